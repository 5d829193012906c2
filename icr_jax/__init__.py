"""icr_jax: Independent Contact Regions for force-closure grasps, in JAX.

Pipeline (one module per stage): mesh -> wrenches -> gws, zones (host, Qhull) ->
inclusion (jit) -> growth (jit) -> icr (results).  See DESIGN.md and README.md.

Importing icr_jax changes no environment variable and no JAX setting.  Call
:func:`use_native_loops` first thing in a program for XLA's native-loop option (faster growth
kernel on CPU; see :mod:`icr_jax.xla_flags`).  Submodules not imported here (``icr_jax.data``,
``icr_jax.plot``, ``icr_jax.analysis``, ``icr_jax.sweep``, ...) load on first attribute access.
"""
import importlib as _importlib
import importlib.util as _importlib_util

from .batch import BatchResult, compute_icr_batch
from .cache import enable_compilation_cache
from .engine import Engine, EngineCache
from .contact import Frictional, Frictionless, SoftFinger
from .errors import (CapacityError, HullError, ICRError, InvalidContactError, InvalidGraspError,
                     InvalidMeshError, InvalidOptionError, InvalidTaskError, NotForceClosureError,
                     SweepError, TWSNotContainedError)
from .gws import GraspWrenchSpace, grasp_wrench_space
from .icr import compute_icr
from .method import Method
from .mesh import GraspObject, from_arrays, from_trimesh, load_object
from .planar import ellipse, planar_object
from .refine import refine
from .result import ICRResult, Status
from .sampling import random_grasps
from .task import minkowski_tws, ows_tws
from .tws import DiscreteTWS, InsphereTWS, SphereTWS
from .wrenches import primitive_wrenches
from .xla_flags import native_loops, use_native_loops

__version__ = "0.1.0"

__all__ = [
    "use_native_loops", "native_loops", "enable_compilation_cache",
    "load_object", "from_trimesh", "from_arrays", "GraspObject", "refine",
    "Frictionless", "Frictional", "SoftFinger", "primitive_wrenches",
    "SphereTWS", "InsphereTWS", "DiscreteTWS", "ows_tws", "minkowski_tws",
    "planar_object", "ellipse",
    "grasp_wrench_space", "GraspWrenchSpace",
    "compute_icr", "ICRResult", "Status", "compute_icr_batch", "BatchResult", "random_grasps",
    "Engine", "EngineCache", "Method",
    "ICRError", "InvalidMeshError", "InvalidGraspError", "InvalidContactError", "InvalidTaskError",
    "InvalidOptionError", "NotForceClosureError", "TWSNotContainedError", "HullError", "CapacityError",
    "SweepError",
]


def __getattr__(name: str):
    """Import a submodule on first access (``icr_jax.data.cup()`` after ``import icr_jax``)."""
    if not name.startswith("_") and _importlib_util.find_spec(f"{__name__}.{name}") is not None:
        return _importlib.import_module(f".{name}", __name__)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__():
    import pkgutil
    return sorted(set(globals()) | {m.name for m in pkgutil.iter_modules(__path__) if not m.name.startswith("_")})
