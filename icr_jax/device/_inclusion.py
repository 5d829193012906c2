"""Inclusion tests of candidate vertices in a finger's search zones (jit).

For candidate s and zone z of its finger, G = A_z W_s^T + e_z (R x M: rows are the
zone's facets, columns the vertex's primitive wrenches).

* Primitive test (paper Alg. 3): s passes zone z iff some column has max_r G[r, m] <= 0.
* Roa-Suarez test (paper Sec. III-A, ``"roa"``): one search region per finger, the
  intersection of all its zones; s passes iff one primitive wrench lies strictly inside it.
* LP test (paper Alg. 2): s passes zone z iff the value of the matrix game
  min_{alpha in simplex} max_r (G alpha)_r is <= LP_THRESHOLD (1e-9); its certificates and
  solver are in inclusion_lp.py.

The decision rule and its band are defined once, in decision.py.  The device decides what
it can *certify* with a margin ``band`` that covers its own rounding (so float32 and float64
decide alike): a column or a two-column segment that is <= threshold - band on every row
proves a pass; a row that is > threshold + band on every column proves a fail (every convex
combination then violates that facet).  What it cannot certify is returned as undecided
and re-decided on the host in float64 (:mod:`icr_jax.finish._host`: ``decide_host``, ``primitive_host``).
A vertex passes when it passes every zone of its finger.
"""
from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
from jax import lax

from icr_jax.device._decision import (LP_THRESHOLD, TESTS, band_for, column_passes, thresholds, vertex_decided,
                       vertex_passes, zone_fails, zone_passes)
from icr_jax.errors import InvalidOptionError
from icr_jax.device._inclusion_lp import EXACT as _EXACT
from icr_jax.device._inclusion_lp import LP_ITERATIONS, lp_pairs, lp_zone, lp_interior_point

__all__ = ["LP_THRESHOLD", "KEY_ROWS", "LaneZones", "lane_zones", "decide", "decide_lanes",
           "decide_lanes_dense", "band_for",
           "lp_interior_point"]

# rows of each zone that phase 1 of decide_lanes tests against every column
KEY_ROWS = 32


class LaneZones(NamedTuple):
    """Zones of L lanes laid out for ``decide_lanes``'s matrix products.

    Each facet row is (a, e): the offset is a (K+1)-th coordinate, paired with a constant 1
    appended to every wrench, so a . w + e is one product and each phase one batched matmul
    (on the CPU faster than the same sums written elementwise).

    Attributes:
      key: (L, K+1, Z*R0) the first R0 (key) rows of each zone, zone-major along the last axis
        (phase 1's operand, so that it needs no transpose per call).
      rows: (L, Z, K+1, R) every row of each zone (phases 2 and 3; a (lane, zone) is one
        contiguous block, which XLA gathers far faster than a strided one).
    """

    key: jax.Array
    rows: jax.Array


def lane_zones(AT, e, key_rows: int = KEY_ROWS) -> LaneZones:
    """``LaneZones`` of zones AT (..., Z, K, R) (rows last) and offsets e (..., Z, R)."""
    ATa = jnp.concatenate([AT, e[..., None, :]], axis=-2)          # (..., Z, K+1, R)
    *lead, Z, K1, R = ATa.shape
    R0 = min(int(key_rows), R)
    key = jnp.swapaxes(ATa[..., :R0], -3, -2).reshape(tuple(lead) + (K1, Z * R0))
    return LaneZones(key, ATa)


def _with_ones(Wc):
    """(..., M, K+1): a constant 1 appended to every wrench Wc (..., M, K), which multiplies the
    offset row of a zone, so that a . w + e is one product."""
    return jnp.concatenate([Wc, jnp.ones(Wc.shape[:-1] + (1,), Wc.dtype)], axis=-1)


