"""Unit tests of each core stage: mesh, cones, wrenches, GWS, zones, inclusion, growth, batch."""
from __future__ import annotations

import numpy as np
import pytest
import trimesh

import icr_jax as icr
from icr_jax.device import _inclusion as inclusion
from icr_jax.finish import _host as fhost
from icr_jax.grasp import _zones as zmod
from icr_jax.grasp._wrenches import rotations

from conftest import icr_obj, model_path


# ----------------------------------------------------------------------------- mesh

def test_file_normals_survive_loading():
    path = model_path("cup")
    vn = np.array([l.split()[1:4] for l in open(path) if l.startswith("vn ")], float)
    obj = icr.load_object(path, center=None)
    # cup.obj maps vertex i to normal i (f i//i)
    np.testing.assert_array_equal(obj.normals, vn)
    assert obj.num_points == 2911 and obj.faces.shape == (5822, 3)
    assert obj.origin_kind == "file" and np.all(obj.origin == 0)
    assert obj.lam == pytest.approx(np.linalg.norm(obj.points, axis=1).max())


def test_centre_options_move_points_not_normals():
    path = model_path("sphere")
    a = icr.load_object(path, center=None)
    b = icr.load_object(path, center="mass")
    c = icr.load_object(path, center="centroid")
    np.testing.assert_allclose(b.origin, [25, 25, 25], atol=0.05)   # sphere of radius 25 at (25,25,25)
    np.testing.assert_allclose(b.points + b.origin, a.points, atol=1e-12)
    np.testing.assert_allclose(c.origin, a.points.mean(0))
    np.testing.assert_array_equal(a.normals, b.normals)
    assert b.lam == pytest.approx(25, rel=1e-2) and a.lam > 60


def test_neighbour_lists_are_sorted_face_edges():
    obj = icr_obj("sphere")
    edges = set()
    for f in obj.faces:
        for i in range(3):
            for j in range(3):
                if i != j:
                    edges.add((int(f[i]), int(f[j])))
    for s in range(0, obj.num_points, 97):
        nb = obj.neighbors(s)
        assert list(nb) == sorted({t for (u, t) in edges if u == s})


def test_mesh_without_normals_gets_negated_trimesh_normals(tmp_path):
    m = trimesh.creation.icosphere(subdivisions=2)
    p = tmp_path / "ico.obj"
    with open(p, "w") as fh:
        for v in m.vertices:
            fh.write("v %.17g %.17g %.17g\n" % tuple(v))
        for f in m.faces + 1:
            fh.write("f %d %d %d\n" % tuple(f))
    obj = icr.load_object(p, center=None)
    np.testing.assert_allclose(obj.normals, -m.vertex_normals, atol=1e-9)
    # inward: normals point towards the centre
    assert np.all(np.einsum("ij,ij->i", obj.normals, obj.points) < 0)


@pytest.mark.parametrize("bad, match", [
    ("nan", "non-finite coordinate"),
    ("normal", "has length"),
    ("face", "outside"),
    ("unused", "used by no face"),
])
def test_invalid_meshes_are_named(bad, match):
    m = trimesh.creation.icosphere(subdivisions=1)
    pts, nrm, faces = m.vertices.copy(), -m.vertex_normals.copy(), m.faces.copy()
    if bad == "nan":
        pts[3, 1] = np.nan
    elif bad == "normal":
        nrm[5] *= 1.1
    elif bad == "face":
        faces[2, 0] = len(pts) + 4
    elif bad == "unused":
        pts = np.vstack([pts, [[0, 0, 2]]])
        nrm = np.vstack([nrm, [[0, 0, 1]]])
    with pytest.raises(icr.InvalidMeshError, match=match):
        icr.from_arrays(pts, nrm, faces)


# ----------------------------------------------------------------------------- cones and wrenches

