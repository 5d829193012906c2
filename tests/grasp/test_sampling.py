"""Drawing grasps and handing their hulls on.

* ``gws.separated_from_origin`` never claims a force-closure grasp (Qhull's verdict).
* ``random_grasps`` (which skips Qhull for separated candidates) draws exactly the grasps of a
  plain loop that runs Qhull on every candidate; its hulls can be handed to
  ``compute_icr_batch(hulls=...)``, which then gives the same results and checks the hulls.
"""
from __future__ import annotations

from functools import lru_cache

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import icr_jax as icr
from icr_jax.grasp._gws import separated_from_origin
from icr_jax.grasp._wrenches import wrench_table

from conftest import icr_obj, model_path

SETTINGS = dict(derandomize=True, deadline=None, database=None, print_blob=True,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])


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
