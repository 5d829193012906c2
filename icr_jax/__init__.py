"""icr_jax: Independent Contact Regions for force-closure grasps, in JAX.

Subpackages, in pipeline order: ``mesh`` (the object) -> ``grasp`` (wrenches, TWS, GWS and
search zones, on the host, Qhull) -> ``device`` (decision rule, inclusion tests and region
growth under jit) -> ``finish`` (host float64 decisions) -> ``result``.  On top: ``kernels``
(the functional core), ``engine`` (the batch path), ``api`` (compute_icr,
compute_icr_batch), ``search`` (best_grasp), ``sweep``, ``cli``, ``plot``; ``analysis``
measures results.  See docs/architecture.md.

Importing icr_jax changes no environment variable and no JAX setting: it imports nothing (not
even JAX) until a name is used, and then sets nothing itself.  Call
:func:`use_native_loops` first thing in a program for XLA's native-loop option (faster growth
kernel on CPU; see :mod:`icr_jax.engine._xla_flags`).  Submodules (``icr_jax.data``, ``icr_jax.plot``,
``icr_jax.analysis``, ``icr_jax.sweep``, ...) load on first attribute access too.
"""
import importlib as _importlib
import importlib.util as _importlib_util
from typing import TYPE_CHECKING as _TYPE_CHECKING

__version__ = "0.1.0"

# the public names, by the module that defines them.  Each loads on first access, so that
# ``import icr_jax`` imports no JAX (JAX's own import sets TF_CPP_MIN_LOG_LEVEL and, without
# TPUs, TPU_SKIP_MDS_QUERY) and costs nothing until something is used
_EXPORTS = {
    "engine": ("use_native_loops", "native_loops", "enable_compilation_cache", "Engine", "EngineCache", "Method"),
    "mesh": ("load_object", "from_trimesh", "from_arrays", "GraspObject", "MeshWarning", "refine", "planar_object",
             "ellipse"),
    "grasp": ("Frictionless", "Frictional", "SoftFinger", "primitive_wrenches", "SphereTWS", "InsphereTWS",
              "DiscreteTWS", "ows_tws", "minkowski_tws", "grasp_wrench_space", "GraspWrenchSpace", "random_grasps"),
    "search": ("best_grasp",),
    "api": ("compute_icr", "compute_icr_batch"),
    "result": ("ICRResult", "BatchResult"),
    "errors": ("Status", "ICRError", "InvalidMeshError", "InvalidGraspError", "InvalidContactError",
               "InvalidTaskError", "InvalidOptionError", "NotForceClosureError",
               "TWSNotContainedError", "HullError", "CapacityError", "SweepError"),
}
_HOME = {name: module for module, names in _EXPORTS.items() for name in names}

__all__ = [name for names in _EXPORTS.values() for name in names]

if _TYPE_CHECKING:   # what static tools (type checkers, editors) see; the same names as _EXPORTS
    from .engine import (use_native_loops, native_loops, enable_compilation_cache, Engine, EngineCache,  # noqa: F401
                         Method)
    from .mesh import (load_object, from_trimesh, from_arrays, GraspObject, MeshWarning, refine,  # noqa: F401
                       planar_object, ellipse)
    from .grasp import (Frictionless, Frictional, SoftFinger, primitive_wrenches, SphereTWS,  # noqa: F401
                        InsphereTWS, DiscreteTWS, ows_tws, minkowski_tws, grasp_wrench_space, GraspWrenchSpace,
                        random_grasps)
    from .search import best_grasp  # noqa: F401
    from .api import compute_icr, compute_icr_batch  # noqa: F401
    from .result import ICRResult, BatchResult  # noqa: F401
    from .errors import (Status, ICRError, InvalidMeshError, InvalidGraspError, InvalidContactError,  # noqa: F401
                         InvalidTaskError, InvalidOptionError, NotForceClosureError, TWSNotContainedError,
                         HullError, CapacityError, SweepError)


def __getattr__(name: str):
    """A public name or a submodule, imported on first access (``icr_jax.compute_icr``,
    ``icr_jax.data.cup()`` after ``import icr_jax``)."""
    if name in _HOME:
        value = getattr(_importlib.import_module(f".{_HOME[name]}", __name__), name)
        globals()[name] = value
        return value
    if not name.startswith("_") and _importlib_util.find_spec(f"{__name__}.{name}") is not None:
        return _importlib.import_module(f".{name}", __name__)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__():
    import pkgutil
    return sorted(set(globals()) | set(_HOME)
                  | {m.name for m in pkgutil.iter_modules(__path__) if not m.name.startswith("_")})
