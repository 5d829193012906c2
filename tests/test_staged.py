"""The speed changes of issue 3: staged inclusion test, origin separation, hull reuse, lazy zones.

* ``inclusion.decide_lanes`` (staged: key rows, best column, open pairs in groups, LP solves)
  against ``inclusion.decide_lanes_dense`` (every value at once) and the exact float64 host
  decision, on real cup zones (float32 and float64, the decision band and a wide one), on
  hand-made zones and on small random synthetic zones (hypothesis).
* ``gws.separated_from_origin`` never claims a force-closure grasp (Qhull's verdict).
* ``random_grasps`` (which skips Qhull for separated candidates) draws exactly the grasps of a
  plain loop that runs Qhull on every candidate; its hulls can be handed to
  ``compute_icr_batch(hulls=...)``, which then gives the same results and checks the hulls.
* ``zones.SearchZones`` gathers its padded arrays on demand (``A``, ``e``, ``finger``, ``gather``).
"""
from __future__ import annotations

from functools import lru_cache, partial

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import icr_jax as icr
from icr_jax import icr as core
from icr_jax import inclusion
from icr_jax import zones as zmod
from icr_jax.batch import prepare_batch
from icr_jax.gws import separated_from_origin
from icr_jax.wrenches import wrench_table

from conftest import icr_obj, model_path

