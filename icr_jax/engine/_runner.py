"""Kernel calls of one batch and the one run -> host re-decision -> rerun loop.

A kernel call runs F finger problems (the N fingers of each grasp of a sub-batch, padded with
sentinel problems that finish at once).  Its results are certified on the host: vertices the
device could not decide are re-decided in float64 (icr.finish_problems, icr.resolve_on_host)
and only the problems whose regions those decisions change run again, with the decisions as
overrides.  A queue that overflows is re-allocated larger and the call reruns.
"""
from __future__ import annotations

import threading
import time
from functools import partial
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from icr_jax.device import _growth
from icr_jax.device import _growth_native
from icr_jax.errors import ICRError
from icr_jax.finish._certify import MAX_RUNS, PESSIMISTIC_RUNS, finish_problems, resolve_on_host
from icr_jax.kernels._tables import decision_band
from icr_jax.engine._xla_flags import KERNEL_OPTIONS, kernel_jit, unknown_option
from icr_jax.device._zone_table import PAD, ZoneTable, host_buffer, zone_table

__all__ = ["ShapeKey", "ShapeRegistry", "Runner"]


class ShapeKey(NamedTuple):
    """The static shape of one compiled kernel call."""

    kernel: str      # "native", "lanes" or "dense"
    test: str
    problems: int    # F finger problems per call
    zones: int       # Z zones per finger
    rows: int        # R facets per zone
    dim: int         # K wrench dimension
    queue: int       # Q queue capacity (0 for "dense")
    lanes: int
    chunk: int
    devices: int
    dtype: str


# the engine's lane-kernel call, made from the host: a top-level program, so it carries icr_jax's
# compiler options (xla_flags.kernel_jit), while the public kernel stays a plain jit usable inside
# any trace.  The native kernel keeps XLA's defaults, under which it runs faster (bench/README.md,
# compile_option.py), and so does the dense strategy's decide_all (not measured).
_LANES = kernel_jit(_growth.grow_lanes, static_argnames=("test", "lanes", "queue_capacity", "chunk"))


def _jit_entries(fn) -> int:
    """Entries in the compile cache of jitted ``fn`` (0 if it has none to report)."""
    size = getattr(fn, "_cache_size", None)
    return int(size()) if size is not None else 0


class ShapeRegistry:
    """The kernel shapes an engine has compiled, and whether a call compiled a new one.

    A call compiled when the jitted function's own cache grew during it, so the timing stays
    right after ``jax.clear_caches()``; the registry drops its shapes once it sees a cache
    smaller than it left it (the caches were cleared), so capacity planning does not count on
    shapes that are gone.
    """

    def __init__(self):
        self._keys: set = set()
        self._marks: dict = {}     # jitted function -> its cache entries after our last call
        self._lock = threading.Lock()

    def _check(self) -> None:
        if any(_jit_entries(fn) < n for fn, n in self._marks.items()):
            self._keys.clear()
            self._marks.clear()

    def shapes(self) -> frozenset:
        """The ShapeKeys compiled (and still in JAX's caches, as far as can be seen)."""
        with self._lock:
            self._check()
            return frozenset(self._keys)

    def call(self, key: ShapeKey, fn, thunk):
        """``thunk()`` (a call of jitted ``fn`` with the shape ``key``): (its value, whether it compiled).

        Raises ICRError, naming ``ICR_JAX_KERNEL_OPTIONS=0``, where XLA does not know the kernels'
        compiler options."""
        before = _jit_entries(fn)
        try:
            out = thunk()
        except Exception as err:
            if unknown_option(err):
                raise ICRError(f"this XLA does not know icr_jax's kernel compiler options {dict(KERNEL_OPTIONS)}; "
                               f"set ICR_JAX_KERNEL_OPTIONS=0 in the environment (before importing icr_jax) "
                               f"to compile with XLA's defaults") from err
            raise
        after = _jit_entries(fn)
        with self._lock:
            self._check()
            self._keys.add(key)
            self._marks[fn] = after
        return out, after > before


