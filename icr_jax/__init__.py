"""icr_jax: Independent Contact Regions for force-closure grasps, in JAX.

Pipeline (one module per stage): mesh -> wrenches -> gws, zones (host, Qhull) ->
inclusion (jit) -> growth (jit) -> icr (results).  See DESIGN.md and README.md.
"""
from . import xla_flags as _xla_flags

_xla_flags.request()  # before anything starts JAX

from .batch import BatchResult, compute_icr_batch
from .cache import enable_compilation_cache
from .engine import Engine, EngineCache
from .contact import Frictional, Frictionless, SoftFinger
from .errors import (CapacityError, HullError, ICRError, InvalidContactError, InvalidGraspError,
                     InvalidMeshError, InvalidOptionError, InvalidTaskError, NotForceClosureError,
                     TWSNotContainedError, SweepError)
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

__version__ = "0.1.0"

__all__ = [
    "enable_compilation_cache",
    "load_object", "from_trimesh", "from_arrays", "GraspObject", "refine",
    "Frictionless", "Frictional", "SoftFinger", "primitive_wrenches",
    "SphereTWS", "InsphereTWS", "DiscreteTWS", "ows_tws", "minkowski_tws",
    "planar_object", "ellipse",
    "grasp_wrench_space", "GraspWrenchSpace",
    "compute_icr", "ICRResult", "Status", "compute_icr_batch", "BatchResult", "random_grasps",
    "Engine", "EngineCache", "Method",
    "ICRError", "InvalidMeshError", "InvalidGraspError", "InvalidContactError", "InvalidTaskError",
    "InvalidOptionError", "NotForceClosureError", "TWSNotContainedError", "HullError", "CapacityError", "SweepError",
]