SETTINGS = dict(derandomize=True, deadline=None, database=None, print_blob=True,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
TWS = icr.InsphereTWS(0.75)
DTYPES = (jnp.float32, jnp.float64)


@partial(jax.jit, static_argnames=("test", "open_capacity", "key_rows"))
def _staged(A, e, Wc, band, test, open_capacity, key_rows):
    return inclusion.decide_lanes(test, A, e, Wc, band, open_capacity=open_capacity, key_rows=key_rows)


@partial(jax.jit, static_argnames=("test", "open_capacity"))
def _dense(A, e, Wc, band, test, open_capacity):
    return inclusion.decide_lanes_dense(test, A, e, Wc, band, open_capacity=open_capacity)


def _host_truth(test, A, e, W, count):
    """Exact float64 decisions (L, C) of candidates W (L, C, M, K) in zones A (L, Z, R, K), e (L, Z, R)."""
    L, C = W.shape[:2]
    out = np.zeros((L, C), bool)
    for l in range(L):
        for c in range(C):
            out[l, c] = inclusion.decide_host(test, A[l], e[l], W[l, c], int(count[l]))[0]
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
    Wd, _, wscale = core.device_tables(obj, c, dtype)
    A = np.concatenate([z.gather(dtype)[0] for z in zs])
    e = np.concatenate([z.gather(dtype)[1] for z in zs])
    band = [3e4 * core.decision_band(np.float32, wscale, p.eps) if wide else core.decision_band(dtype, wscale, p.eps)
            for p in preps]
    band = np.repeat(band, 4)
    return (jnp.asarray(A), jnp.asarray(e), Wd[jnp.asarray(cands)], jnp.asarray(band, dtype)), truth


@pytest.mark.parametrize("dtype", DTYPES, ids=["f32", "f64"])
@pytest.mark.parametrize("test", ["primitive", pytest.param("lp", marks=pytest.mark.slow)])
def test_staged_equals_dense_on_cup_zones(test, dtype):
    """Zones of 512 rows: stage 1 sees KEY_ROWS of them, stage 2 the rest; groups of 4 pairs."""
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


# This test found that stage 4's lp_interior_point went NaN on the sentinel's LPs (every
# column equal, padded rows) and certified false passes from NaN iterates; certify() now
# rejects non-finite iterates.


@pytest.mark.parametrize("dtype", DTYPES, ids=["f32", "f64"])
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


@pytest.mark.parametrize("dtype", DTYPES, ids=["f32", "f64"])
def test_interior_point_certificates_match_highs(dtype):
    """Stage 4's solver on hard LPs of real cup zones (the pairs that no column, segment, row or
    two-row mix settles): every pass it certifies has HiGHS value <= the threshold, every fail
    a value above it, and it settles most of them (a broken iteration would settle none and
    only cost host time, which no decision test would notice)."""
    obj, c, preps, zs, cands, _ = _cup_lanes(0.8)
    W64 = wrench_table(obj, c)
    Wd, _, wscale = core.device_tables(obj, c, dtype)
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
                    if inclusion._segment_ok_host(Gz, 0.0) or inclusion._row_pair_fail_host(Gz, 0.0):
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
        value[i] = inclusion.lp_value(Gz[:, real].T)
        band[i] = core.decision_band(dtype, wscale, preps[f // 4].eps)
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
    """Key rows 2 (stage 2 sees the other 10) or all 12; groups of 1 or 3 (candidate, zone) pairs."""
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


@pytest.mark.parametrize("key_rows", [2, R_])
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


# ----------------------------------------------------------------------------- separated_from_origin

@pytest.mark.parametrize("mu", [0.2, 0.5, 0.8])
def test_separation_never_claims_force_closure(mu):
    obj = icr_obj("cup")
    c = icr.Frictional(mu, 8)
    W = wrench_table(obj, c)
    K = W.shape[2]
    rng = np.random.default_rng(int(mu * 10))
    cands = np.stack([rng.choice(obj.num_points, 4, replace=False) for _ in range(250)])
    sep = separated_from_origin(W[cands].reshape(len(cands), -1, K))
    assert sep.shape == (len(cands),) and sep.dtype == bool
    radius = np.full(len(cands), np.nan)
    for i, g in enumerate(cands):
        try:
            radius[i] = icr.grasp_wrench_space(W[g]).insphere_radius
        except icr.HullError:
            pass
    fc = radius > 1e-10
    assert not np.any(sep & fc), cands[sep & fc]
    # a separated grasp has the origin strictly outside its hull
    assert np.all(radius[sep & np.isfinite(radius)] < 0)
    # not vacuous: both kinds occur and most non-closure grasps are proved
    assert fc.sum() >= 5 and sep.sum() >= 0.5 * (~fc).sum()
    # the exact (NNLS) stage only adds proofs to Gilbert's iteration, and does add some
    gilbert = separated_from_origin(W[cands].reshape(len(cands), -1, K), exact=False)
    assert np.all(sep[gilbert]) and sep.sum() > gilbert.sum()


def test_separation_simple_sets():
    rng = np.random.default_rng(0)
    P = rng.normal(size=(5, 20, 6))
    # one-sided: every point has x_0 > 0.5 (and x_0 = 0.5 is a separating hyperplane)
    one_sided = P.copy()
    one_sided[..., 0] = np.abs(one_sided[..., 0]) + 0.5
    assert separated_from_origin(one_sided).tolist() == [True] * 5
    # far away from the origin
    assert separated_from_origin(P + 50.0).all()
    # centrally symmetric sets contain the origin
    assert not separated_from_origin(np.concatenate([P, -P], axis=1)).any()
    # a mixed batch
    mixed = np.stack([one_sided[0], np.concatenate([P[1, :10], -P[1, :10]])])
    assert separated_from_origin(mixed).tolist() == [True, False]
    # the origin itself as a point: never separated
    with_origin = one_sided.copy()
    with_origin[:, 3] = 0.0
    assert not separated_from_origin(with_origin).any()
    # no grasps
    out = separated_from_origin(np.zeros((0, 36, 6)))
    assert out.shape == (0,) and out.dtype == bool


@settings(max_examples=60, **SETTINGS)
@given(seed=st.integers(0, 2 ** 32 - 1), V=st.integers(8, 30), K=st.sampled_from([3, 6]),
       squash=st.sampled_from([1.0, 1e-2, 1e-4]), where=st.sampled_from(["inside", "near", "outside"]))
def test_separation_sound_on_random_sets(seed, V, K, squash, where):
    """Wherever Qhull says the origin is inside the hull, separation is never claimed."""
    rng = np.random.default_rng(seed)
    P = rng.normal(size=(V, K))
    P[:, -1] *= squash                                                  # thin hulls are the hard case
    lam = rng.dirichlet(np.full(V, 0.3 if where == "near" else 1.0))
    P = P - lam @ P                                                     # origin = a convex combination
    if where == "outside":
        P = P + rng.normal(size=K) * 0.05
    try:
        r = icr.grasp_wrench_space(P[None]).insphere_radius
    except icr.HullError:
        return
    sep = bool(separated_from_origin(P[None])[0])
    if r > 1e-10:
        assert not sep
    if sep:
        assert r < 0


# ----------------------------------------------------------------------------- random_grasps

def _plain_random_grasps(obj, contact, n_fingers, count, seed, min_radius=1e-10):
    """The plain method: Qhull on every candidate, drawn in random_grasps' batches and order."""
    W = wrench_table(obj, contact)
    S = obj.num_points
    rng = np.random.default_rng(seed)
    max_tries = 200 * count + 1000
    out, tries = [], 0
    while len(out) < count:
        n_draw = min(max(64, 4 * (count - len(out))), max_tries - tries)
        assert n_draw > 0
        cands = [rng.choice(S, size=n_fingers, replace=False) for _ in range(n_draw)]
        tries += n_draw
        for c in cands:
            if len(out) == count:
                break
            try:
                r = icr.grasp_wrench_space(W[c]).insphere_radius
            except icr.HullError:
                continue
            if r > min_radius:
                out.append(c)
    return np.array(out, np.int64).reshape(count, n_fingers)


@pytest.mark.parametrize("seed", [0, pytest.param(7, marks=pytest.mark.slow)])
@pytest.mark.parametrize("mu", [0.2, pytest.param(0.8, marks=pytest.mark.slow)])
def test_random_grasps_equal_plain_loop(mu, seed):
    obj = icr_obj("cup")
    c = icr.Frictional(mu, 8)
    want = _plain_random_grasps(obj, c, 4, 20, seed)
    got = icr.random_grasps(obj, c, 4, 20, seed=seed)
    assert got.dtype == np.int64
    np.testing.assert_array_equal(got, want)
    g2, hulls = icr.random_grasps(obj, c, 4, 20, seed=seed, return_hulls=True, threads=1)
    np.testing.assert_array_equal(g2, want)
    assert len(hulls) == 20
    W = wrench_table(obj, c)
    for g, h in zip(g2, hulls):
        assert isinstance(h, icr.GraspWrenchSpace)
        np.testing.assert_array_equal(h.wrenches, W[g].reshape(-1, W.shape[2]))
        fresh = icr.grasp_wrench_space(W[g])
        assert h.insphere_radius == pytest.approx(fresh.insphere_radius, rel=1e-9, abs=1e-15)
        assert h.force_closure


@pytest.mark.parametrize("n_fingers, min_radius", [(3, 1e-10), (4, 2e-3), (4, -0.05)])
def test_random_grasps_equal_plain_loop_other_settings(n_fingers, min_radius):
    """Fewer fingers (mostly separated candidates), a real radius bound, and a negative one
    (the prefilter must then stay off: separated candidates can be kept)."""
    obj = icr_obj("cup")
    c = icr.Frictional(0.5, 8)
    count = 8 if n_fingers == 3 else 15
    want = _plain_random_grasps(obj, c, n_fingers, count, 3, min_radius)
    got, hulls = icr.random_grasps(obj, c, n_fingers, count, seed=3, min_radius=min_radius, return_hulls=True)
    np.testing.assert_array_equal(got, want)
    assert all(h.insphere_radius > min_radius for h in hulls)
    if min_radius < 0:
        assert any(not h.force_closure for h in hulls)


def test_random_grasps_zero_count_and_threads():
    obj = icr_obj("cup")
    c = icr.Frictional(0.5, 8)
    g, h = icr.random_grasps(obj, c, 4, 0, seed=1, return_hulls=True)
    assert g.shape == (0, 4) and h == []
    np.testing.assert_array_equal(icr.random_grasps(obj, c, 4, 6, seed=2, threads=1),
                                  icr.random_grasps(obj, c, 4, 6, seed=2, threads=2))
    for bad in (0, -1, 1.5, True):
        with pytest.raises(icr.InvalidOptionError):
            icr.random_grasps(obj, c, 4, 2, seed=1, threads=bad)


# ----------------------------------------------------------------------------- compute_icr_batch(hulls=...)

@lru_cache(maxsize=None)
def _batch_case():
    obj = icr_obj("cup")
    c = icr.Frictional(0.5, 8)
    grasps, hulls = icr.random_grasps(obj, c, 4, 9, seed=21, return_hulls=True)
    local = np.r_[0, obj.neighbors(0)[:3]]                              # not force closure
    W = wrench_table(obj, c)
    grasps = np.vstack([grasps[:4], local, grasps[4:]])
    hulls = hulls[:4] + [icr.grasp_wrench_space(W[local])] + hulls[4:]
    hulls[2] = None                                                     # Qhull runs for this one only
    return obj, c, grasps, hulls


@pytest.mark.parametrize("test", ["primitive", pytest.param("lp", marks=pytest.mark.slow)])
def test_batch_with_hulls_equals_without(test):
    obj, c, grasps, hulls = _batch_case()
    a = icr.compute_icr_batch(obj, grasps, c, test=test, batch_size=16)
    b = icr.compute_icr_batch(obj, grasps, c, test=test, batch_size=16, hulls=hulls)
    assert list(a.status) == [0, 0, 0, 0, int(icr.Status.NOT_FORCE_CLOSURE)] + [0] * 5
    np.testing.assert_array_equal(a.status, b.status)
    np.testing.assert_array_equal(a.masks, b.masks)
    np.testing.assert_array_equal(a.sizes, b.sizes)
    np.testing.assert_array_equal(a.insphere_radius, b.insphere_radius)
    np.testing.assert_array_equal(a.tws_radius, b.tws_radius)
    assert a.qhull_options == b.qhull_options and a.messages == b.messages
    assert a.sizes[a.status == 0].min() > 0
    # a tuple of hulls works as well as a list
    t = icr.compute_icr_batch(obj, grasps, c, test=test, batch_size=16, hulls=tuple(hulls))
    np.testing.assert_array_equal(t.masks, a.masks)


def test_batch_rejects_wrong_hulls():
    obj, c, grasps, hulls = _batch_case()
    with pytest.raises(icr.InvalidOptionError, match="entries"):
        icr.compute_icr_batch(obj, grasps, c, hulls=hulls[:-1])
    with pytest.raises(icr.InvalidOptionError, match="entries"):
        icr.compute_icr_batch(obj, grasps, c, hulls=hulls + [None])
    with pytest.raises(icr.InvalidOptionError):
        icr.compute_icr_batch(obj, grasps, c, hulls=5)
    for bad in ("hull", tuple(hulls[0]), hulls[0].A):
        with pytest.raises(icr.InvalidOptionError, match="GraspWrenchSpace"):
            icr.compute_icr_batch(obj, grasps, c, hulls=[bad] + hulls[1:])
    # another grasp's hull
    swapped = [hulls[1], hulls[0]] + hulls[2:]
    with pytest.raises(icr.InvalidOptionError, match="wrenches differ"):
        icr.compute_icr_batch(obj, grasps, c, hulls=swapped)
    # the same grasp under another contact model
    W8 = wrench_table(obj, icr.Frictional(0.8, 8))
    other = [icr.grasp_wrench_space(W8[grasps[0]])] + hulls[1:]
    with pytest.raises(icr.InvalidOptionError, match="wrenches differ"):
        icr.compute_icr_batch(obj, grasps, c, hulls=other)
    # ... and under another origin
    moved = icr.load_object(model_path("cup"), center="mass")
    Wm = wrench_table(moved, c)
    with pytest.raises(icr.InvalidOptionError, match="wrenches differ"):
        icr.compute_icr_batch(obj, grasps, c, hulls=[icr.grasp_wrench_space(Wm[grasps[0]])] + hulls[1:])


# ----------------------------------------------------------------------------- SearchZones

def test_search_zones_gather_on_demand():
    obj = icr_obj("cup")
    c = icr.Frictional(0.5, 8)
    g = icr.random_grasps(obj, c, 4, 2, seed=4)
    preps = prepare_batch(obj, g, c, TWS, threads=1)
    for p in preps:
        z = p.zones
        A, e = z.A, z.e
        N, Z, R = z.facets.shape
        assert A.shape == (N, Z, R, z.normals.shape[1]) and e.shape == (N, Z, R)
        assert z.capacity == (Z, R) and A.dtype == e.dtype == np.float64
        pad = z.facets < 0
        assert pad.any() and (~pad).any()
        assert np.all(e[pad] == zmod.PAD) and np.all(A[pad] == 0.0)
        np.testing.assert_array_equal(A[~pad], z.normals[z.facets[~pad]])
        np.testing.assert_array_equal(e[~pad], z.offsets[z.facets[~pad]])
        np.testing.assert_array_equal(z.offsets, p.eps)
        np.testing.assert_array_equal(z.normals, p.gws.A)
        # zones beyond count are entirely padding; real ones are not
        for n in range(N):
            assert np.all(pad[n, z.count[n]:]) and not np.any(np.all(pad[n, :z.count[n]], axis=-1))
            An, en = z.finger(n)
            np.testing.assert_array_equal(An, A[n])
            np.testing.assert_array_equal(en, e[n])
        A64, e64 = z.gather(np.float64)
        np.testing.assert_array_equal(A64, A)
        np.testing.assert_array_equal(e64, e)
        A32, e32 = z.gather(np.float32)
        assert A32.dtype == e32.dtype == np.float32
        np.testing.assert_array_equal(A32, A.astype(np.float32))
        np.testing.assert_array_equal(e32, e.astype(np.float32))
        # into (non-contiguous) slices of bigger arrays, as the batch runner does when it
        # runs a grasp in a bucket with more rows
        outA = np.full((N + 2, Z, R + 5, A.shape[-1]), 7.0, np.float32)
        oute = np.full((N + 2, Z, R + 5), 7.0, np.float32)
        rA, re = z.gather(np.float32, outA[1:N + 1, :, :R], oute[1:N + 1, :, :R])
        np.testing.assert_array_equal(outA[1:N + 1, :, :R], A32)
        np.testing.assert_array_equal(oute[1:N + 1, :, :R], e32)
        np.testing.assert_array_equal(rA, A32)
        np.testing.assert_array_equal(re, e32)
        untouched = np.ones(oute.shape, bool)
        untouched[1:N + 1, :, :R] = False
        assert np.all(oute[untouched] == 7.0) and np.all(outA[untouched] == 7.0)


# ----------------------------------------------------------------------------- capacities

def test_plan_capacities_merges_only_upwards():
    """Every grasp runs at a capacity >= its own; rare small buckets merge up; compiled shapes are preferred."""
    from icr_jax.batch import plan_capacities

    groups = {(9, 256): [1, 2], (9, 384): list(range(10, 400)), (9, 512): [5, 6], (7, 96): [0]}
    for compiled in (lambda z, r: False, lambda z, r: r == 384, lambda z, r: True):
        plan = plan_capacities(groups, compiled)
        placed = sorted(i for v in plan.values() for i in v)
        assert placed == sorted(i for v in groups.values() for i in v)
        for (z, r), idx in plan.items():
            for i in idx:
                (own,) = [k for k, v in groups.items() if i in v]
                assert own[0] == z and own[1] <= r
        assert max(r for z, r in plan if z == 9) == 512   # the largest need is always served
    # nothing compiled: one compile beats four; everything compiled: no padding at all
    assert len([k for k in plan_capacities(groups) if k[0] == 9]) == 1
    assert set(plan_capacities(groups, lambda z, r: True)) == set(groups)


def test_min_zone_rows_same_regions_one_shape():
    """min_zone_rows pads zones (same regions) and makes grasps with different hulls share one kernel shape."""
    obj = icr_obj("cup")
    c = icr.Frictional(mu=0.5, edges=6)
    g, h = icr.random_grasps(obj, c, 4, 6, seed=4, return_hulls=True)
    need = max(zmod.rows_needed(x) for x in h)
    assert need == max(int(np.bincount(x.simplices.ravel()).max()) for x in h)
    plain = icr.compute_icr_batch(obj, g, contact=c, tws=TWS, test="primitive", hulls=h)

    def rows_run(min_zone_rows):
        """(masks, the R of every kernel call) of a run on an engine of its own."""
        with icr.Engine(obj, c, icr.Method(min_zone_rows=min_zone_rows)) as eng:
            out = eng.run(g, TWS, hulls=h)
            return out.masks, {k.rows for k in eng.registry.shapes()} | {call.rows for call in eng.last_calls}

    masks, used = rows_run(need + 200)
    np.testing.assert_array_equal(plain.masks, masks)
    assert used == {-(-(need + 200) // 32) * 32}
    # below the grasps' own buckets: each grasp that fits runs at exactly that capacity (its
    # zones trimmed), the others at their own bucket; the regions do not change
    sizes = sorted(zmod.rows_needed(x) for x in h)
    cut = sizes[len(sizes) // 2]
    r_min = -(-cut // 32) * 32
    assert r_min < zmod.bucket(cut)   # not vacuous: the grasps at the cut are trimmed
    masks, used = rows_run(cut)
    np.testing.assert_array_equal(plain.masks, masks)
    assert used <= {r_min} | {zmod.bucket(n) for n in sizes if n > r_min}
    for bad in (0, -3, 2.5, True):
        with pytest.raises(icr.InvalidOptionError, match="min_zone_rows"):
            icr.compute_icr_batch(obj, g, contact=c, tws=TWS, min_zone_rows=bad)


def test_small_groups_on_big_meshes_run_unpadded(monkeypatch):
    """A capacity group smaller than batch_size runs at the next power of two of its size where
    padding would carry large (problems x vertices) arrays; the regions do not change."""
    from icr_jax import schedule as smod

    assert smod.group_batch_size(3, 64, 4, 2911) == 64             # 64 * 4 * 2912 entries: padded
    assert smod.group_batch_size(3, 64, 4, 186303) == 4            # a 186k-vertex mesh: 4 grasps
    assert smod.group_batch_size(1, 64, 4, 186303) == 1
    assert smod.group_batch_size(17, 64, 4, 186303) == 32
    assert smod.group_batch_size(64, 64, 4, 186303) == 64          # full calls keep their shape
    assert smod.group_batch_size(100, 64, 4, 186303) == 64
    obj = icr_obj("cup")
    c = icr.Frictional(mu=0.5, edges=6)
    g, h = icr.random_grasps(obj, c, 4, 3, seed=21, return_hulls=True)
    R = max(zmod.rows_needed(x) for x in h)
    plain = icr.compute_icr_batch(obj, g, contact=c, tws=TWS, hulls=h, min_zone_rows=R)
    monkeypatch.setattr(smod, "PAD_ENTRIES", 0)                      # the cup as if it were big
    with icr.Engine(obj, c, icr.Method(min_zone_rows=R)) as eng:
        small = eng.run(g, TWS, hulls=h)
        calls = [call.batch_size for call in eng.last_calls]          # the calls' sizes as planned
    np.testing.assert_array_equal(plain.masks, small.masks)
    assert calls == [4]                                              # 4 grasps, not 64


@pytest.mark.slow
def test_prepared_reused_across_tests():
    """prepared= (prepare_batch once) gives the regions of the plain calls for both tests, and
    is refused for other grasps, another contact model or another TWS."""
    obj = icr_obj("cup")
    c = icr.Frictional(mu=0.5, edges=6)
    g, h = icr.random_grasps(obj, c, 4, 5, seed=8, return_hulls=True)
    bad_row = np.array([[0, 0, 1, 2]])                          # repeated vertex: INVALID_GRASP
    grasps = np.concatenate([g, bad_row])
    preps = prepare_batch(obj, grasps, c, TWS)
    for test in ("primitive", "lp"):
        plain = icr.compute_icr_batch(obj, grasps, contact=c, tws=TWS, test=test)
        reused = icr.compute_icr_batch(obj, grasps, contact=c, tws=TWS, test=test, prepared=preps)
        np.testing.assert_array_equal(plain.masks, reused.masks)
        np.testing.assert_array_equal(plain.status, reused.status)
        assert reused.status[-1] == int(icr.Status.INVALID_GRASP)
    bad = {
        "other grasps": dict(grasps=grasps[::-1]),
        "other contact": dict(contact=icr.Frictional(mu=0.6, edges=6)),
        "other TWS": dict(tws=icr.InsphereTWS(0.5)),
        "both": dict(hulls=list(h) + [None]),
        "length": dict(prepared=preps[:-1]),
        "type": dict(prepared=[None] * len(preps)),
    }
    for name, kw in bad.items():
        args = dict(grasps=grasps, contact=c, tws=TWS, prepared=preps)
        args.update(kw)
        with pytest.raises(icr.InvalidOptionError, match="prepared|hulls"):
            icr.compute_icr_batch(obj, args.pop("grasps"), **args)