def decide_lanes(test: str, A, e, Wc, band, open_capacity: int = 16, key_rows: int = KEY_ROWS,
                 lp_capacity: int = 4, lp_iterations: int = LP_ITERATIONS, valid=None, AT=None,
                 zones=None):
    """Certified decisions for L lanes of C candidates each, every lane with its own finger's zones.

    Args:
      A: (L, Z, R, K), e: (L, Z, R) zones; Wc: (L, C, M, K) candidates' wrenches; band: (L,).
      open_capacity: (candidate, zone) pairs given the full test at once (phase 3 below).
      key_rows: rows of each zone tested against every column in phase 1.
      lp_capacity, lp_iterations: LPs solved at once in phase 4, and the iterations spent.
      valid: optional (L, C) bool; the other candidates (queue padding) get no phase 3 or 4
        work, and their flags are meaningless.
      AT: optional (L, Z, K, R), A with rows last; A may then be None.
      zones: optional ``LaneZones`` (the growth kernel's layout, built once per problem); A, AT
        and e are then not used, and ``key_rows`` is the one the layout was built with.
    Returns:
      (passes, decided), each (L, C) bool: ``passes`` is certain where ``decided``.
    Padded facets (A = 0, e = PAD) never fail a zone; padded zones pass everything.

    The full test costs Z R M K multiply-adds per candidate; most of it is avoided in phases:

    1. every column against the first ``key_rows`` rows of each zone (zones.py puts the rows
       in a scrambled order, so these are a spread sample of the zone's facets): a zone where
       every column violates one of them fails (primitive test; for the LP test a key row
       that every column violates), which rejects most failing candidates;
    2. the column that did best on the key rows against the zone's other rows: a zone it
       satisfies passes (this decides most zones of passing candidates);
    3. the (candidate, zone) pairs left open by both get the full test (and, for the LP, the
       segment and row-mix certificates), ``open_capacity`` pairs at a time, until none is
       left or their candidate has failed; for the LP test each candidate's open pair closest
       to a key-row failure certificate is taken first (fewer groups);
    4. (LP test) pairs that no certificate settled get an interior-point solve of the LP
       (``lp_interior_point``), whose iterates are checked as certificates.

    Every phase certifies with the margin ``band``, so the decisions are those of the
    unstaged test (``decide_lanes_dense``).
    """
    if test == "roa":
        if A is None:
            A = jnp.swapaxes(AT, 2, 3)
        return decide_lanes_dense(test, A, e, Wc, band)
    if test not in TESTS:
        raise InvalidOptionError(f"unknown test {test!r}")
    lp = test == "lp"
    if zones is None:
        zones = lane_zones(jnp.swapaxes(A, 2, 3) if AT is None else AT, e, key_rows)
    Wa = _with_ones(Wc)                                          # (L, C, M, K+1)
    tp, tf = thresholds(test, band)                              # (L,) pass at or below, fail above
    zpass, zfail, margin = _screen(zones, Wa, tp, tf, lp)
    open_ = ~zpass & ~jnp.any(zfail, axis=-1, keepdims=True)
    if valid is not None:
        open_ = open_ & valid[..., None]
    zpass, zfail, hard = _full_tests(zones, Wa, tp, tf, open_, zpass, zfail, margin, open_capacity)
    if lp:
        zpass, zfail = _lp_solves(zones, Wa, tp, tf, hard, zpass, zfail, lp_capacity, lp_iterations)
    passes = vertex_passes(zpass)
    return passes, vertex_decided(passes, zfail)


def _screen(zones: LaneZones, Wa, tp, tf, lp: bool):
    """Phases 1 and 2 of ``decide_lanes``: (zpass, zfail, margin) of every (lane, candidate, zone).

    Wa (L, C, M, K+1) wrenches with the constant 1; tp, tf (L,).  zpass, zfail (L, C, Z) bool;
    margin (L, C, Z) the best key-row failure certificate's value (LP test; None otherwise).
    """
    L, Z, K1, R = zones.rows.shape
    R0 = zones.key.shape[-1] // Z
    C, M = Wa.shape[1], Wa.shape[2]
    b4 = tf[:, None, None, None]
    # phase 1: key rows, every column: one (C M, K+1) x (K+1, Z R0) product per lane
    GA = jnp.matmul(Wa.reshape(L, C * M, K1), zones.key, precision=_EXACT).reshape(L, C, M, Z, R0)
    colA = jnp.swapaxes(GA.max(axis=-1), 2, 3)                   # (L, C, Z, M)
    margin = None
    if lp:
        rowmin = GA.min(axis=2)                                  # (L, C, Z, R0)
        zfail = jnp.any(rowmin > b4, axis=-1)                    # (L, C, Z)
        margin = rowmin.max(axis=-1)
    else:
        zfail = zone_fails(colA, b4)                             # maxima over key rows: a lower bound
    # phase 2: the best column on the key rows against all rows (the key rows again: a little
    # more work than the others alone, cheaper than a second copy of the zones without them)
    best = jnp.argmin(colA, axis=-1)                             # (L, C, Z)
    dmax = jnp.take_along_axis(colA, best[..., None], axis=-1)[..., 0]
    if R0 < R:
        wb = jnp.take_along_axis(Wa[:, :, None], best[..., None, None], axis=3)[:, :, :, 0]   # (L, C, Z, K+1)
        # batched over (lane, zone): (C, K+1) x (K+1, R)
        GB = jnp.einsum("lczk,lzkr->lzcr", wb, zones.rows, precision=_EXACT)          # (L, Z, C, R)
        dmax = jnp.swapaxes(GB.max(axis=-1), 1, 2)
    zpass = column_passes(dmax, tp[:, None, None])
    return zpass, zfail & ~zpass, margin


