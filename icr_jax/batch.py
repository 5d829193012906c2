"""The batch layer: many grasps of one object under one contact model and task.

``compute_icr_batch`` runs the grasps through an :class:`~icr_jax.engine.Engine` (from
``engine.default_engines`` unless an EngineCache or an engine is given); ``random_grasps``
draws force-closure grasps.  Every grasp gets a Status; nothing raises for a single bad grasp.
"""
from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor
from typing import Optional

import numpy as np

from .contact import ContactModel
from .engine import EngineCache, default_engines
from .errors import ICRError, InvalidGraspError, InvalidOptionError
from .icr import check_grasp, check_options, default_contact, default_tws
from .mesh import GraspObject
from .method import Method
from .preparation import check_object, host_threads, prepare_batch
from .result import BatchResult
from .schedule import plan_capacities
from .tws import TaskWrenchSpace
from .wrenches import wrench_table

__all__ = ["BatchResult", "compute_icr_batch", "random_grasps", "prepare_batch", "plan_capacities"]


def compute_icr_batch(obj: GraspObject, grasps, contact: Optional[ContactModel] = None,
                      tws: Optional[TaskWrenchSpace] = None, test: str = "primitive",
                      explore: str = "connected", throw: bool = False, dtype=None, *,
                      method: Optional[Method] = None, engines: Optional[EngineCache] = None,
                      hulls=None, prepared=None, **knobs) -> BatchResult:
    """Independent contact regions of many grasps at once.

    Args:
      obj, contact, tws, test, explore, dtype: as :func:`icr_jax.compute_icr`.
      grasps: (B, N) vertex ids, one grasp per row.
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
    engine = (default_engines if engines is None else engines).get(obj, contact, method)
    return engine.run(grasps, tws, test, explore, throw, dtype, hulls=hulls, prepared=prepared)


def _hull_bytes(h) -> int:
    """Bytes held by a GraspWrenchSpace's arrays."""
    return int(sum(x.nbytes for x in (h.wrenches, h.A, h.b, h.simplices, h.vertices)))


def random_grasps(obj: GraspObject, contact: Optional[ContactModel] = None, n_fingers: int = 4,
                  count: int = 1, seed: int = 0, min_radius: float = 1e-10, max_tries: Optional[int] = None,
                  tws: Optional[TaskWrenchSpace] = None, return_hulls: bool = False, threads: Optional[int] = None,
                  hull_memory: Optional[int] = None):
    """Random force-closure grasps: distinct vertex ids drawn uniformly, kept when force closure.

    Deterministic for a seed (numpy's PCG64).  A candidate is kept when its GWS insphere
    radius exceeds ``min_radius`` (and, if ``tws`` is given, the TWS is contained).  Candidates
    whose wrenches can cheaply be separated from the origin (gws.separated_from_origin) are
    certainly not force closure and skip Qhull; that changes the time, not the grasps.

    Args:
      count: grasps wanted.  max_tries: candidates drawn at most (default 200 * count + 1000).
      return_hulls: also return the kept grasps' GraspWrenchSpace list, to pass to
        ``compute_icr_batch(..., hulls=...)`` so the hulls are not computed again.
      threads: host threads for Qhull (default: the CPUs available, at most 8).
      hull_memory: with ``return_hulls``, keep hulls only while their arrays total at most this
        many bytes (draw order); the later entries of the list are None (compute_icr_batch then
        runs Qhull for those).  A cup hull at L = 8 takes about 0.12 MB.  Default: no limit.
    Returns:
      (count, n_fingers) int64; with ``return_hulls``, (grasps, list of count hulls).
    Raises:
      ICRError: fewer than ``count`` force-closure grasps were found within ``max_tries``.
    """
    from .gws import grasp_wrench_space, separated_from_origin
    from .errors import HullError
    from .tws import epsilon

    contact = default_contact() if contact is None else contact
    check_options(contact, tws if tws is not None else default_tws(), "primitive", "connected", "auto", obj)
    if not isinstance(obj, GraspObject):
        check_grasp(obj, ())  # raises InvalidMeshError naming the type
    if isinstance(seed, (bool, np.bool_)) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise InvalidOptionError(f"seed must be an integer >= 0, got {seed!r}")
    S = obj.num_points
    if not (isinstance(n_fingers, (int, np.integer)) and 1 <= n_fingers <= S):
        raise InvalidGraspError(f"n_fingers must be an integer in 1..{S}, got {n_fingers!r}")
    if not (isinstance(count, (int, np.integer)) and count >= 0):
        raise InvalidGraspError(f"count must be an integer >= 0, got {count!r}")
    threads = host_threads(threads)
    if hull_memory is not None and (isinstance(hull_memory, bool) or not isinstance(hull_memory, (int, np.integer))
                                    or hull_memory < 0):
        raise InvalidOptionError(f"hull_memory must be an integer >= 0 (bytes) or None, got {hull_memory!r}")
    budget = np.inf if hull_memory is None else int(hull_memory)
    W64 = wrench_table(obj, contact)
    K = W64.shape[2]
    rng = np.random.default_rng(seed)
    max_tries = max_tries if max_tries is not None else 200 * count + 1000
    out, hulls, tries = [], [], 0
    kept = hulled = 0
    # a separated candidate has every b <= 0, so it could only be kept with min_radius < 0
    prefilter = min_radius >= 0

    def hull(c):
        try:
            gws = grasp_wrench_space(W64[c])
        except HullError:
            return None
        if not gws.insphere_radius > min_radius:
            return None
        if tws is not None and not bool(np.all(epsilon(tws, gws.A, gws.b) <= gws.b)):
            return None
        return gws

    with ThreadPoolExecutor(threads, thread_name_prefix="icr_jax-qhull") as pool:
        while len(out) < count:
            n_draw = min(max(64, 4 * (count - len(out))), max_tries - tries)
            if n_draw <= 0:
                raise ICRError(f"found only {len(out)} of {count} force-closure grasps with {n_fingers} fingers "
                               f"in {tries} random tries (min_radius {min_radius}); the contact model may be too "
                               f"weak for this object (try more fingers or more friction)")
            cands = np.stack([rng.choice(S, size=n_fingers, replace=False) for _ in range(n_draw)])
            tries += n_draw
            todo = np.ones(n_draw, bool)
            if prefilter:
                todo = ~separated_from_origin(W64[cands].reshape(n_draw, -1, K))
            # Qhull the candidates in draw order, a chunk at a time, and stop once enough are kept:
            # a batch draws several times what it needs (the grasps kept are the first force-
            # closure ones in draw order, exactly as if every candidate were tested), so hulls
            # of candidates after the last one kept would be wasted
            idx = np.flatnonzero(todo)
            pos = 0
            while pos < idx.size and len(out) < count:
                rate = (kept + 1) / (hulled + 1)          # running acceptance of Qhull'd candidates
                k = int(min(idx.size - pos, max(4 * threads, np.ceil((count - len(out)) / rate))))
                chunk = idx[pos:pos + k]
                pos += k
                for j, h in zip(chunk, pool.map(hull, cands[chunk], chunksize=max(1, k // (4 * threads)))):
                    hulled += 1
                    if h is not None:
                        kept += 1
                        if len(out) < count:
                            out.append(cands[j])
                            size = _hull_bytes(h)
                            hulls.append(h if size <= budget else None)
                            # later hulls are dropped too once one did not fit: the kept ones
                            # stay a prefix of the grasps
                            budget = budget - size if size <= budget else -1
    grasps = np.array(out, dtype=np.int64).reshape(count, n_fingers)
    return (grasps, hulls) if return_hulls else grasps