@partial(jax.jit, static_argnames=("devices", "native", "test", "lanes", "Q", "chunk"))
def sharded_grow(W, nbr, seeds, table, overrides, band, optimistic, *, devices: int, native: bool, test: str,
                 lanes: int, Q: int, chunk: int):
    """The growth kernel over ``devices`` local devices: shard_map with the problem arrays split
    along their first axis, the wrench and neighbour tables and the facet table replicated.

    One jitted function for every engine (its static arguments pick the kernel), so engines of
    other contact models with the same shapes reuse its compiled kernels.  Returns member,
    undecided (F, S) and overflow (F,).
    """
    P = jax.sharding.PartitionSpec
    mesh = jax.sharding.Mesh(np.array(jax.local_devices()[:devices]), ("problems",))
    split = P("problems")

    def grow(W, nbr, seeds, table, overrides, band, optimistic):
        if native:
            g = _growth_native.grow_sequential(W, nbr, seeds, table, overrides, band, optimistic, queue_capacity=Q,
                                     key_rows=_growth_native.NATIVE_KEY_ROWS, row_chunk=_growth_native.NATIVE_ROW_CHUNK)
        else:
            g = _growth.grow_lanes(W, nbr, seeds, table, None, overrides, band, optimistic, test=test,
                                   lanes=lanes, queue_capacity=Q, chunk=chunk)
        return g.member, g.undecided, g.overflow

    specs = (P(), P(), split, ZoneTable(split, split, P(), P()), split, split, P())
    return jax.shard_map(grow, mesh=mesh, in_specs=specs, out_specs=(split, split, split),
                         check_vma=False)(W, nbr, seeds, table, overrides, band, optimistic)


# sharded_grow's program for the lane kernel, with icr_jax's compiler options (see _LANES)
_SHARDED_LANES = kernel_jit(sharded_grow, static_argnames=("devices", "native", "test", "lanes", "Q", "chunk"))


class _Layout(NamedTuple):
    """A call's finger problems: seeds (F,) int32, band (F,), zones (a ZoneTable, or dense
    (A (F, Z, R, K), e (F, Z, R)) for the dense strategy), overrides (F, S+1) int8."""

    seeds: np.ndarray
    band: np.ndarray
    zones: object
    overrides: np.ndarray


