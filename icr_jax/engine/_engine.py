"""The engine: everything kept between calls for one object and contact model.

In the spirit of an allocate/update split: the engine allocates the device tables, the queue
capacity, the thread pools and the host buffers once and keeps them; each ``run`` prepares the
grasps on the host (Qhull, eps, zones), plans the kernel calls by zone capacity
(schedule.Schedule) and runs them on a kernel thread of its own while the host prepares the
next grasps (XLA releases the GIL); each call is certified on the host (runner.Runner).  A
queue that overflows is re-allocated larger and kept for later calls.  The shapes compiled are
recorded in a registry keyed by :class:`~icr_jax.engine._runner.ShapeKey`.

``compute_icr`` and ``compute_icr_batch`` take their engine from an :class:`EngineCache`,
``default_engines`` unless the caller passes one; it holds at most ``maxsize`` engines.
"""
from __future__ import annotations

import math
import os
import threading
import time
import weakref
from concurrent.futures import ThreadPoolExecutor
from contextlib import contextmanager
from typing import Optional

import jax
import numpy as np

from icr_jax.grasp._contact import ContactModel
from icr_jax.errors import CapacityError, InvalidOptionError, check_bool, check_int
from icr_jax.grasp._prepare import check_contact, check_grasp, check_options, default_contact, default_tws, raise_for
from icr_jax.result import conditions
from icr_jax.kernels._tables import device_tables, float_dtype
from icr_jax.engine._method import DEFAULT_BATCH_SIZE, Method
from icr_jax.grasp._prepare import check_grasps, host_threads
from icr_jax.engine._preparation import check_object, check_prepared, prepare_stream
from icr_jax.result import BatchResult, ICRResult, Status, seconds
from icr_jax.engine._runner import Runner, ShapeRegistry
from icr_jax.engine._schedule import NATIVE_BATCH, Schedule
from icr_jax.grasp._tws import TaskWrenchSpace
from icr_jax.grasp._wrenches import wrench_table

__all__ = ["Engine", "EngineCache", "default_engines"]


class _Pools:
    """Thread pools lent to one run at a time and kept for the next.

    Lent, not shared: runs at the same time (e.g. a warm-up in a thread beside a sweep) each
    get pools of their own, so that one's kernel calls never queue behind the other's compile.
    At most ``keep`` idle pools of a kind and size are kept; a forked child starts afresh.
    """

    def __init__(self, keep: int = 1):
        self.keep = keep
        self.closed = False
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
                if self._pid == os.getpid() and not self.closed and len(free) < self.keep:
                    free.append(pool)
                    pool = None
            if pool is not None:
                pool.shutdown(wait=False)

    def close(self) -> None:
        with self._lock:
            pools = [p for free in self._free.values() for p in free]
            self._free, self.closed = {}, True
        for p in pools:
            p.shutdown(wait=False)


class BufferCache:
    """Aligned host buffers (zone tables, overrides) handed from one run to the next.

    Fresh buffers page-fault on their first writes; kept ones do not.  At most ``max_bytes``
    are kept; a buffer is held by one run at a time (taken, then given back).
    """

    def __init__(self, max_bytes: int = 128 << 20):
        self.max_bytes = check_int("buffer_bytes", max_bytes, 0)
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
        """Keep ``buf`` for a later run (dropped if the cache is full)."""
        n = self.nbytes(buf)
        with self._lock:
            if self._bytes + n <= self.max_bytes:
                self._free.setdefault(key, []).append(buf)
                self._bytes += n

    def keys(self) -> list:
        with self._lock:
            return [k for k, v in self._free.items() for _ in v]


