"""icr_jax: Independent Contact Regions for force-closure grasps, in JAX.

Pipeline (one module per stage): mesh -> wrenches -> gws, zones (host, Qhull) ->
inclusion (jit) -> growth (jit) -> result.  On top: icr (one grasp), engine, runner and
schedule (the batch path and its kernel calls), batch, kernels (the functional core), sweep
and cluster, cli, plot.  See README.md.

Importing icr_jax changes no environment variable and no JAX setting: it imports nothing (not
even JAX) until a name is used, and then sets nothing itself.  Call
:func:`use_native_loops` first thing in a program for XLA's native-loop option (faster growth
kernel on CPU; see :mod:`icr_jax.xla_flags`).  Submodules (``icr_jax.data``, ``icr_jax.plot``,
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
    "xla_flags": ("use_native_loops", "native_loops"),
    "cache": ("enable_compilation_cache",),
    "mesh": ("load_object", "from_trimesh", "from_arrays", "GraspObject", "MeshWarning"),
    "refinement": ("refine",),
    "contact": ("Frictionless", "Frictional", "SoftFinger"),
    "wrenches": ("primitive_wrenches",),
    "tws": ("SphereTWS", "InsphereTWS", "DiscreteTWS"),
    "task": ("ows_tws", "minkowski_tws"),
    "planar": ("planar_object", "ellipse"),
    "gws": ("grasp_wrench_space", "GraspWrenchSpace"),
    "icr": ("compute_icr",),
    "result": ("ICRResult", "Status", "BatchResult"),
    "batch": ("compute_icr_batch",),
    "sampling": ("random_grasps",),
    "grasp_search": ("best_grasp",),
    "engine": ("Engine", "EngineCache"),
    "method": ("Method",),
    "errors": ("ICRError", "InvalidMeshError", "InvalidGraspError", "InvalidContactError",
               "InvalidTaskError", "InvalidOptionError", "NotForceClosureError",
               "TWSNotContainedError", "HullError", "CapacityError", "SweepError"),
}
_HOME = {name: module for module, names in _EXPORTS.items() for name in names}

__all__ = [name for names in _EXPORTS.values() for name in names]

if _TYPE_CHECKING:   # what static tools (type checkers, editors) see; the same names as _EXPORTS
    from .xla_flags import use_native_loops, native_loops  # noqa: F401
    from .cache import enable_compilation_cache  # noqa: F401
    from .mesh import load_object, from_trimesh, from_arrays, GraspObject, MeshWarning  # noqa: F401
    from .refinement import refine  # noqa: F401
    from .contact import Frictionless, Frictional, SoftFinger  # noqa: F401
    from .wrenches import primitive_wrenches  # noqa: F401
    from .tws import SphereTWS, InsphereTWS, DiscreteTWS  # noqa: F401
    from .task import ows_tws, minkowski_tws  # noqa: F401
    from .planar import planar_object, ellipse  # noqa: F401
    from .gws import grasp_wrench_space, GraspWrenchSpace  # noqa: F401
    from .icr import compute_icr  # noqa: F401
    from .result import ICRResult, Status, BatchResult  # noqa: F401
    from .batch import compute_icr_batch  # noqa: F401
    from .sampling import random_grasps  # noqa: F401
    from .grasp_search import best_grasp  # noqa: F401
    from .engine import Engine, EngineCache  # noqa: F401
    from .method import Method  # noqa: F401
    from .errors import (ICRError, InvalidMeshError, InvalidGraspError, InvalidContactError,  # noqa: F401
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
