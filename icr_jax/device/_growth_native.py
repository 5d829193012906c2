"""Sequential form: the "native" growth kernel for the primitive test on the CPU (jit).

XLA's CPU runtime executes every operation of a loop body as a separate task, with a fixed
cost per operation and step (plus generic gathers and scatters): the lane kernel
(growth.py) amortises that over many lanes and candidates per step.  XLA can instead compile a whole
while loop into one native function (its "small while loop" hoisting, see icr_jax.engine._xla_flags),
provided the loop holds no scatter, sort, custom call or library-fused product.  This kernel
is written for that mode: one problem after another, one vertex at a time, with the paper's
early exits (a vertex stops at its first failed zone, a zone at its first satisfying column),
i.e. the reference library's scalar BFS.  Its decisions are the lane kernel's (the rule and
band of decision.py, the same overrides), so the host re-decisions and reruns are unchanged.
Without the hoisting it runs body operation by operation like any XLA loop, slower than
hoisted, so callers choose it by default only where ``xla_flags.native_loops()`` holds.
Hence, below: element updates are dynamic-update-slices (``_dus``), products are explicit
multiply-adds (``_dot_first``), and no lax.cond updates a large buffer (a conditional copies
the buffers it updates).
"""
from __future__ import annotations

from functools import partial
from typing import NamedTuple

import jax
import jax.numpy as jnp
from jax import lax

from icr_jax.device._decision import column_may_pass, column_passes, thresholds
from icr_jax.errors import check_int
from icr_jax.device._growth_common import UNKNOWN, GrowthRun, no_problems, table_ids, verdict
from icr_jax.device._zone_table import ZoneTable

__all__ = ["grow_native", "grow_sequential", "grow_sequential_packed", "NATIVE_KEY_ROWS", "NATIVE_ROW_CHUNK"]

# key rows per zone (every column is tested on them first, to order the columns and drop the
# ones that fail there) and rows per step of a column's scan: the fastest pair of a grid search
# on cup grasps
NATIVE_KEY_ROWS = 16
NATIVE_ROW_CHUNK = 16


def grow_native(W, nbr, seeds, table: ZoneTable, overrides, band, optimistic=True, *, queue_capacity,
                key_rows: int = NATIVE_KEY_ROWS, row_chunk: int = NATIVE_ROW_CHUNK) -> GrowthRun:
    """Breadth-first growth of F finger problems, primitive test, one problem and vertex at a time.

    Args as ``grow_many`` (``table`` a ZoneTable), for the primitive test only.  ``key_rows``:
    rows of each zone tested against every column first; ``row_chunk``: rows per step when a
    column is checked against a whole zone.
    Returns:
      GrowthRun with member/undecided (F, S), overflow (F,), steps = vertices tested.
    """
    for name, v in (("queue_capacity", queue_capacity), ("key_rows", key_rows), ("row_chunk", row_chunk)):
        check_int(name, v, 1)
    if seeds.shape[0] == 0:
        return no_problems(W)
    table = ZoneTable(*(jnp.asarray(x) for x in table))
    return grow_sequential(W, nbr, seeds, table, overrides, band, jnp.asarray(optimistic, bool),
                        queue_capacity=int(queue_capacity), key_rows=int(key_rows), row_chunk=int(row_chunk))


@partial(jax.jit, static_argnames=("queue_capacity", "key_rows", "row_chunk"))
def grow_sequential_packed(W, nbr, seeds, table, overrides, band, optimistic, *, queue_capacity, key_rows, row_chunk):
    """``grow_sequential``'s results as one (F, S+1) uint8 array: member (bit 0) and undecided
    (bit 1) of vertex s in column s; in column S, the overflow flag (bit 0) and whether the
    problem has any undecided vertex (bit 1), so the host reads the undecided set only where
    there is one.  One output is one transfer: separate results would cost a transfer each,
    which on the CPU is comparable to a small call's kernel."""
    g = grow_sequential(W, nbr, seeds, table, overrides, band, optimistic, queue_capacity=queue_capacity,
                     key_rows=key_rows, row_chunk=row_chunk)
    code = g.member.astype(jnp.uint8) | (g.undecided.astype(jnp.uint8) << 1)
    flags = g.overflow.astype(jnp.uint8) | (jnp.any(g.undecided, axis=1).astype(jnp.uint8) << 1)
    return jnp.concatenate([code, flags[:, None]], axis=1)


