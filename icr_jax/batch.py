"""The batch / sweep layer: many grasps of one object under one contact model and task.

Host: Qhull of every grasp in a thread pool (scipy's Qhull releases the GIL), eps and zones
on the calling thread as the pool delivers the hulls.  Grasps are bucketed by their zone
capacity (facets per zone, rounded up) so that one large hull does not inflate everyone's
padding; each bucket runs through one jitted kernel in fixed-size sub-batches (padded, so
the kernel compiles once per bucket shape).  The sub-batches run in a thread of their own as
soon as their grasps are prepared, while the pool goes on with the next grasps (_Schedule).
The pool, the kernel thread and the host buffers of the kernel calls (at most 128 MB) are
kept from one batch to the next.  Every grasp gets a Status; nothing raises for a single bad
grasp.
"""
from __future__ import annotations

import os
import threading
import time
from concurrent.futures import ThreadPoolExecutor, wait
from contextlib import contextmanager
from functools import lru_cache, partial
from typing import NamedTuple, Optional

import jax
import jax.numpy as jnp
import numpy as np

from . import growth as _growth
from .contact import ContactModel
from .errors import HullError, ICRError, InvalidGraspError, InvalidMeshError, InvalidOptionError
from .gws import grasp_wrench_space
from .icr import (MAX_RUNS, PESSIMISTIC_RUNS, PreparedGrasp, check_grasp, check_options, conditions, decision_band, default_contact,
                  default_tws, device_tables, finish_problems, float_dtype, hull_failed, prepare_grasp, raise_for,
                  resolve_on_host)
from .mesh import GraspObject
from .result import Status
from .tws import TaskWrenchSpace
from .wrenches import wrench_table
from .xla_flags import native_loops
from .zones import PAD, ZoneTable, host_buffer, zone_table

# random_grasps moved to icr_jax.sampling; importable from here as before
from .sampling import hull_bytes as _hull_bytes, random_grasps  # noqa: E402,F401

__all__ = ["BatchResult", "compute_icr_batch", "random_grasps", "prepare_batch"]


class BatchResult(NamedTuple):
    """Results of a batch of B grasps with N fingers on an object with S vertices.

    Attributes:
      grasps: (B, N) int64 seeds.
      status: (B,) int8 :class:`Status` codes.
      masks: (B, N, S) bool region masks (all False where status != OK).
      sizes: (B, N) int64 region sizes.
      insphere_radius: (B,) GWS insphere radii (nan where no hull).
      tws_radius: (B,) spherical TWS radii (nan for discrete TWS or no hull).
      qhull_options: list of B option strings.
      messages: list of B strings, why a status is not OK ("" if OK).
      host_decisions: (B,) vertices re-decided on the host; lp_solves: (B,) HiGHS solves.
      conditions: the parameters (JSON-ready).
      timing_s: seconds in "hull" (wall time of the host preparation: Qhull, eps and zones,
        all threads), "kernel", "host", "total", and "compile" (first-call kernel time of each
        new bucket shape, included in "kernel").  The kernels run while the host prepares the
        next grasps, so "hull" + "kernel" + "host" can exceed "total".
    """

    grasps: np.ndarray
    status: np.ndarray
    masks: np.ndarray
    sizes: np.ndarray
    insphere_radius: np.ndarray
    tws_radius: np.ndarray
    qhull_options: list
    messages: list
    host_decisions: np.ndarray
    lp_solves: np.ndarray
    conditions: dict
    timing_s: dict

    @property
    def regions(self) -> list:
        """B tuples of N sorted int64 arrays (empty arrays where status != OK)."""
        return [tuple(np.flatnonzero(m).astype(np.int64) for m in g) for g in self.masks]

    @property
    def num_points(self) -> np.ndarray:
        """(B,) total ICR points per grasp."""
        return self.sizes.sum(axis=1)

    def result(self, i: int, throw: bool = False):
        """Raise the ICRError of grasp ``i`` if ``throw`` and its status is not OK; else its regions."""
        if throw and self.status[i] != Status.OK:
            raise ICRError(self.messages[i])
        return tuple(np.flatnonzero(m).astype(np.int64) for m in self.masks[i])


def _check_object(obj):
    if not isinstance(obj, GraspObject):
        raise InvalidMeshError(f"obj must be a GraspObject (icr.load_object), got {type(obj).__name__}")


def _check_grasps(obj, grasps):
    try:
        g = np.asarray(grasps)
    except Exception:  # ragged rows
        raise InvalidGraspError(f"grasps must be a (B, N) array of vertex ids (rows of equal length), "
                                f"got {grasps!r:.200}") from None
    if g.ndim != 2 or g.shape[0] == 0 or g.shape[1] == 0:
        raise InvalidGraspError(f"grasps must have shape (B, N), got {g.shape}")
    return g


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
    from .gws import GraspWrenchSpace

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


