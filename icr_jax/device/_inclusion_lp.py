"""Device part of the LP test: certificates and an interior-point solver (jit).

The LP test (paper Alg. 2) asks whether the matrix game min_{alpha in simplex} max_r (G alpha)_r
of a zone's values G is <= LP_THRESHOLD.  Every alpha gives an upper bound of that value and
every mix y of rows the lower bound min_m (y^T G)_m, so a pass is certified by a column, a
two-column segment or an interior-point iterate alpha, a fail by a row, a two-row mix or an
iterate y, each checked with the thresholds of decision.thresholds.  Every certificate is the
computed value itself, so how good a certificate the search finds only decides how many
candidates it settles, never how.
"""
from __future__ import annotations

from typing import NamedTuple

import jax.numpy as jnp
from jax import lax

from icr_jax.device._decision import thresholds, zone_passes
from icr_jax.device._zone_table import is_padding

__all__ = ["lp_interior_point", "LP_ITERATIONS", "LP_CENTRING"]

# interior-point iterations for the LPs no cheap certificate settles (decide_lanes, phase 4)
LP_ITERATIONS = 15
# its centring parameter: the fraction of the current duality measure each Newton step aims at
# (chosen on cup grasps for the fewest LPs left to the host)
LP_CENTRING = 0.3

# the products are matmuls: full float32 on every backend (a GPU would use TF32 by default,
# whose rounding the decision band does not cover)
EXACT = lax.Precision.HIGHEST


