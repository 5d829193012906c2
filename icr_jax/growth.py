"""Stage 5: region growth (jit).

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

Undecided vertices (see inclusion.py) are decided on the host and the growth is rerun with
``overrides`` (0 unknown, 1 pass, 2 fail).  A pessimistic run stops at undecided vertices
(fewest host decisions); an optimistic run grows through them, so it discovers every vertex
whose decision can matter: after it, one rerun with those decided explores a subset of its
vertices, all decided, and is exact.  Callers do up to two pessimistic runs, then that.
"""
from __future__ import annotations

import numbers
from functools import partial
from typing import NamedTuple

import jax
import jax.numpy as jnp
from jax import lax

from .errors import InvalidOptionError
from .inclusion import LaneZones, decide, decide_lanes, lane_zones
from .zones import PAD, ZoneTable

__all__ = ["Growth", "grow_connected", "grow_many", "grow_native", "decide_all", "connected_component", "PASS", "FAIL", "UNKNOWN"]

UNKNOWN, PASS, FAIL = 0, 1, 2


class Growth(NamedTuple):
    """Output of a growth run.

    member: (N, S) bool region masks (optimistic where ``undecided``).
    undecided: (N, S) bool vertices the device could not certify (and no override covered).
    overflow: (N,) bool, a queue ran out of capacity: that problem is incomplete, re-allocate.
    steps: () int32 loop iterations.
    """

    member: jax.Array
    undecided: jax.Array
    overflow: jax.Array
    steps: jax.Array


def _no_problems(W) -> Growth:
    """The Growth of zero finger problems on a mesh with wrench table W (S+1, M, K)."""
    S = W.shape[0] - 1
    return Growth(jnp.zeros((0, S), bool), jnp.zeros((0, S), bool), jnp.zeros((0,), bool), jnp.int32(0))


