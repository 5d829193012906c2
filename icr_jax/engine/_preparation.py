"""Host preparation of a batch: checks, then Qhull, eps and search zones of every grasp.

Qhull runs in a thread pool (scipy's Qhull releases the GIL); eps and zones, short numpy steps
that hold the GIL, run on the calling thread as the pool delivers the hulls.  Nothing raises
for a single bad grasp: each gets a PreparedGrasp with its Status.
"""
from __future__ import annotations

import time
from concurrent.futures import Executor, ThreadPoolExecutor
from functools import partial
from typing import Optional

import numpy as np

from icr_jax.grasp._contact import ContactModel
from icr_jax.errors import HullError, InvalidGraspError, InvalidMeshError, InvalidOptionError
from icr_jax.grasp._gws import grasp_wrench_space
from icr_jax.grasp._prepare import PreparedGrasp, check_grasp, check_options, hull_failed, prepare_grasp, check_grasps, host_threads
from icr_jax.mesh._object import GraspObject
from icr_jax.result import Status
from icr_jax.grasp._tws import TaskWrenchSpace
from icr_jax.grasp._wrenches import wrench_table

__all__ = ["prepare_batch", "prepare_stream", "check_prepared", "check_object"]

def check_object(obj):
    if not isinstance(obj, GraspObject):
        raise InvalidMeshError(f"obj must be a GraspObject (icr.load_object), got {type(obj).__name__}")


def _rows_ok(obj: GraspObject, g: np.ndarray):
    """(B,) bool: the rows of ``g`` (B, N) that ``check_grasp`` accepts, decided for all rows at once
    (ids in range, none repeated); None for a dtype that needs check_grasp's own handling."""
    if g.dtype == bool or not np.issubdtype(g.dtype, np.integer):
        return None
    s = np.sort(g, axis=1)
    return (s[:, 0] >= 0) & (s[:, -1] < obj.num_points) & np.all(s[:, 1:] != s[:, :-1], axis=1)


def _row_ids(obj: GraspObject, row, ok) -> np.ndarray:
    """check_grasp(obj, row), skipped for a row already known valid (``ok`` from _rows_ok)."""
    return np.array(row, np.int64) if ok else check_grasp(obj, row)   # a copy, as check_grasp gives


def _hull_of(h, ids: np.ndarray, W64: np.ndarray) -> bool:
    """Whether hull ``h`` was computed from the wrenches of grasp ``ids`` in table W64 (S, M, K)."""
    K = W64.shape[2]
    return h.wrenches.shape == (len(ids) * W64.shape[1], K) and np.array_equal(h.wrenches, W64[ids].reshape(-1, K))


def _per_grasp(name: str, value, B: int, what: str) -> list:
    """``value`` as a list of B entries, one per grasp (an InvalidOptionError naming ``name`` otherwise)."""
    try:
        out = list(value)
    except TypeError:
        raise InvalidOptionError(f"{name} must be a list of {what}, got {value!r:.100}") from None
    if len(out) != B:
        raise InvalidOptionError(f"{name} has {len(out)} entries for {B} grasps")
    return out


def _check_hulls(obj, hulls, W64, g, ok):
    """The hulls given to compute_icr_batch, checked against the grasps' own wrenches.

    ``ok``: _rows_ok(obj, g).  Rows that are not valid grasps are left to prepare_batch (status
    INVALID_GRASP)."""
    from icr_jax.grasp._gws import GraspWrenchSpace

    if hulls is None:
        return [None] * len(g)
    hulls = _per_grasp("hulls", hulls, len(g), "GraspWrenchSpace (one per grasp)")
    for i, (h, row) in enumerate(zip(hulls, g)):
        if h is None:
            continue
        if not isinstance(h, GraspWrenchSpace):
            raise InvalidOptionError(f"hulls[{i}] must be a GraspWrenchSpace or None, got {type(h).__name__}")
        try:
            r = _row_ids(obj, row, ok is not None and ok[i])
        except InvalidGraspError:
            continue
        if not _hull_of(h, r, W64):
            raise InvalidOptionError(f"hulls[{i}] was not computed from grasp {r.tolist()} under this contact "
                                     f"model and origin (its wrenches differ)")
    return hulls


