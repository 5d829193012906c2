"""The mesh stage's refinement: the smooth and flat surface models, creases, grasp sites, the
resolution option, and regions on refined meshes (against tests/reference/oracle.py, and converging)."""
import warnings

import numpy as np
import pytest
import trimesh

import icr_jax as icr
import oracle as ref
from icr_jax.mesh._refinement import AUTO_CELLS, CREASE_ANGLE

CONTACT = icr.Frictional(0.5, 8)


def quiet(fn, *a, **k):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", icr.MeshWarning)
        return fn(*a, **k)


@pytest.fixture(scope="module")
def cyl8():
    return quiet(icr.from_trimesh, trimesh.creation.cylinder(radius=0.03, height=0.1, sections=8), center="mass")


def _angles(a, b):
    return np.degrees(np.arccos(np.clip(np.einsum("ij,ij->i", a, b), -1, 1)))


def test_smooth_normals_follow_the_cylinder_and_keep_its_rims(cyl8):
    r = icr.refine(cyl8, 0.004)
    P, N = r.points, r.normals
    S = cyl8.num_points
    np.testing.assert_array_equal(P[:S], cyl8.points)           # original ids, positions, normals kept
    np.testing.assert_array_equal(N[:S], cyl8.normals)
    side = np.abs(P[:, 2]) < 0.05 - 1e-9
    radial = np.zeros_like(P[side])
    radial[:, :2] = -P[side, :2] / np.linalg.norm(P[side, :2], axis=1, keepdims=True)
    # the blend of the rim's radial corner normals is radial everywhere on the side (the flat model is not)
    assert _angles(N[side], radial).max() < 1e-5
    cap = (np.abs(P[:, 2]) > 0.05 - 1e-9) & (np.linalg.norm(P[:, :2], axis=1) < 0.025)   # inside the rim's 8-gon
    assert np.allclose(N[cap], [[0, 0, -np.sign(z)] for z in P[cap, 2]])   # the 90 degree rim is a crease
    flat = icr.refine(cyl8, 0.004, surface="flat")
    np.testing.assert_array_equal(flat.points, r.points)
    assert _angles(flat.normals[side], radial).max() > 20          # a new vertex takes its face's normal
    # a crease angle above the rim's 90 degrees blends the rim too: caps tilt near it
    soft = icr.refine(cyl8, 0.004, crease_angle=120)
    near_rim = cap & (np.linalg.norm(P[:, :2], axis=1) > 0.02)
    assert _angles(soft.normals[near_rim], N[near_rim]).max() > 5


def test_a_new_vertex_on_a_crease_gets_the_mean_of_its_sides():
    box = quiet(icr.from_trimesh, trimesh.creation.box(extents=(0.2, 0.1, 0.15)), center="mass")
    r = icr.refine(box, 0.02)
    P, N = r.points, r.normals
    # midpoints of the edge between the +x and +y faces (x = 0.1, y = 0.05), away from the corners
    on = (np.abs(P[:, 0] - 0.1) < 1e-12) & (np.abs(P[:, 1] - 0.05) < 1e-12) & (np.abs(P[:, 2]) < 0.07)
    assert on.sum() >= 3
    np.testing.assert_allclose(N[on], np.tile([-1, -1, 0], (on.sum(), 1)) / np.sqrt(2), atol=1e-12)
    inner = (np.abs(P[:, 2] - 0.075) < 1e-12) & (np.abs(P[:, 0]) < 0.09) & (np.abs(P[:, 1]) < 0.04)
    np.testing.assert_allclose(N[inner], np.tile([0, 0, -1.0], (inner.sum(), 1)), atol=1e-12)


def test_grasp_sites_are_the_same_at_every_resolution(cyl8):
    a, b = icr.refine(cyl8, 0.004), icr.refine(cyl8, 0.002)
    np.testing.assert_array_equal(a.sites, b.sites)
    np.testing.assert_array_equal(a.points[a.sites], b.points[b.sites])
    np.testing.assert_array_equal(a.normals[a.sites], b.normals[b.sites])
    S = cyl8.num_points
    rim = np.flatnonzero(np.linalg.norm(cyl8.points[:, :2], axis=1) > 0.029)
    assert not np.isin(rim, a.sites).any()                      # on the rim crease: no finger
    assert np.isin(np.flatnonzero(np.linalg.norm(cyl8.points[:, :2], axis=1) < 1e-9), a.sites).all()
    assert (a.sites >= S).sum() > 0 and a.info["refined"]["sites"] == len(a.sites)
    flat = icr.refine(cyl8, 0.004, surface="flat")
    assert len(flat.sites) > len(a.sites)                       # flat: every original point is a site


