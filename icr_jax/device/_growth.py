"""Region growth (jit).

``grow_many`` is the paper's breadth-first growth (Alg. 1) for many *finger problems* (one
finger of one grasp: a seed and its zones) as a masked, fixed-shape computation.  Each of
``lanes`` persistent lanes holds one problem's queue (static capacity Q); a step tests the
next ``chunk`` queued vertices of every lane at once, marks the passing ones as members and
enqueues their not-yet-seen neighbours; a lane whose queue runs dry takes the next problem
from the pool.  Only the frontier is ever tested, so the work is proportional to the regions
and their boundary, not to the mesh, and uneven regions do not leave lanes idle (a plain
``vmap`` of a while-loop runs every grasp for as many steps as the slowest).  A queue that
would overflow sets that problem's ``overflow`` flag; the caller re-allocates a larger Q and
reruns (jax-md style), so results are never silently truncated.

``decide_all`` tests every vertex against every finger (problems in sequence, vertices in
chunks, so memory stays bounded); ``connected_component`` then gives the seed's component.
This is the dense strategy (for ``explore="all"``, and a cross-check of the frontier one).

``grow_native`` (growth_native.py, also served from this module) is the same growth one
problem and one vertex at a time, for the primitive test on the CPU.  Every kernel applies
the decision rule of decision.py and the host overrides through ``_verdict``.

Undecided vertices (see inclusion.py) are decided on the host and the growth is rerun with
``overrides`` (0 unknown, 1 pass, 2 fail).  A pessimistic run stops at undecided vertices
(fewest host decisions); an optimistic run grows through them, so it discovers every vertex
whose decision can matter: after it, one rerun with those decided explores a subset of its
vertices, all decided, and is exact.  Callers do up to two pessimistic runs, then that.
"""
from __future__ import annotations

from functools import partial
from typing import NamedTuple

import jax
import jax.numpy as jnp
from jax import lax

from icr_jax.errors import InvalidOptionError, check_int
from icr_jax.device._inclusion import LaneZones, decide, decide_lanes, lane_zones
from icr_jax.device._zone_table import PAD, ZoneTable
from icr_jax.device._growth_common import (FAIL, PASS, UNKNOWN, GrowthRun, no_problems, table_ids,  # noqa: F401
                                            verdict)
from icr_jax.device._zone_table import is_padding

__all__ = ["GrowthRun", "grow_connected", "grow_many", "grow_lanes", "decide_all", "connected_component", "PASS", "FAIL",
           "UNKNOWN"]

def _lane_enqueue(queue, tail, stamp, overflow, f1, cand, mask, S, Q, C):
    """Append the not-yet-seen ids of ``cand`` where ``mask`` to one lane's queue.

    ``stamp[s] == f1`` marks s as seen by the lane's current problem (f1 = problem id + 1),
    so a lane needs no clearing when it moves on to the next problem.
    """
    cand = jnp.sort(jnp.where(mask, cand, S))
    first = cand != jnp.concatenate([jnp.full((1,), -1, cand.dtype), cand[:-1]])
    new = first & (cand < S) & (stamp[cand] != f1)
    pos = tail + jnp.cumsum(new, dtype=jnp.int32) - 1
    fits = new & (pos < Q)
    overflow = overflow | jnp.any(new & (pos >= Q))
    queue = queue.at[jnp.where(fits, pos, Q + C)].set(cand, mode="drop")
    stamp = stamp.at[jnp.where(new, cand, S)].set(f1)
    tail = jnp.minimum(tail + jnp.sum(new, dtype=jnp.int32), Q)
    return queue, tail, stamp, overflow


def _lane_load(queue, tail, stamp, overflow, f, seed, nbr, S, Q, C):
    """Start problem ``f`` (seed ``seed``) in a lane: empty queue, the seed's neighbours enqueued."""
    f1 = f + 1
    stamp = stamp.at[seed].set(f1)
    return _lane_enqueue(queue, jnp.int32(0), stamp, jnp.bool_(False), f1, nbr[seed],
                         jnp.ones(nbr.shape[1], bool), S, Q, C)