def _table_ids(table: ZoneTable, f):
    """(Z, R) rows of problem f's zones in ``table.normals`` / ``table.offsets``: its grasp's own
    facet ids offset by its base, padding (-1) mapped to the table's last row, the padding row."""
    ids = table.facets[f]
    return jnp.where(ids >= 0, ids + table.base[f], table.normals.shape[0] - 1)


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
              optimistic=True) -> Growth:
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
      Growth with member/undecided (F, S) and overflow (F,).
    """
    for name, v in (("lanes", lanes), ("queue_capacity", queue_capacity), ("chunk", chunk)):
        # a zero chunk would never advance a queue (a hang); zero lanes would grow nothing
        if isinstance(v, bool) or not isinstance(v, numbers.Integral) or v < 1:
            raise InvalidOptionError(f"{name} must be an integer >= 1, got {v!r}")
    if isinstance(A, ZoneTable):
        if e is not None:
            raise InvalidOptionError("with a ZoneTable, e must be None (the table holds the offsets)")
        AT = ZoneTable(*(jnp.asarray(x) for x in A))
    else:
        AT = jnp.swapaxes(A, 2, 3)                     # the kernel works with rows last
    if seeds.shape[0] == 0:
        return _no_problems(W)
    return _grow_many(W, nbr, seeds, AT, e, overrides, band, jnp.asarray(optimistic, bool), test=test,
                      lanes=lanes, queue_capacity=queue_capacity, chunk=chunk)


@partial(jax.jit, static_argnames=("test", "lanes", "queue_capacity", "chunk"))
def _grow_many(W, nbr, seeds, AT, e, overrides, band, optimistic, *, test, lanes, queue_capacity, chunk):
    """grow_many with the zones rows last, AT (F, Z, K, R) and e (F, Z, R), or in a ZoneTable (e None)."""
    S = W.shape[0] - 1
    F = seeds.shape[0]
    L, Q, C = int(lanes), int(queue_capacity), int(chunk)
    D = nbr.shape[1]
    lane_f = jnp.arange(L, dtype=jnp.int32)
    active = lane_f < F
    lane_f = jnp.where(active, lane_f, F)             # F is the idle / dump row
    seeds_p = jnp.concatenate([seeds, jnp.full((1,), S, jnp.int32)])
    queue = jnp.full((L, Q + C), S, jnp.int32)
    stamp = jnp.zeros((L, S + 1), jnp.int32)
    load = jax.vmap(lambda q, st, f, sd: _lane_load(q, jnp.int32(0), st, jnp.bool_(False), f, sd, nbr, S, Q, C))
    queue, tail, stamp, ovf = load(queue, stamp, lane_f, seeds_p[lane_f])
    head = jnp.zeros((L,), jnp.int32)
    tail = jnp.where(active, tail, 0)
    member = jnp.zeros((F + 1, S + 1), bool).at[lane_f, seeds_p[lane_f]].set(True)
    und = jnp.zeros((F + 1, S + 1), bool)
    overflow = jnp.zeros((F + 1,), bool)

    def lane_zones_of(f):
        # a lane's copy of its problem's zones; an idle lane (f = F) gets padding (PAD passes
        # at once, so idle lanes cost no stage-3 work)
        g = jnp.minimum(f, F - 1)
        if isinstance(AT, ZoneTable):
            ids = _table_ids(AT, g)                                  # (Z, R)
            a, ee = jnp.swapaxes(AT.normals[ids], 1, 2), AT.offsets[ids]
        else:
            a, ee = AT[g], e[g]
        ee = jnp.where(f < F, ee, PAD)
        if test == "roa":
            return a, ee, band[g]
        # laid out once per problem for the test's matrix products (inclusion.LaneZones)
        return (*lane_zones(a, ee), band[g])

    def take(q, h, t):
        ids = lax.dynamic_slice(q, (h,), (C,))
        valid = h + jnp.arange(C, dtype=jnp.int32) < t
        return jnp.where(valid, ids, S), valid

    def test_lanes(queue, head, tail, lane_f, zl):
        ids, valid = jax.vmap(take)(queue, head, tail)              # (L, C)
        if test == "roa":
            ATl, el, bl = zl
            passes, decided = decide_lanes(test, None, el, W[ids], bl, valid=valid, AT=ATl)
        else:
            passes, decided = decide_lanes(test, None, None, W[ids], zl[2], valid=valid,
                                           zones=LaneZones(zl[0], zl[1]))
        o = overrides[jnp.minimum(lane_f, F - 1)[:, None], ids]   # idle lanes: no valid ids
        unsure = valid & ~decided & (o == UNKNOWN)
        guess = jnp.where(optimistic, passes | ~decided, passes)
        ok = jnp.where(o == PASS, True, jnp.where(o == FAIL, False, guess)) & valid
        return ids, ok, unsure

    def grow_lane(q, t, st, ov, f, ids, ok):
        return _lane_enqueue(q, t, st, ov, f + 1, nbr[ids].reshape(-1), jnp.repeat(ok, D), S, Q, C)

    reload = jax.vmap(lambda q, t, st, ov, f1, cand: _lane_enqueue(q, t, st, ov, f1, cand, jnp.ones(D, bool),
                                                                   S, Q, C))

    def cond(c):
        return jnp.any(c[0] < F)

    def load_zones(zl, done, new_f):
        # only the lanes that took a new problem copy its zones (a gather of every lane's
        # zones each step would copy L Z R K values per step, as much as the test reads)
        def one(l, zl):
            return lax.cond(done[l], lambda z: tuple(b.at[l].set(v) for b, v in zip(z, lane_zones_of(new_f[l]))),
                            lambda z: z, zl)
        return lax.fori_loop(0, L, one, zl)

    def body(c):
        lane_f, queue, head, tail, stamp, ovf, member, und, overflow, nxt, steps, zl = c
        ids, ok, unsure = test_lanes(queue, head, tail, lane_f, zl)
        rows = lane_f[:, None]
        member = member.at[rows, ids].set(member[rows, ids] | ok)
        und = und.at[rows, ids].set(und[rows, ids] | unsure)
        head = jnp.minimum(head + C, tail)
        queue, tail, stamp, ovf = jax.vmap(grow_lane)(queue, tail, stamp, ovf, lane_f, ids, ok)
        overflow = overflow.at[lane_f].set(overflow[lane_f] | ovf)
        # lanes whose problem is finished (or overflowed) take the next one from the pool;
        # the others get the sentinel seed, whose neighbours are all the sentinel: a no-op,
        # so no lane-sized array is copied (that would cost O(L S) per step on big meshes)
        done = (lane_f < F) & ((head >= tail) | ovf)
        rank = jnp.cumsum(done, dtype=jnp.int32) - 1
        new_f = jnp.where(done, jnp.where(nxt + rank < F, nxt + rank, F), lane_f)
        nxt = nxt + jnp.sum(done, dtype=jnp.int32)
        seed_new = jnp.where(done, seeds_p[new_f], S)
        head = jnp.where(done, 0, head)
        tail = jnp.where(done, 0, tail)
        stamp = stamp.at[jnp.arange(L), seed_new].set(new_f + 1)
        queue, tail, stamp, ovf = reload(queue, tail, stamp, ovf & ~done, new_f + 1, nbr[seed_new])
        member = member.at[new_f, seed_new].set(True)
        zl = load_zones(zl, done, new_f)
        lane_f = new_f
        return lane_f, queue, head, tail, stamp, ovf, member, und, overflow, nxt, steps + 1, zl

    init = (lane_f, queue, head, tail, stamp, ovf, member, und, overflow,
            jnp.int32(min(L, F)), jnp.int32(0), jax.vmap(lane_zones_of)(lane_f))
    out = lax.while_loop(cond, body, init)
    member, und, overflow, steps = out[6], out[7], out[8], out[10]
    return Growth(member[:F, :S], und[:F, :S], overflow[:F], steps)


def grow_connected(W, nbr, seeds, A, e, overrides, band, *, test, queue_capacity, chunk=8,
                   optimistic=True) -> Growth:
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
        # padded zones pass every vertex, so the full test gives all-pass, all-decided (checked
        # in tests/test_big.py); skipping it spares S / chunk steps per padding problem
        return jnp.ones((S,), bool), jnp.ones((S,), bool)

    def problem(args):
        return lax.cond(jnp.all(args[1] < -1e29), empty, full, args)

    passes, decided = lax.map(problem, (A, e, band))
    o = overrides[:, :S]
    ok = jnp.where(o == PASS, True, jnp.where(o == FAIL, False, passes))
    return ok, ~decided & (o == UNKNOWN)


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


# ---------------------------------------------------------------------------------------------
# The sequential ("native") kernel for the primitive test on the CPU.
#
# XLA's CPU runtime executes every operation of a loop body as a separate task, with a fixed
# cost per operation and step (plus generic gathers and scatters): the lane kernel above
# amortises that over 16 lanes and 8 candidates per step.  XLA can instead compile a whole while loop into one native function
# (its "small while loop" hoisting, enabled by icr_jax.xla_flags), provided the loop holds no
# scatter, sort, custom call or library-fused product.  This kernel is written for that mode: one
# problem after another, one vertex at a time, with the paper's early exits (a vertex stops at its
# first failed zone, a zone at its first satisfying column), i.e. the reference library's scalar
# BFS.  Its decisions are the lane kernel's (the same certificates, band and overrides), so the
# host re-decisions and reruns are unchanged.  Without the hoisting it runs body operation by
# operation like any XLA loop (on 64 cup grasps, one device, at c405541: 0.71-0.73 ms of CPU per
# grasp, against 0.33-0.49 hoisted and 0.94-0.95 for the lane kernel, which has the lower wall
# time there), so callers choose it by default only where ``xla_flags.native_loops()`` holds.


# key rows per zone (every column is tested on them first, to order the columns and drop the
# ones that fail there) and rows per step of a column's scan; 16 and 16 were the fastest of
# (4..32) x (8..32) on 64 cup grasps (L 8, mu 0.5): 0.34 ms per grasp, 32 and 32 0.39 (c405541).
# With the rows stored transposed (17bc298), the medians of 7 calls: 16/16 0.21, 16/32 0.25,
# 32/32 0.22, 32/16 0.22, 8/16 0.24, 8/8 0.33 ms per grasp
NATIVE_KEY_ROWS = 16
NATIVE_ROW_CHUNK = 16


def grow_native(W, nbr, seeds, table: ZoneTable, overrides, band, optimistic=True, *, queue_capacity,
                key_rows: int = NATIVE_KEY_ROWS, row_chunk: int = NATIVE_ROW_CHUNK) -> Growth:
    """Breadth-first growth of F finger problems, primitive test, one problem and vertex at a time.

    Args as ``grow_many`` (``table`` a ZoneTable), for the primitive test only.  ``key_rows``:
    rows of each zone tested against every column first; ``row_chunk``: rows per step when a
    column is checked against a whole zone.
    Returns:
      Growth with member/undecided (F, S), overflow (F,), steps = vertices tested.
    """
    for name, v in (("queue_capacity", queue_capacity), ("key_rows", key_rows), ("row_chunk", row_chunk)):
        if isinstance(v, bool) or not isinstance(v, numbers.Integral) or v < 1:
            raise InvalidOptionError(f"{name} must be an integer >= 1, got {v!r}")
    if seeds.shape[0] == 0:
        return _no_problems(W)
    table = ZoneTable(*(jnp.asarray(x) for x in table))
    return _grow_native(W, nbr, seeds, table, overrides, band, jnp.asarray(optimistic, bool),
                        queue_capacity=int(queue_capacity), key_rows=int(key_rows), row_chunk=int(row_chunk))


@partial(jax.jit, static_argnames=("queue_capacity", "key_rows", "row_chunk"))
def _grow_native_packed(W, nbr, seeds, table, overrides, band, optimistic, *, queue_capacity, key_rows, row_chunk):
    """``_grow_native``'s results as one (F, S+1) uint8 array: member (bit 0) and undecided
    (bit 1) of vertex s in column s; in column S, the overflow flag (bit 0) and whether the
    problem has any undecided vertex (bit 1), so the host reads the undecided set only where
    there is one.  One output is one transfer: a call's three separate results cost about as
    much host time as a small call's kernel on the CPU."""
    g = _grow_native(W, nbr, seeds, table, overrides, band, optimistic, queue_capacity=queue_capacity,
                     key_rows=key_rows, row_chunk=row_chunk)
    code = g.member.astype(jnp.uint8) | (g.undecided.astype(jnp.uint8) << 1)
    flags = g.overflow.astype(jnp.uint8) | (jnp.any(g.undecided, axis=1).astype(jnp.uint8) << 1)
    return jnp.concatenate([code, flags[:, None]], axis=1)