# neighbour writes unrolled together when a vertex's neighbours are queued: a mesh whose maximum
# degree D is <= PUSH_BLOCK has them all unrolled, a larger D loops over blocks, so that the loop
# body and its compile time stay bounded (the sphere model has D = 49)
PUSH_BLOCK = 8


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


class _Native(NamedTuple):
    """What ``grow_sequential``'s loops read.  Wa (S+1, M, K+1) wrenches with a constant 1 (which
    multiplies the offset: a . w + e is one sum of products); nbr, seeds, table, overrides,
    band, optimistic as ``grow_native``'s; the static sizes, with CH rows per scan step and R0
    key rows; inf and col_ids (M,) constants."""

    Wa: jax.Array
    nbr: jax.Array
    seeds: jax.Array
    table: ZoneTable
    overrides: jax.Array
    band: jax.Array
    optimistic: jax.Array
    inf: jax.Array
    col_ids: jax.Array
    S: int
    M: int
    F: int
    Z: int
    R: int
    D: int
    Q: int
    CH: int
    R0: int


@partial(jax.jit, static_argnames=("queue_capacity", "key_rows", "row_chunk"))
def grow_sequential(W, nbr, seeds, table, overrides, band, optimistic, *, queue_capacity, key_rows, row_chunk):
    """``grow_native`` (its arguments; ``optimistic`` a traced bool): the problems in sequence."""
    S = W.shape[0] - 1
    F, Z, R = table.facets.shape
    dt = W.dtype
    Wa = jnp.concatenate([W, jnp.ones(W.shape[:-1] + (1,), dt)], axis=-1)          # (S+1, M, K+1)
    CH = min(int(row_chunk), R)
    while R % CH:   # chunks tile the rows exactly (R is a multiple of 32 in practice)
        CH -= 1
    R0 = min(int(key_rows), CH)    # the key rows lie in the first chunk, which is always loaded
    k = _Native(Wa, nbr, seeds, table, overrides, band, optimistic, jnp.asarray(jnp.inf, dt), jnp.arange(W.shape[1]),
                S, W.shape[1], F, Z, R, nbr.shape[1], int(queue_capacity), CH, R0)
    init = (jnp.zeros((F, S + 1), bool), jnp.zeros((F, S + 1), bool), jnp.zeros((S + 1,), jnp.int32),
            jnp.zeros((F,), bool), jnp.int32(0), jnp.zeros((Z, table.normals.shape[1] + 1, R), dt),
            jnp.zeros((S + 1, Z), jnp.int32), jnp.full((S + 1, Z), k.inf))
    member, und, _, overflow, steps, _, _, _ = lax.fori_loop(jnp.int32(0), jnp.int32(F),
                                                             lambda f, c: _native_problem(k, f, c), init)
    return GrowthRun(member[:, :S], und[:, :S], overflow, steps)