def grow_many(W, nbr, seeds, A, e, overrides, band, *, test, lanes, queue_capacity, chunk=8,
              optimistic=True) -> GrowthRun:
    """Breadth-first growth of F independent finger problems, on ``lanes`` persistent lanes.

    A finger problem is one finger of one grasp: its seed and its zones.  Each lane grows one
    problem at a time, ``chunk`` queued vertices per step; a lane whose queue runs dry takes
    the next problem from the pool, so lanes stay busy however uneven the regions are.

    Args:
      W: (S+1, M, K) primitive wrenches plus one sentinel row.
      nbr: (S+1, D) int32 neighbour table padded with the sentinel S (row S all sentinel).
      seeds: (F,) int32 seed vertex of each problem.
      A: (F, Z, R, K), e: (F, Z, R) padded zones of each problem's finger (zones.py); or A a
        ``zones.ZoneTable`` (facet ids into one table, the least data to send) and e None.
      overrides: (F, S+1) int8 host decisions (UNKNOWN / PASS / FAIL).
      band: (F,) decision margins (inclusion.band_for).
      test: "primitive", "lp" or "roa".  lanes: L.  queue_capacity: Q.  chunk: C.
      optimistic: grow through undecided vertices (True) or stop at them (False); traced, so
        both kinds of run share one compiled kernel.
    Returns:
      GrowthRun with member/undecided (F, S) and overflow (F,).
    """
    for name, v in (("lanes", lanes), ("queue_capacity", queue_capacity), ("chunk", chunk)):
        check_int(name, v, 1)   # a zero chunk would never advance a queue (a hang); zero lanes grow nothing
    if isinstance(A, ZoneTable):
        if e is not None:
            raise InvalidOptionError("with a ZoneTable, e must be None (the table holds the offsets)")
        AT = ZoneTable(*(jnp.asarray(x) for x in A))
    else:
        AT = jnp.swapaxes(A, 2, 3)                     # the kernel works with rows last
    if seeds.shape[0] == 0:
        return no_problems(W)
    return grow_lanes(W, nbr, seeds, AT, e, overrides, band, jnp.asarray(optimistic, bool), test=test,
                      lanes=lanes, queue_capacity=queue_capacity, chunk=chunk)


class _Lanes(NamedTuple):
    """What every step of ``grow_lanes`` reads: arrays as ``grow_lanes``'s arguments, seeds_p
    (F+1,) the seeds and the sentinel S (the idle problem F's seed), and the static sizes."""

    W: jax.Array
    nbr: jax.Array
    seeds_p: jax.Array
    AT: object
    e: object
    overrides: jax.Array
    band: jax.Array
    optimistic: jax.Array
    test: str
    S: int
    F: int
    L: int
    Q: int
    C: int
    D: int


class _LaneState(NamedTuple):
    """The loop state of ``grow_lanes`` for L lanes: problem lane_f (L,) (F: idle), queue (L, Q+C),
    head, tail (L,), stamp (L, S+1), ovf (L,); member, und (F+1, S+1) and overflow (F+1,) by
    problem (row F: the idle lanes' dump row); nxt () the next problem of the pool; steps ();
    zl the lanes' zones (``_lane_zones_of``, with a leading L axis)."""

    lane_f: jax.Array
    queue: jax.Array
    head: jax.Array
    tail: jax.Array
    stamp: jax.Array
    ovf: jax.Array
    member: jax.Array
    und: jax.Array
    overflow: jax.Array
    nxt: jax.Array
    steps: jax.Array
    zl: tuple


@partial(jax.jit, static_argnames=("test", "lanes", "queue_capacity", "chunk"))
def grow_lanes(W, nbr, seeds, AT, e, overrides, band, optimistic, *, test, lanes, queue_capacity, chunk):
    """grow_many with the zones rows last, AT (F, Z, K, R) and e (F, Z, R), or in a ZoneTable (e None)."""
    S = W.shape[0] - 1
    F = seeds.shape[0]
    L, Q, C = int(lanes), int(queue_capacity), int(chunk)
    seeds_p = jnp.concatenate([seeds, jnp.full((1,), S, jnp.int32)])
    k = _Lanes(W, nbr, seeds_p, AT, e, overrides, band, optimistic, test, S, F, L, Q, C, nbr.shape[1])
    out = lax.while_loop(lambda c: jnp.any(c.lane_f < F), lambda c: _lane_step(k, c), _lane_start(k))
    return GrowthRun(out.member[:F, :S], out.und[:F, :S], out.overflow[:F], out.steps)


