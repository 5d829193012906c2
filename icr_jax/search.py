"""Finding a grasp worth computing: the most forgiving of K random force-closure grasps.

:func:`best_grasp` draws K force-closure grasps (:func:`icr_jax.grasp._sampling.random_grasps`) on
the object's grasp sites (``obj.sites``: after ``icr.refine``, points of the original surface
off its creases, the same at every resolution; otherwise every vertex), off internal bodies,
computes their regions in one batch, and keeps the grasp whose smallest region radius is the
largest: the one a hand can miss by the most with every finger.  An unresolved region counts
as radius 0 (its true size is not known), so a grasp with one is only chosen when every grasp
has one.  Ties go to the earliest draw, so a seed gives one grasp.
"""
from __future__ import annotations

from typing import NamedTuple, Optional

import numpy as np

__all__ = ["BestGrasp", "best_grasp", "grasp_candidates"]


class BestGrasp(NamedTuple):
    """What :func:`best_grasp` found.

    Attributes:
      grasp: (N,) int64 vertex ids (the object's numbering).
      result: the :class:`~icr_jax.result.ICRResult` of that grasp.
      index: its place among the K grasps drawn (0-based).
      min_radius: its smallest region radius (mesh units; 0 if a region is not resolved).
      grasps: (K, N) every grasp drawn, in draw order.
      scores: (K,) each one's smallest region radius, as ``min_radius`` (-inf: no regions).
    """

    grasp: np.ndarray
    result: object
    index: int
    min_radius: float
    grasps: np.ndarray
    scores: np.ndarray


def grasp_candidates(obj) -> np.ndarray:
    """(K,) sorted vertex ids where samplers put fingers: ``obj.sites`` (every vertex if None),
    less the vertices of internal bodies (``obj.graspable``)."""
    ids = np.arange(obj.num_points, dtype=np.int64) if obj.sites is None else np.asarray(obj.sites, np.int64)
    return ids[obj.graspable[ids]]


def _scores(batch) -> np.ndarray:
    r = np.where(batch.resolved, batch.radii, 0.0)
    r = np.where(np.isnan(r), 0.0, r)
    s = r.min(axis=1)
    return np.where(np.asarray(batch.status) == 0, s, -np.inf)


def best_grasp(obj, contact=None, tws=None, n_fingers: int = 4, count: int = 16, seed=0,
               test: str = "primitive", explore: str = "connected", among: Optional[np.ndarray] = None) -> BestGrasp:
    """The most forgiving of ``count`` random force-closure grasps (module docstring).

    Args:
      obj: a GraspObject (refined with ``icr.refine`` for regions that mean something).
      contact, tws, test, explore: as :func:`icr_jax.compute_icr` (defaults: Frictional(0.5, 8),
        InsphereTWS(0.75), "primitive", "connected").
      n_fingers: fingers per grasp.  count: grasps drawn (K >= 1); 1 gives a random grasp.
      seed: an integer >= 0 or a numpy SeedSequence (the draw of ``random_grasps``).
      among: (K,) candidate vertex ids (default :func:`grasp_candidates`).
    Returns:
      a :class:`BestGrasp`.
    Raises:
      ICRError: fewer than ``count`` force-closure grasps were found (``random_grasps``).
    """
    from icr_jax.api import compute_icr_batch
    from icr_jax.grasp._prepare import default_contact, default_tws
    from icr_jax.grasp._sampling import random_grasps

    contact = default_contact() if contact is None else contact
    tws = default_tws() if tws is None else tws
    ids = grasp_candidates(obj) if among is None else among
    grasps, hulls = random_grasps(obj, contact, n_fingers=n_fingers, count=count, seed=seed, tws=tws,
                                  return_hulls=True, among=ids)
    batch = compute_icr_batch(obj, grasps, contact=contact, tws=tws, test=test, explore=explore, hulls=hulls)
    scores = _scores(batch)
    k = int(np.argmax(scores))                         # the first of equal scores: the earliest draw
    return BestGrasp(grasps[k], batch.result(k), k, float(max(scores[k], 0.0)), grasps, scores)