def check_prepared(obj: GraspObject, prepared, W64: np.ndarray, g: np.ndarray, tws: TaskWrenchSpace) -> list:
    """The prepared grasps given to compute_icr_batch, checked against these grasps, this
    contact model (the hulls' wrenches) and this TWS (the zones' eps)."""
    from icr_jax.grasp._tws import epsilon

    prepared = _per_grasp("prepared", prepared, len(g), "PreparedGrasp (prepare_batch)")
    ok = _rows_ok(obj, g)
    for i, (p, row) in enumerate(zip(prepared, g)):
        if not isinstance(p, PreparedGrasp):
            raise InvalidOptionError(f"prepared[{i}] must be a PreparedGrasp, got {type(p).__name__}")
        try:
            r = _row_ids(obj, row, ok is not None and ok[i])
        except InvalidGraspError:
            if p.status != Status.INVALID_GRASP:
                raise InvalidOptionError(f"prepared[{i}] is not the preparation of grasp row {i}") from None
            continue
        if not np.array_equal(p.grasp, r):
            raise InvalidOptionError(f"prepared[{i}] was prepared for grasp {np.asarray(p.grasp).tolist()}, "
                                     f"not {r.tolist()}")
        h = p.gws
        if h is not None and not _hull_of(h, r, W64):
            raise InvalidOptionError(f"prepared[{i}] was not computed under this contact model and origin "
                                     f"(its wrenches differ)")
        if p.eps is not None and not np.array_equal(p.eps, epsilon(tws, h.A, h.b)):
            raise InvalidOptionError(f"prepared[{i}] was prepared for another task wrench space (its eps differ)")
    return prepared


def prepare_batch(obj: GraspObject, grasps, contact: ContactModel, tws: TaskWrenchSpace,
                  threads: Optional[int] = None, hulls=None) -> list:
    """PreparedGrasp of every row of ``grasps`` (B, N), computed in a thread pool of its own.

    ``hulls``: optional list of B GraspWrenchSpace (or None) already computed for these rows.
    """
    threads = host_threads(threads)
    if threads == 1:
        return list(prepare_stream(obj, grasps, contact, tws, hulls))
    with ThreadPoolExecutor(threads, thread_name_prefix="icr_jax-qhull") as pool:
        return list(prepare_stream(obj, grasps, contact, tws, hulls, pool, threads))


# grasps per task of the Qhull pool: the pool's bookkeeping of a future holds the GIL, so a
# future per grasp would cost more than many hulls; chunks of 8 share it
POOL_CHUNK = 8


def _qhull_of(obj: GraspObject, W64: np.ndarray, row, hull, known: bool):
    """The pool's part of one grasp: (ids, hull or the error, seconds); Qhull releases the GIL."""
    t0 = time.perf_counter()
    try:
        ids = _row_ids(obj, row, known)
    except InvalidGraspError as exc:
        return row, exc, 0.0
    if hull is None:
        try:
            hull = grasp_wrench_space(W64[ids])
        except HullError as exc:
            return ids, exc, time.perf_counter() - t0
    return ids, hull, time.perf_counter() - t0


def _qhull_chunk(obj, W64, items) -> list:
    return [_qhull_of(obj, W64, *a) for a in items]


def _finish(W64: np.ndarray, tws: TaskWrenchSpace, ids, hull, seconds: float) -> PreparedGrasp:
    """eps and zones of one grasp whose hull is known (short numpy steps holding the GIL: the
    calling thread does them while the pool runs Qhull on the next grasps)."""
    if isinstance(hull, InvalidGraspError):
        row = np.asarray(ids)
        return PreparedGrasp(row.astype(np.int64, copy=False) if row.dtype.kind in "iu"
                             else np.zeros(len(row), np.int64), Status.INVALID_GRASP, str(hull),
                             None, None, None, np.nan, 0.0)
    if isinstance(hull, HullError):
        return hull_failed(ids, hull, seconds)
    p = prepare_grasp(W64, ids, tws, gws=hull)
    return p._replace(seconds=p.seconds + seconds)


def prepare_stream(obj: GraspObject, grasps, contact: ContactModel, tws: TaskWrenchSpace, hulls=None,
                   pool: Optional[Executor] = None, threads: int = 1, wrenches: Optional[np.ndarray] = None):
    """The PreparedGrasp of each row of ``grasps``, in row order, as ``pool`` (``threads``
    workers; None: the calling thread alone) delivers them.  An iterator: the caller starts on
    the first grasps while Qhull runs on the next.  The arguments are checked at once, before
    the first grasp is prepared.  ``wrenches``: the caller's ``wrench_table(obj, contact)``
    (S, M, K) float64, computed here when None.
    """
    check_object(obj)
    check_options(contact, tws, "primitive", "connected", obj)   # before any table is built
    W64 = wrench_table(obj, contact) if wrenches is None else wrenches
    g = check_grasps(obj, grasps)
    ok = _rows_ok(obj, g)
    hulls = _check_hulls(obj, hulls, W64, g, ok)
    valid = [False] * len(g) if ok is None else ok.tolist()
    items = list(zip(g, hulls, valid))
    if all(h is not None for h in hulls) or len(items) < 4:
        pool = None  # no Qhull left to run: the rest is short numpy work that threads only slow down

    def stream():
        if pool is None:
            for a in items:
                yield _finish(W64, tws, *_qhull_of(obj, W64, *a))
            return
        c = max(1, min(POOL_CHUNK, len(items) // (4 * threads)))
        chunks = pool.map(partial(_qhull_chunk, obj, W64), [items[i:i + c] for i in range(0, len(items), c)])
        try:
            for chunk in chunks:
                for r in chunk:
                    yield _finish(W64, tws, *r)
        finally:
            chunks.close()   # cancels the grasps not yet started (when the caller stops early)

    return stream()
