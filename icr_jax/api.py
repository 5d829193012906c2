"""The two entry points: ``compute_icr`` (one grasp) and ``compute_icr_batch`` (many grasps of
one object under one contact model and task).

Both run through an :class:`~icr_jax.engine.Engine` (from ``engine.default_engines`` unless an
EngineCache is given).  ``compute_icr`` raises an ICRError for a bad grasp unless
``throw=False``; ``compute_icr_batch`` gives every grasp a Status and raises for none.
"""
from __future__ import annotations

from typing import Optional

from icr_jax.grasp._contact import ContactModel
from icr_jax.engine._engine import EngineCache, engine_for
from icr_jax.mesh._object import GraspObject
from icr_jax.engine._method import Method
from icr_jax.engine._preparation import check_object
from icr_jax.errors import InvalidMeshError
from icr_jax.result import BatchResult, ICRResult
from icr_jax.grasp._tws import TaskWrenchSpace

__all__ = ["compute_icr", "compute_icr_batch"]


def compute_icr_batch(obj: GraspObject, grasps, contact: Optional[ContactModel] = None,
                      tws: Optional[TaskWrenchSpace] = None, test: str = "primitive",
                      explore: str = "connected", throw: bool = False, dtype=None, *,
                      method: Optional[Method] = None, engines: Optional[EngineCache] = None,
                      hulls=None, prepared=None, **knobs) -> BatchResult:
    """Independent contact regions of many grasps at once.

    Args:
      obj, contact, tws, test, explore, dtype: as :func:`icr_jax.compute_icr`.
      grasps: (B, N) vertex ids, one grasp per row (B = 0 gives an empty BatchResult).
      throw: raise the first non-OK grasp's ICRError instead of reporting it.
      method: implementation choices (:class:`icr_jax.Method`); ``knobs`` (any Method field by
        name, e.g. ``batch_size=16`` or ``kernel="lanes"``) replace its fields.  No choice
        changes a region.
      engines: the EngineCache to take the engine from (default ``engine.default_engines``);
        or use ``Engine(obj, contact, method).run(...)`` directly.
      hulls: the grasps' hulls if already computed (``random_grasps(..., return_hulls=True)`` or
        ``icr.grasp_wrench_space``): one GraspWrenchSpace or None per grasp; Qhull then runs only
        for the None entries.  Each is checked against the grasp's wrenches.
      prepared: instead of ``hulls``, the grasps' host preparation (hulls, eps and search zones:
        ``prepare_batch(obj, grasps, contact, tws)``, one PreparedGrasp per grasp), e.g. to run
        both tests on the same grasps while building their zones once; checked against the
        grasps, the contact model's wrenches and the TWS's eps.  Its time is then not in
        ``timing_s["hull"]``.
    Returns:
      BatchResult; ``regions[i]`` equals ``compute_icr(obj, grasps[i], ...).regions``.
    """
    check_object(obj)
    method = Method.of(method, **knobs)
    engine = engine_for(engines, obj, contact, method)
    return engine.run(grasps, tws, test, explore, throw, dtype, hulls=hulls, prepared=prepared)


def compute_icr(obj: GraspObject, grasp, contact: Optional[ContactModel] = None,
                tws: Optional[TaskWrenchSpace] = None, test: str = "primitive", explore: str = "connected",
                throw: bool = True, dtype=None, *, method=None, engines=None, **knobs) -> ICRResult:
    """Independent contact regions of one grasp.

    Args:
      obj: the object (``load_object``).
      grasp: (N,) distinct vertex ids, the seeds.
      contact: contact model (default ``Frictional(mu=0.5, edges=8)``), the same for every finger.
      tws: task wrench space (default ``InsphereTWS(0.75)``, the paper's benchmark TWS).
      test: "primitive" (paper Alg. 3), "lp" (Alg. 2, exact: decisions equal HiGHS's) or "roa"
        (Roa-Suarez, paper Sec. III-A: a primitive wrench strictly inside the intersection of
        the finger's zones; see icr_jax.device._inclusion).
      explore: "connected" (each region is the component of qualifying vertices holding its
        seed, as the paper's BFS) or "all" (every qualifying vertex, plus the seed).
      throw: raise an ICRError when the grasp is not force closure, its hull fails or the TWS
        is not contained; with ``throw=False`` a result with that ``status`` and empty regions.
      dtype: device dtype, float32 (default) or float64; the regions are the same either way.
      method, engines, knobs: as :func:`icr_jax.compute_icr_batch` (one grasp per kernel call
        unless ``batch_size`` says otherwise).  The grasp runs through the batch path: the same
        kernels and certification as ``compute_icr_batch``, and the same engine (its tables and
        compiled kernels) for the same object, contact model and Method.
    Returns:
      ICRResult.
    """
    if not isinstance(obj, GraspObject):
        raise InvalidMeshError(f"obj must be a GraspObject (icr.load_object), got {type(obj).__name__}")
    method = Method.of(method, **knobs)
    engine = engine_for(engines, obj, contact, method)
    return engine.icr(grasp, tws, test, explore, throw, dtype)