def _lane_start(k: _Lanes) -> _LaneState:
    """Lane l starts problem l (lanes beyond F idle), its seed a member, its neighbours queued."""
    S, F, L, Q, C = k.S, k.F, k.L, k.Q, k.C
    lane_f = jnp.arange(L, dtype=jnp.int32)
    active = lane_f < F
    lane_f = jnp.where(active, lane_f, F)             # F is the idle / dump row
    queue = jnp.full((L, Q + C), S, jnp.int32)
    stamp = jnp.zeros((L, S + 1), jnp.int32)
    load = jax.vmap(lambda q, st, f, sd: _lane_load(q, jnp.int32(0), st, jnp.bool_(False), f, sd, k.nbr, S, Q, C))
    queue, tail, stamp, ovf = load(queue, stamp, lane_f, k.seeds_p[lane_f])
    member = jnp.zeros((F + 1, S + 1), bool).at[lane_f, k.seeds_p[lane_f]].set(True)
    return _LaneState(lane_f, queue, jnp.zeros((L,), jnp.int32), jnp.where(active, tail, 0), stamp, ovf, member,
                      jnp.zeros((F + 1, S + 1), bool), jnp.zeros((F + 1,), bool), jnp.int32(min(L, F)),
                      jnp.int32(0), jax.vmap(lambda f: _lane_zones_of(k, f))(lane_f))


def _lane_zones_of(k: _Lanes, f):
    """One lane's copy of problem f's zones: (key, rows, band) of ``inclusion.LaneZones`` (roa:
    (AT (Z, K, R), e (Z, R), band)).  An idle lane (f = F) gets padding (PAD passes at once, so
    idle lanes cost no phase-3 work)."""
    g = jnp.minimum(f, k.F - 1)
    if isinstance(k.AT, ZoneTable):
        ids = table_ids(k.AT, g)                                  # (Z, R)
        a, ee = jnp.swapaxes(k.AT.normals[ids], 1, 2), k.AT.offsets[ids]
    else:
        a, ee = k.AT[g], k.e[g]
    ee = jnp.where(f < k.F, ee, PAD)
    if k.test == "roa":
        return a, ee, k.band[g]
    # laid out once per problem for the test's matrix products (inclusion.LaneZones)
    return (*lane_zones(a, ee), k.band[g])


def _lane_test(k: _Lanes, c: _LaneState):
    """Test the next C queued vertices of every lane: ids, ok, unsure, each (L, C)."""
    C, S = k.C, k.S

    def take(q, h, t):
        ids = lax.dynamic_slice(q, (h,), (C,))
        valid = h + jnp.arange(C, dtype=jnp.int32) < t
        return jnp.where(valid, ids, S), valid

    ids, valid = jax.vmap(take)(c.queue, c.head, c.tail)          # (L, C)
    if k.test == "roa":
        ATl, el, bl = c.zl
        passes, decided = decide_lanes(k.test, None, el, k.W[ids], bl, valid=valid, AT=ATl)
    else:
        passes, decided = decide_lanes(k.test, None, None, k.W[ids], c.zl[2], valid=valid,
                                       zones=LaneZones(c.zl[0], c.zl[1]))
    o = k.overrides[jnp.minimum(c.lane_f, k.F - 1)[:, None], ids]   # idle lanes: no valid ids
    ok, unsure = verdict(passes, decided, o, k.optimistic)
    return ids, ok & valid, valid & unsure


def _lane_load_zones(k: _Lanes, zl, done, new_f):
    """zl with the zones of new_f (L,) copied into the lanes where done (L,): only those lanes (a
    gather of every lane's zones each step would copy as much as the test reads)."""
    def one(l, zl):
        return lax.cond(done[l], lambda z: tuple(b.at[l].set(v) for b, v in zip(z, _lane_zones_of(k, new_f[l]))),
                        lambda z: z, zl)
    return lax.fori_loop(0, k.L, one, zl)


