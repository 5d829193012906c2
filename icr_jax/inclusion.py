"""Stage 4: inclusion tests of candidate vertices in a finger's search zones (jit).

For candidate s and zone z of its finger, G = A_z W_s^T + e_z (R x M: rows are the
zone's facets, columns the vertex's primitive wrenches).

* Primitive test (paper Alg. 3): s passes zone z iff some column has max_r G[r, m] <= 0.
* Roa-Suarez test (paper Sec. III-A, ``"roa"``): one search region per finger, the
  intersection of all its zones; s passes iff one primitive wrench lies strictly inside it.
* LP test (paper Alg. 2): s passes zone z iff the value of the matrix game
  min_{alpha in simplex} max_r (G alpha)_r is <= LP_THRESHOLD (1e-9).  Every alpha gives an
  upper bound of that value and every mix y of rows the lower bound min_m (y^T G)_m, so
  passes are certified by a column or a two-column segment, fails by a row or a two-row mix.

The device decides what it can *certify* with a margin ``band`` that covers its own
rounding (so float32 and float64 decide alike): a column or a two-column segment that is
<= threshold - band on every row proves a pass; a row that is > threshold + band on
every column proves a fail (every convex combination then violates that facet).  What
it cannot certify is returned as undecided and re-decided on the host in float64
(``decide_host``: the same certificates exactly, then HiGHS on Algorithm 2's LP).
A vertex passes when it passes every zone of its finger.
"""
from __future__ import annotations

import itertools
from functools import lru_cache
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax

__all__ = ["LP_THRESHOLD", "KEY_ROWS", "LaneZones", "lane_zones", "decide", "decide_lanes",
           "decide_lanes_dense", "decide_host", "primitive_host", "band_for"]

LP_THRESHOLD = 1e-9
# rows of each zone that stage 1 of decide_lanes tests against every column
KEY_ROWS = 32
# interior-point iterations for the LPs no cheap certificate settles (decide_lanes, stage 4)
LP_ITERATIONS = 15
# its centring parameter: on 256 cup grasps (L 10, mu 0.8) 0.3 left 51 vertices to the host
# against 133 with 0.1 and 92 with 0.4 (LP test 6.1 -> 4.2-4.8 ms per grasp); 0.3 was also
# the fastest at L 8, mu 0.5 and L 6, mu 0.8
LP_CENTRING = 0.3
TESTS = ("primitive", "lp", "roa")


# the products are matmuls: full float32 on every backend (a GPU would use TF32 by default,
# whose rounding the decision band does not cover)
_EXACT = lax.Precision.HIGHEST


