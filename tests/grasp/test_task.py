"""Task wrench spaces from the object (OWS_D, gravity, Minkowski sums) and the paper's Sec. IV-B
example (Krug et al. 2010: cup, primitive test, mu = 0.8, L = 8, F_G = 10, F_D = 0.6, F_grav = 1.5)."""
import time
import warnings

import jax

jax.config.update("jax_enable_x64", True)

import numpy as np  # noqa: E402
import pytest  # noqa: E402
import trimesh  # noqa: E402
from scipy.spatial import ConvexHull  # noqa: E402

import icr_jax as icr  # noqa: E402
from icr_jax.errors import InvalidTaskError  # noqa: E402
from icr_jax.grasp._task import best_containing_grasp, hull_vertices  # noqa: E402
from icr_jax.grasp._tws import epsilon  # noqa: E402

from conftest import model_path  # noqa: E402

# The Sec. IV-B grasp: best_containing_grasp(cup, contact, tws, candidates=1000, seed=0), i.e. among
# the first 1000 random 4-vertex grasps (seed 0) that are force closure and contain the TWS, the one
# with the largest margin min_h (b_h - eps_h); it is candidate 299 (100 of the 1000 contain the TWS).
CUP_GRASP = [652, 1322, 1925, 2743]
CUP_SIZES = [27, 33, 10, 3]          # our primitive-test regions (73 points; the paper's grasp: 52)


@pytest.fixture(scope="module")
def ellipsoid():
    m = trimesh.creation.icosphere(subdivisions=2)
    m.apply_scale([1.0, 0.7, 0.5])
    m.apply_translation([0.3, -0.2, 0.1])
    return icr.from_trimesh(m, center="mass", name="ellipsoid")


@pytest.fixture(scope="module")
def cup():
    return icr.load_object(model_path("cup"), center="mass")


@pytest.fixture(scope="module")
def cup_setup(cup):
    contact = icr.Frictional(mu=0.8, edges=8, force=10)
    return cup, contact, icr.ows_tws(cup, force=0.6, gravity=1.5, contact=contact)


def support(w, d):
    """max_t d . t for directions d (D, K) over wrenches w (T, K)."""
    return (np.asarray(w) @ np.asarray(d).T).max(axis=0)


def unit_dirs(K, n=400, seed=0):
    d = np.random.default_rng(seed).normal(size=(n, K))
    return d / np.linalg.norm(d, axis=1, keepdims=True)


def rowset(w, decimals=12):
    return sorted(map(tuple, np.round(np.asarray(w), decimals).tolist()))


# ----------------------------------------------------------------------------- OWS_D

def test_ows_definition_3d_and_planar(ellipsoid):
    FD, g = 0.6, 1.5
    t = icr.ows_tws(ellipsoid, force=FD, gravity=g, reduce=False)
    S = ellipsoid.num_points
    w = t.wrenches
    assert w.shape == (S + 1, 6) and np.all(w[0] == 0)
    n, p, lam = ellipsoid.normals, ellipsoid.points, ellipsoid.lam
    assert np.allclose(w[1:, :3], (1 + g / FD) * FD * n)
    assert np.allclose(w[1:, 3:], np.cross(p, FD * n) / lam)
    # a custom origin moves the torques only (lam stays obj.lam)
    o = np.array([0.1, 0.0, -0.05])
    with pytest.warns(UserWarning):
        t2 = icr.ows_tws(ellipsoid, force=FD, gravity=g, origin=o, reduce=False)
    assert np.allclose(t2.wrenches[1:, 3:], np.cross(p - o, FD * n) / lam)
    assert np.allclose(t2.wrenches[:, :3], w[:, :3])
    # planar: (c F n, (p x F n)_z / lam)
    e = icr.ellipse()
    tp = icr.ows_tws(e, force=0.5, reduce=False, include_zero=False).wrenches
    f = 0.5 * e.normals
    assert tp.shape == (60, 3)
    assert np.allclose(tp[:, :2], f)
    assert np.allclose(tp[:, 2], (e.points[:, 0] * f[:, 1] - e.points[:, 1] * f[:, 0]) / e.lam)


