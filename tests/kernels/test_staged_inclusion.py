"""The staged inclusion test (``inclusion.decide_lanes``: key rows, best column, open pairs in
groups, LP solves) against ``inclusion.decide_lanes_dense`` (every value at once) and the exact
float64 host decision, on real cup zones (float32 and float64, the decision band and a wide
one), on hand-made zones and on small random synthetic zones (hypothesis); the interior-point
certificates against HiGHS.
"""
from __future__ import annotations

from functools import lru_cache

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import icr_jax as icr
from icr_jax.kernels import _tables as tables
from icr_jax.device import _inclusion as inclusion
from icr_jax.finish import _host as fhost
from icr_jax.finish import _host as inclusion_host
from icr_jax.grasp import _zones as zmod
from icr_jax.engine._preparation import prepare_batch
from icr_jax.grasp._wrenches import wrench_table
from icr_jax.engine._xla_flags import kernel_jit

from conftest import icr_obj

SETTINGS = dict(derandomize=True, deadline=None, database=None, print_blob=True,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
TWS = icr.InsphereTWS(0.75)
# the device default (float32) in the quick suite, float64 in the full one (the quick suite's float64
# device case is test_staged_equals_dense_on_cup_zones)
DTYPE_PARAMS = [pytest.param(jnp.float32, id="f32"), pytest.param(jnp.float64, id="f64", marks=pytest.mark.slow)]


# compiled as the engine compiles the lane kernel, whose decisions these are (xla_flags.kernel_jit)
@kernel_jit(static_argnames=("test", "open_capacity", "key_rows"))
def _staged(A, e, Wc, band, test, open_capacity, key_rows):
    return inclusion.decide_lanes(test, A, e, Wc, band, open_capacity=open_capacity, key_rows=key_rows)


@kernel_jit(static_argnames=("test", "open_capacity"))
def _dense(A, e, Wc, band, test, open_capacity):
    return inclusion.decide_lanes_dense(test, A, e, Wc, band, open_capacity=open_capacity)


def _host_truth(test, A, e, W, count):
    """Exact float64 decisions (L, C) of candidates W (L, C, M, K) in zones A (L, Z, R, K), e (L, Z, R)."""
    L, C = W.shape[:2]
    out = np.zeros((L, C), bool)
    for l in range(L):
        for c in range(C):
            out[l, c] = fhost.decide_host(test, A[l], e[l], W[l, c], int(count[l]))[0]
    return out


def _check_agreement(test, staged, dense, truth=None):
    """The staged decisions against the dense ones (and the exact host ones where given)."""
    (sp, sd), (dp, dd) = (tuple(np.asarray(x) for x in staged), tuple(np.asarray(x) for x in dense))
    both = sd & dd
    np.testing.assert_array_equal(sp[both], dp[both], err_msg="staged and dense passes disagree")
    if test == "primitive":
        np.testing.assert_array_equal(sd, dd, err_msg="primitive: staged and dense decide different candidates")
    else:
        assert not np.any(dd & ~sd), "lp: dense decided candidates the staged test left open"
    # a pass is only claimed where decided
    assert not np.any(sp & ~sd) and not np.any(dp & ~dd)
    if truth is not None:
        np.testing.assert_array_equal(sp[sd], truth[sd], err_msg="staged decision contradicts the host")
        np.testing.assert_array_equal(dp[dd], truth[dd], err_msg="dense decision contradicts the host")


# ----------------------------------------------------------------------------- staged vs dense: cup zones

C_LANE = 40          # candidates per lane
N_GRASPS = 3


@lru_cache(maxsize=None)
def _cup_lanes(mu):
    """Zones (float64, padded to one capacity), candidates and host truth of N_GRASPS cup grasps."""
    obj = icr_obj("cup")
    c = icr.Frictional(mu, 8)
    grasps = icr.random_grasps(obj, c, 4, N_GRASPS, seed=11)
    preps = prepare_batch(obj, grasps, c, TWS, threads=1)
    assert all(p.status == icr.Status.OK for p in preps)
    # one capacity for both mu: the kernels compile once per (test, dtype)
    Z = max(max(p.zones.capacity[0] for p in preps), 9)
    R = max(max(p.zones.capacity[1] for p in preps), 512)
    zs = [zmod.search_zones(p.gws, p.eps, 4, capacity=(Z, R)) for p in preps]
    S = obj.num_points
    nbr = obj.neighbor_table()
    rng = np.random.default_rng(int(mu * 100))
    cands = []
    for g in grasps:
        for s in g:
            ring1 = nbr[s]                                              # may hold the sentinel S
            real = ring1[ring1 < S]
            ring2 = np.setdiff1d(np.unique(nbr[real].ravel()), np.r_[ring1, s, S])
            ring3 = np.setdiff1d(np.unique(nbr[ring2].ravel()), np.r_[ring1, ring2, s, S])
            # the seed, its rings (where regions end) and random vertices (mostly failing)
            ids = np.r_[s, ring1, ring2, ring3][:C_LANE - 10]
            ids = np.r_[ids, rng.choice(np.setdiff1d(np.arange(S), ids), C_LANE - len(ids), replace=False)]
            cands.append(ids)
    cands = np.array(cands, np.int64)                                   # (L, C)
    W64 = wrench_table(obj, c)
    Wp = np.concatenate([W64, np.zeros((1,) + W64.shape[1:])])
    A64 = np.concatenate([z.A for z in zs])
    e64 = np.concatenate([z.e for z in zs])
    count = np.concatenate([z.count for z in zs])
    truth = {t: _host_truth(t, A64, e64, Wp[cands], count) for t in ("primitive", "lp")}
    return obj, c, preps, zs, cands, truth


def _cup_args(mu, dtype, wide=False):
    """Device arrays of _cup_lanes(mu) in ``dtype`` and the host truth.  ``wide``: a band of
    3e4 times float32's (about 0.3, more than the TWS offsets), whatever the dtype."""
    obj, c, preps, zs, cands, truth = _cup_lanes(mu)
    Wd, _, wscale = tables.device_tables(obj, c, dtype)
    A = np.concatenate([z.gather(dtype)[0] for z in zs])
    e = np.concatenate([z.gather(dtype)[1] for z in zs])
    band = [3e4 * tables.decision_band(np.float32, wscale, p.eps) if wide else tables.decision_band(dtype, wscale, p.eps)
            for p in preps]
    band = np.repeat(band, 4)
    return (jnp.asarray(A), jnp.asarray(e), Wd[jnp.asarray(cands)], jnp.asarray(band, dtype)), truth


@pytest.mark.parametrize("dtype", [jnp.float32, jnp.float64], ids=["f32", "f64"])   # both quick: one float64 device case
@pytest.mark.parametrize("test", ["primitive", pytest.param("lp", marks=pytest.mark.slow)])
def test_staged_equals_dense_on_cup_zones(test, dtype):
    """Zones of 512 rows: phase 1 sees KEY_ROWS of them, phase 2 the rest; groups of 4 pairs."""
    key_rows = inclusion.KEY_ROWS
    stats = []
    for mu in (0.2, 0.8):
        args, truth = _cup_args(mu, dtype)
        staged = _staged(*args, test=test, open_capacity=4, key_rows=key_rows)
        dense = _dense(*args, test=test, open_capacity=4)
        _check_agreement(test, staged, dense, truth[test])
        sp, sd = (np.asarray(x) for x in staged)
        stats.append((sp.sum(), (sd & ~sp).sum()))
        # the seeds (candidate 0 of each lane) pass their own finger's zones
        assert np.all(sp[:, 0] | ~sd[:, 0]) and truth[test][:, 0].all()
    # not vacuous: passes and fails at both mu
    assert all(p > 0 and f > 0 for p, f in stats), stats


# The sentinel's LPs (every column equal, padded rows) drive phase 4's lp_interior_point to NaN
# iterates: certify() must reject non-finite iterates, or they certify false passes.


@pytest.mark.parametrize("dtype", DTYPE_PARAMS)
@pytest.mark.parametrize("test", ["primitive", pytest.param("lp", marks=pytest.mark.slow)])
def test_staged_sound_with_wide_band_on_cup_zones(test, dtype):
    """A wide band leaves many candidates undecided, the padded sentinel candidate (wrench 0,
    G = e on every column) among them; what is decided must still be exact."""
    for mu in (0.2, 0.8):
        args, truth = _cup_args(mu, dtype, wide=True)
        staged = _staged(*args, test=test, open_capacity=4, key_rows=inclusion.KEY_ROWS)
        dense = _dense(*args, test=test, open_capacity=4)
        _check_agreement(test, staged, dense, truth[test])
        assert not np.asarray(staged[1]).all()


@pytest.mark.parametrize("dtype", DTYPE_PARAMS)
def test_interior_point_certificates_match_highs(dtype):
    """Phase 4's solver on hard LPs of real cup zones (the pairs that no column, segment, row or
    two-row mix settles): every pass it certifies has HiGHS value <= the threshold, every fail
    a value above it, and it settles most of them (a broken iteration would settle none and
    only cost host time, which no decision test would notice)."""
    obj, c, preps, zs, cands, _ = _cup_lanes(0.8)
    W64 = wrench_table(obj, c)
    Wd, _, wscale = tables.device_tables(obj, c, dtype)
    hard = []
    for j, z in enumerate(zs):
        for n in range(z.facets.shape[0]):
            A, e = z.finger(n)
            for s in cands[4 * j + n][cands[4 * j + n] < obj.num_points]:
                G = np.matmul(A, W64[s].T) + e[..., None]                # (Z, R, M)
                for zi in range(int(z.count[n])):
                    Gz = G[zi][e[zi] > -1e29]
                    if (Gz.max(axis=0) <= 0).any() or (Gz.min(axis=1) > 0).any():
                        continue                                         # a column or a row settles it
                    if inclusion_host._segment_ok_host(Gz, 0.0) or inclusion_host._row_pair_fail_host(Gz, 0.0):
                        continue
                    hard.append((4 * j + n, int(s), zi))
    assert len(hard) >= 8, len(hard)
    hard = hard[:48]
    R = max(zs[f // 4].facets.shape[2] for f, _, _ in hard)
    G = np.full((len(hard), W64.shape[1], R), zmod.PAD)
    value = np.zeros(len(hard))
    band = np.zeros(len(hard))
    for i, (f, s, zi) in enumerate(hard):
        A, e = zs[f // 4].finger(f % 4)
        Gz = (A[zi] @ W64[s].T + e[zi][:, None]).T                       # (M, R)
        real = e[zi] > -1e29
        G[i, :, :real.sum()] = Gz[:, real]
        value[i] = fhost.lp_value(Gz[:, real].T)
        band[i] = tables.decision_band(dtype, wscale, preps[f // 4].eps)
    thr = inclusion.LP_THRESHOLD
    ok, fail = jax.jit(inclusion.lp_interior_point)(jnp.asarray(G, dtype), jnp.asarray(thr - band, dtype),
                                                    jnp.asarray(thr + band, dtype))
    ok, fail = np.asarray(ok), np.asarray(fail)
    assert not np.any(ok & fail)
    assert np.all(value[ok] <= thr + 1e-7) and np.all(value[fail] > thr - 1e-7), (value[ok], value[fail])
    assert (ok | fail).mean() >= 0.75, (ok | fail).mean()


# ----------------------------------------------------------------------------- staged vs dense: synthetic zones

L_, Z_, R_, M_, K_, C_ = 2, 3, 12, 4, 6, 6


@pytest.mark.slow
@settings(max_examples=25, **SETTINGS)
@given(seed=st.integers(0, 2 ** 32 - 1), test=st.sampled_from(["primitive", "lp"]),
       key_rows=st.sampled_from([2, R_]), pad_frac=st.sampled_from([0.0, 0.3, 0.8]), pad_zone=st.booleans(),
       shift=st.sampled_from([-0.8, -0.4, 0.0, 0.3]), grid=st.booleans(),
       band=st.sampled_from([0.0, 1e-12, 0.05]))
def test_staged_equals_dense_on_random_zones(seed, test, key_rows, pad_frac, pad_zone, shift, grid, band):
    """Key rows 2 (phase 2 sees the other 10) or all 12; groups of 1 or 3 (candidate, zone) pairs."""
    rng = np.random.default_rng(seed)
    A = rng.normal(size=(L_, Z_, R_, K_))
    A /= np.linalg.norm(A, axis=-1, keepdims=True)
    e = rng.normal(scale=0.5, size=(L_, Z_, R_)) + shift
    W = rng.normal(scale=0.6, size=(L_, C_, M_, K_))
    if grid:   # dyadic values: many exact ties G = 0, computed exactly in any order
        A, e, W = (np.round(x * 2) / 2 for x in (A, e, W))
    pad = rng.random((L_, Z_, R_)) < pad_frac
    pad[..., 0] = False
    if pad_zone:
        pad[rng.integers(L_), rng.integers(Z_)] = True                  # one zone entirely padding
    A[pad] = 0.0
    e[pad] = zmod.PAD
    bandv = np.full(L_, band)
    args = (jnp.asarray(A), jnp.asarray(e), jnp.asarray(W), jnp.asarray(bandv))
    truth = _host_truth(test, A, e, W, np.full(L_, Z_))
    dense = _dense(*args, test=test, open_capacity=3)
    staged = [_staged(*args, test=test, open_capacity=oc, key_rows=key_rows) for oc in (1, 3)]
    for s in staged:
        _check_agreement(test, s, dense, truth)
    # every open pair is tested in the end: the group size changes nothing
    for x, y in zip(*staged):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))


def _hand_made_zones(test):
    """Zones and candidates of the synthetic shape (2 lanes, 3 zones of 12 rows, 6 candidates
    of 4 columns, 6-D wrenches; only the first 3 coordinates are used).

    Lane 0: a zone of 6 rows, then padded zones; lane 1: a zone with padding rows and a wedge
    (two rows, then padding) that one candidate meets only with a mix of two columns while
    its other columns violate both rows.  Candidates: violating columns next to a satisfying
    one (two orders), only violating ones, the zero wrench, the wedge candidate, only
    satisfying ones."""
    rows = np.array([[1, 0, 0], [0, 1, 0], [0, 0, 1], [1, 1, 1], [1, 1, 0], [0, 1, 1]], float)
    rows /= np.linalg.norm(rows, axis=1, keepdims=True)
    A = np.zeros((L_, Z_, R_, K_))
    e = np.full((L_, Z_, R_), zmod.PAD)
    A[0, 0, :6, :3], e[0, 0, :6] = rows, -0.5
    A[1, 0, :4, :3], e[1, 0, :4] = rows[:4], -0.5
    A[1, 1, :2, :3], e[1, 1, :2] = np.array([[1, 1, 0], [-1, 1, 0]]) / np.sqrt(2), -0.5
    bad, good, zero = np.ones(3), -np.ones(3), np.zeros(3)
    c1, c2, v = np.array([2.0, -1, 0]), np.array([-2.0, -1, 0]), np.array([0.0, 2, 0])
    W = np.zeros((L_, C_, M_, K_))
    W[:, :, :, :3] = np.stack([[bad, good, bad, bad], [good, bad, bad, bad], [bad] * 4, [zero] * 4,
                               [c1, c2, v, v], [good] * 4])
    want = np.array([[True, True, False, True, True, True],
                     [True, True, False, True, test == "lp", True]])    # (c1 + c2) / 2 is in the wedge
    return A, e, W, want


@pytest.mark.parametrize("key_rows", [2, pytest.param(R_, marks=pytest.mark.slow)])   # 2: phase 2 has rows to test
@pytest.mark.parametrize("test", ["primitive", pytest.param("lp", marks=pytest.mark.slow)])
def test_staged_hand_made_zones(test, key_rows):
    """A column violating every key row does not fail a zone that another column, or a mix of
    two, satisfies (same shapes as the synthetic test: its kernels are reused)."""
    A, e, W, want = _hand_made_zones(test)
    args = (jnp.asarray(A), jnp.asarray(e), jnp.asarray(W), jnp.asarray([1e-12, 1e-12]))
    truth = _host_truth(test, A, e, W, np.full(L_, Z_))
    np.testing.assert_array_equal(truth, want)
    dense = _dense(*args, test=test, open_capacity=3)
    for oc in (1, 3):
        staged = _staged(*args, test=test, open_capacity=oc, key_rows=key_rows)
        p, d = (np.asarray(x) for x in staged)
        assert d.all()
        np.testing.assert_array_equal(p, want)
        _check_agreement(test, staged, dense, truth)