def _segment_ok(G, thr):
    """(C,): a segment from the best column (least max over rows) to another one lies <= thr on
    every row.  G (C, M, R), thr (C,).

    Only the M - 1 segments through the best column are tried on the device (all M(M-1)/2 cost
    several times more for few extra passes); the host tries every pair before it calls an LP solver.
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


def lp_zone(G, band, open_capacity):
    """LP certificates of one zone for (L, C) candidates, G (L, C, M, R), band (L,).

    Column and row certificates are cheap and decide most candidates; the segment and row-mix
    certificates (several passes over G) run only on the first ``open_capacity`` candidates
    that are still open, gathered from all lanes.  Open ones beyond that stay undecided (the
    host decides them), so the capacity only trades device work against host work.
    """
    L, C, M, R = G.shape
    tp, tf = thresholds("lp", band)
    thr_pass = jnp.broadcast_to(tp[:, None], (L, C)).reshape(-1)
    thr_fail = jnp.broadcast_to(tf[:, None], (L, C)).reshape(-1)
    Gf = G.reshape(L * C, M, R)
    ok = zone_passes(Gf.max(axis=-1), thr_pass[:, None], axis=1)      # one column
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


def lp_pairs(G, thr_pass, thr_fail):
    """LP certificates for P (candidate, zone) pairs, G (P, M, R): (passes, fails), each (P,)."""
    ok = zone_passes(G.max(axis=-1), thr_pass[:, None], axis=1) | _segment_ok(G, thr_pass)
    fail = jnp.any(G.min(axis=1) > thr_fail[:, None], axis=-1) | _row_pair_fail(G, thr_fail)
    return ok, fail


class _IPState(NamedTuple):
    """Interior-point iterate of P LPs with M columns and R rows: primal alpha (P, M), bound z
    (P,), slacks s (P, R); dual y (P, R), lam (P, M), nu (P,); it () the iteration; ok, fail
    (P,) the certificates found so far."""

    it: jnp.ndarray
    a: jnp.ndarray
    z: jnp.ndarray
    s: jnp.ndarray
    y: jnp.ndarray
    lam: jnp.ndarray
    nu: jnp.ndarray
    ok: jnp.ndarray
    fail: jnp.ndarray


# the products with vectors are written as broadcast products and sums, which XLA fuses with
# the elementwise work around them (as dots, each would be a separate call: the iteration is
# a few dozen small operations, so their fixed costs would be most of its time)

def _cols(B, v):
    """B^T v: B (P, M, R), v (P, M) -> (P, R)."""
    return jnp.sum(B * v[:, :, None], axis=1)


def _rows(B, u):
    """B u: B (P, M, R), u (P, R) -> (P, M)."""
    return jnp.sum(B * u[:, None, :], axis=2)


def _certify(B, a, y, tp, tf):
    """(passes, fails) (P,) certified by the iterates a (P, M) and y (P, R), made feasible."""
    ah = jnp.maximum(a, 0.0)
    ah = ah / jnp.sum(ah, axis=1, keepdims=True)
    yh = jnp.maximum(y, 0.0)
    yh = yh / jnp.sum(yh, axis=1, keepdims=True)
    up = _cols(B, ah).max(axis=1)
    lo = _rows(B, yh).min(axis=1)
    # an iterate that has broken down (inf/nan) certifies nothing: XLA's max may skip NaNs
    fa = jnp.all(jnp.isfinite(ah), axis=1) & jnp.isfinite(up)
    fy = jnp.all(jnp.isfinite(yh), axis=1) & jnp.isfinite(lo)
    return fa & (up <= tp), fy & (lo > tf)


def _step_len(v, dv):
    """(P,) the largest step t with v + t dv >= 0 (inf where dv >= 0); v, dv (P, n)."""
    r = jnp.where(dv < 0, -v / jnp.where(dv < 0, dv, -1.0), jnp.inf)
    return jnp.min(r, axis=1)


def _newton_direction(B, c: _IPState):
    """The centred Newton direction (da (P, M), dz (P,), ds (P, R), dy (P, R), dl (P, M), dnu (P,))
    from one (M+2) x (M+2) system per LP."""
    P, M, R = B.shape
    dt = B.dtype
    a, z, s, y, lam, nu = c.a, c.z, c.s, c.y, c.lam, c.nu
    mu = (jnp.sum(s * y, axis=1) + jnp.sum(a * lam, axis=1)) / (R + M)
    rp1 = s - z[:, None] + _cols(B, a)
    rp2 = jnp.sum(a, axis=1) - 1.0
    rd1 = 1.0 - jnp.sum(y, axis=1)
    rc1 = LP_CENTRING * mu[:, None] - s * y
    rc2 = LP_CENTRING * mu[:, None] - lam * a
    Ds = y / s
    t = rc1 / s + Ds * rp1
    H = jnp.einsum("pmr,pnr->pmn", B * Ds[:, None, :], B, precision=EXACT) + jnp.eye(M, dtype=dt) * (lam / a)[:, :, None]
    g = _rows(B, Ds)
    b1 = lam + nu[:, None] - _rows(B, y + t) + rc2 / a           # -rd2 - B t + rc2 / a
    b2 = rd1 - jnp.sum(t, axis=1)
    # the (M+2) x (M+2) Newton system [[H, -g, -1], [g^T, -sum Ds, 0], [1^T, 0, 0]]
    last = jnp.concatenate([jnp.ones((P, 1, M), dt), jnp.zeros((P, 1, 2), dt)], axis=2)   # (P, 1, M+2)
    Kt = jnp.concatenate([
        jnp.concatenate([H, -g[:, :, None], -jnp.ones((P, M, 1), dt)], axis=2),
        jnp.concatenate([g, -jnp.sum(Ds, axis=1, keepdims=True), jnp.zeros((P, 1), dt)], axis=1)[:, None, :],
        last], axis=1)
    rhs = jnp.concatenate([b1, b2[:, None], -rp2[:, None]], axis=1)
    sol = jnp.linalg.solve(Kt, rhs[..., None])[..., 0]
    da, dz, dnu = sol[:, :M], sol[:, M], sol[:, M + 1]
    ds = -rp1 + dz[:, None] - _cols(B, da)
    dy = (rc1 - y * ds) / s
    dl = (rc2 - lam * da) / a
    return da, dz, ds, dy, dl, dnu


def _ip_step(B, tp, tf, c: _IPState) -> _IPState:
    """One damped Newton step of every LP, and the certificates of the new iterates."""
    da, dz, ds, dy, dl, dnu = _newton_direction(B, c)
    ap = jnp.minimum(1.0, 0.99 * jnp.minimum(_step_len(c.s, ds), _step_len(c.a, da)))
    ad = jnp.minimum(1.0, 0.99 * jnp.minimum(_step_len(c.y, dy), _step_len(c.lam, dl)))
    a, z, s = c.a + ap[:, None] * da, c.z + ap * dz, c.s + ap[:, None] * ds
    y, lam, nu = c.y + ad[:, None] * dy, c.lam + ad[:, None] * dl, c.nu + ad * dnu
    o, f = _certify(B, a, y, tp, tf)
    return _IPState(c.it + 1, a, z, s, y, lam, nu, c.ok | o, c.fail | f)


def _ip_start(B, valid) -> _IPState:
    """The starting point: alpha uniform, z above every row, y uniform, lam 1, nu 0."""
    P, M, R = B.shape
    dt = B.dtype
    a = jnp.full((P, M), 1.0 / M, dt)
    Ba = _cols(B, a)
    z = Ba.max(axis=1) + 1.0
    return _IPState(jnp.int32(0), a, z, z[:, None] - Ba, jnp.full((P, R), 1.0 / R, dt), jnp.ones((P, M), dt),
                    jnp.zeros((P,), dt), ~valid, ~valid)


def lp_interior_point(G, thr_pass, thr_fail, iterations: int = LP_ITERATIONS, valid=None):
    """Certificates for P zone LPs (Algorithm 2) by a primal-dual interior-point method.

    The LP: min z s.t. G^T alpha <= z (one row per facet), alpha in the simplex; its dual is
    max nu s.t. y^T G^T >= nu, y in the simplex (the matrix game of the module docstring).
    Newton steps reduce to one (M+2) x (M+2) system per LP; every iterate is turned into a
    primal point alpha (pass if max_r (G alpha)_r <= thr_pass) and a dual point y (fail if
    min_m (y^T G)_m > thr_fail), and those values are the certificates, so the solver's own
    accuracy only decides how many LPs are settled, never how.

    Args:
      G: (P, M, R) values a_r . w_m + e_r (padded rows PAD), thr_pass, thr_fail: (P,).
      valid: (P,) bool, the LPs that matter (the others do not keep the iteration going).
    Returns:
      (passes, fails), each (P,) bool.
    """
    P = G.shape[0]
    valid = jnp.ones((P,), bool) if valid is None else valid
    real = ~is_padding(G[:, 0, :])                                    # (P, R)
    # padded rows become copies of row 0 (a repeated constraint changes nothing), and the
    # LP is scaled by a power of two (exact) so the iteration sees values of order one
    Gr = jnp.where(real[:, None, :], G, G[:, :, :1])
    sc = jnp.exp2(jnp.round(jnp.log2(jnp.maximum(jnp.max(jnp.abs(Gr), axis=(1, 2)), 1e-30))))
    B = Gr / sc[:, None, None]                                    # (P, M, R)
    tp, tf = thr_pass / sc, thr_fail / sc

    def cond(c):
        return (c.it < iterations) & ~jnp.all(c.ok | c.fail)

    # stop when every LP of the group is settled
    out = lax.while_loop(cond, lambda c: _ip_step(B, tp, tf, c), _ip_start(B, valid))
    ok, fail = out.ok & valid, out.fail & valid
    return ok, fail & ~ok
