"""Which kernel calls the prepared grasps of a batch go to.

Grasps are bucketed by their zone capacity (zones per finger Z, facets per zone R, rounded up)
so that one large hull does not inflate everyone's padding; each call is padded to a fixed
number of grasps so that the kernel compiles once per bucket shape.  Which grasps share a call
depends only on the grasps, their order and the shapes compiled, never on timing.
"""
from __future__ import annotations

from concurrent.futures import wait
from typing import NamedTuple

__all__ = ["plan_capacities", "group_batch_size", "Schedule", "Call", "NATIVE_BATCH", "PAD_ENTRIES"]


class Call(NamedTuple):
    """One kernel call as planned: the batch's grasp indices, the grasps it is padded to, R."""

    grasps: tuple
    batch_size: int
    rows: int

# problems x vertices above which a call's padding problems cost more than their compile saves
PAD_ENTRIES = 1 << 22


def group_batch_size(n: int, batch_size: int, N: int, S: int) -> int:
    """Grasps per kernel call for a capacity group of ``n`` grasps.

    Calls are padded to ``batch_size`` grasps so that every call shares one compiled shape;
    but each padding problem still carries (S + 1)-long masks, overrides and queue stamps
    through every run (on a mesh of 10^5 vertices, a call padded to 64 grasps for one grasp
    takes several times the time of one padded to 8).  Where the padded call's (problems x vertices) exceed
    PAD_ENTRIES, a group smaller than ``batch_size`` runs at the next power of two of its size
    instead (few distinct shapes, and no extra compile: the group has no full call).
    """
    if n >= batch_size or batch_size * N * (S + 1) <= PAD_ENTRIES:
        return batch_size
    return min(batch_size, 1 << max(n - 1, 0).bit_length())


# plan_capacities' exchange rate between compiling a new kernel shape and padding zone rows:
# tuning parameters of the plan (compile_s=, row_s=), not measurements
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


class Schedule:
    """Which kernel calls the prepared OK grasps go to, decided as they arrive.

    Lane kernel (its time grows with the zone capacity): one group per (Z, R) capacity bucket;
    a call as soon as a group holds ``batch_size`` grasps; at the end the partial groups are
    merged upwards where a compile would cost more than the padding (plan_capacities) and run.
    Native kernel (it reads only the real rows of each zone, so a larger capacity costs memory,
    not time): one group per Z; each call at the smallest capacity already compiled (or planned
    in this batch) that holds its grasps, else at their largest bucket.

    The calls run on ``device``, a one-thread executor, in the order planned; masks and counts
    are written in place.  ``calls`` lists them as planned (:class:`Call`).  Which grasps share
    a call depends on the order of the grasps, their capacities and (native kernel) the shapes
    the engine compiled before, never on a region: the regions are the same whatever the plan.
    """

    def __init__(self, runner, preps, device, batch_size, r_min, masks, sizes, n_host, n_lp):
        self.runner, self.preps, self.device = runner, preps, device
        self.batch_size, self.r_min = batch_size, r_min
        self.masks, self.sizes, self.n_host, self.n_lp = masks, sizes, n_host, n_lp
        self.native = runner.kernel_name == "native"
        self.groups: dict = {}
        self.planned: set = set()     # (F, Z, R) of the calls submitted
        self.calls: list = []
        self.futures: list = []

    def _F(self, bs):
        return self.runner.problems(bs)

    def _compiled(self, F) -> set:
        """(Z, R) of the kernel shapes with F problems compiled before or planned in this batch."""
        r = self.runner
        return ({(k.zones, k.rows) for k in r.engine.registry.shapes()
                 if (k.kernel, k.test, k.problems, k.dtype) == (r.kernel_name, r.test, F, r.dtype.name)}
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
        gk = (Z, None) if self.native else (Z, R)
        grp = self.groups.setdefault(gk, [])
        grp.append(i)
        full = self.batch_size
        if (self.native and remaining < self.batch_size
                and self.batch_size * self.runner.N * (self.runner.S + 1) <= PAD_ENTRIES):
            # near the end of the batch, smaller calls (same shape, padded: cheap for this
            # kernel where the mesh is small), so that the last one, which nothing overlaps,
            # is short
            full = max(1, self.batch_size // 4)
        if len(grp) >= full:
            del self.groups[gk]
            self._submit(grp, self.batch_size, self._native_capacity(Z, grp, self.batch_size)
                         if self.native else R)

    def finish(self):
        """Run what is left in the groups and wait for every call (a call's error is raised here)."""
        N, S = self.runner.N, self.runner.S
        if self.native:
            groups = self.groups
        else:
            compiled = self._compiled(self._F(self.batch_size))
            groups = plan_capacities(self.groups, lambda z, r: (z, r) in compiled)
        for (Z, R), idx in sorted(groups.items(), key=lambda kv: (kv[0][0], kv[0][1] or 0)):
            bs = group_batch_size(len(idx), self.batch_size, N, S)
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
        self.calls.append(Call(tuple(idx), bs, R))
        self.futures.append(self.device.submit(self._run, list(idx), bs, R))

    def _run(self, idx, bs, R):
        ok, host, lp = self.runner.run([self.preps[i] for i in idx], bs, R)
        self.masks[idx] = ok
        self.sizes[idx] = ok.sum(axis=2)     # here, beside the next grasps' preparation
        self.n_host[idx] += host
        self.n_lp[idx] += lp