def _pair_values(zones: LaneZones, Wa, idx):
    """G (P, M, R) of the (lane, candidate, zone) pairs with flat ids idx (P,) (L*C*Z: padding,
    read as the last pair), and their lanes (P,)."""
    L, Z, K1, R = zones.rows.shape
    C = Wa.shape[1]
    T = L * C * Z
    take = jnp.minimum(idx, T - 1)
    li, ci, zi = take // (C * Z), (take // Z) % C, take % Z
    a = zones.rows.reshape(L * Z, K1 * R)[li * Z + zi].reshape(-1, K1, R)    # (P, K+1, R)
    G = jnp.einsum("pmk,pkr->pmr", Wa[li, ci], a, precision=_EXACT)          # (P, M, R)
    return G, li


def _record(zpass, zfail, idx, ok, fail):
    """zpass, zfail (L, C, Z) with the flat pairs idx (P,) set to ok, fail (P,) (padding dropped)."""
    shape = zpass.shape
    zpass = zpass.reshape(-1).at[idx].set(ok, mode="drop").reshape(shape)
    zfail = zfail.reshape(-1).at[idx].set(fail, mode="drop").reshape(shape)
    return zpass, zfail


def _pick(open_, size: int, margin):
    """(size,) flat ids of open pairs (open_ (L, C, Z)) to test next, padded with L*C*Z.

    With ``margin`` (LP test), each candidate's open pair closest to a key-row failure comes
    first, so that a failing candidate is usually settled by one pair and its others skipped.
    """
    T = open_.size
    flat = open_.reshape(-1)
    if margin is None:
        return jnp.nonzero(flat, size=size, fill_value=T)[0]
    m = jnp.where(open_, margin, -jnp.inf)
    top = open_ & (m == m.max(axis=-1, keepdims=True))
    first = jnp.nonzero(top.reshape(-1), size=size, fill_value=T)[0]
    rest = jnp.nonzero(flat & ~top.reshape(-1), size=size, fill_value=T)[0]
    both = jnp.concatenate([first, rest])
    ok = both < T
    pos = jnp.where(ok, jnp.cumsum(ok) - 1, size)
    return jnp.full((size,), T, both.dtype).at[pos].set(both, mode="drop")


def _full_tests(zones: LaneZones, Wa, tp, tf, open_, zpass, zfail, margin, open_capacity: int):
    """Phase 3 of ``decide_lanes``: the full test of the open pairs, ``open_capacity`` at a time.

    open_, zpass, zfail (L, C, Z) bool; ``margin`` as ``_screen``'s (None: primitive test).
    Returns (zpass, zfail, hard): hard (L, C, Z) the LP pairs no certificate settled.
    """
    lp = margin is not None
    P = max(1, min(int(open_capacity), open_.size))

    def body(c):
        open_, zpass, zfail, hard = c
        flat = open_.reshape(-1)
        idx = _pick(open_, P, margin)
        G, li = _pair_values(zones, Wa, idx)
        if lp:
            ok, fail = lp_pairs(G, tp[li], tf[li])
            # what the certificates leave open goes to the LP solver of phase 4
            hard = hard.reshape(-1).at[idx].set(~ok & ~fail, mode="drop").reshape(open_.shape)
        else:
            colmax = G.max(axis=-1)                              # (P, M)
            ok = zone_passes(colmax, tp[li][:, None], axis=1)
            fail = zone_fails(colmax, tf[li][:, None], axis=1)
        zpass, zfail = _record(zpass, zfail, idx, ok, fail)
        # a candidate with a failed zone is decided: its other open pairs are not needed
        open_ = flat.at[idx].set(False, mode="drop").reshape(open_.shape) & ~jnp.any(zfail, axis=-1, keepdims=True)
        return open_, zpass, zfail, hard

    _, zpass, zfail, hard = lax.while_loop(lambda c: jnp.any(c[0]), body, (open_, zpass, zfail, jnp.zeros_like(open_)))
    return zpass, zfail, hard