def _native_problem(k: _Native, f, c):
    """Grow problem f.  c: member, und (F, S+1); stamp (S+1,) (== f+1: seen by problem f);
    overflow (F,); steps (); rows (Z, K+1, R) the zone buffer; ccol (S+1, Z) int32 and cmx
    (S+1, Z) the certificates each tested vertex hands on (``_native_vertex``)."""
    member, und, stamp, overflow, steps, rows_buf, ccol, cmx = c
    S, Z, Q = k.S, k.Z, k.Q
    seed = k.seeds[f]
    f1 = f + 1
    tp, tf = thresholds("primitive", k.band[f])
    rows, nrows = _native_load_rows(k, f, rows_buf)
    stamp = _dus(stamp, f1, seed)
    member = _dus(member, True, f, seed)
    queue = jnp.full((Q + 1,), S, jnp.int32)       # slot Q: where entries that do not fit go
    parq = jnp.full((Q + 1,), S, jnp.int32)        # the vertex that queued each entry
    # rows of ccol/cmx from earlier problems are stale, but every row is written before it is
    # read: a vertex is read only as the parent of what it queued, after its own test (the
    # seed, queued untested, and untested vertices hand on none: +inf)
    cmx = lax.dynamic_update_slice(cmx, jnp.full((1, Z), k.inf), (seed, jnp.int32(0)))
    queue, parq, tail, stamp, ovf = _native_push(k, f1, seed, True, queue, parq, jnp.int32(0), stamp, seed >= S)

    def vcond(c):
        return (c[2] < c[3]) & ~c[5]

    out = lax.while_loop(vcond, lambda c: _native_visit(k, f, rows, nrows, tp, tf, c),
                         (queue, parq, jnp.int32(0), tail, stamp, ovf, member, und, steps, jnp.int32(0), ccol, cmx))
    _, _, _, _, stamp, ovf, member, und, steps, _, ccol, cmx = out
    return member, und, stamp, _dus(overflow, ovf & (seed < S), f), steps, rows, ccol, cmx