class Runner:
    """Runs the sub-batches of one batch through the engine's kernels (from its kernel thread)."""

    def __init__(self, engine, test: str, explore: str, dtype, N: int, tables, W64: np.ndarray):
        self.engine, self.test, self.explore, self.dtype, self.N = engine, test, explore, dtype, N
        self.plan = engine.method.plan(test, explore)
        self.frontier = explore == "connected" and self.plan.strategy == "frontier"   # else decide_all
        self.kernel_name = ("native" if self.plan.native else "lanes") if self.frontier else "dense"
        self.Wd, self.nbd, self.wscale = tables
        self.W64 = W64
        self.S = engine.obj.num_points
        self.devices = engine.devices(self.plan.native)
        self._buffers: dict = {}
        self.t_kernel = self.t_host = self.t_compile = 0.0

    def problems(self, batch_size: int) -> int:
        """Finger problems of a call of ``batch_size`` grasps: padded to a multiple of the devices."""
        D = self.devices if self.frontier else 1
        return -(-batch_size * self.N // D) * D

    def _buffer(self, key, make):
        """This batch's host buffer ``key``: kept from its last call, or from an earlier batch
        (the engine's buffer cache), or ``make()``."""
        buf = self._buffers.get(key)
        if buf is None:
            buf = self.engine.buffers.take(key)
        if buf is None:
            buf = make()
        self._buffers[key] = buf
        return buf

    def release(self) -> None:
        """Give the buffers back to the engine (no kernel call may still read them)."""
        for key, buf in self._buffers.items():
            self.engine.buffers.give(key, buf)
        self._buffers = {}

    def _layout(self, preps, F: int, R: int) -> _Layout:
        N, S = self.N, self.S
        preps = [p._replace(zones=p.zones.trimmed(R)) for p in preps]
        Z = preps[0].zones.capacity[0]
        K = preps[0].zones.normals.shape[-1]
        seeds = np.full(F, S, np.int32)
        band = np.zeros(F, self.dtype)
        for j, p in enumerate(preps):
            seeds[j * N:(j + 1) * N] = p.grasp
            band[j * N:(j + 1) * N] = decision_band(self.dtype, self.wscale, p.eps)
        if self.frontier:
            # facet ids into one table: a third of the data of the padded zones; packed into
            # this batch's buffer of the shape (the calls run one after the other)
            key = ("zones", F, Z, R, K, self.dtype.str)
            old = self._buffers.get(key) or self.engine.buffers.take(key)
            zones = self._buffers[key] = zone_table([p.zones for p in preps], F, Z, R, self.dtype, old)
        else:
            A = np.zeros((F, Z, R, K), self.dtype)   # padding problems: A = 0, e = PAD
            e = np.full((F, Z, R), PAD, self.dtype)
            for j, p in enumerate(preps):
                r = p.zones.capacity[1]
                p.zones.gather(self.dtype, A[j * N:(j + 1) * N, :, :r], e[j * N:(j + 1) * N, :, :r])
            zones = jax.device_put((A, e))     # once per sub-batch, not once per rerun
        overrides = self._buffer(("overrides", F, S), lambda: host_buffer((F, S + 1), np.int8, 0))
        overrides.fill(0)
        return _Layout(seeds, band, zones, overrides)

    def run(self, preps, batch_size: int, R: int):
        """Region masks (b, N, S) of ``preps`` (b <= batch_size prepared OK grasps, zones of at
        most R rows), host decisions (b,) and LP solves (b,)."""
        b, N, S = len(preps), self.N, self.S
        F = self.problems(batch_size)
        lay = self._layout(preps, F, R)
        host, lp = np.zeros(F, np.int64), np.zeros(F, np.int64)
        run = np.zeros(F, bool)
        run[:b * N] = True
        ok = None
        for attempt in range(MAX_RUNS):
            optimistic = attempt >= PESSIMISTIC_RUNS
            new_ok, und = self._call(np.where(run, lay.seeds, S).astype(np.int32), lay, optimistic)
            if ok is None:                  # the first run: every problem ran
                ok = new_ok
            else:                           # the problems not rerun keep their masks
                ok[run] = new_ok[run]
                if und is not None:
                    und[~run] = False
            if und is None or not und.any():
                break
            t0 = time.perf_counter()
            run, done = self._redecide(preps, ok, und, lay.overrides, optimistic, host, lp)
            self.t_host += time.perf_counter() - t0
            if done:
                break
        else:  # pragma: no cover - the optimistic run makes the next one exact (growth.py)
            raise RuntimeError("growth did not settle after host re-decisions")
        masks = self._final(ok[:b * N], lay.seeds[:b * N])
        return masks.reshape(b, N, S), host[:b * N].reshape(b, N).sum(1), lp[:b * N].reshape(b, N).sum(1)

    def _redecide(self, preps, ok, und, overrides, optimistic, host, lp):
        """Host float64 decisions of the undecided vertices, written to ``overrides`` (and the
        counts to ``host``/``lp``, per problem).  Returns (the problems to run again, done)."""
        N = self.N
        if self.frontier and not optimistic:
            # finish each problem on the host; only those that would take too many host tests
            # run again on the device
            again, h, k = finish_problems(self.test, self.W64, lambda f: (preps[f // N].zones, f % N), ok, und,
                                          overrides, self.engine.obj.indptr, self.engine.obj.indices)
            host += h
            lp += k
            return again, not again.any()
        changed = np.zeros(len(ok), bool)
        for f in np.flatnonzero(und.any(axis=1)):
            pairs = [(int(f) % N, int(s)) for s in np.flatnonzero(und[f])]
            decided, k = resolve_on_host(self.test, self.W64, preps[int(f) // N].zones, pairs)
            for _, s, passes in decided:
                overrides[f, s] = _growth.PASS if passes else _growth.FAIL
                # a problem needs another run only where the host contradicts the run's guess
                changed[f] |= passes != optimistic
            host[f] += len(decided)
            lp[f] += k
        if not self.frontier:               # every vertex was tested: the decisions are final
            o = overrides[:, :self.S]
            ok[o == _growth.PASS] = True
            ok[o == _growth.FAIL] = False
            return changed, True
        return changed, not changed.any()

    def _final(self, ok, seeds):
        """The regions from the certified decisions ``ok`` (F, S) of the problems with ``seeds``."""
        if self.frontier:
            return ok
        if self.explore == "all":
            ok[np.arange(len(seeds)), seeds] = True
            return ok
        t0 = time.perf_counter()
        out = np.asarray(_growth.connected_component(jnp.asarray(ok), self.nbd, jnp.asarray(seeds)))
        self.t_kernel += time.perf_counter() - t0
        return out

    def _call(self, seeds, lay: _Layout, optimistic: bool):
        """One run of every problem: (ok (F, S), undecided (F, S) or None where no vertex is),
        writable host arrays; an overflowing queue is re-allocated and the run repeated."""
        t0 = time.perf_counter()
        while True:
            Q = self.engine.queue_capacity if self.frontier else 0
            key = self._key(lay, Q)
            (ok, und, overflow), compiled = self._kernel(key, seeds, lay, optimistic)
            if not np.any(overflow):
                break
            self.engine.grow_queue(Q)
        dt = time.perf_counter() - t0
        self.t_kernel += dt
        if compiled:
            self.t_compile += dt
        return ok, und

    def _key(self, lay: _Layout, Q: int) -> ShapeKey:
        shape = lay.zones.facets.shape if self.frontier else lay.zones[1].shape
        K = self.Wd.shape[-1]
        m = self.engine.method
        # lanes beyond the problems would only idle (one grasp: one lane per finger)
        lanes, chunk = (min(m.lanes, shape[0]), m.chunk) if self.kernel_name == "lanes" else (0, 0)
        D = self.devices if self.frontier else 1
        return ShapeKey(self.kernel_name, self.test, shape[0], shape[1], shape[2], K, Q, lanes, chunk, D,
                        self.dtype.name)

    def _kernel(self, key: ShapeKey, seeds, lay: _Layout, optimistic: bool):
        """((ok, undecided or None, overflow (F,)), whether the call compiled)."""
        reg = self.engine.registry
        if key.kernel == "dense":
            A, e = lay.zones
            fn = _growth.decide_all
            (ok, und), c = reg.call(key, fn, lambda: fn(self.Wd, A, e, jnp.asarray(lay.overrides),
                                                        jnp.asarray(lay.band), test=self.test))
            ok, und = np.array(ok)[:, :self.S], np.array(und)[:, :self.S]
            return (ok, und if und.any() else None, np.zeros(len(ok), bool)), c
        if key.devices > 1:
            fn = sharded_grow if key.kernel == "native" else _SHARDED_LANES
            out, c = reg.call(key, fn, lambda: jax.device_get(fn(
                self.Wd, self.nbd, seeds, lay.zones, lay.overrides, lay.band, np.bool_(optimistic),
                devices=key.devices, native=key.kernel == "native", test=key.test, lanes=key.lanes,
                Q=key.queue, chunk=key.chunk)))
            ok, und, overflow = (np.array(x) for x in out)
            return (ok, und if und.any() else None, overflow), c
        if key.kernel == "native":
            return reg.call(key, _growth_native.grow_sequential_packed, lambda: self._native(key, seeds, lay, optimistic))
        return reg.call(key, _LANES, lambda: self._lanes(key, seeds, lay, optimistic))

    def _native(self, key: ShapeKey, seeds, lay: _Layout, optimistic: bool):
        # numpy arguments straight to the jitted kernel (the zone table and overrides are
        # aligned for XLA to use in place), and one packed result back
        code = np.asarray(_growth_native.grow_sequential_packed(
            self.Wd, self.nbd, seeds, lay.zones, lay.overrides, lay.band, np.bool_(optimistic),
            queue_capacity=key.queue, key_rows=_growth_native.NATIVE_KEY_ROWS, row_chunk=_growth_native.NATIVE_ROW_CHUNK))
        bits, flags = code[:, :self.S], code[:, self.S]
        und = (bits >> 1).view(bool) if (flags & 2).any() else None
        return (bits & 1).view(bool), und, (flags & 1) != 0

    def _lanes(self, key: ShapeKey, seeds, lay: _Layout, optimistic: bool):
        g = _LANES(self.Wd, self.nbd, seeds, lay.zones, None, lay.overrides, lay.band, np.bool_(optimistic),
                   test=self.test, lanes=key.lanes, queue_capacity=key.queue, chunk=key.chunk)
        # one transfer for the three results (each np.array() waits and copies alone)
        ok, und, overflow = jax.device_get((g.member, g.undecided, g.overflow))
        return np.array(ok), (np.array(und) if und.any() else None), overflow
