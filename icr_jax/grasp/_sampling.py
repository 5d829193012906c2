"""Random force-closure grasps: the sampling stage in front of the batch layer.

Candidates are drawn uniformly (distinct vertex ids), screened by a certified, batched test
that proves most non-force-closure candidates so without Qhull (:func:`gws.separated_from_origin`:
a direction d with d . w > 0 for every wrench w of the candidate), and only the rest go to
Qhull, in a thread pool (scipy's Qhull releases the GIL).  The hulls of the kept grasps can be
returned so that the regions do not compute them again.

The thread pool is the caller's (``pool=``, e.g. one kept per sweep worker) or one made for
the call; nothing is kept between calls here.
"""
from __future__ import annotations

from concurrent.futures import Executor, ThreadPoolExecutor
from contextlib import nullcontext
from typing import Optional, Union

import numpy as np

from icr_jax.grasp._contact import ContactModel
from icr_jax.errors import HullError, ICRError, InvalidGraspError, InvalidOptionError, check_int, real_number
from icr_jax.grasp._gws import grasp_wrench_space, separated_from_origin
from icr_jax.grasp._prepare import check_contact, check_grasp, check_options, default_contact
from icr_jax.mesh._object import GraspObject
from icr_jax.grasp._prepare import host_threads
from icr_jax.grasp._tws import TaskWrenchSpace, epsilon
from icr_jax.grasp._wrenches import wrench_table

__all__ = ["random_grasps", "hull_bytes", "thread_count"]


def hull_bytes(h) -> int:
    """Bytes held by a GraspWrenchSpace's arrays."""
    return int(sum(x.nbytes for x in (h.wrenches, h.A, h.b, h.simplices, h.vertices)))


def thread_count(threads=None) -> int:
    """The host thread count asked for (validated), or the CPUs this process may use, at most 8
    (``preparation.host_threads``: Qhull threads are counted alike for sampling and batches)."""
    return host_threads(threads)


def _check_arguments(obj, contact, tws, n_fingers, count, seed, hull_memory, max_tries, min_radius):
    check_contact(contact, obj)
    if tws is not None:
        check_options(contact, tws, "primitive", "connected", obj)
    if not isinstance(obj, GraspObject):
        check_grasp(obj, ())  # raises InvalidMeshError naming the type
    if not isinstance(seed, np.random.SeedSequence):
        check_int("seed", seed, 0, hint=" or a numpy.random.SeedSequence")
    check_int("n_fingers", n_fingers, 1, obj.num_points, InvalidGraspError)
    n_ok = int(obj.graspable.sum())
    if n_ok < n_fingers:
        raise InvalidGraspError(f"n_fingers={n_fingers} needs as many graspable vertices, but only {n_ok} of "
                                f"{obj.num_points} vertices are graspable (the others lie on internal bodies, "
                                f"enclosed by another body: obj.info['internal_bodies'])")
    check_int("count", count, 0, error=InvalidGraspError)
    if hull_memory is not None:
        check_int("hull_memory", hull_memory, 0, hint=" (bytes) or None")
    if max_tries is not None:
        check_int("max_tries", max_tries, 1, hint=" or None")
    if real_number(min_radius, finite=False) is None:   # -inf keeps every hull
        raise InvalidOptionError(f"min_radius must be a number (not nan), got {min_radius!r}")


def _check_wrenches(obj, contact, W) -> np.ndarray:
    W = np.asarray(W)
    want = (obj.num_points, contact.num_columns(obj.dim), obj.wrench_dim)
    if W.shape != want or W.dtype != np.float64:
        raise InvalidOptionError(f"wrenches must be wrench_table(obj, contact): float64 of shape {want}, "
                                 f"got {W.dtype} of shape {W.shape}")
    return W