def test_refine_rejects_bad_options(cyl8):
    for bad in (dict(max_edge=0.0), dict(max_edge=float("nan")), dict(max_edge=True),
                dict(max_edge=0.01, surface="round"), dict(max_edge=0.01, crease_angle=-1)):
        with pytest.raises(icr.InvalidOptionError):
            icr.refine(cyl8, **bad)


def test_load_object_resolution_is_the_command_lines_object(tmp_path, cyl8):
    p = tmp_path / "can.stl"
    trimesh.Trimesh(cyl8.file_points(), cyl8.faces).export(p)
    plain = quiet(icr.load_object, p)
    assert "refined" not in plain.info and plain.sites is None
    auto = quiet(icr.load_object, p, resolution="auto")
    h = np.sqrt(trimesh.Trimesh(plain.points, plain.faces).area / AUTO_CELLS)   # area by trimesh
    assert auto.info["refined"]["max_edge"] == pytest.approx(h)
    again = icr.refine(plain, h, crease_angle=CREASE_ANGLE)
    np.testing.assert_array_equal(auto.points, again.points)
    np.testing.assert_array_equal(auto.normals, again.normals)
    from icr_jax.cli import _main as cli
    same = quiet(cli.load_model, str(p), resolution="auto")
    np.testing.assert_array_equal(same.normals, auto.normals)
    with pytest.raises(icr.InvalidOptionError):
        quiet(icr.load_object, p, resolution="fine")
    with pytest.raises(icr.InvalidOptionError, match="surface"):      # the refine's own check, before reading
        icr.load_object(p, resolution="auto", surface="round")


def test_regions_on_the_refined_graph_equal_the_reference():
    """The refined object's regions equal tests/reference/oracle.py's on the same points, normals and
    graph: refining changes the object, not the algorithm."""
    m = trimesh.creation.uv_sphere(radius=0.04, count=[8, 8])
    obj = icr.refine(quiet(icr.from_trimesh, m, center="mass"), 0.006)
    grasp = icr.random_grasps(obj, CONTACT, n_fingers=4, count=1, seed=2, among=obj.sites)[0]
    res = icr.compute_icr(obj, grasp, contact=CONTACT)
    faces = [tuple(int(v) for v in f) for f in obj.faces]
    robj = ref.RefObject("sphere", obj.points, obj.normals, faces, ref.neighbour_lists(faces, obj.num_points),
                         np.zeros(3), obj.points, float(obj.lam))
    rr = ref.compute(robj, grasp.tolist(), ref.Contact("frictional", mu=0.5, edges=8), ref.TWS("insphere", 0.75))
    assert [sorted(r) for r in rr.regions] == [r.tolist() for r in res.regions]
    assert res.sizes.sum() > 40


@pytest.mark.slow
def test_areas_converge_on_halving_the_edge_length():
    """On a low UV sphere the smooth model's resolved regions change by far less than 15% when
    the edge halves, while the flat model's shrink (bench/convergence.py has the full figures)."""
    m = trimesh.creation.uv_sphere(radius=0.04, count=[8, 8])
    obj = quiet(icr.from_trimesh, m, center="mass")
    h = 0.003
    base = icr.refine(obj, h)
    grasps = icr.random_grasps(base, CONTACT, n_fingers=4, count=3, seed=1, among=base.sites)
    out = {}
    for surface in ("smooth", "flat"):
        a = []
        for e in (h, h / 2):
            b = icr.compute_icr_batch(icr.refine(obj, e, surface=surface), grasps, contact=CONTACT)
            a.append(icr.analysis.region_areas(b.obj, b.masks))
            if surface == "smooth":
                assert b.resolved.mean() >= 0.75
        out[surface] = a
    s1, s2 = out["smooth"]
    assert np.median(np.abs(s2 - s1) / s1) < 0.05
    f1, f2 = out["flat"]
    assert np.median(f2 / f1) < 0.8