def test_cone_columns_follow_design():
    c = icr.Frictional(mu=0.5, edges=4, force=2.0)
    cols = c.local_columns()
    assert cols.shape == (5, 4)
    np.testing.assert_allclose(cols[0], [0, 0, 2, 0])
    a = np.arctan(0.5)
    # first edge at theta = -pi: F(-sin a, 0, cos a)
    np.testing.assert_allclose(cols[1], [-2 * np.sin(a), 0, 2 * np.cos(a), 0], atol=1e-15)
    np.testing.assert_allclose(np.linalg.norm(cols[:, :3], axis=1), 2.0)
    assert icr.Frictional(0.5, 4, centre_wrench=False).local_columns().shape == (4, 4)
    s = icr.SoftFinger(mu=0.5, edges=4, mu_t=0.3, force=2.0).local_columns()
    np.testing.assert_allclose(s[-2:], [[0, 0, 2, 0.6], [0, 0, 2, -0.6]])
    np.testing.assert_allclose(icr.Frictionless(force=3.0).local_columns(), [[0, 0, 3, 0]])


@pytest.mark.parametrize("kw", [dict(mu=-0.1), dict(mu=0.5, edges=1), dict(mu=0.5, force=0.0),
                                dict(mu=float("nan"))])
def test_invalid_contacts(kw):
    with pytest.raises(icr.InvalidContactError):
        icr.Frictional(**kw)
    with pytest.raises(icr.InvalidContactError):
        icr.SoftFinger(mu=0.5, edges=4, mu_t=-1.0)


def test_rotations_take_z_to_normal():
    rng = np.random.default_rng(0)
    n = rng.normal(size=(50, 3))
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    n = np.vstack([n, [[0, 0, 1], [0, 0, -1], [1e-12, 0, 1]]])
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    R = rotations(n)
    np.testing.assert_allclose(R[:, :, 2], n, atol=1e-12)
    np.testing.assert_allclose(np.einsum("sji,sjk->sik", R, R), np.broadcast_to(np.eye(3), R.shape), atol=1e-12)
    np.testing.assert_array_equal(R[-2], np.diag([1.0, -1.0, -1.0]))
    np.testing.assert_array_equal(R[-3], np.eye(3))


def test_primitive_wrenches_by_hand():
    obj = icr_obj("cup")
    c = icr.SoftFinger(mu=0.4, edges=5, mu_t=0.2)
    W = icr.primitive_wrenches(obj, c)
    assert W.shape == (obj.num_points, 8, 6)
    for s in (0, 17, 2000):
        p = obj.points[s]
        n = rotations(obj.normals[s:s + 1])[0][:, 2]     # R z: the file normal to within 1e-6
        assert np.abs(n - obj.normals[s]).max() < 2e-6
        # the centre column is the normal force; torsion columns add +-mu_t F n
        np.testing.assert_allclose(W[s, 0, :3], n, atol=1e-12)
        np.testing.assert_allclose(W[s, 0, 3:], np.cross(p, n) / obj.lam, atol=1e-12)
        np.testing.assert_allclose(W[s, 6, 3:], (np.cross(p, n) + 0.2 * n) / obj.lam, atol=1e-12)
        # every edge makes angle atan(mu) with the normal
        cosang = W[s, 1:6, :3] @ n
        np.testing.assert_allclose(cosang, np.cos(np.arctan(0.4)), atol=1e-12)


# ----------------------------------------------------------------------------- GWS and zones

def _cup_grasp():
    return np.array([2282, 2231, 2674, 2152])   # the first grasp of shared/ref/icrcpp_cup.json


def test_gws_facets_and_incidence():
    obj = icr_obj("cup")
    W = icr.primitive_wrenches(obj, icr.Frictional(0.5, 8))
    gws = icr.grasp_wrench_space(W[_cup_grasp()])
    assert gws.qhull_options == "Q0 Qt" and gws.force_closure
    np.testing.assert_allclose(np.linalg.norm(gws.A, axis=1), 1.0, atol=1e-12)
    # every wrench is inside (a.w + b >= 0), every facet's simplex lies on it
    vals = gws.wrenches @ gws.A.T + gws.b
    assert vals.min() > -1e-12
    on = np.take_along_axis(vals.T, gws.simplices, axis=1)
    assert np.abs(on).max() < 1e-12
    assert gws.insphere_radius == pytest.approx(gws.b.min())