def _check_prepared(obj: GraspObject, prepared, W64: np.ndarray, g: np.ndarray, tws: TaskWrenchSpace) -> list:
    """The prepared grasps given to compute_icr_batch, checked against these grasps, this
    contact model (the hulls' wrenches) and this TWS (the zones' eps)."""
    from .tws import epsilon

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
    """PreparedGrasp of every row of ``grasps`` (B, N), computed in a thread pool.

    ``hulls``: optional list of B GraspWrenchSpace (or None) already computed for these rows.
    """
    return list(_prepare_stream(obj, grasps, contact, tws, threads, hulls))


# grasps per task of the Qhull pool: a future per grasp cost 8.5-9.2 us of wall time per grasp
# in the pool's (GIL-held) bookkeeping, chunks of 8 0.9-1.0 us (measured on an empty task)
POOL_CHUNK = 8


def _prepare_stream(obj: GraspObject, grasps, contact: ContactModel, tws: TaskWrenchSpace,
                    threads: Optional[int] = None, hulls=None):
    """The PreparedGrasp of each row of ``grasps``, in row order, as the thread pool delivers
    them (an iterator: the caller starts on the first grasps while Qhull runs on the next).

    The arguments are checked at once, before the first grasp is prepared.
    """
    _check_object(obj)
    W64 = wrench_table(obj, contact)
    g = _check_grasps(obj, grasps)
    ok = _rows_ok(obj, g)
    hulls = _check_hulls(obj, hulls, W64, g, ok)
    valid = [False] * len(g) if ok is None else ok.tolist()

    def qhull_of(args):
        # the pool's part: the row's ids and its hull (Qhull releases the GIL)
        row, hull, known = args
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

    def qhull_chunk(items):
        return [qhull_of(a) for a in items]

    def finish(ids, hull, seconds):
        # eps and zones: short numpy steps that hold the GIL, done by the calling thread while
        # the pool runs Qhull on the next grasps (on 256 cup grasps, 2 threads: 1.26-1.29
        # against 1.39 ms per grasp with the whole preparation in the pool)
        if isinstance(hull, InvalidGraspError):
            row = np.asarray(ids)
            return PreparedGrasp(row.astype(np.int64, copy=False) if row.dtype.kind in "iu"
                                 else np.zeros(len(row), np.int64), Status.INVALID_GRASP, str(hull),
                                 None, None, None, np.nan, 0.0)
        if isinstance(hull, HullError):
            return hull_failed(ids, hull, seconds)
        p = prepare_grasp(W64, ids, tws, gws=hull)
        return p._replace(seconds=p.seconds + seconds)

    threads = _threads(threads)
    if all(h is not None for h in hulls):
        threads = 1  # no Qhull left to run: the rest is short numpy work that threads only slow down
    items = list(zip(g, hulls, valid))

    def stream():
        if threads == 1 or len(items) < 4:
            for a in items:
                yield finish(*qhull_of(a))
            return
        c = max(1, min(POOL_CHUNK, len(items) // (4 * threads)))
        with _POOLS.lease("qhull", threads) as pool:
            chunks = pool.map(qhull_chunk, [items[i:i + c] for i in range(0, len(items), c)])
            try:
                for chunk in chunks:
                    for r in chunk:
                        yield finish(*r)
            finally:
                chunks.close()   # cancels the grasps not yet started (when the caller stops early)

    return stream()


class _Pools:
    """Thread pools lent to one batch at a time and kept for the next.

    A pool started for each batch cost its thread starts on the calling thread, which waits for
    each new thread to run, and the kernel thread started while the Qhull pool held both cores
    (on 128 cup grasps: about 5% of the main thread's busy time).  Lent, not shared: batches
    running at the same time (e.g. a warm-up in a thread beside a sweep) each get pools of their
    own, so one's kernel calls never queue behind the other's compile.  At most ``keep`` idle
    pools of a kind and size are kept; a forked child starts afresh.
    """

    def __init__(self, keep: int = 4):
        self.keep = keep
        self._free: dict = {}
        self._pid = os.getpid()
        self._lock = threading.Lock()

    @contextmanager
    def lease(self, kind: str, threads: int):
        key = (kind, threads)
        with self._lock:
            if self._pid != os.getpid():   # a forked child: the parent's threads are not here
                self._free, self._pid = {}, os.getpid()
            free = self._free.get(key)
            pool = free.pop() if free else None
        if pool is None:
            pool = ThreadPoolExecutor(threads, thread_name_prefix=f"icr_jax-{kind}")
        try:
            yield pool
        finally:
            with self._lock:
                free = self._free.setdefault(key, [])
                if self._pid == os.getpid() and len(free) < self.keep:
                    free.append(pool)
                    pool = None
            if pool is not None:
                pool.shutdown(wait=False)


_POOLS = _Pools()


def _threads(threads) -> int:
    """The host thread count asked for (validated), or the CPUs available, at most 8."""
    if threads is not None and (isinstance(threads, bool) or not isinstance(threads, (int, np.integer))
                                or threads < 1):
        raise InvalidOptionError(f"threads must be an integer >= 1, got {threads!r}")
    return threads or min(8, _cpu_count())


def _cpu_count():
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover
        return os.cpu_count() or 1


def compute_icr_batch(obj: GraspObject, grasps, contact: Optional[ContactModel] = None,
                      tws: Optional[TaskWrenchSpace] = None, test: str = "primitive",
                      explore: str = "connected", strategy: str = "auto", batch_size: int = 64,
                      threads: Optional[int] = None, chunk: int = 8, lanes: int = 16, throw: bool = False,
                      dtype=None, devices: Optional[int] = None, hulls=None,
                      min_zone_rows: Optional[int] = None, prepared=None, kernel: str = "auto") -> BatchResult:
    """Independent contact regions of many grasps at once.

    Args:
      obj, contact, tws, test, explore, strategy: as :func:`icr_jax.compute_icr`.
      grasps: (B, N) vertex ids, one grasp per row.
      batch_size: grasps per kernel call; the last call is padded.  Lowered automatically so
        that the per-call (grasps x fingers x vertices) masks stay under 2^26 entries on big meshes,
        and to NATIVE_BATCH (32) for the native kernel, whose calls start as soon as that many
        grasps are prepared (and, on small meshes, take a quarter of that near the end of the
        batch, so that the last call, which nothing overlaps, is short).
      threads: host threads for Qhull (default: the CPUs available, at most 8).  The pool, like
        the kernel thread, is kept for later calls (batches running at the same time, e.g. from
        two threads, each get their own).
      chunk: vertices per finger tested per growth step.
      lanes: finger problems grown side by side in the lane kernel (growth.grow_many).  16 (with
        chunk 8): on 128 cup grasps 15-20% less kernel time than 8 lanes, about as fast as 24 or 32.
      throw: raise the first non-OK grasp's ICRError instead of reporting it.
      dtype: device dtype (float32 default, or float64); the regions are the same either way.
      devices: JAX devices to spread the finger problems over (default: all local devices,
        e.g. several GPUs, or CPU devices made with XLA_FLAGS=--xla_force_host_platform_device_count;
        but one for the native kernel, which runs one problem at a time: a second CPU device
        only added its own thread's overhead, and the host preparation beside it needs the cores).
      hulls: the grasps' hulls if already computed (``random_grasps(..., return_hulls=True)`` or
        ``icr.grasp_wrench_space``): one GraspWrenchSpace or None per grasp; Qhull then runs only
        for the None entries, so several tests on the same grasps pay for the hulls once.  Each
        is checked against the grasp's wrenches.
      min_zone_rows: run every grasp whose zones fit in this many facets (rounded up to a
        multiple of 32) at exactly that capacity, so that calls with different hulls share one
        compiled kernel (a new kernel shape compiles in 2-4 s); grasps that need more rows get
        their own capacity bucket.  Kernel time grows about linearly with the capacity, so
        the largest need of the grasps to come (``zones.rows_needed``) is the value to pass.
      prepared: instead of ``hulls``, the grasps' host preparation (hulls, eps and search zones:
        ``prepare_batch(obj, grasps, contact, tws)``, one PreparedGrasp per grasp), e.g. to run
        both tests on the same grasps while building their zones once; checked against the
        grasps, the contact model's wrenches and the TWS's eps.  Its time is then not in
        ``timing_s["hull"]``.
      kernel: the growth kernel of the frontier strategy.  "lanes": ``growth.grow_many`` (every
        test, every backend).  "native": ``growth.grow_native``, one problem and one vertex at a
        time with the paper's early exits, for the primitive test on the CPU when XLA compiles
        its loops natively (``icr_jax.xla_flags``; InvalidOptionError otherwise): 2-3x less CPU
        time than the lane kernel on the cup, and a fraction of its compile time.  "auto"
        (default): "native" where it can run, else "lanes".  Both give the same regions
        (tested); ``chunk`` and ``lanes`` only concern the lane kernel.
    Returns:
      BatchResult; ``regions[i]`` equals ``compute_icr(obj, grasps[i], ...).regions``.
    """
    t_start = time.perf_counter()
    _check_object(obj)
    contact = default_contact() if contact is None else contact
    tws = default_tws() if tws is None else tws
    check_options(contact, tws, test, explore, strategy, obj)
    if kernel not in KERNELS:
        raise InvalidOptionError(f"kernel must be one of {KERNELS}, got {kernel!r}")
    for name, v in (("batch_size", batch_size), ("lanes", lanes), ("chunk", chunk),
                    ("min_zone_rows", 1 if min_zone_rows is None else min_zone_rows)):
        if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 1:
            raise InvalidOptionError(f"{name} must be an integer >= 1, got {v!r}")
    # not bucketed: the capacity is the caller's choice (kernel time is about linear in it)
    r_min = -(-int(min_zone_rows) // 32) * 32 if min_zone_rows is not None else 0
    if strategy == "auto":
        strategy = "frontier" if explore == "connected" else "dense"
    native = _native_kernel(kernel, test, explore, strategy)
    dtype = float_dtype(dtype)
    g = _check_grasps(obj, grasps)
    B, N = g.shape
    S = obj.num_points
    W64 = wrench_table(obj, contact)
    t0 = time.perf_counter()
    if prepared is not None:
        if hulls is not None:
            raise InvalidOptionError("give hulls or prepared, not both")
        stream = iter(_check_prepared(obj, prepared, W64, g, tws))
    else:
        stream = _prepare_stream(obj, g, contact, tws, threads, hulls)
    if devices is None:
        # the native kernel runs one problem at a time: a second CPU device only adds its own
        # thread's overhead (128 cup grasps: 0.68-0.76 against 0.47-0.50 ms of CPU per grasp,
        # no less wall time), and the host preparation it runs beside needs the cores
        devices = 1 if native else jax.local_device_count()
    if not (isinstance(devices, (int, np.integer)) and 1 <= devices <= jax.local_device_count()):
        raise InvalidOptionError(f"devices must be an integer in 1..{jax.local_device_count()}, got {devices!r}")
    masks = np.zeros((B, N, S), bool)
    n_host = np.zeros(B, np.int64)
    n_lp = np.zeros(B, np.int64)
    Wd, nbd, wscale = device_tables(obj, contact, dtype)
    runner = _Runner(test, explore, strategy, Wd, nbd, S, N, dtype, lanes, chunk, int(devices),
                     (obj.indptr, obj.indices), native)
    # per call the kernel holds (batch_size * N, S) masks and overrides: bound them
    batch_size = max(1, min(int(batch_size), (1 << 26) // (N * (S + 1))))
    if native:
        batch_size = min(batch_size, NATIVE_BATCH)
    preps: list = []
    sizes = np.zeros((B, N), np.int64)
    plan = _Schedule(runner, preps, W64, wscale, batch_size, r_min, masks, sizes, n_host, n_lp)
    # the kernels run in a thread of their own while the host prepares the next grasps (XLA
    # releases the GIL): grasps go to a kernel call as soon as enough of one capacity are ready
    with _POOLS.lease("kernel", 1) as device:
        plan.device = device
        try:
            for p in stream:
                preps.append(p)
                if p.status == Status.OK:
                    plan.add(len(preps) - 1, B - len(preps))
                elif throw:
                    raise_for(p)
            t_hull = time.perf_counter() - t0
            plan.finish()
        except BaseException:
            plan.cancel()        # and waits for the call running
            if hasattr(stream, "close"):
                stream.close()   # stops the Qhull pool (its queued grasps are cancelled)
            raise
        finally:
            runner.release()     # no kernel call is left to read the buffers
    if len(preps) != B:  # pragma: no cover - the stream yields one per row
        raise RuntimeError(f"prepared {len(preps)} of {B} grasps")
    t_kernel, t_host, t_compile = runner.t_kernel, runner.t_host, runner.t_compile

    status = np.array([int(p.status) for p in preps], np.int8)
    conds = conditions(obj, contact, tws, test, explore, dtype)
    conds["num_grasps"] = B
    timing = {"hull": t_hull, "kernel": t_kernel, "host": t_host, "compile": t_compile,
              "total": time.perf_counter() - t_start}
    return BatchResult(
        grasps=np.stack([p.grasp for p in preps]) if B else np.zeros((0, N), np.int64),
        status=status, masks=masks, sizes=sizes,
        insphere_radius=np.array([p.gws.insphere_radius if p.gws is not None else np.nan for p in preps]),
        tws_radius=np.array([p.tws_radius for p in preps]),
        qhull_options=[p.gws.qhull_options if p.gws is not None else "" for p in preps],
        messages=[p.message for p in preps], host_decisions=n_host, lp_solves=n_lp,
        conditions=conds, timing_s=timing)


_seen_shapes: set = set()

KERNELS = ("auto", "lanes", "native")


def _native_kernel(kernel: str, test: str, explore: str, strategy: str) -> bool:
    """Whether the frontier growth runs on growth.grow_native (see compute_icr_batch's ``kernel``)."""
    if kernel == "lanes":
        return False
    fits = test == "primitive" and explore == "connected" and strategy == "frontier"
    if kernel == "native":
        if not fits:
            raise InvalidOptionError(f"kernel='native' grows connected regions with the primitive test "
                                     f"(strategy 'frontier'), not test={test!r}, explore={explore!r}, "
                                     f"strategy={strategy!r}")
        if not native_loops():
            raise InvalidOptionError("kernel='native' needs XLA to compile its loops natively on the CPU, "
                                     "which is set up when icr_jax is imported before JAX starts and "
                                     "ICR_JAX_NATIVE_LOOPS is not 0 (see icr_jax.xla_flags); use kernel='lanes'")
        return True
    return fits and native_loops()

# problems x vertices above which a call's padding problems cost more than their compile saves
PAD_ENTRIES = 1 << 22


def _group_batch_size(n: int, batch_size: int, N: int, S: int) -> int:
    """Grasps per kernel call for a capacity group of ``n`` grasps.

    Calls are padded to ``batch_size`` grasps so that every call shares one compiled shape;
    but each padding problem still carries (S + 1)-long masks, overrides and queue stamps
    through every run (measured on a 186k-vertex mesh, one grasp: 0.41 s per call padded to
    64 grasps, 0.09 s padded to 8).  Where the padded call's (problems x vertices) exceed
    PAD_ENTRIES, a group smaller than ``batch_size`` runs at the next power of two of its size
    instead (few distinct shapes, and no extra compile: the group has no full call).
    """
    if n >= batch_size or batch_size * N * (S + 1) <= PAD_ENTRIES:
        return batch_size
    return min(batch_size, 1 << max(n - 1, 0).bit_length())

# cost model of plan_capacities: a new kernel shape compiles in a few seconds (primitive about
# 2.5 s, LP about 5 s on the 2-core machine); a padded row costs about 2 us per grasp
COMPILE_S = 3.0
ROW_S = 2e-6


def plan_capacities(groups: dict, is_compiled=lambda z, r: False, compile_s: float = COMPILE_S,
                    row_s: float = ROW_S) -> dict:
    """Merge capacity buckets upwards where a compile would cost more than the padding.

    ``groups`` maps (Z, R) capacities to lists of grasp indices; a grasp may always run with a
    larger R (more padding rows, same result).  For each Z, the capacities actually compiled
    are chosen to minimise (compile time of shapes not yet compiled) + (grasps x rows x
    ``row_s``), by dynamic programming over the sorted R values; the largest R is always kept.
    Returns the merged mapping.
    """
    out: dict = {}
    for Z in sorted({z for z, _ in groups}):
        Rs = sorted(r for z, r in groups if z == Z)
        n = [len(groups[(Z, r)]) for r in Rs]
        k = len(Rs)
        best = [0.0] * (k + 1)
        choice = [k - 1] * (k + 1)
        for i in range(k - 1, -1, -1):
            best[i] = float("inf")
            for j in range(i, k):
                c = (0.0 if is_compiled(Z, Rs[j]) else compile_s) + sum(n[i:j + 1]) * Rs[j] * row_s + best[j + 1]
                if c < best[i]:
                    best[i], choice[i] = c, j
        i = 0
        while i < k:
            j = choice[i]
            out[(Z, Rs[j])] = sorted(x for r in Rs[i:j + 1] for x in groups[(Z, r)])
            i = j + 1
    return out


# grasps per call of the native kernel: it runs one problem at a time, so small calls cost
# little, and they let the first kernels start early while the host prepares the rest
NATIVE_BATCH = 32


class _Schedule:
    """Which kernel calls the prepared OK grasps go to, decided as they arrive.

    Lane kernel (its time grows with the zone capacity): one group per (Z, R) capacity bucket;
    a call as soon as a group holds ``batch_size`` grasps; at the end the partial groups are
    merged upwards where a compile would cost more than the padding (plan_capacities) and run.
    Native kernel (it reads only the real rows of each zone, so a larger capacity costs memory,
    not time): one group per Z; each call at the smallest capacity already compiled (or planned
    in this batch) that holds its grasps, else at their largest bucket.

    The calls run on ``device``, a one-thread executor, in the order planned; masks and counts
    are written in place.  Which grasps share a call depends only on the order of the grasps
    and their capacities, never on timing, so the compiled shapes are the same in every run.
    """

    def __init__(self, runner, preps, W64, wscale, batch_size, r_min, masks, sizes, n_host, n_lp):
        self.runner, self.preps, self.W64, self.wscale = runner, preps, W64, wscale
        self.batch_size, self.r_min = batch_size, r_min
        self.masks, self.sizes, self.n_host, self.n_lp = masks, sizes, n_host, n_lp
        self.groups: dict = {}
        self.planned: set = set()     # (F, Z, R) of the calls submitted
        self.futures: list = []
        self.device = None

    def _F(self, bs):
        return self.runner.problems(bs)

    def _compiled(self, F) -> set:
        """(Z, R) of the kernel shapes with F problems compiled before or planned in this batch."""
        r = self.runner
        seen = _seen_shapes.copy()   # copy(): atomic, while the device thread may add to the set
        return ({(k[4], k[5]) for k in seen if k[:4] == (r.test, r.explore, r.strategy, F) and k[-1] == r.native}
                | {(z, R) for f, z, R in self.planned if f == F})

    def _key(self, i):
        z = self.preps[i].zones
        Z, R = z.capacity
        return Z, (self.r_min if self.r_min and z.rows <= self.r_min else R)

    def _native_capacity(self, Z, idx, bs):
        need = max(self._key(i)[1] for i in idx)
        fit = sorted(R for z, R in self._compiled(self._F(bs)) if z == Z and R >= need)
        return fit[0] if fit else need

    def add(self, i, remaining: int = 0):
        """Grasp i is prepared (and OK); ``remaining``: grasps still to be prepared after it."""
        Z, R = self._key(i)
        gk = (Z, None) if self.runner.native else (Z, R)
        grp = self.groups.setdefault(gk, [])
        grp.append(i)
        full = self.batch_size
        if (self.runner.native and remaining < self.batch_size
                and self.batch_size * self.runner.N * (self.runner.S + 1) <= PAD_ENTRIES):
            # near the end of the batch, smaller calls (same shape, padded: cheap for this
            # kernel where the mesh is small), so that the last one, which nothing overlaps,
            # is short
            full = max(1, self.batch_size // 4)
        if len(grp) >= full:
            del self.groups[gk]
            self._submit(grp, self.batch_size, self._native_capacity(Z, grp, self.batch_size)
                         if self.runner.native else R)

    def finish(self):
        """Run what is left in the groups and wait for every call (a call's error is raised here)."""
        N, S = self.runner.N, self.runner.S
        if self.runner.native:
            groups = self.groups
        else:
            compiled = self._compiled(self._F(self.batch_size))
            groups = plan_capacities(self.groups, lambda z, r: (z, r) in compiled)
        for (Z, R), idx in sorted(groups.items(), key=lambda kv: (kv[0][0], kv[0][1] or 0)):
            bs = _group_batch_size(len(idx), self.batch_size, N, S)
            for s0 in range(0, len(idx), bs):
                sub = idx[s0:s0 + bs]
                self._submit(sub, bs, self._native_capacity(Z, sub, bs) if R is None else R)
        self.groups = {}
        for f in self.futures:
            f.result()

    def cancel(self):
        """Cancel the calls not yet started and wait for the one running (it writes in place)."""
        for f in self.futures:
            f.cancel()
        wait(self.futures)

    def _submit(self, idx, bs, R):
        self.planned.add((self._F(bs), self._key(idx[0])[0], R))
        self.futures.append(self.device.submit(self._run, list(idx), bs, R))

    def _run(self, idx, bs, R):
        ok, stats = self.runner.run([self.preps[i] for i in idx], bs, self.W64, self.wscale, R)
        self.masks[idx] = ok
        self.sizes[idx] = ok.sum(axis=2)     # here, beside the next grasps' preparation
        self.n_host[idx] += stats["host_decisions"]
        self.n_lp[idx] += stats["lp_solves"]


@lru_cache(maxsize=None)
def _pmapped_native(queue_capacity):
    """grow_native mapped over devices (as _pmapped_grow)."""
    f = partial(_growth._grow_native, queue_capacity=queue_capacity, key_rows=_growth.NATIVE_KEY_ROWS,
                row_chunk=_growth.NATIVE_ROW_CHUNK)
    return jax.pmap(f, in_axes=(None, None, 0, ZoneTable(0, 0, None, None), 0, 0, None))


@lru_cache(maxsize=None)
def _pmapped_grow(test, lanes, queue_capacity, chunk):
    """grow_many mapped over devices: W and nbr replicated, the problem arrays split."""
    f = partial(_growth._grow_many, test=test, lanes=lanes, queue_capacity=queue_capacity, chunk=chunk)
    return jax.pmap(f, in_axes=(None, None, 0, ZoneTable(0, 0, None, None), None, 0, 0, None))


class _BufferCache:
    """Aligned host buffers (zone tables, overrides) handed from one batch to the next.

    A batch's runner takes the buffers of its call shapes from here and gives them back when
    the batch is done: allocated anew for every batch, their first writes page-fault (on 128
    cup grasps, the zone tables' allocation was about a tenth of the kernel thread's host time).
    At most ``max_bytes`` are kept; a buffer is only ever held by one runner at a time.
    """

    def __init__(self, max_bytes: int):
        self.max_bytes = max_bytes
        self._free: dict = {}
        self._bytes = 0
        self._lock = threading.Lock()

    @staticmethod
    def nbytes(buf) -> int:
        return int(sum(x.nbytes for x in buf)) if isinstance(buf, tuple) else int(buf.nbytes)

    def take(self, key):
        """A free buffer stored under ``key``, or None."""
        with self._lock:
            free = self._free.get(key)
            if not free:
                return None
            buf = free.pop()
            self._bytes -= self.nbytes(buf)
            return buf

    def give(self, key, buf) -> None:
        """Keep ``buf`` for a later batch (dropped if the cache is full)."""
        n = self.nbytes(buf)
        with self._lock:
            if self._bytes + n <= self.max_bytes:
                self._free.setdefault(key, []).append(buf)
                self._bytes += n


_HOST_BUFFERS = _BufferCache(128 << 20)


class _Runner:
    """Runs sub-batches of prepared grasps through the kernels, re-deciding on the host."""

    def __init__(self, test, explore, strategy, Wd, nbd, S, N, dtype, lanes, chunk, devices, graph, native=False):
        self.test, self.explore, self.strategy = test, explore, strategy
        self.native = native                              # growth.grow_native instead of grow_many
        self.frontier = explore == "connected" and strategy == "frontier"   # else decide_all
        self.indptr, self.indices = graph                 # the mesh's CSR neighbour lists
        self.Wd, self.nbd, self.S, self.N, self.dtype = Wd, nbd, S, N, dtype
        self.lanes, self.chunk, self.devices = lanes, chunk, devices
        self.Q = min(S, 2048)
        # host buffers reused by every call of a shape, taken from and given back to _HOST_BUFFERS
        self._buffers: dict = {}
        self.t_kernel = self.t_host = self.t_compile = 0.0

    def _buffer(self, key):
        """This runner's buffer ``key``, or one from an earlier batch, or None."""
        buf = self._buffers.get(key)
        return _HOST_BUFFERS.take(key) if buf is None else buf

    def release(self) -> None:
        """Give the buffers back for later batches (no kernel may still read them)."""
        for key, buf in self._buffers.items():
            _HOST_BUFFERS.give(key, buf)
        self._buffers = {}

    def problems(self, batch_size: int) -> int:
        """Finger problems of a call of ``batch_size`` grasps: padded to a multiple of the devices."""
        return -(-batch_size * self.N // self.devices) * self.devices

    def _kernel(self, seeds, A, e, overrides, band, optimistic=True):
        """(ok, undecided), each (F, S) numpy, for flattened finger problems; undecided is None
        where no vertex is."""
        shape = A.facets.shape if isinstance(A, ZoneTable) else A.shape
        key = (self.test, self.explore, self.strategy) + shape + (self.Q, self.lanes, self.chunk, self.native)
        t0 = time.perf_counter()
        if self.frontier:
            while True:
                ok, und, overflow = self._grow(seeds, A, overrides, band, optimistic)
                if not np.any(overflow):
                    break
                self.Q = min(4 * self.Q, self.S)  # a queue never holds more than S ids
                key = key[:-4] + (self.Q, self.lanes, self.chunk, self.native)
        else:
            ok, und = _growth.decide_all(self.Wd, jnp.asarray(A, self.dtype), jnp.asarray(e, self.dtype),
                                         jnp.asarray(overrides), jnp.asarray(band, self.dtype),
                                         test=self.test)
            ok, und = np.array(ok)[:, :self.S], np.array(und)[:, :self.S]
            und = und if und.any() else None
        dt = time.perf_counter() - t0
        self.t_kernel += dt
        if key not in _seen_shapes:
            _seen_shapes.add(key)
            self.t_compile += dt
        return ok, und

    def _grow(self, seeds, table, overrides, band, optimistic):
        """One frontier run on the sub-batch's ZoneTable ``table``: (member (F, S), undecided
        (F, S) or None where no vertex is, overflow (F,)) as writable host arrays."""
        if self.native and self.devices <= 1:
            # numpy arguments straight to the jitted kernel (jit's own transfer of them is the
            # cheapest; the zone table and overrides are aligned for XLA to use in place), and
            # one packed result back
            code = np.asarray(_growth._grow_native_packed(
                self.Wd, self.nbd, seeds, table, overrides, band, np.bool_(optimistic), queue_capacity=self.Q,
                key_rows=_growth.NATIVE_KEY_ROWS, row_chunk=_growth.NATIVE_ROW_CHUNK))
            bits, flags = code[:, :self.S], code[:, self.S]
            und = (bits >> 1).view(bool) if (flags & 2).any() else None
            return (bits & 1).view(bool), und, (flags & 1) != 0
        g = self._grow_device(seeds, table, overrides, band, optimistic)
        # one transfer for the three results (each np.array() waits and copies alone)
        ok, und, overflow = jax.device_get((g.member, g.undecided, g.overflow))
        return np.array(ok), (np.array(und) if und.any() else None), overflow      # writable host copies

    def _grow_device(self, seeds, table, overrides, band, optimistic):
        """One frontier run of the lane kernel, or of the native one on several devices: a Growth."""
        D = self.devices
        seeds, overrides = jnp.asarray(seeds), jnp.asarray(overrides)
        if self.native:

            def split(a):
                return a.reshape((D, a.shape[0] // D) + a.shape[1:])
            g = _pmapped_native(self.Q)(self.Wd, self.nbd, split(seeds),
                                        table._replace(facets=split(table.facets), base=split(table.base)),
                                        split(overrides), split(band), jnp.asarray(optimistic, bool))
            return _growth.Growth(*(x.reshape((-1,) + x.shape[2:]) for x in g[:3]), g.steps.sum())
        if D <= 1:
            return _growth.grow_many(self.Wd, self.nbd, seeds, table, None, overrides, band, test=self.test,
                                     lanes=self.lanes, queue_capacity=self.Q, chunk=self.chunk,
                                     optimistic=optimistic)
        # one pool of problems per device (run() makes F a multiple of D); the facet table is
        # replicated, the problems' ids into it are split
        def split(a):
            return a.reshape((D, a.shape[0] // D) + a.shape[1:])
        g = _pmapped_grow(self.test, self.lanes, self.Q, self.chunk)(
            self.Wd, self.nbd, split(seeds), table._replace(facets=split(table.facets), base=split(table.base)), None,
            split(overrides), split(band), jnp.asarray(optimistic, bool))
        return _growth.Growth(*(x.reshape((-1,) + x.shape[2:]) for x in g[:3]), g.steps.max())

    def run(self, preps, batch_size, W64, wscale, R=None):
        """Region masks (b, N, S) of up to ``batch_size`` prepared OK grasps, and per-grasp counts.

        ``R``: the zone row capacity of the kernel (at least every grasp's own; plan_capacities)."""
        b, N, S = len(preps), self.N, self.S
        F = self.problems(batch_size)
        # flatten to finger problems; padding problems have the sentinel seed S and finish at once
        Z = preps[0].zones.capacity[0]
        # the planned capacity: buckets may be merged (plan_capacities) and min_zone_rows may be
        # below a grasp's own bucket; every grasp's real rows fit (trimmed() checks)
        R = R or max(p.zones.capacity[1] for p in preps)
        preps = [p._replace(zones=p.zones.trimmed(R)) for p in preps]
        K = preps[0].zones.normals.shape[-1]
        seeds = np.full(F, S, np.int32)
        band = np.zeros(F, self.dtype)
        for j, p in enumerate(preps):
            seeds[j * N:(j + 1) * N] = p.grasp
            band[j * N:(j + 1) * N] = decision_band(self.dtype, wscale, p.eps)
        if self.frontier:
            # the growth kernel gathers a lane's zones from facet ids when the lane takes a
            # problem: a third of the data of the padded zones to send
            # (packed into this runner's buffers of the shape: fresh ones cost page faults, and
            # the calls run one after the other, each done with its table when it returns)
            key = ("zones", F, Z, R, K, self.dtype.str)
            A = self._buffers[key] = zone_table([p.zones for p in preps], F, Z, R, self.dtype, self._buffer(key))
            e = None
        else:
            # gathered straight into the device dtype (padding problems: A = 0, e = PAD)
            A = np.zeros((F, Z, R, K), self.dtype)
            e = np.full((F, Z, R), PAD, self.dtype)
            for j, p in enumerate(preps):
                r = p.zones.capacity[1]
                p.zones.gather(self.dtype, A[j * N:(j + 1) * N, :, :r], e[j * N:(j + 1) * N, :, :r])
        overrides = self._buffer(("overrides", F, S))
        if overrides is None:
            overrides = host_buffer((F, S + 1), np.int8, 0)
        else:
            overrides.fill(0)
        self._buffers[("overrides", F, S)] = overrides
        host = np.zeros(b, np.int64)
        lp = np.zeros(b, np.int64)
        run = np.zeros(F, bool)
        run[:b * N] = True
        ok = None
        for attempt in range(MAX_RUNS):
            # only problems with open decisions run again; the others keep their masks
            if attempt == 0 and not self.frontier:
                # to the device once per sub-batch, not once per rerun.  (The frontier kernels
                # take the zone table as it is: it is aligned for XLA to use in place, and a
                # jitted call takes numpy arrays for a fraction of device_put's cost.)
                A, e = jax.device_put((A, e))
            new_ok, und = self._kernel(np.where(run, seeds, S).astype(np.int32), A, e, overrides, band,
                                       optimistic=attempt >= PESSIMISTIC_RUNS)
            if attempt == 0:   # every problem ran
                ok = new_ok
            else:
                ok[run] = new_ok[run]
                if und is not None:
                    und[~run] = False
            if und is None or not und.any():
                break
            t0 = time.perf_counter()
            optimistic = attempt >= PESSIMISTIC_RUNS
            changed = np.zeros(F, bool)
            if self.frontier and not optimistic:
                # finish each problem on the host (icr.finish_on_host); only the problems that
                # would take too many host tests run again on the device
                run, h, k = finish_problems(self.test, W64, lambda f: (preps[f // N].zones, f % N), ok, und,
                                            overrides, self.indptr, self.indices)
                host += h[:b * N].reshape(b, N).sum(axis=1)
                lp += k[:b * N].reshape(b, N).sum(axis=1)
                self.t_host += time.perf_counter() - t0
                if not run.any():
                    break
                continue
            for f in np.flatnonzero(und.any(axis=1)):
                j, n = divmod(int(f), N)
                pairs = [(n, int(s)) for s in np.flatnonzero(und[f])]
                decided, k = resolve_on_host(self.test, W64, preps[j].zones, pairs)
                for _, s, passes in decided:
                    overrides[f, s] = _growth.PASS if passes else _growth.FAIL
                    # a problem needs another run only where the host contradicts the run's guess
                    changed[f] |= passes != optimistic
                host[j] += len(decided)
                lp[j] += k
            self.t_host += time.perf_counter() - t0
            if self.explore == "all" or self.strategy == "dense":
                o = overrides[:, :S]
                ok = np.where(o == _growth.PASS, True, np.where(o == _growth.FAIL, False, ok))
                break
            run = changed
            if not run.any():
                break
        else:  # pragma: no cover - the optimistic run makes the next one exact (growth.py)
            raise RuntimeError("growth did not settle after host re-decisions")
        ok = ok[:b * N]
        t0 = time.perf_counter()
        if self.explore == "all":
            ok[np.arange(b * N), seeds[:b * N]] = True
        elif self.strategy == "dense":
            ok = np.asarray(_growth.connected_component(jnp.asarray(ok), self.nbd, jnp.asarray(seeds[:b * N])))
        self.t_kernel += time.perf_counter() - t0
        return ok.reshape(b, N, S), {"host_decisions": host, "lp_solves": lp}