def test_ows_reduction_keeps_the_hull(ellipsoid):
    full = icr.ows_tws(ellipsoid, force=0.6, gravity=1.5, reduce=False).wrenches
    red = icr.ows_tws(ellipsoid, force=0.6, gravity=1.5).wrenches
    assert len(red) < len(full)
    assert rowset(red) == rowset(full[hull_vertices(full)])
    d = unit_dirs(6)
    assert np.allclose(support(red, d), support(full, d), rtol=0, atol=1e-14)
    # a closed surface: the zero wrench is interior, so reduction drops it
    assert not np.any(np.all(red == 0, axis=1))


@pytest.mark.slow
def test_discrete_eps_equals_bruteforce(ellipsoid):
    """eps of the reduced DiscreteTWS = brute-force max over every unreduced wrench, for real GWS
    facets and for random directions."""
    contact = icr.Frictional(mu=0.6, edges=6)
    full = icr.ows_tws(ellipsoid, force=0.05, gravity=0.1, reduce=False)
    red = icr.ows_tws(ellipsoid, force=0.05, gravity=0.1, reduce=True)
    g, margin, n_ok, _ = best_containing_grasp(ellipsoid, contact, full, candidates=60, seed=1)
    assert g is not None and margin > 0 and n_ok > 0
    W = icr.primitive_wrenches(ellipsoid, contact)
    gws = icr.grasp_wrench_space(W[g])
    brute = np.max(-(gws.A @ full.wrenches.T), axis=1)
    assert np.allclose(epsilon(red, gws.A, gws.b), brute, rtol=0, atol=1e-14)
    A = unit_dirs(6, seed=5)
    assert np.allclose(epsilon(red, A, np.ones(len(A))), np.max(-(A @ full.wrenches.T), axis=1), atol=1e-14)
    # and the ICR of the reduced and the unreduced task are the same
    r1 = icr.compute_icr(ellipsoid, g, contact=contact, tws=red)
    r2 = icr.compute_icr(ellipsoid, g, contact=contact, tws=full)
    assert [a.tolist() for a in r1.regions] == [b.tolist() for b in r2.regions]


@pytest.mark.parametrize("planar", [False, True])
def test_gravity_scaled_ows_contains_unscaled(ellipsoid, planar):
    obj = icr.ellipse() if planar else ellipsoid
    for FD, g in [(0.6, 1.5), (0.3, 3.0)]:
        scaled = icr.ows_tws(obj, force=FD, gravity=g).wrenches
        plain = icr.ows_tws(obj, force=FD, reduce=False).wrenches
        eq = ConvexHull(scaled).equations                    # n . x + c <= 0 inside
        assert np.max(plain @ eq[:, :-1].T + eq[:, -1]) <= 1e-12
        # ... and strictly larger (the force domain grew)
        assert np.max(scaled[:, : obj.dim], initial=0) > np.max(plain[:, : obj.dim], initial=0)


def test_ows_warnings(ellipsoid):
    file_origin = icr.from_trimesh(trimesh.creation.icosphere(subdivisions=1), center=None)
    with pytest.warns(UserWarning, match="centre of mass"):
        icr.ows_tws(file_origin, force=0.5, gravity=1.0)
    with pytest.warns(UserWarning, match="custom origin"):
        icr.ows_tws(ellipsoid, force=0.5, gravity=1.0, origin=np.zeros(3))
    with pytest.warns(UserWarning, match="F_D"):
        icr.ows_tws(ellipsoid, force=2.0, contact=icr.Frictional(mu=0.5, force=1.0))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        icr.ows_tws(ellipsoid, force=0.5, gravity=1.0, contact=icr.Frictional(mu=0.5, force=1.0))
        icr.ows_tws(file_origin, force=0.5)                  # no gravity: any origin is fine
        icr.ows_tws(icr.ellipse(), force=0.5, gravity=1.0)   # the ellipse's origin is its CoM