def _lp_solves(zones: LaneZones, Wa, tp, tf, hard, zpass, zfail, lp_capacity: int, lp_iterations: int):
    """Phase 4 of ``decide_lanes`` (LP test): an interior-point solve of Algorithm 2's LP for the
    pairs still open, hard (L, C, Z), ``lp_capacity`` at a time; its primal and dual iterates
    are checked as certificates.  Returns (zpass, zfail), (L, C, Z)."""
    T = hard.size
    P4 = max(1, min(int(lp_capacity), T))

    def cond(c):
        return jnp.any(c[0] & ~jnp.any(c[2], axis=-1, keepdims=True))

    def body(c):
        hard, zpass, zfail = c
        flat = (hard & ~jnp.any(zfail, axis=-1, keepdims=True)).reshape(-1)
        idx = jnp.nonzero(flat, size=P4, fill_value=T)[0]
        G, li = _pair_values(zones, Wa, idx)
        ok, fail = lp_interior_point(G, tp[li], tf[li], lp_iterations, valid=idx < T)
        zpass, zfail = _record(zpass, zfail, idx, ok, fail)
        return flat.at[idx].set(False, mode="drop").reshape(hard.shape), zpass, zfail

    _, zpass, zfail = lax.while_loop(cond, body, (hard, zpass, zfail))
    return zpass, zfail


def decide_lanes_dense(test: str, A, e, Wc, band, open_capacity: int = 32):
    """Every (candidate, zone, column, row) value at once: the unstaged twin of ``decide_lanes``.

    Used for the Roa-Suarez test (one intersected region needs every zone anyway) and in the
    tests as the plain statement of what the staged version must decide.

    Args:
      A: (L, Z, R, K), e: (L, Z, R) zones; Wc: (L, C, M, K) candidates' wrenches; band: (L,).
    Returns:
      (passes, decided), each (L, C) bool: ``passes`` is certain where ``decided``.
    Padded facets (A = 0, e = PAD) never fail a zone; padded zones pass everything.
    """
    b3 = band[:, None, None]
    tp, tf = thresholds(test, b3)

    def zone(args):
        a, ee = args                                             # (L, R, K), (L, R)
        G = jnp.einsum("lrk,lcmk->lcmr", a, Wc) + ee[:, None, None, :]
        if test == "primitive":
            colmax = G.max(axis=-1)                              # (L, C, M)
            return zone_passes(colmax, tp), zone_fails(colmax, tf)
        if test == "lp":
            return lp_zone(G, band, open_capacity)
        if test == "roa":
            return G.max(axis=-1), None
        raise InvalidOptionError(f"unknown test {test!r}")

    f1, f2 = lax.map(zone, (jnp.moveaxis(A, 1, 0), jnp.moveaxis(e, 1, 0)))   # (Z, L, C[, M])
    if test != "roa":
        passes = vertex_passes(f1, axis=0)
        return passes, vertex_decided(passes, f2, axis=0)
    colmax = f1.max(axis=0)                                      # roa: one intersected region
    sure = jnp.any(colmax < -b3, axis=-1)
    return sure, sure | ~jnp.any(colmax < b3, axis=-1)


def decide(test: str, A, e, Wc, band):
    """``decide_lanes`` for one finger: A (Z, R, K), e (Z, R), Wc (C, M, K) -> two (C,) flags."""
    band = jnp.reshape(jnp.asarray(band, A.dtype), (1,))
    passes, decided = decide_lanes(test, A[None], e[None], Wc[None], band, open_capacity=Wc.shape[0])
    return passes[0], decided[0]