def test_bare_qhull_is_convexhull_without_volume():
    """gws.qhull_facets gives ConvexHull's facets exactly, for every option set the GWS tries
    (and through ConvexHull itself, its fallback, with bare=False)."""
    from scipy.spatial import ConvexHull, QhullError
    from icr_jax.grasp import _gws as gmod

    obj = icr_obj("cup")
    c = icr.Frictional(0.2, 8, centre_wrench=True)
    W = icr.primitive_wrenches(obj, c)
    # force-closure grasps, and plain random ones (at mu 0.2 most of those fail Q0)
    raw = np.random.default_rng(0).choice(obj.num_points, (12, 4))
    grasps = np.concatenate([icr.random_grasps(obj, c, 4, 12, seed=3), raw])
    seen = set()
    for bare in (True, False):
        for g in grasps:
            pts = np.asarray(W[g], np.float64).reshape(-1, 6)
            for opts in ("Q0", None, "QJ"):
                try:
                    ref = ConvexHull(pts, qhull_options=opts)
                except QhullError:
                    with pytest.raises(QhullError):
                        gmod.qhull_facets(pts, opts, bare=bare)
                    seen.add(("fail", opts))
                    continue
                simp, eq = gmod.qhull_facets(pts, opts, bare=bare)
                np.testing.assert_array_equal(simp, ref.simplices)
                np.testing.assert_array_equal(eq, ref.equations)
                seen.add(("ok", opts))
            h = icr.grasp_wrench_space(W[g])
            np.testing.assert_array_equal(h.vertices, np.unique(h.simplices))
    # the grasps exercise every option set, and Q0's failure (the fallbacks' reason to exist)
    assert {("ok", "Q0"), ("ok", None), ("ok", "QJ"), ("fail", "Q0")} <= seen


def test_zones_contain_their_vertex_and_pad_harmlessly():
    obj = icr_obj("cup")
    c = icr.Frictional(0.5, 8)
    W = icr.primitive_wrenches(obj, c)
    g = _cup_grasp()
    gws = icr.grasp_wrench_space(W[g])
    eps = np.full(gws.num_facets, 1e-3)
    z = zmod.search_zones(gws, eps, 4)
    M = c.num_columns()
    lists = zmod.zone_lists(gws, 4)
    for n in range(4):
        assert z.count[n] == len(lists[n]) <= M
        for k, (v, facets) in enumerate(lists[n]):
            assert v // M == n
            # the zone's facets are exactly those whose simplex holds v
            np.testing.assert_array_equal(facets, np.flatnonzero((gws.simplices == v).any(1)))
            real = z.facets[n, k] >= 0
            np.testing.assert_array_equal(np.sort(z.facets[n, k][real]), facets)
        assert np.all(z.e[n][z.facets[n] < 0] == zmod.PAD)
    # the seed itself passes all of its finger's zones (its own column is their vertex)
    for n in range(4):
        ok, _ = fhost.decide_host("primitive", z.A[n], z.e[n], W[g[n]], int(z.count[n]))
        assert ok


@pytest.mark.parametrize("H", [0, 1, 2, 3, 7, 8, 9, 255, 256, 257, 1151, 4097])
def test_scrambled_order_is_the_hash_sort_of_its_own_ids(H):
    # the cached power-of-two order filtered to ids < H must be exactly the sort of 0..H-1 by
    # the 32-bit multiplicative hash (the zones' row order, which the kernel's key rows rely on)
    direct = np.argsort((np.arange(H, dtype=np.uint64) * 2654435761) & 0xFFFFFFFF, kind="stable")
    got = zmod._scrambled(H)
    assert got.dtype.kind == "i"
    np.testing.assert_array_equal(got, direct)
    np.testing.assert_array_equal(np.sort(got), np.arange(H))


def test_degenerate_and_non_closure_grasps():
    obj = icr_obj("cup")
    W = icr.primitive_wrenches(obj, icr.Frictionless())
    with pytest.raises(icr.HullError, match="degenerate"):
        icr.grasp_wrench_space(W[[0, 1, 2, 3]])          # 4 wrenches cannot span 6-D
    with pytest.raises(icr.NotForceClosureError) as ei:
        icr.compute_icr(obj, [0, 1, 2, 3], contact=icr.Frictional(0.2, 6), tws=icr.SphereTWS(0.0))
    assert ei.value.insphere_radius <= 1e-10
    r = icr.compute_icr(obj, [0, 1, 2, 3], contact=icr.Frictional(0.2, 6), throw=False)
    assert r.status == icr.Status.NOT_FORCE_CLOSURE and r.num_points == 0