def test_ows_validation(ellipsoid):
    for bad in (0.0, -1.0, float("nan"), "1", True):
        with pytest.raises(InvalidTaskError):
            icr.ows_tws(ellipsoid, force=bad)
    with pytest.raises(InvalidTaskError):
        icr.ows_tws(ellipsoid, force=1.0, gravity=-0.1)
    with pytest.raises(InvalidTaskError):
        icr.ows_tws(ellipsoid, force=1.0, origin=np.zeros(2))
    with pytest.raises(InvalidTaskError):
        icr.ows_tws(ellipsoid, force=1.0, reduce="yes")


def test_degenerate_sets():
    rng = np.random.default_rng(0)
    assert hull_vertices(np.zeros((1, 6))).tolist() == [0]
    assert hull_vertices(np.ones((5, 6))).tolist() == [0]                 # all coincide
    line = np.outer(rng.uniform(-1, 1, 20), rng.normal(size=6)) + 0.5
    hv = hull_vertices(line)
    assert len(hv) == 2
    flat = rng.normal(size=(50, 2)) @ rng.normal(size=(2, 3))            # a plane in 3-D
    hv = hull_vertices(flat)
    planar_hull = ConvexHull((flat - flat.mean(0)) @ np.linalg.svd(flat - flat.mean(0))[2][:2].T)
    assert hv.tolist() == sorted(planar_hull.vertices.tolist())
    for P in (line, flat, rng.normal(size=(30, 3)) * [1, 1, 0] + [0, 0, 2]):
        d = unit_dirs(P.shape[1], 200, seed=3)
        assert np.allclose(support(P[hull_vertices(P)], d), support(P, d), atol=1e-12)


def test_flat_ows_sphere_about_centre():
    """A sphere about its centre: every torque is zero, the OWS is flat (rank 3 in 6-D)."""
    m = trimesh.creation.icosphere(subdivisions=2, radius=2.0)
    v = np.asarray(m.vertices)
    obj = icr.from_arrays(v, -v / np.linalg.norm(v, axis=1, keepdims=True), m.faces)   # exact radial normals
    full = icr.ows_tws(obj, force=1.0, reduce=False).wrenches
    assert np.abs(full[:, 3:]).max() < 1e-12
    red = icr.ows_tws(obj, force=1.0, reduce=True).wrenches
    assert 4 <= len(red) <= len(full)
    d = unit_dirs(6)
    assert np.allclose(support(red, d), support(full, d), atol=1e-12)
    # the same for a planar circle (rank 2 in 3-D)
    circle = icr.ellipse(1.0, 1.0, 24)
    c = icr.ows_tws(circle, force=1.0)
    assert np.abs(c.wrenches[:, 2]).max() < 1e-12 and len(c.wrenches) == 24


# ----------------------------------------------------------------------------- Minkowski sums

@pytest.mark.slow
def test_minkowski_with_zero_is_identity(ellipsoid):
    for obj in (ellipsoid, icr.ellipse()):
        t = icr.ows_tws(obj, force=0.6, gravity=1.5)
        zero = icr.DiscreteTWS(np.zeros((1, obj.wrench_dim)))
        for s in (icr.minkowski_tws(t, zero), icr.minkowski_tws(zero, t)):
            assert rowset(s.wrenches) == rowset(t.wrenches[hull_vertices(t.wrenches)])
        assert rowset(icr.minkowski_tws(t).wrenches) == rowset(t.wrenches)


def test_minkowski_support_functions_add():
    rng = np.random.default_rng(2)
    a, b, c = (rng.normal(size=(n, 6)) for n in (12, 10, 5))
    s = icr.minkowski_tws(a, icr.DiscreteTWS(b), c)
    d = unit_dirs(6, seed=4)
    assert np.allclose(support(s.wrenches, d), support(a, d) + support(b, d) + support(c, d), atol=1e-12)
    assert len(hull_vertices(s.wrenches)) == len(s.wrenches)            # reduced
    # eps of the sum = the sum of the eps (for any facets)
    A = unit_dirs(6, 50, seed=9)
    one = np.ones(len(A))
    ea = sum(epsilon(icr.DiscreteTWS(x), A, one) for x in (a, b, c))
    assert np.allclose(epsilon(s, A, one), ea, atol=1e-12)
    # a planar sum with the gravity-free OWS and a small box of torques
    e = icr.ellipse()
    box = np.array([[0, 0, -0.01], [0, 0, 0.01]])
    sp = icr.minkowski_tws(icr.ows_tws(e, force=0.2), box)
    d3 = unit_dirs(3, seed=1)
    assert np.allclose(support(sp.wrenches, d3), support(icr.ows_tws(e, force=0.2).wrenches, d3) + support(box, d3))