def _native_load_rows(k: _Native, f, rows):
    """(rows (Z, K+1, R), nrows (Z,) int32): problem f's zone rows written into the buffer rows.

    Gathered CH rows at a time up to each zone's real rows only; the rows a scan reads are
    exactly those chunks (the padding ids in the last one pick the padding row; the first chunk,
    the key rows, is always loaded).  Stored transposed, rows along the last axis: a chunk's
    products are then K+1 multiply-adds of contiguous vectors, which XLA vectorises (reducing
    along a short minor axis is much slower).  Gathered from the normals and offsets as they
    are (a joined copy of the whole table would mostly copy unused rows); no lax.cond (it would
    copy the buffer).
    """
    CH, dt = k.CH, k.Wa.dtype
    nrows = jnp.sum(k.table.facets[f] >= 0, axis=1, dtype=jnp.int32)              # (Z,) real rows
    gid = table_ids(k.table, f)

    def load_zone(z, rows):
        def load(r0, rows):
            idx = lax.dynamic_slice(gid, (z, r0 * CH), (1, CH))[0]
            chunk = jnp.concatenate([k.table.normals[idx], k.table.offsets[idx][:, None]], axis=1).astype(dt)   # (CH, K+1)
            return lax.dynamic_update_slice(rows, chunk.T[None], (z, jnp.int32(0), r0 * CH))
        return lax.fori_loop(jnp.int32(0), jnp.maximum((nrows[z] + CH - 1) // CH, 1), load, rows)

    return lax.fori_loop(jnp.int32(0), jnp.int32(k.Z), load_zone, rows), nrows


def _native_push(k: _Native, f1, s, ok, queue, parq, tail, stamp, ovf):
    """Queue the not-yet-seen neighbours of s, in table order, if ok; queue, parq (Q+1,).

    The stamps are read in one gather before any is written (a row's neighbours are distinct),
    and the D writes are unrolled (in a loop over blocks of PUSH_BLOCK where D is larger), masked
    rather than under a lax.cond, and do not read the arrays they update: otherwise XLA keeps
    copies of the (S+1,) stamps, O(S) work per vertex on a big mesh.  Ids not to be marked go
    to the sentinel slot S, entries that do not fit to the queue's spare slot Q, as does the
    last block's padding (slots nothing reads).  Returns (queue, parq, tail, stamp, ovf).
    """
    S, Q = k.S, k.Q
    nb = k.nbr[s]                                                                  # (D,)
    new = ok & (nb < S) & (stamp[nb] != f1)
    pos = tail + jnp.cumsum(new, dtype=jnp.int32) - 1
    fits = new & (pos < Q)
    mark, slot = jnp.where(new, nb, S), jnp.where(fits, pos, Q)

    def writes(queue, parq, stamp, ids, marks, slots):
        for d in range(ids.shape[0]):
            stamp = _dus(stamp, f1, marks[d])
            queue = _dus(queue, ids[d], slots[d])
            parq = _dus(parq, s, slots[d])
        return queue, parq, stamp

    if k.D <= PUSH_BLOCK:
        queue, parq, stamp = writes(queue, parq, stamp, nb, mark, slot)
    else:
        # padding: ids and marks S, slots Q (the sentinel slots)
        n = -(-k.D // PUSH_BLOCK)
        pad = n * PUSH_BLOCK - k.D
        nb, mark, slot = (jnp.pad(x, (0, pad), constant_values=v).reshape(n, PUSH_BLOCK)
                          for x, v in ((nb, S), (mark, S), (slot, Q)))

        def block(j, c):
            return writes(*c, nb[j], mark[j], slot[j])
        queue, parq, stamp = lax.fori_loop(jnp.int32(0), jnp.int32(n), block, (queue, parq, stamp))
    return queue, parq, tail + jnp.sum(fits, dtype=jnp.int32), stamp, ovf | jnp.any(new & ~fits)


def _native_visit(k: _Native, f, rows, nrows, tp, tf, c):
    """Test the vertex at the head of problem f's queue, record it, queue its neighbours.

    c: queue, parq (Q+1,), head, tail, stamp (S+1,), ovf, member, und (F, S+1), steps, first
    (the zone tested first), ccol (S+1, Z) int32, cmx (S+1, Z).
    """
    queue, parq, head, tail, stamp, ovf, member, und, steps, first, ccol, cmx = c
    Z = k.Z
    s = queue[head]
    p = parq[head]
    o = k.overrides[f, s]
    pcol = lax.dynamic_index_in_dim(ccol, p, 0, keepdims=False)
    pmx = lax.dynamic_index_in_dim(cmx, p, 0, keepdims=False)
    r, first, cols, mxs = lax.cond(o == UNKNOWN, lambda: _native_vertex(k, s, rows, nrows, tp, tf, first, p, pcol, pmx),
                                   lambda: (jnp.int32(1), first, pcol, jnp.full((Z,), k.inf)))
    mxs = jnp.where(r == 1, mxs, k.inf)
    ccol = lax.dynamic_update_slice(ccol, cols[None], (s, jnp.int32(0)))
    cmx = lax.dynamic_update_slice(cmx, mxs[None], (s, jnp.int32(0)))
    ok, unsure = verdict(r == 1, r != 3, o, k.optimistic)
    member = _dus(member, ok, f, s)
    und = _dus(und, unsure, f, s)
    queue, parq, tail, stamp, ovf = _native_push(k, f + 1, s, ok, queue, parq, tail, stamp, ovf)
    return queue, parq, head + 1, tail, stamp, ovf, member, und, steps + 1, first, ccol, cmx


def _native_vertex(k: _Native, s, rows, nrows, tp, tf, first, p, pcol, pmx):
    """Vertex s against every zone: (1 pass, 2 fail, 3 undecided; the zone that failed, else
    ``first``; the (Z,) columns and maxima that certify its passes).

    Zone ``first`` goes first, then the others in order; the vertex stops at its first failed
    zone.  The result does not depend on the order (one failed zone fails the vertex), but the
    work does: ``first`` is the problem's last failed zone, which often fails the next boundary
    vertex too.

    ``p`` is the vertex that queued s, ``pcol``/``pmx`` (Z,) its passing columns and their
    maxima (+inf where it has none).  Facet normals are unit vectors, so a . w_s + e <= a . w_p
    + e + |w_s - w_p| on every row: where p's maximum plus that distance is at most 4 bands
    below 0, s's own maximum for that column, as computed here, is at most -band (the band
    bounds a computed value's error), so the zone passes exactly as its scan would find, and
    the scan is skipped.  The bound is what s then hands on.
    """
    w = lax.dynamic_index_in_dim(k.Wa, s, 0, keepdims=False)                         # (M, K+1)
    wp = lax.dynamic_index_in_dim(k.Wa, p, 0, keepdims=False)
    Z = k.Z

    def zbody(c):
        i, res, _, cols, mxs = c
        z = jnp.where(i == 0, first, jnp.where(i <= first, i - 1, i))
        j = pcol[z]
        d = jnp.sqrt(jnp.sum(jnp.square(lax.dynamic_index_in_dim(w, j, 0, keepdims=False)
                                        - lax.dynamic_index_in_dim(wp, j, 0, keepdims=False))))
        bound = pmx[z] + d

        def scan():
            return _native_zone(k, lax.dynamic_index_in_dim(rows, z, 0, keepdims=False), nrows[z], w, tp, tf)

        # handed on with an eighth of a band added: more than the rounding of the sum and the
        # distance (a few ulps of the values' scale; the band is 64), so the handed-on values
        # stay within a band above the truth along any chain of skips
        r, m, mx = lax.cond(bound <= 4 * tp, lambda: (jnp.int32(1), j, bound - tp / 8), scan)
        # a failed zone fails the vertex; an open one leaves it open unless a later one fails
        return i + 1, jnp.where(r == 1, res, r), z, _dus(cols, m, z), _dus(mxs, jnp.where(r == 1, mx, k.inf), z)

    _, res, z, cols, mxs = lax.while_loop(lambda c: (c[0] < Z) & (c[1] != 2), zbody,
                                          (jnp.int32(0), jnp.int32(1), first, jnp.zeros((Z,), jnp.int32),
                                           jnp.full((Z,), k.inf)))
    return res, jnp.where(res == 2, z, first), cols, mxs


def _native_zone(k: _Native, rz, n, w, tp, tf):
    """(1 pass, 2 fail, 3 open; the passing column m; its maximum mx) of one zone, rows rz
    (K+1, R) of which n are real, for the vertex's wrenches w (M, K+1).

    Every column on the key rows first: the ones failing there are out, and the others are
    tried in order of their key-row maximum, until one passes every row (decision.py's rule).
    A passing zone's column and maximum (-inf for an empty zone) are the certificate the vertex
    hands to the neighbours it queues.
    """
    ca = jnp.max(_dot_first(rz[:, None, :k.R0], w.T[:, :, None]), axis=-1)           # (M,)

    def cond(c):
        return jnp.any(c[0]) & (c[1] == 0)

    def body(c):
        alive, st, unsure, _, _ = c
        m = jnp.argmin(jnp.where(alive, ca, k.inf)).astype(jnp.int32)
        mx = _native_column_max(k, rz, n, lax.dynamic_index_in_dim(w, m, 0, keepdims=False), tf)
        passes = column_passes(mx, tp)
        return (alive & (k.col_ids != m), passes.astype(jnp.int32), unsure | (~passes & column_may_pass(mx, tf)),
                m, mx)

    _, st, unsure, m, mx = lax.while_loop(cond, body, (column_may_pass(ca, tf), jnp.int32(n == 0), jnp.bool_(False),
                                                       jnp.int32(0), -k.inf))
    return jnp.where(st == 1, 1, jnp.where(unsure, 3, 2)).astype(jnp.int32), m, mx


def _native_column_max(k: _Native, rz, n, wm, tf):
    """max over the zone's n real rows of a . w + e for one column wm (K+1,), CH rows at a time,
    stopping at the first chunk above tf (the column then fails the zone); rz (K+1, R)."""
    CH = k.CH

    def body(c):
        r0, mx = c
        return r0 + CH, jnp.maximum(mx, jnp.max(_dot_first(lax.dynamic_slice_in_dim(rz, r0, CH, axis=1), wm)))

    return lax.while_loop(lambda c: (c[0] < n) & column_may_pass(c[1], tf), body, (jnp.int32(0), -k.inf))[1]