class LaneZones(NamedTuple):
    """Zones of L lanes laid out for ``decide_lanes``'s matrix products.

    Each facet row is (a, e): the offset is a (K+1)-th coordinate, paired with a constant 1
    appended to every wrench, so a . w + e is one product and each stage one batched matmul
    (on the CPU 1.5-3x faster than the same sums written elementwise).

    Attributes:
      key: (L, K+1, Z*R0) the first R0 (key) rows of each zone, zone-major along the last axis
        (stage 1's operand, so that it needs no transpose per call).
      rows: (L, Z, K+1, R) every row of each zone (stages 2 and 3; a (lane, zone) is one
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


def band_for(dtype, scale: float) -> float:
    """Decision margin for values of magnitude ``scale`` computed in ``dtype``.

    A value a.w + e sums 7 products of unit-scale terms (6 wrench coordinates and the offset):
    64 ulps of the scale bounds its rounding error with room to spare (float32: 7.6e-6 x scale,
    float64: 1.4e-14 x scale).
    """
    return float(64.0 * np.finfo(np.dtype(dtype)).eps * scale)


@lru_cache(maxsize=None)
def _pairs(M: int):
    p = list(itertools.combinations(range(M), 2))
    if not p:
        return np.zeros(0, np.int32), np.zeros(0, np.int32)
    i, j = zip(*p)
    return np.array(i, np.int32), np.array(j, np.int32)


def _segment_ok(G, thr):
    """(C,): a segment from the best column (least max over rows) to another one lies <= thr on
    every row.  G (C, M, R), thr (C,).

    Only the M - 1 segments through the best column are tried on the device (all M(M-1)/2 cost
    4-8x more for few extra passes); the host tries every pair before it calls an LP solver.
    """
    M = G.shape[1]
    if M < 2:
        return jnp.zeros(G.shape[:1], bool)
    best = jnp.argmin(G.max(axis=-1), axis=1)                    # (C,)
    c = jnp.take_along_axis(G, best[:, None, None], axis=1)      # (C, 1, R) value at t = 0
    d = G - c                                                    # (C, M, R) slope towards column m
    safe = jnp.where(d != 0, d, 1.0)
    ratio = (thr[:, None, None] - c) / safe
    big = jnp.asarray(jnp.inf, G.dtype)
    hi = jnp.minimum(1.0, jnp.min(jnp.where(d > 0, ratio, big), axis=-1))
    lo = jnp.maximum(0.0, jnp.max(jnp.where(d < 0, ratio, -big), axis=-1))
    t = jnp.clip(0.5 * (lo + hi), 0.0, 1.0)
    # verify the point itself: the certificate is this value, not the interval arithmetic
    val = jnp.max(c + t[..., None] * d, axis=-1)
    return jnp.any((lo <= hi) & (val <= thr[:, None]), axis=1)


def _row_pair_fail(G, thr, tries=1):
    """(C,): a mix of one of the ``tries`` best rows (largest min over columns) with some row
    exceeds thr on every column.  G (C, M, R), thr (C,).

    Such a mix y is a dual certificate of failure (every convex combination of the columns
    violates it); it decides most LP failures that no single row decides.
    """
    rowmin = G.min(axis=1)                                       # (C, R)
    _, best = lax.top_k(rowmin, tries)                           # (C, k)
    ga = jnp.take_along_axis(G, best[:, None, :], axis=2)        # (C, M, k)
    ga = jnp.moveaxis(ga, 2, 1)[..., None]                       # (C, k, M, 1)
    Gb = G[:, None]                                              # (C, 1, M, R)
    d = ga - Gb                                                  # value t d + G_b, t in [0, 1]
    ratio = (thr[:, None, None, None] - Gb) / jnp.where(d != 0, d, 1.0)
    big = jnp.asarray(jnp.inf, G.dtype)
    lo = jnp.maximum(0.0, jnp.max(jnp.where(d > 0, ratio, -big), axis=2))
    hi = jnp.minimum(1.0, jnp.min(jnp.where(d < 0, ratio, big), axis=2))
    t = jnp.clip(0.5 * (lo + hi), 0.0, 1.0)[:, :, None, :]
    val = jnp.min(t * ga + (1.0 - t) * Gb, axis=2)               # (C, k, R): the certificate itself
    return jnp.any(val > thr[:, None, None], axis=(1, 2))


def _lp_zone(G, band, open_capacity):
    """LP certificates of one zone for (L, C) candidates, G (L, C, M, R), band (L,).

    Column and row certificates are cheap and decide most candidates; the segment and row-mix
    certificates (several passes over G) run only on the first ``open_capacity`` candidates
    that are still open, gathered from all lanes.  Open ones beyond that stay undecided (the
    host decides them), so the capacity only trades device work against host work.
    """
    L, C, M, R = G.shape
    thr_pass = jnp.broadcast_to((LP_THRESHOLD - band)[:, None], (L, C)).reshape(-1)
    thr_fail = jnp.broadcast_to((LP_THRESHOLD + band)[:, None], (L, C)).reshape(-1)
    Gf = G.reshape(L * C, M, R)
    ok = jnp.any(Gf.max(axis=-1) <= thr_pass[:, None], axis=1)
    fail = jnp.any(Gf.min(axis=1) > thr_fail[:, None], axis=-1)
    k = min(int(open_capacity), L * C)
    open_ = ~ok & ~fail
    idx = jnp.nonzero(open_, size=k, fill_value=L * C)[0]
    take = jnp.minimum(idx, L * C - 1)
    Gk = Gf[take]
    seg = _segment_ok(Gk, thr_pass[take])
    mix = _row_pair_fail(Gk, thr_fail[take])
    ok = ok.at[idx].set(ok[take] | seg, mode="drop")
    fail = fail.at[idx].set(fail[take] | mix, mode="drop")
    return ok.reshape(L, C), fail.reshape(L, C)


def _lp_pairs(G, thr_pass, thr_fail):
    """LP certificates for P (candidate, zone) pairs, G (P, M, R): (passes, fails), each (P,)."""
    ok = jnp.any(G.max(axis=-1) <= thr_pass[:, None], axis=1) | _segment_ok(G, thr_pass)
    fail = jnp.any(G.min(axis=1) > thr_fail[:, None], axis=-1) | _row_pair_fail(G, thr_fail)
    return ok, fail


def decide_lanes(test: str, A, e, Wc, band, open_capacity: int = 16, key_rows: int = KEY_ROWS,
                 lp_capacity: int = 4, lp_iterations: int = LP_ITERATIONS, valid=None, AT=None,
                 zones=None):
    """Certified decisions for L lanes of C candidates each, every lane with its own finger's zones.

    Args:
      A: (L, Z, R, K), e: (L, Z, R) zones; Wc: (L, C, M, K) candidates' wrenches; band: (L,).
      open_capacity: (candidate, zone) pairs given the full test at once (stage 3 below).
      key_rows: rows of each zone tested against every column in stage 1.
      lp_capacity, lp_iterations: LPs solved at once in stage 4, and the iterations spent.
      valid: optional (L, C) bool; the other candidates (queue padding) get no stage 3 or 4
        work, and their flags are meaningless.
      AT: optional (L, Z, K, R), A with rows last; A may then be None.
      zones: optional ``LaneZones`` (the growth kernel's layout, built once per problem); A, AT
        and e are then not used, and ``key_rows`` is the one the layout was built with.
    Returns:
      (passes, decided), each (L, C) bool: ``passes`` is certain where ``decided``.
    Padded facets (A = 0, e = PAD) never fail a zone; padded zones pass everything.

    The full test costs Z R M K multiply-adds per candidate; most of it is avoided in stages:

    1. every column against the first ``key_rows`` rows of each zone (zones.py puts the rows
       in a scrambled order, so these are a spread sample of the zone's facets): a zone where
       every column violates one of them fails (primitive test; for the LP test a key row
       that every column violates), which rejects most failing candidates;
    2. the column that did best on the key rows against the zone's other rows: a zone it
       satisfies passes (this decides about 95% of the zones of passing candidates);
    3. the (candidate, zone) pairs left open by both get the full test (and, for the LP, the
       segment and row-mix certificates), ``open_capacity`` pairs at a time, until none is
       left or their candidate has failed; for the LP test each candidate's open pair closest
       to a key-row failure certificate is taken first (measured: 20% fewer groups);
    4. (LP test) pairs that no certificate settled get an interior-point solve of the LP
       (``lp_interior_point``), whose iterates are checked as certificates.

    Every stage certifies with the margin ``band``, so the decisions are those of the
    unstaged test (``decide_lanes_dense``).
    """
    if test == "roa":
        if A is None:
            A = jnp.swapaxes(AT, 2, 3)
        return decide_lanes_dense(test, A, e, Wc, band)
    if test not in TESTS:
        raise ValueError(f"unknown test {test!r}")
    lp = test == "lp"
    if zones is None:
        zones = lane_zones(jnp.swapaxes(A, 2, 3) if AT is None else AT, e, key_rows)
    L, Z, K1, R = zones.rows.shape
    R0 = zones.key.shape[-1] // Z
    C, M = Wc.shape[1], Wc.shape[2]
    # a constant 1 per wrench multiplies the offset row: a . w + e in one product
    Wa = jnp.concatenate([Wc, jnp.ones(Wc.shape[:-1] + (1,), Wc.dtype)], axis=-1)   # (L, C, M, K+1)
    thr = LP_THRESHOLD if lp else 0.0
    tp = thr - band                                              # (L,) pass below
    tf = thr + band                                              # (L,) fail above
    b4 = tf[:, None, None, None]

    # stage 1: key rows, every column: one (C M, K+1) x (K+1, Z R0) product per lane
    GA = jnp.matmul(Wa.reshape(L, C * M, K1), zones.key, precision=_EXACT).reshape(L, C, M, Z, R0)
    colA = jnp.swapaxes(GA.max(axis=-1), 2, 3)                   # (L, C, Z, M)
    if lp:
        rowmin = GA.min(axis=2)                                  # (L, C, Z, R0)
        zfail = jnp.any(rowmin > b4, axis=-1)                    # (L, C, Z)
    else:
        zfail = jnp.all(colA > b4, axis=-1)
    # stage 2: the best column on the key rows against all rows (the key rows again: 8% more
    # work than the others alone, cheaper than a second copy of the zones without them)
    best = jnp.argmin(colA, axis=-1)                             # (L, C, Z)
    dmax = jnp.take_along_axis(colA, best[..., None], axis=-1)[..., 0]
    if R0 < R:
        wb = jnp.take_along_axis(Wa[:, :, None], best[..., None, None], axis=3)[:, :, :, 0]   # (L, C, Z, K+1)
        # batched over (lane, zone): (C, K+1) x (K+1, R)
        GB = jnp.einsum("lczk,lzkr->lzcr", wb, zones.rows, precision=_EXACT)          # (L, Z, C, R)
        dmax = jnp.swapaxes(GB.max(axis=-1), 1, 2)
    zpass = dmax <= tp[:, None, None]
    zfail = zfail & ~zpass
    open_ = ~zpass & ~jnp.any(zfail, axis=-1, keepdims=True)
    if valid is not None:
        open_ = open_ & valid[..., None]

    # stage 3: the full test on the open pairs, a group at a time
    T = L * C * Z
    P = max(1, min(int(open_capacity), T))
    blocks = zones.rows.reshape(L * Z, K1 * R)

    def pair_values(idx):
        take = jnp.minimum(idx, T - 1)
        li, ci, zi = take // (C * Z), (take // Z) % C, take % Z
        a = blocks[li * Z + zi].reshape(-1, K1, R)                # (P, K+1, R)
        G = jnp.einsum("pmk,pkr->pmr", Wa[li, ci], a, precision=_EXACT)      # (P, M, R)
        return G, li

    def record(zpass, zfail, idx, ok, fail):
        zpass = zpass.reshape(-1).at[idx].set(ok, mode="drop").reshape(L, C, Z)
        zfail = zfail.reshape(-1).at[idx].set(fail, mode="drop").reshape(L, C, Z)
        return zpass, zfail

    def cond(c):
        return jnp.any(c[0])

    if lp:
        # margin of the best key-row certificate of failure of each pair: the open pair of
        # each candidate closest to failing is taken first (see pick), so that a failing
        # candidate is usually settled by one pair and its other open pairs are skipped
        margin = rowmin.max(axis=-1)                             # (L, C, Z)

    def pick(open_, size):
        flat = open_.reshape(-1)
        if not lp:
            return jnp.nonzero(flat, size=size, fill_value=T)[0]
        m = jnp.where(open_, margin, -jnp.inf)
        top = open_ & (m == m.max(axis=-1, keepdims=True))
        first = jnp.nonzero(top.reshape(-1), size=size, fill_value=T)[0]
        rest = jnp.nonzero(flat & ~top.reshape(-1), size=size, fill_value=T)[0]
        both = jnp.concatenate([first, rest])
        ok = both < T
        pos = jnp.where(ok, jnp.cumsum(ok) - 1, size)
        return jnp.full((size,), T, both.dtype).at[pos].set(both, mode="drop")

    def body(c):
        open_, zpass, zfail, hard = c
        flat = open_.reshape(-1)
        idx = pick(open_, P)
        G, li = pair_values(idx)
        if lp:
            ok, fail = _lp_pairs(G, tp[li], tf[li])
            # what the certificates leave open goes to the LP solver of stage 4
            hard = hard.reshape(-1).at[idx].set(~ok & ~fail, mode="drop").reshape(L, C, Z)
        else:
            colmax = G.max(axis=-1)
            ok = jnp.any(colmax <= tp[li][:, None], axis=1)
            fail = jnp.all(colmax > tf[li][:, None], axis=1)
        zpass, zfail = record(zpass, zfail, idx, ok, fail)
        # a candidate with a failed zone is decided: its other open pairs are not needed
        open_ = flat.at[idx].set(False, mode="drop").reshape(L, C, Z) & ~jnp.any(zfail, axis=-1, keepdims=True)
        return open_, zpass, zfail, hard

    hard = jnp.zeros_like(open_)
    _, zpass, zfail, hard = lax.while_loop(cond, body, (open_, zpass, zfail, hard))

    if lp:
        # stage 4: an interior-point solve of Algorithm 2's LP for the few pairs still open,
        # ``lp_capacity`` at a time; its primal and dual iterates are checked as certificates
        P4 = max(1, min(int(lp_capacity), T))

        def cond4(c):
            return jnp.any(c[0] & ~jnp.any(c[2], axis=-1, keepdims=True))

        def body4(c):
            hard, zpass, zfail = c
            flat = (hard & ~jnp.any(zfail, axis=-1, keepdims=True)).reshape(-1)
            idx = jnp.nonzero(flat, size=P4, fill_value=T)[0]
            G, li = pair_values(idx)
            ok, fail = lp_interior_point(G, tp[li], tf[li], lp_iterations, valid=idx < T)
            zpass, zfail = record(zpass, zfail, idx, ok, fail)
            return flat.at[idx].set(False, mode="drop").reshape(L, C, Z), zpass, zfail

        _, zpass, zfail = lax.while_loop(cond4, body4, (hard, zpass, zfail))
    passes = jnp.all(zpass, axis=-1)
    return passes, passes | jnp.any(zfail, axis=-1)


def lp_interior_point(G, thr_pass, thr_fail, iterations: int = LP_ITERATIONS, valid=None):
    """Certificates for P zone LPs (Algorithm 2) by a primal-dual interior-point method.

    The LP: min z s.t. G^T alpha <= z (one row per facet), alpha in the simplex; its dual is
    max nu s.t. y^T G^T >= nu, y in the simplex (the matrix game of inclusion.py's header).
    Newton steps reduce to one (M+2) x (M+2) system per LP; every iterate is turned into a
    primal point alpha (pass if max_r (G alpha)_r <= thr_pass) and a dual point y (fail if
    min_m (y^T G)_m > thr_fail), and those values are the certificates, so the solver's own
    accuracy only decides how many LPs are settled, never how.  Measured on the 29 cup LPs
    (L 8, mu 0.2 and 0.8, the candidates of tests/test_staged.py) that no column, segment, row
    or two-row mix settles: 15 iterations settle 97% in float32 with ``LP_CENTRING`` 0.3, 83%
    with 0.1.

    Args:
      G: (P, M, R) values a_r . w_m + e_r (padded rows PAD), thr_pass, thr_fail: (P,).
      valid: (P,) bool, the LPs that matter (the others do not keep the iteration going).
    Returns:
      (passes, fails), each (P,) bool.
    """
    P, M, R = G.shape
    dt = G.dtype
    valid = jnp.ones((P,), bool) if valid is None else valid
    real = G[:, 0, :] > -1e29                                     # (P, R)
    # padded rows become copies of row 0 (a repeated constraint changes nothing), and the
    # LP is scaled by a power of two (exact) so the iteration sees values of order one
    Gr = jnp.where(real[:, None, :], G, G[:, :, :1])
    sc = jnp.exp2(jnp.round(jnp.log2(jnp.maximum(jnp.max(jnp.abs(Gr), axis=(1, 2)), 1e-30))))
    B = Gr / sc[:, None, None]                                    # (P, M, R)
    tp, tf = thr_pass / sc, thr_fail / sc
    # the products with vectors are written as broadcast products and sums, which XLA fuses
    # with the elementwise work around them (as dots, each was a separate call: the
    # iteration is a few dozen small operations, so their fixed costs were most of its time)

    def cols(v):                                                  # (P, M) -> B^T v: (P, R)
        return jnp.sum(B * v[:, :, None], axis=1)

    def rows(u):                                                  # (P, R) -> B u: (P, M)
        return jnp.sum(B * u[:, None, :], axis=2)

    a = jnp.full((P, M), 1.0 / M, dt)
    Ba = cols(a)
    z = Ba.max(axis=1) + 1.0
    s = z[:, None] - Ba
    y = jnp.full((P, R), 1.0 / R, dt)
    lam = jnp.ones((P, M), dt)
    nu = jnp.zeros((P,), dt)
    sigma = LP_CENTRING
    eye = jnp.eye(M, dtype=dt)
    ones_m1 = jnp.ones((P, M, 1), dt)
    last = jnp.concatenate([jnp.ones((P, 1, M), dt), jnp.zeros((P, 1, 2), dt)], axis=2)   # (P, 1, M+2)

    def certify(a, y):
        ah = jnp.maximum(a, 0.0)
        ah = ah / jnp.sum(ah, axis=1, keepdims=True)
        yh = jnp.maximum(y, 0.0)
        yh = yh / jnp.sum(yh, axis=1, keepdims=True)
        up = cols(ah).max(axis=1)
        lo = rows(yh).min(axis=1)
        # an iterate that has broken down (inf/nan) certifies nothing: XLA's max may skip NaNs
        fa = jnp.all(jnp.isfinite(ah), axis=1) & jnp.isfinite(up)
        fy = jnp.all(jnp.isfinite(yh), axis=1) & jnp.isfinite(lo)
        return fa & (up <= tp), fy & (lo > tf)

    def step_len(v, dv):
        r = jnp.where(dv < 0, -v / jnp.where(dv < 0, dv, -1.0), jnp.inf)
        return jnp.min(r, axis=1)

    def cond(c):
        return (c[0] < iterations) & ~jnp.all(c[7] | c[8])

    def body(c):
        it, a, z, s, y, lam, nu, ok, fail = c
        mu = (jnp.sum(s * y, axis=1) + jnp.sum(a * lam, axis=1)) / (R + M)
        Ba = cols(a)
        rp1 = s - z[:, None] + Ba
        rp2 = jnp.sum(a, axis=1) - 1.0
        rd1 = 1.0 - jnp.sum(y, axis=1)
        rc1 = sigma * mu[:, None] - s * y
        rc2 = sigma * mu[:, None] - lam * a
        Ds = y / s
        t = rc1 / s + Ds * rp1
        H = jnp.einsum("pmr,pnr->pmn", B * Ds[:, None, :], B, precision=_EXACT) + eye * (lam / a)[:, :, None]
        g = rows(Ds)
        b1 = lam + nu[:, None] - rows(y + t) + rc2 / a           # -rd2 - B t + rc2 / a
        b2 = rd1 - jnp.sum(t, axis=1)
        # the (M+2) x (M+2) Newton system [[H, -g, -1], [g^T, -sum Ds, 0], [1^T, 0, 0]]
        Kt = jnp.concatenate([
            jnp.concatenate([H, -g[:, :, None], -ones_m1], axis=2),
            jnp.concatenate([g, -jnp.sum(Ds, axis=1, keepdims=True), jnp.zeros((P, 1), dt)], axis=1)[:, None, :],
            last], axis=1)
        rhs = jnp.concatenate([b1, b2[:, None], -rp2[:, None]], axis=1)
        sol = jnp.linalg.solve(Kt, rhs[..., None])[..., 0]
        da, dz, dnu = sol[:, :M], sol[:, M], sol[:, M + 1]
        ds = -rp1 + dz[:, None] - cols(da)
        dy = (rc1 - y * ds) / s
        dl = (rc2 - lam * da) / a
        ap = jnp.minimum(1.0, 0.99 * jnp.minimum(step_len(s, ds), step_len(a, da)))
        ad = jnp.minimum(1.0, 0.99 * jnp.minimum(step_len(y, dy), step_len(lam, dl)))
        a, z, s = a + ap[:, None] * da, z + ap * dz, s + ap[:, None] * ds
        y, lam, nu = y + ad[:, None] * dy, lam + ad[:, None] * dl, nu + ad * dnu
        o, f = certify(a, y)
        return it + 1, a, z, s, y, lam, nu, ok | o, fail | f

    # stop when every LP of the group is settled (most need 8-12 iterations)
    out = lax.while_loop(cond, body, (jnp.int32(0), a, z, s, y, lam, nu, ~valid, ~valid))
    ok, fail = out[7] & valid, out[8] & valid
    return ok, fail & ~ok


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

    def zone(args):
        a, ee = args                                             # (L, R, K), (L, R)
        G = jnp.einsum("lrk,lcmk->lcmr", a, Wc) + ee[:, None, None, :]
        if test == "primitive":
            colmax = G.max(axis=-1)
            return jnp.any(colmax <= -b3, axis=2), jnp.any(colmax <= b3, axis=2)
        if test == "lp":
            return _lp_zone(G, band, open_capacity)
        if test == "roa":
            return G.max(axis=-1), None
        raise ValueError(f"unknown test {test!r}")

    f1, f2 = lax.map(zone, (jnp.moveaxis(A, 1, 0), jnp.moveaxis(e, 1, 0)))   # (Z, L, C[, M])
    if test == "primitive":   # ties (G = 0) pass
        sure = jnp.all(f1, axis=0)
        return sure, sure | ~jnp.all(f2, axis=0)
    if test == "lp":
        passes = jnp.all(f1, axis=0)
        return passes, passes | jnp.any(f2, axis=0)
    colmax = f1.max(axis=0)                                      # roa: one intersected region
    sure = jnp.any(colmax < -b3, axis=-1)
    return sure, sure | ~jnp.any(colmax < b3, axis=-1)


def decide(test: str, A, e, Wc, band):
    """``decide_lanes`` for one finger: A (Z, R, K), e (Z, R), Wc (C, M, K) -> two (C,) flags."""
    band = jnp.reshape(jnp.asarray(band, A.dtype), (1,))
    passes, decided = decide_lanes(test, A[None], e[None], Wc[None], band, open_capacity=Wc.shape[0])
    return passes[0], decided[0]


# ----------------------------------------------------------------------------- host, float64

def lp_value(G: np.ndarray) -> float:
    """Optimal z of Algorithm 2 (with z >= 0) for one zone, G (R, M), by HiGHS."""
    from scipy.optimize import Bounds, LinearConstraint, milp

    R, M = G.shape
    c = np.zeros(M + 1)
    c[-1] = 1.0
    # rows: G alpha - z <= 0, then sum(alpha) = 1; every variable >= 0
    A = np.zeros((R + 1, M + 1))
    A[:R, :M] = G
    A[:R, M] = -1.0
    A[R, :M] = 1.0
    lo = np.full(R + 1, -np.inf)
    hi = np.zeros(R + 1)
    lo[R] = hi[R] = 1.0
    # scipy's milp with no integer variables is HiGHS's LP solver, with less input handling
    # than linprog's (1.8 vs 2.5 ms per cup zone LP, the same optimal values); presolve is off
    # because it costs more than it saves on these small dense LPs (same decisions)
    res = milp(c, constraints=LinearConstraint(A, lo, hi), bounds=Bounds(0.0, np.inf),
               options={"presolve": False})
    if res.status != 0 or res.x is None:
        raise RuntimeError(f"HiGHS failed on an inclusion LP: {res.message}")
    return float(res.x[-1])


def decide_host(test: str, A: np.ndarray, e: np.ndarray, W: np.ndarray, count: int) -> tuple[bool, int]:
    """Exact float64 decision of one vertex W (M, K) against one finger's zones A (Z, R, K), e (Z, R).

    The LP test uses exact certificates first (a column or a segment that satisfies every row:
    pass; a row, or a mix of two rows, that every column violates: fail) and HiGHS only for
    the zones they leave open, most promising failures first.
    Returns (passes, number of LP solves).  ``count`` is the number of real zones.
    """
    rows = e[:count] > -1e29
    # a batched matmul, not einsum: this runs once per host decision (3x faster on LP zones)
    G = np.matmul(A[:count], W.T) + e[:count][..., None]                  # (Z, R, M)
    G = np.where(rows[..., None], G, -np.inf)
    if test == "roa":
        return bool(np.any(G.max(axis=(0, 1)) < 0.0)), 0
    colmax = G.max(axis=1)                                                 # (Z, M)
    if test == "primitive":
        return bool(np.all(np.any(colmax <= 0.0, axis=1))), 0
    thr = LP_THRESHOLD
    if np.any(G.min(axis=2) > thr):                                        # one row fails a zone
        return False, 0
    open_zones = []                                                        # (z, its real rows)
    for z in np.flatnonzero(~np.any(colmax <= thr, axis=1)):
        Gz = G[z][rows[z]]
        if not _segment_ok_host(Gz, thr):
            open_zones.append((int(z), Gz))
    for _, Gz in open_zones:
        if _row_pair_fail_host(Gz, thr):
            return False, 0
    # the zone whose best single row comes closest to failing it goes first
    open_zones.sort(key=lambda zg: -zg[1].min(axis=1).max())
    solves = 0
    for _, Gz in open_zones:
        solves += 1
        if lp_value(Gz) > thr:
            return False, solves
    return True, solves


def primitive_host(normals: np.ndarray, offsets: np.ndarray, ids: np.ndarray, starts: np.ndarray,
                   W: np.ndarray) -> bool:
    """``decide_host``'s primitive test of one vertex W (M, K), from facet ids.

    The finger's zones are given as ``ids`` (L,), the real facet ids of its zones one zone after
    the other (``SearchZones.finger_ids``), and ``starts`` (C,), each zone's first position;
    ``normals`` (H, K) and ``offsets`` (H,) are the grasp's facets.  Each value a . w + e is made
    of the same products and sums as decide_host's (bit for bit equal on 11,904 cup
    vertex-finger pairs), computed once per facet and laid out with the facets last, so the
    zone maxima reduce a contiguous axis: on the cup 50 against 117 us per decision, and no
    padded (C, R, K) gather per finger.
    """
    G = np.matmul(W, normals.T)                                  # (M, H)
    G += offsets
    colmax = np.maximum.reduceat(np.take(G, ids, axis=1), starts, axis=1) if ids.size else G[:, :0]
    return bool(np.all(np.any(colmax <= 0.0, axis=0)))          # some column satisfies each zone


def _row_pair_fail_host(G: np.ndarray, thr: float, tries: int = 4) -> bool:
    """Some mix t row_a + (1 - t) row_b of one of the ``tries`` best rows with any row exceeds thr on every column.

    Such a mix y is a dual certificate: every convex combination of columns violates it.
    """
    best = np.argsort(-G.min(axis=1))[:tries]
    for a in best:
        ga = G[a]
        d = ga[None, :] - G                       # value t d + G[b], t in [0, 1]
        with np.errstate(divide="ignore", invalid="ignore"):
            ratio = (thr - G) / np.where(d != 0, d, 1.0)
        lo = np.maximum(0.0, np.where(d > 0, ratio, -np.inf).max(axis=1))
        hi = np.minimum(1.0, np.where(d < 0, ratio, np.inf).min(axis=1))
        t = np.clip(0.5 * (lo + hi), 0.0, 1.0)
        val = (t[:, None] * ga[None, :] + (1.0 - t[:, None]) * G).min(axis=1)
        if np.any(val > thr):                      # the certificate is this value itself
            return True
    return False


def _segment_ok_host(G: np.ndarray, thr: float) -> bool:
    """Float64 twin of ``_segment_ok`` for one zone G (R, M)."""
    pi, pj = _pairs(G.shape[1])
    if pi.size == 0:
        return False
    c = G[:, pj]
    d = G[:, pi] - c
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = (thr - c) / np.where(d != 0, d, 1.0)
    hi = np.minimum(1.0, np.where(d > 0, ratio, np.inf).min(axis=0))
    lo = np.maximum(0.0, np.where(d < 0, ratio, -np.inf).max(axis=0))
    t = np.clip(0.5 * (lo + hi), 0.0, 1.0)
    val = (c + t * d).max(axis=0)
    return bool(np.any((lo <= hi) & (val <= thr)))