def random_grasps(obj: GraspObject, contact: Optional[ContactModel] = None, n_fingers: int = 4,
                  count: int = 1, seed: Union[int, np.random.SeedSequence] = 0, min_radius: float = 1e-10,
                  max_tries: Optional[int] = None, tws: Optional[TaskWrenchSpace] = None,
                  return_hulls: bool = False, threads: Optional[int] = None, hull_memory: Optional[int] = None,
                  screen: bool = True, pool: Optional[Executor] = None, wrenches: Optional[np.ndarray] = None,
                  among=None):
    """Random force-closure grasps: distinct vertex ids drawn uniformly, kept when force closure.

    Only graspable vertices are drawn (``obj.graspable``: not on internal bodies); when every
    vertex is graspable the draws are those of ``rng.choice(S, n_fingers, replace=False)``.
    Deterministic for a seed (numpy's PCG64 from ``numpy.random.default_rng(seed)``).  A candidate
    is kept when its GWS insphere radius exceeds ``min_radius`` (and, if ``tws`` is given, the TWS
    is contained).  The kept grasps are the first such candidates in draw order.

    Args:
      count: grasps wanted.  max_tries: candidates drawn at most (default 200 * count + 1000).
      seed: an integer >= 0 or a ``numpy.random.SeedSequence`` (e.g. one chunk's of a sweep).
      return_hulls: also return the kept grasps' GraspWrenchSpace list, to pass to
        ``compute_icr_batch(..., hulls=...)`` so the hulls are not computed again.
      threads: host threads for Qhull (default: the CPUs available, at most 8).
      hull_memory: with ``return_hulls``, keep hulls only while their arrays total at most this
        many bytes (draw order); the later entries of the list are None (compute_icr_batch then
        runs Qhull for those).  A cup hull at L = 8 takes about 0.12 MB.  Default: no limit.
      screen: first reject the candidates that ``gws.separated_from_origin`` proves not force
        closure (batched, certified), so Qhull runs only on the rest.  It changes the time, never
        the grasps (a separated candidate has every facet offset b <= 0, so no min_radius >= 0
        could keep it); off, Qhull decides every candidate.
      pool: a ``concurrent.futures.Executor`` to run Qhull in (default: a pool of ``threads``
        threads made for this call).
      wrenches: the caller's ``wrench_table(obj, contact)`` (S, M, K) float64; None: computed here.
      among: (K,) vertex ids to draw fingers from (e.g. ``obj.sites``, as ``icr.best_grasp`` does;
        those on internal bodies are left out); None: every graspable vertex.
    Returns:
      (count, n_fingers) int64; with ``return_hulls``, (grasps, list of count hulls).
    Raises:
      ICRError: fewer than ``count`` force-closure grasps were found within ``max_tries``.
      InvalidGraspError: fewer graspable vertices than ``n_fingers``.
    """
    contact = default_contact() if contact is None else contact
    _check_arguments(obj, contact, tws, n_fingers, count, seed, hull_memory, max_tries, min_radius)
    threads = thread_count(threads)
    budget = np.inf if hull_memory is None else int(hull_memory)
    W64 = wrench_table(obj, contact) if wrenches is None else _check_wrenches(obj, contact, wrenches)
    ids = np.flatnonzero(obj.graspable) if among is None else _check_among(obj, among, n_fingers)
    rng = np.random.default_rng(seed)
    max_tries = max_tries if max_tries is not None else 200 * count + 1000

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

    if pool is None and threads > 1:
        ctx = ThreadPoolExecutor(threads, thread_name_prefix="icr_jax-sampling")
    else:
        ctx = nullcontext(pool)
    with ctx as ex:
        out, hulls = _draw(ids, W64, rng, n_fingers, count, max_tries, min_radius,
                           screen and min_radius >= 0, hull, ex, threads, budget)
    grasps = np.array(out, dtype=np.int64).reshape(count, n_fingers)
    return (grasps, hulls) if return_hulls else grasps


def _check_among(obj, among, n_fingers) -> np.ndarray:
    from icr_jax.mesh._object import vertex_ids

    ids = np.unique(vertex_ids(among, obj.num_points, "candidate vertex id").reshape(-1))
    ids = ids[obj.graspable[ids]]                        # never a finger on an internal body
    if len(ids) < n_fingers:
        raise InvalidGraspError(f"{n_fingers} fingers need {n_fingers} distinct graspable candidate vertices; "
                                f"only {len(ids)} given")
    return ids


def _draw(ids, W64, rng, n_fingers, count, max_tries, min_radius, screen, hull, ex, threads, budget):
    """The drawing loop of random_grasps: (kept candidates, their hulls or None past ``budget``).

    Candidates are drawn from the vertex ids ``ids`` (sorted), as positions into it: with every
    vertex graspable (ids = 0..S-1) they are the ids ``rng.choice(S, ...)`` gives.
    """
    K = W64.shape[2]
    S = len(ids)
    remap = S < W64.shape[0]
    out, hulls, tries = [], [], 0
    kept = hulled = 0
    run = ex.map if ex is not None else (lambda f, xs, chunksize=1: map(f, xs))
    while len(out) < count:
        n_draw = min(max(64, 4 * (count - len(out))), max_tries - tries)
        if n_draw <= 0:
            raise ICRError(f"found only {len(out)} of {count} force-closure grasps with {n_fingers} fingers "
                           f"in {tries} random tries (min_radius {min_radius}); the contact model may be too "
                           f"weak for this object (try more fingers or more friction)")
        cands = np.stack([rng.choice(S, size=n_fingers, replace=False) for _ in range(n_draw)])
        if remap:
            cands = ids[cands]
        tries += n_draw
        todo = np.ones(n_draw, bool)
        if screen:
            todo = ~separated_from_origin(W64[cands].reshape(n_draw, -1, K))
        # Qhull the candidates in draw order, a chunk at a time, and stop once enough are kept:
        # the grasps kept are the first force-closure ones in draw order, exactly as if every
        # candidate were tested, and hulls of candidates after the last one kept would be wasted
        idx = np.flatnonzero(todo)
        pos = 0
        while pos < idx.size and len(out) < count:
            rate = (kept + 1) / (hulled + 1)          # running acceptance of Qhull'd candidates
            k = int(min(idx.size - pos, max(4 * threads, np.ceil((count - len(out)) / rate))))
            chunk = idx[pos:pos + k]
            pos += k
            for j, h in zip(chunk, run(hull, cands[chunk], chunksize=max(1, k // (4 * threads)))):
                hulled += 1
                if h is None:
                    continue
                kept += 1
                if len(out) < count:
                    out.append(cands[j])
                    size = hull_bytes(h)
                    hulls.append(h if size <= budget else None)
                    # later hulls are dropped too once one did not fit: the kept ones stay a
                    # prefix of the grasps
                    budget = budget - size if size <= budget else -1
    return out, hulls
