"""The batch layer: many grasps of one object under one contact model and task.

``compute_icr_batch`` runs the grasps through an :class:`~icr_jax.engine.Engine` (from
``engine.default_engines`` unless an EngineCache is given); ``random_grasps``
(re-exported from :mod:`icr_jax.sampling`) draws force-closure grasps.  Every grasp gets a
Status; nothing raises for a single bad grasp.
"""
from __future__ import annotations

from typing import Optional

from .contact import ContactModel
from .engine import EngineCache, engine_for
from .mesh import GraspObject
from .method import Method
from .preparation import check_object, prepare_batch
from .result import BatchResult
from .sampling import random_grasps  # noqa: F401  (re-exported)
from .tws import TaskWrenchSpace

__all__ = ["BatchResult", "compute_icr_batch", "random_grasps", "prepare_batch"]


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
