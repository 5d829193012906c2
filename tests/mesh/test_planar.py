"""Planar objects (K = 3): construction, agreement with an independent 2-D implementation, and
the paper's Roa-Suarez finding on the ellipse (Krug et al. 2010, Sec. III-A, Fig. 4)."""
import jax

jax.config.update("jax_enable_x64", True)

import numpy as np  # noqa: E402
import pytest  # noqa: E402
from scipy.optimize import linprog  # noqa: E402
from scipy.spatial import ConvexHull  # noqa: E402

import icr_jax as icr  # noqa: E402
from icr_jax.errors import InvalidMeshError  # noqa: E402
from conftest import model_path  # noqa: E402

ROA_GRASP = [8, 22, 38, 52]   # bench/roa_ellipse.py: two fingers on each long side


# ----------------------------------------------------------------------------- an independent 2-D ICR

def ref_wrenches(points, normals, mu, centre, lam, F=1.0):
    """(S, M, 3) planar wrenches (f_x, f_y, tau_z / lam), written from scratch.

    The tangent is the normal turned clockwise (the opposite of the library's choice) and the
    edges come in the other order: the wrench *set* of a symmetric cone is the same.
    """
    n = np.asarray(normals, float)
    t = np.stack([n[:, 1], -n[:, 0]], axis=1)
    c, s = 1.0 / np.sqrt(1.0 + mu * mu), mu / np.sqrt(1.0 + mu * mu)
    forces = ([F * n] if centre else []) + [F * (c * n + s * t), F * (c * n - s * t)]
    out = []
    for f in forces:
        tau = points[:, 0] * f[:, 1] - points[:, 1] * f[:, 0]
        out.append(np.column_stack([f, tau / lam]))
    return np.stack(out, axis=1)