def test_minkowski_guard_and_validation():
    rng = np.random.default_rng(0)
    a, b = rng.normal(size=(100, 6)), rng.normal(size=(120, 6))
    with pytest.raises(InvalidTaskError, match="12000"):
        icr.minkowski_tws(a, b, max_wrenches=10_000, reduce=False)
    na, nb = len(hull_vertices(a)), len(hull_vertices(b))
    with pytest.raises(InvalidTaskError, match=str(na * nb)):
        icr.minkowski_tws(a, b, max_wrenches=na * nb - 1)
    with pytest.raises(InvalidTaskError):
        icr.minkowski_tws()
    with pytest.raises(InvalidTaskError):
        icr.minkowski_tws(a, rng.normal(size=(5, 3)))
    with pytest.raises(InvalidTaskError):
        icr.minkowski_tws(a, max_wrenches=0)


# ----------------------------------------------------------------------------- monotonicity

@pytest.mark.slow
def test_larger_tasks_never_give_larger_regions(cup_setup):
    cup, contact, _ = cup_setup
    tasks = [icr.ows_tws(cup, force=0.3, contact=contact),                 # nested: each contains
             icr.ows_tws(cup, force=0.6, contact=contact),                 # the one before
             icr.ows_tws(cup, force=0.6, gravity=1.5, contact=contact)]
    prev = None
    sizes = []
    for t in tasks:
        r = icr.compute_icr(cup, CUP_GRASP, contact=contact, tws=t, test="primitive")
        if prev is not None:
            assert all(np.isin(a, b).all() for a, b in zip(r.regions, prev.regions))
        prev = r
        sizes.append(r.num_points)
    assert sizes[0] > sizes[-1]

    e = icr.ellipse()
    c = icr.Frictional(mu=0.3, centre_wrench=False)
    for test in ("primitive", "lp"):
        prev, sizes = None, []
        b_min = icr.compute_icr(e, [8, 22, 38, 52], contact=c, tws=icr.SphereTWS(0.0)).insphere_radius
        for frac in (0.0, 0.2, 0.4, 0.6, 0.8, 0.95):
            r = icr.compute_icr(e, [8, 22, 38, 52], contact=c, tws=icr.SphereTWS(frac * b_min), test=test)
            if prev is not None:
                assert all(np.isin(a, b).all() for a, b in zip(r.regions, prev.regions))
            prev = r
            sizes.append(r.num_points)
        assert sizes[0] > sizes[-1]


# ----------------------------------------------------------------------------- the paper's example

def test_section_IVB_cup_example(cup_setup):
    cup, contact, tws = cup_setup
    assert cup.origin_kind == "mass"
    assert tws.wrenches.shape[1] == 6
    # the selection rule, checked on the first 300 candidates (the winner is candidate 299)
    g, margin, n_ok, idx = best_containing_grasp(cup, contact, tws, candidates=300, seed=0)
    assert g.tolist() == CUP_GRASP and idx == 299 and margin > 1.0 and n_ok > 0
    icr.compute_icr(cup, CUP_GRASP, contact=contact, tws=tws)            # compile
    t0 = time.perf_counter()
    r = icr.compute_icr(cup, CUP_GRASP, contact=contact, tws=tws, test="primitive")
    dt = time.perf_counter() - t0
    assert r.ok and r.force_closure
    assert r.sizes.tolist() == CUP_SIZES and r.num_points == 73
    assert all(s in reg for s, reg in zip(CUP_GRASP, r.regions))
    print(f"\nSec. IV-B: {r.num_points} ICR points (paper: 52) in {dt:.3f} s (paper: 0.41 s)")
    # without gravity the task is smaller and the regions larger
    r0 = icr.compute_icr(cup, CUP_GRASP, contact=contact, tws=icr.ows_tws(cup, force=0.6))
    assert all(np.isin(a, b).all() for a, b in zip(r.regions, r0.regions))