def _lane_step(k: _Lanes, c: _LaneState) -> _LaneState:
    """One step: test, record, enqueue; lanes whose problem is finished take the next one."""
    S, F, L, Q, C, D = k.S, k.F, k.L, k.Q, k.C, k.D
    ids, ok, unsure = _lane_test(k, c)
    rows = c.lane_f[:, None]
    member = c.member.at[rows, ids].set(c.member[rows, ids] | ok)
    und = c.und.at[rows, ids].set(c.und[rows, ids] | unsure)
    head = jnp.minimum(c.head + C, c.tail)
    grow = jax.vmap(lambda q, t, st, ov, f, i, g: _lane_enqueue(q, t, st, ov, f + 1, k.nbr[i].reshape(-1),
                                                                 jnp.repeat(g, D), S, Q, C))
    queue, tail, stamp, ovf = grow(c.queue, c.tail, c.stamp, c.ovf, c.lane_f, ids, ok)
    overflow = c.overflow.at[c.lane_f].set(c.overflow[c.lane_f] | ovf)
    # lanes whose problem is finished (or overflowed) take the next one from the pool; the
    # others get the sentinel seed, whose neighbours are all the sentinel: a no-op, so no
    # lane-sized array is copied (that would cost O(L S) per step on big meshes)
    done = (c.lane_f < F) & ((head >= tail) | ovf)
    rank = jnp.cumsum(done, dtype=jnp.int32) - 1
    new_f = jnp.where(done, jnp.where(c.nxt + rank < F, c.nxt + rank, F), c.lane_f)
    nxt = c.nxt + jnp.sum(done, dtype=jnp.int32)
    seed_new = jnp.where(done, k.seeds_p[new_f], S)
    head = jnp.where(done, 0, head)
    tail = jnp.where(done, 0, tail)
    stamp = stamp.at[jnp.arange(L), seed_new].set(new_f + 1)
    reload = jax.vmap(lambda q, t, st, ov, f1, cand: _lane_enqueue(q, t, st, ov, f1, cand, jnp.ones(D, bool),
                                                                   S, Q, C))
    queue, tail, stamp, ovf = reload(queue, tail, stamp, ovf & ~done, new_f + 1, k.nbr[seed_new])
    member = member.at[new_f, seed_new].set(True)
    zl = _lane_load_zones(k, c.zl, done, new_f)
    return _LaneState(new_f, queue, head, tail, stamp, ovf, member, und, overflow, nxt, c.steps + 1, zl)


def grow_connected(W, nbr, seeds, A, e, overrides, band, *, test, queue_capacity, chunk=8,
                   optimistic=True) -> GrowthRun:
    """One grasp: ``grow_many`` with one lane per finger.  Shapes as grow_many with F = N."""
    N = seeds.shape[0]
    band = jnp.broadcast_to(jnp.asarray(band, A.dtype), (N,))
    return grow_many(W, nbr, seeds, A, e, overrides, band, test=test, lanes=N,
                     queue_capacity=queue_capacity, chunk=chunk, optimistic=optimistic)


@partial(jax.jit, static_argnames=("test", "chunk"))
def decide_all(W, A, e, overrides, band, *, test, chunk=64):
    """Certified decisions of every vertex for F finger problems (the dense strategy).

    Problems run one after another and vertices in chunks, so the (chunk, M, Z, R) values of
    one step stay cache-sized whatever S and F are.

    Args:
      W: (S', M, K) wrenches (with or without the sentinel row); A (F, Z, R, K), e (F, Z, R);
      overrides (F, S'') int8 with S'' >= S'; band () or (F,).
    Returns:
      passes (F, S'), undecided (F, S'); overrides applied.
    """
    S = W.shape[0]
    F = A.shape[0]
    band = jnp.broadcast_to(jnp.asarray(band, A.dtype), (F,))
    n_chunks = -(-S // chunk)
    Wp = jnp.concatenate([W, jnp.zeros((n_chunks * chunk - S,) + W.shape[1:], W.dtype)], axis=0)
    Wc = Wp.reshape((n_chunks, chunk) + W.shape[1:])

    def full(args):
        a, ee, b = args
        passes, decided = lax.map(lambda wc: decide(test, a, ee, wc, b), Wc)
        return passes.reshape(-1)[:S], decided.reshape(-1)[:S]

    def empty(args):
        # every zone is padding (a batch's padding problem, or a finger with no GWS vertex):
        # padded zones pass every vertex, so the full test gives all-pass, all-decided;
        # skipping it spares S / chunk steps per padding problem
        return jnp.ones((S,), bool), jnp.ones((S,), bool)

    def problem(args):
        return lax.cond(jnp.all(is_padding(args[1])), empty, full, args)

    passes, decided = lax.map(problem, (A, e, band))
    return verdict(passes, decided, overrides[:, :S], False)


@jax.jit
def connected_component(ok, nbr, seeds):
    """(N, S) masks of the components of ``ok`` (N, S) that contain each seed (seed always in).

    ``nbr`` is the (S+1, D) sentinel-padded neighbour table.
    """
    N, S = ok.shape
    okp = jnp.concatenate([ok, jnp.zeros((N, 1), bool)], axis=1)
    start = jnp.zeros((N, S + 1), bool).at[jnp.arange(N), seeds].set(True)

    def cond(c):
        return c[1]

    def body(c):
        m, _ = c
        new = m | (okp & jnp.any(m[:, nbr], axis=-1))
        return new, jnp.any(new != m)

    m, _ = lax.while_loop(cond, body, (start, jnp.bool_(True)))
    return m[:, :S]