def ref_icr(points, normals, grasp, mu, centre=False, radius=1e-3, test="primitive", explore="connected"):
    """Independent contact regions of a planar grasp by the paper's definitions, brute force.

    Zones: for each GWS vertex (3-D Qhull of the grasp's wrenches), the facets containing it,
    shifted by the ball radius.  Primitive test: each zone holds some primitive wrench (<= 0).
    LP test: scipy linprog of Algorithm 2, pass iff z <= 1e-9.  Roa: one primitive wrench strictly
    inside the intersection of all the finger's zones.  Growth: BFS on the polygon ring.
    """
    points = np.asarray(points, float)
    S = len(points)
    lam = np.linalg.norm(points, axis=1).max()
    W = ref_wrenches(points, normals, mu, centre, lam)
    M = W.shape[1]
    G = W[list(grasp)].reshape(-1, 3)
    hull = ConvexHull(G)
    A, b = -hull.equations[:, :3], -hull.equations[:, 3]
    assert b.min() > 1e-10, "reference: not force closure"
    eps = np.full(len(b), radius)
    assert np.all(eps <= b)
    zones = [[] for _ in grasp]
    for v in hull.vertices:
        zones[v // M].append(np.flatnonzero((hull.simplices == v).any(axis=1)))

    def lp_ok(Gz):
        R, L = Gz.shape
        res = linprog(np.r_[np.zeros(L), 1.0], A_ub=np.hstack([Gz, -np.ones((R, 1))]), b_ub=np.zeros(R),
                      A_eq=np.r_[np.ones(L), 0.0][None], b_eq=[1.0], bounds=[(0, None)] * (L + 1), method="highs")
        assert res.status == 0
        return res.x[-1] <= 1e-9

    def qualifies(s, k):
        if test == "roa":
            rows = np.unique(np.concatenate(zones[k]))
            return bool(np.any((A[rows] @ W[s].T + eps[rows][:, None]).max(axis=0) < 0))
        for rows in zones[k]:
            Gz = A[rows] @ W[s].T + eps[rows][:, None]          # (R, M)
            if np.any(Gz.max(axis=0) <= 0):
                continue                                         # a primitive wrench is in the zone
            if test == "primitive" or np.any(Gz.min(axis=1) > 1e-9) or not lp_ok(Gz):
                return False                                     # (a facet no wrench reaches: LP fails)
        return True

    regions = []
    for k, seed in enumerate(grasp):
        if explore == "all":
            regions.append(sorted({seed} | {s for s in range(S) if qualifies(s, k)}))
            continue
        seen, todo, region = {seed}, [seed], {seed}
        while todo:
            u = todo.pop()
            for v in ((u - 1) % S, (u + 1) % S):
                if v not in seen:
                    seen.add(v)
                    if qualifies(v, k):
                        region.add(v)
                        todo.append(v)
        regions.append(sorted(region))
    return regions


def random_convex_polygon(seed=3, n_corners=10, per_edge=6):
    """A random convex polygon: ``n_corners`` corners at sorted random angles on a random rotated
    ellipse (so convex), each edge sampled with ``per_edge`` points; corner normals are bisectors.

    60 points, as the ellipse, so both share compiled kernels (shapes depend on S).
    """
    rng = np.random.default_rng(seed)
    ang = np.sort(rng.uniform(0, 2 * np.pi, n_corners))
    rot = rng.uniform(0, np.pi)
    R = np.array([[np.cos(rot), -np.sin(rot)], [np.sin(rot), np.cos(rot)]])
    corners = (np.column_stack([1.7 * np.cos(ang), 0.9 * np.sin(ang)]) @ R.T) + rng.normal(size=2) * 0.3
    K = len(corners)
    edge_n = []
    for i in range(K):
        d = corners[(i + 1) % K] - corners[i]
        edge_n.append(np.array([-d[1], d[0]]) / np.linalg.norm(d))   # left of a ccw edge: inward
    pts, nrm = [], []
    for i in range(K):
        bis = edge_n[i] + edge_n[i - 1]
        pts.append(corners[i])
        nrm.append(bis / np.linalg.norm(bis))
        for j in range(1, per_edge):
            pts.append(corners[i] + (corners[(i + 1) % K] - corners[i]) * j / per_edge)
            nrm.append(edge_n[i])
    return np.array(pts), np.array(nrm)


def fc_grasps(obj, mu, centre, count, n_fingers, seed):
    rng = np.random.default_rng(seed)
    W = icr.primitive_wrenches(obj, icr.Frictional(mu=mu, centre_wrench=centre))
    out = []
    while len(out) < count:
        g = np.sort(rng.choice(obj.num_points, n_fingers, replace=False))
        try:
            ok = icr.grasp_wrench_space(W[g]).insphere_radius > 2e-3
        except icr.ICRError:
            ok = False
        if ok:
            out.append([int(x) for x in g])
    return out


# ----------------------------------------------------------------------------- construction

def test_ellipse_geometry():
    obj = icr.ellipse(2.0, 1.0, 60)
    assert obj.dim == 2 and obj.wrench_dim == 3 and obj.num_points == 60
    assert obj.origin_kind == "mass" and np.allclose(obj.origin, 0)
    p, n = obj.points, obj.normals
    assert np.allclose(p[:, 0] ** 2 / 4 + p[:, 1] ** 2, 1)
    assert np.allclose(np.linalg.norm(n, axis=1), 1)
    assert np.all(np.einsum("ij,ij->i", n, -p) > 0)               # inward
    grad = np.column_stack([p[:, 0] / 4, p[:, 1]])                  # normal to the ellipse
    assert np.allclose(grad[:, 0] * n[:, 1] - grad[:, 1] * n[:, 0], 0, atol=1e-12)
    assert obj.lam == pytest.approx(2.0)
    assert obj.faces.shape == (60, 2)
    assert obj.neighbors(0).tolist() == [1, 59] and obj.neighbors(30).tolist() == [29, 31]
    with pytest.raises(InvalidMeshError):
        icr.ellipse(n=2)


def test_planar_object_centres_and_validation():
    sq = np.array([[0, 0], [2, 0], [2, 2], [0, 2]], float) + [3.0, 1.0]
    nrm = np.array([[1, 1], [-1, 1], [-1, -1], [1, -1]], float) / np.sqrt(2)
    o = icr.planar_object(sq, nrm, center="mass")
    assert o.origin_kind == "mass" and np.allclose(o.origin, [4, 2])
    assert np.allclose(o.file_points(), sq) and o.lam == pytest.approx(np.sqrt(2))
    assert icr.planar_object(sq, nrm).origin_kind == "file"
    assert icr.planar_object(sq, nrm, center="centroid").origin_kind == "centroid"
    c = icr.planar_object(sq, nrm, center=[3.0, 1.0])
    assert c.origin_kind == "custom" and np.allclose(c.points[0], 0)
    assert sorted(map(tuple, np.sort(o.faces, axis=1).tolist())) == [(0, 1), (0, 3), (1, 2), (2, 3)]
    with pytest.raises(InvalidMeshError):
        icr.planar_object(sq[:2], nrm[:2])
    with pytest.raises(InvalidMeshError):
        icr.planar_object(sq, nrm * 2)
    with pytest.raises(InvalidMeshError):
        icr.planar_object(np.c_[sq, np.zeros(4)], np.c_[nrm, np.zeros(4)])


def test_planar_wrenches_convention():
    """w = (f, (p x f)_z / lam); columns: optional centre F n, then F(n cos a -/+ t sin a)."""
    obj = icr.ellipse()
    mu = 0.4
    W = icr.primitive_wrenches(obj, icr.Frictional(mu=mu, centre_wrench=True, force=2.0))
    assert W.shape == (60, 3, 3)
    p, n = obj.points, obj.normals
    assert np.allclose(W[:, 0, :2], 2.0 * n)
    f = W[..., :2]
    assert np.allclose(np.linalg.norm(f, axis=-1), 2.0)
    # the edges make angle atan(mu) with the normal, one on each side
    cosang = np.einsum("smk,sk->sm", f[:, 1:], n) / 2.0
    assert np.allclose(cosang, 1 / np.sqrt(1 + mu * mu))
    assert np.allclose(f[:, 1] + f[:, 2], 2 * 2.0 / np.sqrt(1 + mu * mu) * n)
    tau = p[:, None, 0] * f[..., 1] - p[:, None, 1] * f[..., 0]
    assert np.allclose(W[..., 2], tau / obj.lam)
    # a force pushing +y at (a, 0) turns the object counter-clockwise: positive tau_z
    o = icr.planar_object(np.array([[1.0, 0], [0, 1], [-1, 0], [0, -1]]),
                          np.array([[0.0, 1], [0, -1], [0, -1], [1, 0]]))
    assert icr.primitive_wrenches(o, icr.Frictionless())[0, 0, 2] > 0


# ----------------------------------------------------------------------------- against the reference

ELLIPSE_CASES = [([8, 22, 38, 52], 0.1, False), ([8, 22, 38, 52], 0.3, False), ([0, 15, 30, 45], 0.5, False),
                 ([2, 17, 32, 47], 0.2, True), ([5, 25, 35, 55], 0.6, True), ([3, 27, 40, 51], 0.35, False)]


@pytest.mark.parametrize("test", ["primitive", pytest.param("lp", marks=pytest.mark.slow),
                                  pytest.param("roa", marks=pytest.mark.slow)])
def test_ellipse_matches_reference(test):
    obj = icr.ellipse()
    for grasp, mu, centre in ELLIPSE_CASES:
        contact = icr.Frictional(mu=mu, centre_wrench=centre)
        # "all" (dense kernels) for the 2-column cones of the primitive and LP tests: fewer compilations
        for explore in ("connected", "all") if not centre and test != "roa" else ("connected",):
            got = icr.compute_icr(obj, grasp, contact=contact, tws=icr.SphereTWS(1e-3), test=test, explore=explore)
            want = ref_icr(obj.points, obj.normals, grasp, mu, centre, 1e-3, test, explore)
            assert [r.tolist() for r in got.regions] == want, (grasp, mu, centre, test, explore)


@pytest.mark.parametrize("test", ["primitive", pytest.param("lp", marks=pytest.mark.slow),
                                  pytest.param("roa", marks=pytest.mark.slow)])
def test_random_polygon_matches_reference(test):
    pts, nrm = random_convex_polygon()
    obj = icr.planar_object(pts, nrm, center="mass")
    assert obj.num_points == 60
    cases = [(mu, centre, g) for mu, centre in [(0.2, False), (0.5, True)]
             for g in fc_grasps(obj, mu, centre, 2, 4, seed=7)]
    if test == "primitive":
        cases += [(0.5, False, g) for g in fc_grasps(obj, 0.5, False, 2, 3, seed=8)]   # 3 fingers
    for mu, centre, grasp in cases:
        contact = icr.Frictional(mu=mu, centre_wrench=centre)
        got = icr.compute_icr(obj, grasp, contact=contact, tws=icr.SphereTWS(1e-3), test=test)
        want = ref_icr(obj.points, obj.normals, grasp, mu, centre, 1e-3, test)
        assert [r.tolist() for r in got.regions] == want, (grasp, mu, centre, test)


@pytest.mark.slow
def test_strategies_agree_planar():
    obj = icr.ellipse()
    c = icr.Frictional(mu=0.3, centre_wrench=False)
    for test in ("primitive", "lp"):
        a = icr.compute_icr(obj, ROA_GRASP, contact=c, tws=icr.SphereTWS(1e-3), test=test, strategy="frontier")
        b = icr.compute_icr(obj, ROA_GRASP, contact=c, tws=icr.SphereTWS(1e-3), test=test, strategy="dense")
        assert [r.tolist() for r in a.regions] == [r.tolist() for r in b.regions]


def test_planar_discrete_tws_and_insphere():
    """K = 3 discrete and insphere TWS go through compute_icr (and agree with the containment rule)."""
    obj = icr.ellipse()
    c = icr.Frictional(mu=0.4, centre_wrench=False)
    ows = icr.ows_tws(obj, force=0.05)
    assert ows.wrenches.shape[1] == 3
    r = icr.compute_icr(obj, ROA_GRASP, contact=c, tws=ows)
    assert r.ok and np.all(r.sizes >= 1)
    r2 = icr.compute_icr(obj, ROA_GRASP, contact=c, tws=icr.InsphereTWS(0.5))
    assert r2.ok
    with pytest.raises(icr.TWSNotContainedError):
        icr.compute_icr(obj, ROA_GRASP, contact=c, tws=icr.ows_tws(obj, force=1.0))


# ----------------------------------------------------------------------------- the paper's finding

def test_roa_suarez_collapses_on_ellipse():
    """Sec. III-A: Roa-Suarez regions vanish for mu >= ~0.27; the primitive regions do not (the LP's:
    test_lp_regions_do_not_collapse_on_ellipse)."""
    obj = icr.ellipse()
    tws = icr.SphereTWS(1e-3)

    def sizes(mu, test):
        return icr.compute_icr(obj, ROA_GRASP, contact=icr.Frictional(mu=mu, centre_wrench=False),
                               tws=tws, test=test).sizes

    # mu = 0.1: Roa-Suarez is non-trivial (and here as large as ours)
    assert np.all(sizes(0.1, "roa") > 1)
    assert np.array_equal(sizes(0.1, "roa"), sizes(0.1, "primitive"))
    # mu = 0.6: only the seeds remain for Roa-Suarez; ours are large (the LP's too: below)
    roa, prim = sizes(0.6, "roa"), sizes(0.6, "primitive")
    assert np.all(roa == 1)
    assert np.all(prim > 5)
    # the transition: not collapsed at 0.27, collapsed at 0.28 (bisection: 0.2718)
    assert np.all(sizes(0.27, "roa") > 1) and np.all(sizes(0.28, "roa") == 1)
    # over the sweep, Roa-Suarez never beats the primitive test
    for mu in (0.15, 0.2, 0.25, 0.35, 0.45):
        assert np.all(sizes(mu, "roa") <= sizes(mu, "primitive"))


@pytest.mark.slow   # in the quick suite, the only test that would compile the ellipse's LP kernel
def test_lp_regions_do_not_collapse_on_ellipse():
    """At mu = 0.6, where the Roa-Suarez regions are only the seeds, the LP test's regions hold
    the primitive test's, which are large."""
    obj = icr.ellipse()
    c = icr.Frictional(mu=0.6, centre_wrench=False)
    prim, lp = (icr.compute_icr(obj, ROA_GRASP, contact=c, tws=icr.SphereTWS(1e-3), test=t)
                for t in ("primitive", "lp"))
    assert np.all(prim.sizes > 5)
    assert all(set(p.tolist()) <= set(q.tolist()) for p, q in zip(prim.regions, lp.regions))


def test_planar_conditions_record_the_two_edge_cone():
    """Results on a planar object say the cone had 2 edges (what was used), and what was asked for."""
    obj = icr.ellipse()
    res = icr.compute_icr(obj, [8, 22, 38, 52], contact=icr.Frictional(mu=0.5, edges=8),
                          tws=icr.SphereTWS(1e-3))
    assert res.conditions["contact"]["edges"] == 2
    assert res.conditions["contact"]["edges_requested"] == 8
    b = icr.compute_icr_batch(obj, [[8, 22, 38, 52]], contact=icr.Frictional(mu=0.5, edges=8),
                              tws=icr.SphereTWS(1e-3))
    assert b.conditions["contact"]["edges"] == 2
    cup = icr.compute_icr(icr.load_object(model_path("cup"), center=None), [573, 916, 1152, 1551])
    assert "edges_requested" not in cup.conditions["contact"]


def test_planar_objects_accept_two_edge_cones():
    """``Frictional(edges=2)`` is the planar cone itself: the same wrenches and regions as any other
    ``edges`` on a planar object; a 3-D object refuses it when its cone is built."""
    obj = icr.ellipse()
    two, eight = icr.Frictional(mu=0.5, edges=2), icr.Frictional(mu=0.5, edges=8)
    np.testing.assert_array_equal(icr.primitive_wrenches(obj, two), icr.primitive_wrenches(obj, eight))
    assert two.num_columns(2) == 3
    g, tws = [8, 22, 38, 52], icr.SphereTWS(1e-3)
    r2 = icr.compute_icr(obj, g, contact=two, tws=tws)
    r8 = icr.compute_icr(obj, g, contact=eight, tws=tws)
    assert r2.ok and r2.conditions["contact"]["edges"] == 2
    assert [sorted(r) for r in r2.regions] == [sorted(r) for r in r8.regions]
    cup = icr.load_object(model_path("cup"), center=None)
    with pytest.raises(icr.InvalidContactError, match=r"edges=2.*>= 3"):
        icr.primitive_wrenches(cup, two)
    with pytest.raises(icr.InvalidContactError, match=r"edges=2.*>= 3"):
        icr.compute_icr(cup, [573, 916, 1152, 1551], contact=icr.SoftFinger(mu=0.5, edges=2, mu_t=0.1))