class Engine:
    """ICR computations of one object under one contact model, with what they keep.

    Args:
      obj: the object (``load_object``).
      contact: contact model (default ``Frictional(mu=0.5, edges=8)``).
      method: implementation choices (:class:`~icr_jax.engine._method.Method`).
      buffers: the BufferCache to keep host buffers in (default: one of its own, 128 MB);
        engines may share one (an EngineCache's engines do), as buffers are keyed by shape.
    Attributes:
      queue_capacity: the growth queues' capacity Q now (grows when a queue overflows).
      registry: the kernel shapes compiled (``registry.shapes()``: ShapeKeys).
      buffers: host buffers kept between runs.
      last_calls: the kernel calls of the latest run (schedule.Call), as planned.
      wrenches: (S, M, K) float64 read-only primitive wrenches (``wrench_table``), computed once.
    Use as a context manager, or call ``close()``, to stop its threads at once.
    """

    def __init__(self, obj, contact: Optional[ContactModel] = None, method: Optional[Method] = None,
                 buffers: Optional[BufferCache] = None):
        check_object(obj)
        self.obj = obj
        self.contact = default_contact() if contact is None else contact
        self.method = Method.of(method)
        check_contact(self.contact, obj)
        self.wrenches = wrench_table(obj, self.contact)  # (S, M, K) float64, read-only
        S = obj.num_points
        self.max_queue = min(S, self.method.max_queue_capacity or S)
        self._Q = min(self.method.queue_capacity or min(S, 2048), self.max_queue)
        self.registry = ShapeRegistry()
        self.buffers = BufferCache() if buffers is None else buffers
        self.last_calls: tuple = ()
        self._pools = _Pools()
        self._tables: dict = {}
        self._lock = threading.Lock()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def close(self) -> None:
        """Stop the kept threads; later runs still work, with pools of their own."""
        self._pools.close()

    # ------------------------------------------------------------------ what the runs share

    @property
    def queue_capacity(self) -> int:
        return self._Q

    def grow_queue(self, Q: int) -> None:
        """A queue of capacity ``Q`` overflowed: allocate 4x (at most ``max_queue``, which
        always suffices at S; CapacityError where the Method's bound is lower and was hit)."""
        with self._lock:
            if Q >= self.max_queue:
                raise CapacityError(f"a growth queue overflowed at max_queue_capacity={self.max_queue} "
                                    f"(the object has {self.obj.num_points} vertices; raise the bound)")
            self._Q = max(self._Q, min(4 * Q, self.max_queue))

    def tables(self, dtype):
        """(W (S+1, M, K), nbr (S+1, D), wrench scale) on the device for ``dtype`` (icr.device_tables)."""
        key = np.dtype(dtype).name
        with self._lock:
            hit = self._tables.get(key)
        if hit is None:
            hit = device_tables(self.obj, self.contact, dtype, self.wrenches)
            with self._lock:
                self._tables.setdefault(key, hit)
        return hit

    def devices(self, native: bool) -> int:
        """Devices the finger problems are spread over: the Method's, else all local devices
        (one for the native kernel: it runs one problem at a time, and the host preparation
        beside it needs the cores)."""
        n = jax.local_device_count()
        d = self.method.devices
        if d is None:
            return 1 if native else n
        if d > n:
            raise InvalidOptionError(f"devices must be an integer in 1..{n}, got {d!r}")
        return d

    # ------------------------------------------------------------------ runs

    def prepare(self, grasps, tws: Optional[TaskWrenchSpace] = None, hulls=None) -> list:
        """The host preparation (hulls, eps, zones) of every row of ``grasps``: PreparedGrasps to
        pass back as ``run(..., prepared=...)``."""
        tws = default_tws() if tws is None else tws
        threads = host_threads(self.method.threads)
        if threads == 1:
            return list(prepare_stream(self.obj, grasps, self.contact, tws, hulls, wrenches=self.wrenches))
        with self._pools.lease("qhull", threads) as pool:
            return list(prepare_stream(self.obj, grasps, self.contact, tws, hulls, pool, threads, self.wrenches))

    def icr(self, grasp, tws: Optional[TaskWrenchSpace] = None, test: str = "primitive",
            explore: str = "connected", throw: bool = True, dtype=None) -> ICRResult:
        """One grasp (N,) through the batch path, in one-grasp kernel calls unless the Method sets
        ``batch_size``: ``compute_icr``'s ICRResult."""
        t0 = time.perf_counter()
        g = check_grasp(self.obj, grasp)
        # one grasp: a one-grasp kernel call, where the Method leaves the batch size open
        batch, preps = self._run(g[None], tws, test, explore, throw, dtype, None, None, self.method.batch_size or 1)
        r = batch.result(0)
        timing = seconds(dict(batch.timing_s, hull=preps[0].seconds, total=time.perf_counter() - t0))
        timing.pop("compile", None)
        return ICRResult(**{**{f: getattr(r, f) for f in r.__dataclass_fields__}, "timing_s": timing,
                            "gws": preps[0].gws})

    def run(self, grasps, tws: Optional[TaskWrenchSpace] = None, test: str = "primitive",
            explore: str = "connected", throw: bool = False, dtype=None, hulls=None,
            prepared=None) -> BatchResult:
        """Independent contact regions of the rows of ``grasps`` (B, N): ``compute_icr_batch``."""
        return self._run(grasps, tws, test, explore, throw, dtype, hulls, prepared,
                         self.method.batch_size or DEFAULT_BATCH_SIZE)[0]

    def _stream(self, g, tws, hulls, prepared, threads: int, pool):
        if prepared is not None:
            if hulls is not None:
                raise InvalidOptionError("give hulls or prepared, not both")
            return iter(check_prepared(self.obj, prepared, self.wrenches, g, tws))
        return prepare_stream(self.obj, g, self.contact, tws, hulls, pool, threads, self.wrenches)

    def _run(self, grasps, tws, test, explore, throw, dtype, hulls, prepared, batch_size: int):
        t_start = time.perf_counter()
        check_bool("throw", throw)
        tws = default_tws() if tws is None else tws
        check_options(self.contact, tws, test, explore, self.obj)
        dtype = float_dtype(dtype)
        g = check_grasps(self.obj, grasps)
        runner = Runner(self, test, explore, dtype, g.shape[1], self.tables(dtype), self.wrenches)
        threads = host_threads(self.method.threads)
        with self._pools.lease("qhull", threads) as pool, self._pools.lease("kernel", 1) as device:
            t0 = time.perf_counter()
            stream = self._stream(g, tws, hulls, prepared, threads, pool if threads > 1 else None)
            preps, out, plan, t_hull = self._drive(runner, stream, device, len(g), throw, t0,
                                                   self._batch_size(runner, batch_size))
        self.last_calls = tuple(plan.calls)
        timing = seconds({"hull": t_hull, "kernel": runner.t_kernel, "host": runner.t_host,
                          "compile": runner.t_compile, "total": time.perf_counter() - t_start})
        conds = conditions(self.obj, self.contact, tws, test, explore, dtype)
        conds["num_grasps"] = len(g)
        return _batch_result(self.obj, preps, g.shape[1], out, conds, timing), preps

    @staticmethod
    def _batch_size(runner, want: int) -> int:
        """Grasps per kernel call: ``want``, bounded so that a call's (grasps x fingers x
        vertices) masks and overrides stay under 2^26 entries (and NATIVE_BATCH for that kernel)."""
        N, S = runner.N, runner.S
        bs = max(1, min(want, (1 << 26) // (N * (S + 1))))
        return min(bs, NATIVE_BATCH) if runner.kernel_name == "native" else bs

    def _drive(self, runner, stream, device, B: int, throw: bool, t0: float, batch_size: int):
        """Prepare the grasps from ``stream`` and hand each OK one to the schedule (calls of
        ``batch_size`` grasps) as it comes; wait for every kernel call.
        Returns (preps, (masks, sizes, host, lp), schedule, hull s)."""
        N, S = runner.N, runner.S
        out = (np.zeros((B, N, S), bool), np.zeros((B, N), np.int64), np.zeros(B, np.int64),
               np.zeros(B, np.int64))
        m = self.method.min_zone_rows
        r_min = -(-int(m) // 32) * 32 if m is not None else 0   # the caller's capacity, not bucketed
        preps: list = []
        plan = Schedule(runner, preps, device, batch_size, r_min, *out)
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
        return preps, out, plan, t_hull


def _batch_result(obj, preps, N: int, out, conds: dict, timing: dict) -> BatchResult:
    masks, sizes, host, lp = out
    B = len(preps)
    grasps = np.stack([p.grasp for p in preps]) if B else np.zeros((0, N), np.int64)
    return BatchResult(
        grasps=grasps,
        status=np.array([int(p.status) for p in preps], np.int8), masks=masks, sizes=sizes,
        insphere_radius=np.array([p.gws.insphere_radius if p.gws is not None else math.nan for p in preps]),
        tws_radius=np.array([p.tws_radius for p in preps], float),
        num_facets=np.array([p.gws.num_facets if p.gws is not None else 0 for p in preps], np.int64),
        num_zones=np.array([p.zones.count if p.zones is not None else np.zeros(N, np.int64) for p in preps],
                           np.int64).reshape(B, N),
        host_decisions=host, lp_solves=lp,
        qhull_options=tuple(p.gws.qhull_options if p.gws is not None else "" for p in preps),
        messages=tuple(p.message for p in preps), conditions=conds, timing_s=timing,
        obj=obj)


def engine_for(engines: Optional["EngineCache"], obj, contact: Optional[ContactModel],
               method: Optional[Method]) -> "Engine":
    """The engine of ``engines`` (default ``default_engines``) for (obj, contact, method): what
    compute_icr and compute_icr_batch run on."""
    if engines is None:
        engines = default_engines
    elif not isinstance(engines, EngineCache):
        raise InvalidOptionError(f"engines must be an icr_jax.EngineCache, got {type(engines).__name__}")
    return engines.get(obj, contact, method)


class EngineCache:
    """Engines by (object, contact model, Method), the ``maxsize`` most recently used.

    An engine keeps its object (and its device tables) alive until it is evicted or the cache
    is cleared (``clear()``); the object is matched by identity.  The engines share one
    BufferCache of at most ``buffer_bytes``.
    """

    def __init__(self, maxsize: int = 8, buffer_bytes: int = 128 << 20):
        self.maxsize = check_int("maxsize", maxsize, 1)
        self.buffers = BufferCache(buffer_bytes)
        self._entries: list = []      # (weakref to the object, contact, method, engine), oldest first
        self._lock = threading.Lock()

    def get(self, obj, contact: Optional[ContactModel] = None, method: Optional[Method] = None) -> Engine:
        contact = default_contact() if contact is None else contact
        method = Method.of(method)
        with self._lock:
            eng = self._find(obj, contact, method)
        if eng is not None:
            return eng
        new = Engine(obj, contact, method, self.buffers)   # outside the lock: it computes tables
        with self._lock:
            eng = self._find(obj, contact, method)   # another thread's, made meanwhile
            if eng is None:
                eng = new
                self._entries.append((weakref.ref(obj), contact, method, eng))
            evicted = [e[3] for e in self._entries[:-self.maxsize]]
            self._entries = self._entries[-self.maxsize:]
        for e in evicted + ([new] if eng is not new else []):
            e.close()
        return eng

    def _find(self, obj, contact, method) -> Optional[Engine]:
        """The cached engine of (obj, contact, method), made the most recent; or None.  The
        caller holds the lock."""
        for i, (ref, c, m, eng) in enumerate(self._entries):
            if ref() is obj and c == contact and m == method:
                self._entries.append(self._entries.pop(i))
                return eng
        return None

    def __len__(self) -> int:
        with self._lock:
            return len(self._entries)

    def clear(self) -> None:
        with self._lock:
            entries, self._entries = self._entries, []
        for e in entries:
            e[3].close()


# the engines compute_icr and compute_icr_batch use unless given an EngineCache (bounded)
default_engines = EngineCache(maxsize=8)
