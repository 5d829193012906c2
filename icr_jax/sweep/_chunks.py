"""The unit of a sweep: its conditions, each chunk's seed and grasps, and the ChunkRunner that
computes chunks (in this process, or kept by a Dask worker for its lifetime) into the bytes of
their files."""
from __future__ import annotations

import itertools
import math
import os
import threading
import time
from typing import NamedTuple, Optional, Sequence

import numpy as np

from icr_jax.grasp._contact import ContactModel
from icr_jax.errors import check_int
from icr_jax.mesh._object import GraspObject
from icr_jax.result import Status
from icr_jax.sweep._files import FORMAT, canonical_json, object_fingerprint, sweep_id
from icr_jax.grasp._tws import TaskWrenchSpace

__all__ = ["Condition", "grid", "chunk_seed", "sweep_arguments", "compute_regions", "ChunkRunner", "ladder_rows"]


def ladder_rows(need: int) -> int:
    """The smallest of 64, 96, 128, 192, 256, 384, ... (2^j and 1.5 x 2^j) >= ``need``: few
    kernel shapes for the chunks (a new one compiles in seconds), at most 1.5x the rows they
    need (kernel time is about linear in the rows)."""
    v = 64
    while True:
        for r in (v, v * 3 // 2):
            if r >= need:
                return r
        v *= 2


class Condition(NamedTuple):
    """One cell of a sweep: contact model, task wrench space, inclusion test, exploration."""

    contact: ContactModel
    tws: TaskWrenchSpace
    test: str = "primitive"
    explore: str = "connected"

    def describe(self) -> dict:
        return {"contact": self.contact.describe(), "tws": self.tws.describe(), "test": self.test,
                "explore": self.explore}


def grid(contact: Sequence[ContactModel], tws: Sequence[TaskWrenchSpace], test: Sequence[str] = ("primitive",),
         explore: Sequence[str] = ("connected",)) -> list:
    """Every combination of the given lists, as Conditions (contact outermost, explore innermost)."""
    return [Condition(c, t, x, e) for c, t, x, e in itertools.product(contact, tws, test, explore)]


def chunk_seed(seed: int, contact: ContactModel, k: int) -> np.random.SeedSequence:
    """The seed of chunk ``k`` of the group of ``contact``: from (sweep seed, contact model, k) alone."""
    import hashlib
    key = int(hashlib.sha256(canonical_json(contact.describe()).encode()).hexdigest()[:16], 16)
    return np.random.SeedSequence(int(seed), spawn_key=(key, int(k)))


def _groups(conditions) -> list:
    """(contact, [condition indices]) per distinct contact model, in order of first appearance."""
    out, where = [], {}
    for i, c in enumerate(conditions):
        key = canonical_json(c.contact.describe())
        if key not in where:
            where[key] = len(out)
            out.append((c.contact, []))
        out[where[key]][1].append(i)
    return out


def sweep_arguments(obj: GraspObject, conditions, count: int, n_fingers: int, seed: int, chunk_size: int,
                    dtype: str) -> dict:
    """The JSON-ready arguments that define a sweep (what a resumed run must repeat exactly)."""
    from icr_jax.result import conditions as details
    return {
        "model": obj.name,
        "object_sha256": object_fingerprint(obj),
        "num_vertices": obj.num_points,
        "origin": obj.origin_kind,
        "count": int(count),
        "fingers": int(n_fingers),
        "seed": int(seed),
        "chunk_size": int(chunk_size),
        "dtype": dtype,
        "conditions": [c.describe() for c in conditions],
        "details": [details(obj, c.contact, c.tws, c.test, c.explore, dtype) for c in conditions],
        "groups": [idx for _, idx in _groups(conditions)],
    }


# ----------------------------------------------------------------------------- one chunk

def compute_regions(obj, grasps, hulls, conds, dtype, batch_kwargs, zone_rows=None):
    """The one call into the batch layer: (a BatchResult per condition of ``conds``, the seconds
    spent building shared zones) on ``grasps`` (B, N) of one contact model, with their ``hulls``.

    Zones are built once per TWS that several tests share (``prepared=``), else the hulls are
    handed over (``hulls=``).  ``zone_rows``: None (compute_icr_batch's capacity buckets) or an
    integer (its ``min_zone_rows``).  Speed only.
    """
    from icr_jax.api import compute_icr_batch
    from icr_jax.engine._preparation import prepare_batch

    kw = dict(batch_kwargs)
    if zone_rows is not None:
        kw["min_zone_rows"] = zone_rows
    out, prepared, t_zones = [], {}, 0.0
    for c in conds:
        tkey = canonical_json(c.tws.describe())
        shared = sum(canonical_json(d.tws.describe()) == tkey for d in conds) > 1
        if shared and tkey not in prepared:
            t0 = time.perf_counter()
            prepared[tkey] = prepare_batch(obj, grasps, c.contact, c.tws, hulls=hulls, threads=kw.get("threads"))
            t_zones += time.perf_counter() - t0
        extra = {"prepared": prepared[tkey]} if shared else {"hulls": hulls}
        out.append(compute_icr_batch(obj, grasps, contact=c.contact, tws=c.tws, test=c.test, explore=c.explore,
                                     dtype=dtype, **extra, **kw))
    return out, t_zones


def _record(ci: int, index: int, b, i: int) -> dict:
    return {"condition": ci, "index": index,
            "status": Status(int(b.status[i])).label, "message": b.messages[i],
            "regions": [[int(v) for v in np.flatnonzero(m)] for m in b.masks[i]],
            "sizes": [int(x) for x in b.sizes[i]],
            "insphere_radius": _num(b.insphere_radius[i]), "tws_radius": _num(b.tws_radius[i]),
            "qhull_options": b.qhull_options[i]}


def _num(x) -> Optional[float]:
    x = float(x)
    return x if math.isfinite(x) else None


class ChunkRunner:
    """What a process keeps to compute chunks of one sweep: the object, the conditions, the
    batch keywords, the sampling thread pool and the wrench table of each contact model (and,
    through JAX, the compiled kernels).

    ``run(g, k)`` gives the chunk file's bytes and its timing; it depends on the header only.
    ``parallel``: chunks whose regions ``run_all`` computes at once (default 2 where the batch
    keywords leave at least 2 host threads, else 1); speed only.
    """

    def __init__(self, obj: GraspObject, conditions, arguments: dict, batch_kwargs: dict, zone_rows=None,
                 parallel: Optional[int] = None):
        from icr_jax.grasp._sampling import thread_count
        self.obj, self.conditions, self.args, self.batch_kwargs = obj, list(conditions), arguments, batch_kwargs
        self.zone_rows = zone_rows
        self._rows = {}   # cone columns -> the zone rows of this process's kernels so far
        self._rows_lock = threading.Lock()
        self.groups = _groups(self.conditions)
        self.sweep_id = sweep_id(arguments)
        self._threads = thread_count(batch_kwargs.get("threads"))
        # chunks whose regions run_all computes at once: two where there are two host threads
        self.parallel = min(2, self._threads) if parallel is None else check_int("parallel", parallel, 1)
        self._pool = None
        self._wrenches = {}   # contact model -> wrench_table(obj, contact), for the draws

    def wrenches(self, contact):
        """``wrench_table(self.obj, contact)`` (S, M, K), computed once per contact model."""
        from icr_jax.grasp._wrenches import wrench_table
        W = self._wrenches.get(contact)
        if W is None:
            W = self._wrenches.setdefault(contact, wrench_table(self.obj, contact))
        return W

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=False)
            self._pool = None

    def draw(self, g: int, k: int):
        """Chunk k of group g's grasps (B, N), their hulls and the seconds taken."""
        from concurrent.futures import ThreadPoolExecutor
        from icr_jax.grasp._sampling import random_grasps

        a = self.args
        contact = self.groups[g][0]
        n = min(a["chunk_size"], a["count"] - k * a["chunk_size"])
        if self._pool is None and self._threads > 1:
            self._pool = ThreadPoolExecutor(self._threads, thread_name_prefix="icr_jax-sweep")
        t0 = time.perf_counter()
        grasps, hulls = random_grasps(self.obj, contact, n_fingers=a["fingers"], count=n,
                                      seed=chunk_seed(a["seed"], contact, k), return_hulls=True,
                                      threads=self._threads, pool=self._pool, wrenches=self.wrenches(contact))
        return grasps, hulls, time.perf_counter() - t0

    def finish(self, g: int, k: int, drawn):
        """The chunk file's bytes and the timing of chunk k of group g, from its ``draw``."""
        grasps, hulls, t_draw = drawn
        contact, idx = self.groups[g]
        start, n = k * self.args["chunk_size"], len(grasps)
        t0 = time.perf_counter()
        batches, t_zones = compute_regions(self.obj, grasps, hulls, [self.conditions[i] for i in idx],
                                           self.args["dtype"], self.batch_kwargs, self._zone_rows(contact, hulls))
        records = [_record(ci, start + i, b, i) for ci, b in zip(idx, batches) for i in range(n)]
        payload = {"format": FORMAT, "sweep": self.sweep_id, "group": g, "chunk": k, "start": start, "count": n,
                   "contact": contact.describe(), "grasps": [[int(x) for x in row] for row in grasps],
                   "results": records}
        timing = {"group": g, "chunk": k, "draw": t_draw, "zones": t_zones,
                  "seconds": t_draw + time.perf_counter() - t0,
                  # how the regions were decided, not what they are: the float32 device values near
                  # zero, re-decided on the host, depend on the kernel's shape and batch
                  "regions": [{"condition": ci, "total": float(b.timing_s["total"]),
                               "compile": float(b.timing_s["compile"]),
                               "host_decisions": int(b.host_decisions.sum()), "lp_solves": int(b.lp_solves.sum())}
                              for ci, b in zip(idx, batches)],
                  "pid": os.getpid()}
        return canonical_json(payload, pretty=True).encode(), timing

    def _zone_rows(self, contact, hulls):
        """``zone_rows`` as given, or for "chunk": the largest need of the chunk's grasps rounded up
        by :func:`ladder_rows`, and never below what this process's earlier chunks with as many
        cone columns used (the kernels depend on the columns and the rows, not on mu), so that
        they share one compiled kernel per test.  Speed only: the regions do not depend on it."""
        from icr_jax.grasp._zones import rows_needed
        if self.zone_rows != "chunk":
            return self.zone_rows
        need = max((rows_needed(h) for h in hulls if h is not None), default=1)
        key = contact.num_columns()
        with self._rows_lock:   # run_all's threads
            self._rows[key] = max(ladder_rows(need), self._rows.get(key, 0))
            return self._rows[key]

    def run(self, g: int, k: int):
        """``finish(g, k, draw(g, k))``."""
        return self.finish(g, k, self.draw(g, k))

    def run_all(self, todo):
        """(g, k, bytes, timing) of every chunk of ``todo``, in the order they finish.

        ``parallel`` chunks have their regions computed at once, in threads (one chunk's kernel
        compile or host work beside the other's kernels: a compile uses one core), and the
        grasps of the next ``parallel + 1`` chunks are drawn ahead in a background thread
        (Qhull beside the kernels).  The bytes of a chunk do not depend on the order; its
        timing does (chunks computed at once share the cores, see ``run_sweep``).  Where a
        chunk fails, the chunks computed meanwhile are yielded before the error is raised; a
        caller that stops early waits for the chunks being computed (at most ``parallel``).
        """
        from concurrent.futures import FIRST_COMPLETED, ThreadPoolExecutor

        todo, par = list(todo), self.parallel
        with ThreadPoolExecutor(1, thread_name_prefix="icr_jax-sweep-draw") as bg, \
                ThreadPoolExecutor(par, thread_name_prefix="icr_jax-sweep-regions") as fin:
            draws, running = [], {}
            try:
                for i, (g, k) in enumerate(todo):
                    while len(draws) < min(i + par + 1, len(todo)):
                        draws.append(bg.submit(self.draw, *todo[len(draws)]))
                    if len(running) == par:
                        yield from _finished(running, FIRST_COMPLETED)
                    drawn, draws[i] = draws[i].result(), None
                    running[fin.submit(self.finish, g, k, drawn)] = (g, k)
                yield from _finished(running, None)
            except Exception:
                yield from _finished(running, None, raise_first=False)   # the caller still writes them
                raise
            finally:   # an error or a caller that stopped early: no more draws or regions
                for f in [d for d in draws if d is not None] + list(running):
                    f.cancel()


def _finished(running: dict, return_when, raise_first: bool = True):
    """Pop and yield (g, k, bytes, timing) of the futures of ``running`` ({future: (g, k)}) that
    finish first (``return_when=FIRST_COMPLETED``) or of all of them (None), in (g, k) order;
    then raise the first failed one's error (``raise_first``) or drop the failed ones."""
    from concurrent.futures import ALL_COMPLETED, wait

    done, _ = wait(list(running), return_when=return_when or ALL_COMPLETED)
    error = None
    for f in sorted(done, key=running.get):   # none is cancelled: run_all cancels only on its way out
        gk = running.pop(f)
        if f.exception() is not None:
            error = error or f.exception()
            continue
        yield gk + f.result()
    if raise_first and error is not None:
        raise error