def test_tws_not_contained_reports_worst_facet():
    obj = icr_obj("cup")
    with pytest.raises(icr.TWSNotContainedError) as ei:
        icr.compute_icr(obj, _cup_grasp(), contact=icr.Frictional(0.2, 6), tws=icr.SphereTWS(10.0))
    assert ei.value.violation > 0 and ei.value.worst_facet >= 0


@pytest.mark.parametrize("grasp, match", [([0, 1, 2, 99999], "out of range"), ([0, 1, 1, 2], "repeated"),
                                          ([[0, 1], [2, 3]], "1-D"), ([0.5, 1, 2, 3], "integers"),
                                          ("0 1 2", "sequence")])
def test_invalid_grasps(grasp, match):
    with pytest.raises(icr.InvalidGraspError, match=match):
        icr.compute_icr(icr_obj("cup"), grasp)


def test_invalid_options():
    obj = icr_obj("cup")
    with pytest.raises(icr.InvalidOptionError):
        icr.compute_icr(obj, _cup_grasp(), test="lps")
    with pytest.raises(icr.InvalidOptionError):
        icr.compute_icr(obj, _cup_grasp(), explore="bfs")
    with pytest.raises(icr.InvalidTaskError):
        icr.SphereTWS(-1.0)
    with pytest.raises(icr.InvalidTaskError):
        icr.DiscreteTWS(np.zeros((3, 5)))


# ----------------------------------------------------------------------------- inclusion

def test_lp_certificates_agree_with_highs():
    """The device's certified LP decisions never contradict HiGHS (random zones and wrenches)."""
    import jax
    import jax.numpy as jnp
    decide_lp = jax.jit(lambda A, e, W, b: inclusion.decide("lp", A, e, W, b))
    rng = np.random.default_rng(1)
    R, M, K = 40, 9, 6
    agree = decided = 0
    for trial in range(60):
        A = rng.normal(size=(1, R, K))
        A /= np.linalg.norm(A, axis=-1, keepdims=True)
        e = rng.normal(scale=0.5, size=(1, R)) - 0.3
        W = rng.normal(scale=0.5, size=(M, K))
        G = A[0] @ W.T + e[0][:, None]
        truth = fhost.lp_value(G) <= inclusion.LP_THRESHOLD
        p, d = decide_lp(jnp.asarray(A), jnp.asarray(e), jnp.asarray(W[None]), 1e-12)
        if bool(d[0]):
            decided += 1
            agree += bool(p[0]) == truth
        host, _ = fhost.decide_host("lp", A, e, W, 1)
        assert host == truth
    assert agree == decided and decided > 20


# ----------------------------------------------------------------------------- growth

@pytest.mark.slow
def test_frontier_equals_dense():
    """The frontier and dense strategies give the same regions (the queue overflow and the
    re-allocation are tested in test_big.py, and through kernels.grow in test_kernels.py)."""
    obj = icr_obj("cup")
    c = icr.Frictional(0.5, 8)
    g = _cup_grasp()
    a = icr.compute_icr(obj, g, contact=c, strategy="frontier")
    b = icr.compute_icr(obj, g, contact=c, strategy="dense")
    for x, y in zip(a.regions, b.regions):
        np.testing.assert_array_equal(x, y)


@pytest.mark.slow
def test_connected_is_within_all_and_seeds_included():
    obj = icr_obj("Fish_5k")
    g = [1929, 910, 642, 1554]
    c = icr.Frictional(0.8, 6)
    con = icr.compute_icr(obj, g, contact=c, tws=icr.SphereTWS(1e-3))
    al = icr.compute_icr(obj, g, contact=c, tws=icr.SphereTWS(1e-3), explore="all")
    for n in range(4):
        assert g[n] in con.regions[n]
        assert set(con.regions[n]) <= set(al.regions[n])


# ----------------------------------------------------------------------------- batch