def _dus(x, v, *idx):
    """x with element ``idx`` set to v (a dynamic-update-slice: scatters would stop the hoisting)."""
    idx = tuple(jnp.asarray(i, jnp.int32) for i in idx)       # int64 loop counters under x64
    return lax.dynamic_update_slice(x, jnp.reshape(v, (1,) * x.ndim).astype(x.dtype), idx)


def _dot_first(a, b):
    """sum_k a[k, ...] b[k, ...] (broadcasting) as explicit multiply-adds: XLA would turn a
    multiply-reduce into a dot, which its CPU backend hands to a library fusion that the loop
    hoisting cannot compile."""
    out = a[0] * b[0]
    for k in range(1, a.shape[0]):
        out = out + a[k] * b[k]
    return out


@partial(jax.jit, static_argnames=("queue_capacity", "key_rows", "row_chunk"))
def _grow_native(W, nbr, seeds, table, overrides, band, optimistic, *, queue_capacity, key_rows, row_chunk):
    S = W.shape[0] - 1
    M = W.shape[1]
    F, Z, R = table.facets.shape
    D = nbr.shape[1]
    Q = int(queue_capacity)
    dt = W.dtype
    # a constant 1 per wrench multiplies the offset: a . w + e is one sum of products
    Wa = jnp.concatenate([W, jnp.ones(W.shape[:-1] + (1,), dt)], axis=-1)          # (S+1, M, K+1)
    inf = jnp.asarray(jnp.inf, dt)
    col_ids = jnp.arange(M)

    CH = min(int(row_chunk), R)
    while R % CH:   # chunks tile the rows exactly (R is a multiple of 32 in practice)
        CH -= 1
    R0 = min(int(key_rows), CH)    # the key rows lie in the first chunk, which is always loaded

    def column_max(rz, n, wm, tf):
        # max over the zone's n real rows of a . w + e for one column, CH rows at a time,
        # stopping at the first chunk above tf (the column then cannot satisfy the zone)
        def cond(c):
            return (c[0] < n) & (c[1] <= tf)

        def body(c):
            r0, mx = c
            return r0 + CH, jnp.maximum(mx, jnp.max(_dot_first(lax.dynamic_slice_in_dim(rz, r0, CH, axis=1), wm)))

        return lax.while_loop(cond, body, (jnp.int32(0), -inf))[1]

    def zone_result(rz, n, w, tp, tf):
        """1 pass, 2 fail, 3 open for one zone (rows rz (K+1, R), n real ones)."""
        # every column on the key rows: the ones above tf there are out, and the others are
        # tried in order of their key-row maximum, until one satisfies every row
        ca = jnp.max(_dot_first(rz[:, None, :R0], w.T[:, :, None]), axis=-1)           # (M,)

        def cond(c):
            return jnp.any(c[0]) & (c[1] == 0)

        def body(c):
            alive, st, unsure, _, _ = c
            m = jnp.argmin(jnp.where(alive, ca, inf)).astype(jnp.int32)
            mx = column_max(rz, n, lax.dynamic_index_in_dim(w, m, 0, keepdims=False), tf)
            return (alive & (col_ids != m), (mx <= tp).astype(jnp.int32), unsure | ((mx > tp) & (mx <= tf)),
                    m, mx)

        _, st, unsure, m, mx = lax.while_loop(cond, body, (ca <= tf, jnp.int32(n == 0), jnp.bool_(False),
                                                           jnp.int32(0), -inf))
        # a passing zone's column and its maximum (-inf for an empty zone): the certificate its
        # vertex hands to the neighbours it queues
        return jnp.where(st == 1, 1, jnp.where(unsure, 3, 2)).astype(jnp.int32), m, mx

    def test(s, rows, nrows, tp, tf, first, p, pcol, pmx):
        """(1 pass, 2 fail, 3 undecided (the certificates of decide_lanes), the zone that failed
        or ``first``, and the (Z,) columns and maxima that certify a pass).

        Zone ``first`` goes first, then the others in order; the vertex stops at its first
        failed zone.  The result does not depend on the order (one failed zone fails the
        vertex), but the work does: ``first`` is the problem's last failed zone, which on the cup
        fails the next boundary vertex often enough to leave 1.9 instead of 3.0 passing zones
        tested before a failing vertex's failed one.

        ``p`` is the vertex that queued s, ``pcol``/``pmx`` (Z,) its passing columns and their
        maxima (+inf where it has none).  Facet normals are unit vectors, so a . w_s + e <=
        a . w_p + e + |w_s - w_p| on every row: where p's maximum plus that distance is at most
        4 bands below 0, s's own maximum for that column, as computed here, is at most -band (the
        band bounds a computed value's error), so the zone passes exactly as its scan would
        find, and the scan is skipped (in a float64 simulation of 20 cup grasps: 32% of the
        passing vertices' zones).  The bound is what s then hands on.
        """
        w = lax.dynamic_index_in_dim(Wa, s, 0, keepdims=False)                         # (M, K+1)
        wp = lax.dynamic_index_in_dim(Wa, p, 0, keepdims=False)

        def zcond(c):
            return (c[0] < Z) & (c[1] != 2)

        def zbody(c):
            i, res, _, cols, mxs = c
            z = jnp.where(i == 0, first, jnp.where(i <= first, i - 1, i))
            j = pcol[z]
            d = jnp.sqrt(jnp.sum(jnp.square(lax.dynamic_index_in_dim(w, j, 0, keepdims=False)
                                            - lax.dynamic_index_in_dim(wp, j, 0, keepdims=False))))
            bound = pmx[z] + d

            def scan():
                return zone_result(lax.dynamic_index_in_dim(rows, z, 0, keepdims=False), nrows[z], w, tp, tf)

            # handed on with an eighth of a band added: more than the rounding of the sum and
            # the distance (a few ulps of the values' scale; the band is 64), so the handed-on
            # values stay within a band above the truth along any chain of skips
            r, m, mx = lax.cond(bound <= 4 * tp, lambda: (jnp.int32(1), j, bound - tp / 8), scan)
            # a failed zone fails the vertex; an open one leaves it open unless a later one fails
            return i + 1, jnp.where(r == 1, res, r), z, _dus(cols, m, z), _dus(mxs, jnp.where(r == 1, mx, inf), z)

        _, res, z, cols, mxs = lax.while_loop(zcond, zbody, (jnp.int32(0), jnp.int32(1), first,
                                                             jnp.zeros((Z,), jnp.int32), jnp.full((Z,), inf)))
        return res, jnp.where(res == 2, z, first), cols, mxs

    def problem(f, c):
        member, und, stamp, overflow, steps, rows_buf, ccol, cmx = c
        seed = seeds[f]
        f1 = f + 1
        tp, tf = -band[f], band[f]
        ids = table.facets[f]
        nrows = jnp.sum(ids >= 0, axis=1, dtype=jnp.int32)                              # (Z,) real rows
        gid = _table_ids(table, f)
        # the problem's zone rows (Z, K+1, R), gathered CH rows at a time up to each zone's real
        # rows only (half the padded capacity on the cup); the rows a scan reads are exactly
        # those chunks (the padding ids in the last one pick the padding row; the first chunk,
        # the key rows, is always loaded).  Stored transposed, rows along the last axis: a
        # chunk's products are then K+1 multiply-adds of contiguous vectors, which XLA
        # vectorises (the (R, K+1) layout reduced along its short minor axis: 2.5x slower)
        def load_zone(z, rows):
            def load(r0, rows):
                # gathered from the normals and offsets as they are: a (H, K+1) copy of the whole
                # table joined first cost 3-7% of the kernel's time (most of its rows are unused)
                idx = lax.dynamic_slice(gid, (z, r0 * CH), (1, CH))[0]
                chunk = jnp.concatenate([table.normals[idx], table.offsets[idx][:, None]], axis=1).astype(dt)   # (CH, K+1)
                return lax.dynamic_update_slice(rows, chunk.T[None], (z, jnp.int32(0), r0 * CH))
            # no lax.cond here or below: a conditional copies the buffers it updates
            return lax.fori_loop(jnp.int32(0), jnp.maximum((nrows[z] + CH - 1) // CH, 1), load, rows)
        rows = lax.fori_loop(jnp.int32(0), jnp.int32(Z), load_zone, rows_buf)
        stamp = _dus(stamp, f1, seed)
        member = _dus(member, True, f, seed)
        queue = jnp.full((Q + 1,), S, jnp.int32)       # slot Q: where entries that do not fit go
        parq = jnp.full((Q + 1,), S, jnp.int32)        # the vertex that queued each entry
        # the certificates (passing columns, maxima) each tested vertex hands on, (S+1, Z); rows
        # of earlier problems are stale, but every row is written before it is read: a vertex
        # is read only as the parent of what it queued, after its own test (the seed, queued
        # untested, and untested vertices hand on none: +inf)
        cmx = lax.dynamic_update_slice(cmx, jnp.full((1, Z), inf), (seed, jnp.int32(0)))

        def push(s, ok, queue, parq, tail, stamp, ovf):
            # the not-yet-seen neighbours of s, in table order, if ok.  The stamps are read in
            # one gather before any is written (a row's neighbours are distinct), and the D
            # writes are unrolled, masked rather than under a lax.cond, and do not read the
            # arrays they update: otherwise XLA keeps copies of the (S+1,) stamps, O(S) work
            # per vertex on a big mesh.  Ids not to be marked go to the sentinel slot S,
            # entries that do not fit to the queue's spare slot Q.
            nb = nbr[s]                                                                  # (D,)
            new = ok & (nb < S) & (stamp[nb] != f1)
            pos = tail + jnp.cumsum(new, dtype=jnp.int32) - 1
            fits = new & (pos < Q)
            for d in range(D):
                stamp = _dus(stamp, f1, jnp.where(new[d], nb[d], S))
                queue = _dus(queue, nb[d], jnp.where(fits[d], pos[d], Q))
                parq = _dus(parq, s, jnp.where(fits[d], pos[d], Q))
            return queue, parq, tail + jnp.sum(fits, dtype=jnp.int32), stamp, ovf | jnp.any(new & ~fits)

        queue, parq, tail, stamp, ovf = push(seed, True, queue, parq, jnp.int32(0), stamp, seed >= S)

        def vbody(c):
            queue, parq, head, tail, stamp, ovf, member, und, steps, first, ccol, cmx = c
            s = queue[head]
            p = parq[head]
            o = overrides[f, s]
            pcol = lax.dynamic_index_in_dim(ccol, p, 0, keepdims=False)
            pmx = lax.dynamic_index_in_dim(cmx, p, 0, keepdims=False)
            r, first, cols, mxs = lax.cond(o == UNKNOWN, lambda: test(s, rows, nrows, tp, tf, first, p, pcol, pmx),
                                           lambda: (jnp.int32(1), first, pcol, jnp.full((Z,), inf)))
            mxs = jnp.where(r == 1, mxs, inf)
            ccol = lax.dynamic_update_slice(ccol, cols[None], (s, jnp.int32(0)))
            cmx = lax.dynamic_update_slice(cmx, mxs[None], (s, jnp.int32(0)))
            passes, decided = r == 1, r != 3
            guess = jnp.where(optimistic, passes | ~decided, passes)
            ok = jnp.where(o == PASS, True, jnp.where(o == FAIL, False, guess))
            member = _dus(member, ok, f, s)
            und = _dus(und, ~decided & (o == UNKNOWN), f, s)
            queue, parq, tail, stamp, ovf = push(s, ok, queue, parq, tail, stamp, ovf)
            return queue, parq, head + 1, tail, stamp, ovf, member, und, steps + 1, first, ccol, cmx

        def vcond(c):
            return (c[2] < c[3]) & ~c[5]

        out = lax.while_loop(vcond, vbody, (queue, parq, jnp.int32(0), tail, stamp, ovf, member, und, steps,
                                            jnp.int32(0), ccol, cmx))
        _, _, _, _, stamp, ovf, member, und, steps, _, ccol, cmx = out
        return member, und, stamp, _dus(overflow, ovf & (seed < S), f), steps, rows, ccol, cmx

    init = (jnp.zeros((F, S + 1), bool), jnp.zeros((F, S + 1), bool), jnp.zeros((S + 1,), jnp.int32),
            jnp.zeros((F,), bool), jnp.int32(0), jnp.zeros((Z, table.normals.shape[1] + 1, R), dt),
            jnp.zeros((S + 1, Z), jnp.int32), jnp.full((S + 1, Z), inf))
    member, und, _, overflow, steps, _, _, _ = lax.fori_loop(jnp.int32(0), jnp.int32(F), problem, init)
    return Growth(member[:, :S], und[:, :S], overflow, steps)