@pytest.mark.slow
def test_batch_equals_single_with_statuses():
    obj = icr_obj("cup")
    c = icr.Frictional(0.5, 8)
    good = icr.random_grasps(obj, c, 4, 6, seed=5)
    local = [0] + list(obj.neighbors(0)[:3])    # four neighbouring contacts: no force closure
    grasps = np.vstack([good[:3], [local], good[3:], [[0, 0, 1, 2]], [[0, 1, 2, 10 ** 6]]])
    for test in ("primitive", "lp"):
        b = icr.compute_icr_batch(obj, grasps, contact=c, test=test, batch_size=4)
        assert list(b.status) == [0, 0, 0, 1, 0, 0, 0, 4, 4]
        assert b.masks.shape == (9, 4, obj.num_points)
        for i in np.flatnonzero(b.status == 0):
            s = icr.compute_icr(obj, grasps[i], contact=c, test=test)
            for x, y in zip(s.regions, b.regions[i]):
                np.testing.assert_array_equal(x, y)
        assert b.sizes[3].sum() == 0 and "not force closure" in b.messages[3]


def test_batch_reports_hull_failures_with_compute_icr_message():
    """One-finger grasps span 3 of 6 wrench dimensions: every row is HULL_FAILED (through the
    thread pool: 8 rows), with the HullError message compute_icr raises."""
    obj = icr_obj("cup")
    c = icr.Frictional(0.5, 8)
    grasps = np.arange(8)[:, None] * 7
    b = icr.compute_icr_batch(obj, grasps, contact=c, threads=2)
    assert list(b.status) == [int(icr.Status.HULL_FAILED)] * 8
    with pytest.raises(icr.HullError) as exc:
        icr.compute_icr(obj, grasps[3], contact=c)
    assert b.messages[3] == str(exc.value) and "degenerate" in b.messages[3]
    assert not b.masks.any() and np.isnan(b.insphere_radius).all()


def test_random_grasps_deterministic_and_force_closure():
    obj = icr_obj("sphere")
    c = icr.Frictional(0.5, 6)
    a = icr.random_grasps(obj, c, 4, 5, seed=3)
    b = icr.random_grasps(obj, c, 4, 5, seed=3)
    np.testing.assert_array_equal(a, b)
    W = icr.primitive_wrenches(obj, c)
    for g in a:
        assert len(set(g)) == 4
        assert icr.grasp_wrench_space(W[g]).force_closure
    with pytest.raises(icr.ICRError, match="found only"):
        icr.random_grasps(obj, icr.Frictionless(), 2, 3, seed=0, max_tries=50)


def test_random_grasps_hull_memory_keeps_a_prefix():
    from icr_jax.grasp._sampling import hull_bytes as _hull_bytes
    obj = icr_obj("sphere")
    c = icr.Frictional(0.5, 6)
    g, hulls = icr.random_grasps(obj, c, 4, 6, seed=3, return_hulls=True)
    W = icr.primitive_wrenches(obj, c)
    for row, h in zip(g, hulls):   # each hull is the grasp's own
        np.testing.assert_array_equal(h.A, icr.grasp_wrench_space(W[row]).A)
    size = [_hull_bytes(h) for h in hulls]
    assert min(size) > 0
    for budget, kept in ((0, 0), (size[0], 1), (sum(size[:3]) + 1, 3), (sum(size), 6)):
        g2, h2 = icr.random_grasps(obj, c, 4, 6, seed=3, return_hulls=True, hull_memory=budget)
        np.testing.assert_array_equal(g2, g)           # the budget never changes the grasps
        assert [h is not None for h in h2] == [True] * kept + [False] * (6 - kept)
        assert all(np.array_equal(a.A, b.A) for a, b in zip(h2[:kept], hulls))
    # a prefix: once one hull does not fit, none after it is kept, even a smaller one
    g3, h3 = icr.random_grasps(obj, c, 4, 6, seed=3, return_hulls=True, hull_memory=size[0] + size[1] - 1)
    assert [h is not None for h in h3][1:] == [False] * 5
    for bad in (-1, 1.5, True, "1"):
        with pytest.raises(icr.InvalidOptionError, match="hull_memory"):
            icr.random_grasps(obj, c, 4, 2, seed=3, return_hulls=True, hull_memory=bad)
