"""Bad input: every failure of a public function is an ICRError subclass naming the offending value.

No raw IndexError, QhullError, FloatingPointError, TypeError or JAX tracer error escapes, and
batch mode never raises for one grasp (a Status per grasp instead).  Most cases fail before any
kernel runs, so the file is fast; the few that compute share one compiled kernel shape.
"""
from __future__ import annotations

import os

import numpy as np
import pytest
import trimesh

import icr_jax as icr
from icr_jax import data
from icr_jax.result import Status


@pytest.fixture(scope="module")
def sphere():
    m = trimesh.creation.icosphere(subdivisions=2)
    return np.asarray(m.vertices), -np.asarray(m.vertex_normals), np.asarray(m.faces)


@pytest.fixture(scope="module")
def cup():
    return data.cup()


def raises(cls, fn, *needles):
    """``fn()`` raises ``cls`` (an ICRError) whose message contains every needle."""
    with pytest.raises(icr.ICRError) as ei:
        fn()
    assert isinstance(ei.value, cls), f"{type(ei.value).__name__} is not {cls.__name__}: {ei.value}"
    assert isinstance(ei.value, ValueError)
    msg = str(ei.value)
    for n in needles:
        assert str(n) in msg, f"{n!r} not in message {msg!r}"
    return ei.value


# ----------------------------------------------------------------------------- arrays

def _mesh_case(kind, P, N, F):
    P, N, F = P.copy(), N.copy(), F.copy()
    if kind == "nonunit":
        N[7] *= 1.5
    elif kind == "zero_normal":
        N[7] = 0
    elif kind == "nan_coord":
        P[3, 1] = np.nan
    elif kind == "inf_coord":
        P[5, 0] = -np.inf
    elif kind == "nan_normal":
        N[9, 2] = np.nan
    elif kind == "no_faces":
        F = np.zeros((0, 3), int)
    elif kind == "missing_vertex":
        F = np.vstack([F, [[0, 1, len(P) + 4]]])
    elif kind == "negative_id":
        F = np.vstack([F, [[0, 1, -1]]])
    elif kind == "unreferenced":
        P = np.vstack([P, [[0.0, 0.0, 3.0]]])
        N = np.vstack([N, [[0.0, 0.0, 1.0]]])
    elif kind == "float_faces":
        F = F.astype(float)
        F[4, 1] += 0.5
    elif kind == "bool_faces":
        F = F.astype(bool)
    elif kind == "str_faces":
        F = F.astype(str)
    elif kind == "str_points":
        P = P.astype(str)
    elif kind == "bool_points":
        P = P > 0
    elif kind == "complex_points":
        P = P + 0j
    elif kind == "flat_faces":
        F = F.ravel()
    elif kind == "quad_faces":
        F = np.hstack([F, F[:, :1]])
    elif kind == "points_1d":
        P = P.ravel()
    elif kind == "normals_shape":
        N = N[:-1]
    elif kind == "ragged_points":
        P = [[0.0, 0.0, 0.0], [1.0, 1.0]]
    elif kind == "none_points":
        P = None
    elif kind == "none_normals":
        N = None
    elif kind == "at_origin":
        P = np.zeros_like(P)
    elif kind == "edge_faces":
        F = F[:, :2]
    return P, N, F


@pytest.mark.parametrize("kind, needles", [
    ("nonunit", ["vertex 7", "length 1.5"]),
    ("zero_normal", ["vertex 7", "length 0"]),
    ("nan_coord", ["vertex 3", "nan"]),
    ("inf_coord", ["vertex 5", "inf"]),
    ("nan_normal", ["vertex 9", "nan"]),
    ("no_faces", ["no faces"]),
    ("missing_vertex", ["face 320", "outside 0..161"]),
    ("negative_id", ["face 320", "-1"]),
    ("unreferenced", ["vertex 162", "used by no face"]),
    ("float_faces", ["faces", ".5 at (4, 1)"]),
    ("bool_faces", ["faces", "bool"]),
    ("str_faces", ["faces", "dtype <U"]),
    ("str_points", ["points", "dtype <U"]),
    ("bool_points", ["points", "bool"]),
    ("complex_points", ["points", "complex"]),
    ("flat_faces", ["faces", "(960,)"]),
    ("quad_faces", ["faces", "(320, 4)"]),
    ("points_1d", ["points", "(486,)"]),
    ("normals_shape", ["normals", "(161, 3)"]),
    ("ragged_points", ["points", "rectangular"]),
    ("none_points", ["points", "None"]),
    ("none_normals", ["normals"]),
    ("at_origin", ["coincide", "lambda"]),
    ("edge_faces", ["3-D points", "(320, 2)"]),     # a planar ring's edges on a 3-D surface
])
def test_from_arrays_names_the_problem(sphere, kind, needles):
    P, N, F = _mesh_case(kind, *sphere)
    raises(icr.InvalidMeshError, lambda: icr.from_arrays(P, N, F), *needles)


def test_from_arrays_accepts_integer_valued_float_faces_and_numpy_scalars(sphere):
    P, N, F = sphere
    a = icr.from_arrays(P, N, F.astype(np.float64))
    b = icr.from_arrays(P, N, F.astype(np.uint16))
    assert np.array_equal(a.faces, b.faces) and a.faces.dtype == np.int64


@pytest.mark.parametrize("center, needles", [
    ("middle", ["center", "'middle'"]),
    ([1.0, 2.0], ["(3,)", "[1.0, 2.0]"]),
    ([np.nan, 0.0, 0.0], ["finite", "nan"]),
    (["a", "b", "c"], ["center", "real numbers"]),
    ({}, ["center"]),
    (np.array([True, False, True]), ["center", "bool"]),   # not the point (1, 0, 1)
])
def test_bad_centres(sphere, center, needles):
    raises(icr.InvalidMeshError, lambda: icr.from_arrays(*sphere, center=center), *needles)


def test_huge_and_tiny_coordinates_build(sphere):
    P, N, F = sphere
    big = icr.from_arrays(P * 1e200, N, F)       # ||p||^2 overflows float64: lambda must not
    assert np.isfinite(big.lam) and big.lam == pytest.approx(1e200)
    tiny = icr.from_arrays(P * 1e-6 + 1e6, N, F, center="centroid")
    assert tiny.lam == pytest.approx(1e-6, rel=1e-3)     # (1e6 + 1e-6 keeps ~4 digits of the 1e-6)
    raises(icr.InvalidMeshError, lambda: icr.from_arrays(P * 1.5e308, N, F, center=[-1e308, 0.0, 0.0]),
           "overflow")


def test_from_trimesh_wrong_types(sphere):
    raises(icr.InvalidMeshError, lambda: icr.from_trimesh("cup.obj"), "Trimesh", "str")
    raises(icr.InvalidMeshError, lambda: icr.from_trimesh(trimesh.Scene()), "Scene", "dump")
    raises(icr.InvalidMeshError, lambda: icr.from_trimesh(trimesh.PointCloud(sphere[0])), "PointCloud")
    raises(icr.InvalidMeshError, lambda: icr.from_trimesh(trimesh.Trimesh()), "no vertices")
    m = trimesh.creation.icosphere(subdivisions=1)
    raises(icr.InvalidMeshError, lambda: icr.from_trimesh(m, inward_normals=np.ones((3, 3))), "(3, 3)")
    raises(icr.InvalidMeshError, lambda: icr.from_trimesh(m, inward_normals="up"), "'up'")
    m2 = trimesh.Trimesh(np.asarray(m.vertices), np.vstack([m.faces, [[0, 1, 500]]]), process=False)
    raises(icr.InvalidMeshError, lambda: icr.from_trimesh(m2, center=None), "outside")


# ----------------------------------------------------------------------------- files

def _obj_text(P, F, N=None):
    lines = [f"v {float(a)!r} {float(b)!r} {float(c)!r}" for a, b, c in P]
    if N is not None:
        lines += [f"vn {float(a)!r} {float(b)!r} {float(c)!r}" for a, b, c in N]
        lines += ["f " + " ".join(f"{i + 1}//{i + 1}" for i in f) for f in F]
    else:
        lines += ["f " + " ".join(str(i + 1) for i in f) for f in F]
    return "\n".join(lines) + "\n"


TRI = "v 0 0 0\nv 1 0 0\nv 0 1 0\n"


@pytest.mark.parametrize("name, content, needles", [
    ("empty.obj", "", ["no vertices", "empty.obj"]),
    ("empty.stl", b"", ["empty.stl"]),
    ("garbage.obj", os.urandom(4096), ["garbage.obj"]),
    ("garbage.stl", os.urandom(4096), ["garbage.stl"]),
    ("garbage.ply", os.urandom(4096), ["garbage.ply"]),
    ("garbage.bin", os.urandom(4096), ["garbage.bin"]),
    ("only_v.obj", TRI, ["no faces"]),
    ("bad_v.obj", "v 0 0 0\nv a 0 0\nv 0 1 0\nf 1 2 3\n", ["bad_v.obj:2", "'a 0 0'"]),
    ("short_v.obj", "v 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n", ["short_v.obj:1", "'0 0'"]),
    ("bad_vn.obj", TRI + "vn x 0 1\nf 1//1 2//1 3//1\n", ["bad_vn.obj:4", "'x 0 1'"]),
    ("short_vn.obj", TRI + "vn 0 1\nf 1//1 2//1 3//1\n", ["short_vn.obj:4", "'0 1'"]),
    ("missing_vertex.obj", TRI + "f 1 2 7\n", ["[1, 2, 7]", "outside 1..3"]),
    ("missing_vertex_vn.obj", TRI + "vn 0 0 1\nf 1//1 2//1 9//1\n", ["[1, 2, 9]", "outside 1..3"]),
    ("zero_index.obj", TRI + "f 0 1 2\n", ["zero_index.obj:4", "index 0", "start at 1"]),
    ("missing_normal.obj", TRI + "vn 0 0 1\nf 1//1 2//5 3//1\n", ["normal outside 1..1"]),
    ("two_vertex_face.obj", TRI + "f 1 2\n", ["two_vertex_face.obj:4", "3 vertices, got 2"]),
    ("bad_token.obj", TRI + "f 1 2 x\n", ["bad_token.obj:4", "'x'"]),
    ("nan.obj", "v nan 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n", ["vertex 0", "nan"]),
])
def test_bad_files(tmp_path, name, content, needles):
    p = tmp_path / name
    p.write_bytes(content if isinstance(content, bytes) else content.encode())
    raises(icr.InvalidMeshError, lambda: icr.load_object(p, center=None), *needles)


# what only the strict normals="file" path refuses ("auto" repairs these, with a warning; test_meshes.py)
@pytest.mark.parametrize("name, content, needles", [
    ("mixed_normals.obj", TRI + "vn 0 0 1\nf 1//1 2 3//1\n", ["no normal index"]),
    ("long_normal.obj", TRI + "vn 0 0 2\nf 1//1 2//1 3//1\n", ["vertex 0", "length 2"]),
    ("unused.obj", TRI + "v 5 5 5\nvn 0 0 1\nf 1//1 2//1 3//1\n", ["vertex 3", "used by no face"]),
    ("conflict.obj", TRI + "v 1 1 0\nvn 0 0 1\nvn 0 0 -1\nf 1//1 2//1 3//1\nf 2//2 4//1 3//1\n",
     ["vertex 1", "several different normals"]),
])
def test_bad_files_strict_normals(tmp_path, name, content, needles):
    p = tmp_path / name
    p.write_text(content)
    raises(icr.InvalidMeshError, lambda: icr.load_object(p, center=None, normals="file"), *needles)


def test_paths_that_are_not_files(tmp_path):
    raises(icr.InvalidMeshError, lambda: icr.load_object(tmp_path), "directory", str(tmp_path))
    (tmp_path / "folder.obj").mkdir()
    raises(icr.InvalidMeshError, lambda: icr.load_object(tmp_path / "folder.obj"), "directory")
    raises(icr.InvalidMeshError, lambda: icr.load_object(tmp_path / "absent.obj"), "no such", "absent.obj")
    raises(icr.InvalidMeshError, lambda: icr.load_object(None), "NoneType")
    raises(icr.InvalidMeshError, lambda: icr.load_object(42), "int", "42")


def test_file_without_normals_gets_negated_trimesh_normals(tmp_path, sphere):
    """Documented behaviour: no 'vn' lines -> trimesh's outward normals, negated."""
    P, N, F = sphere
    p = tmp_path / "novn.obj"
    p.write_text(_obj_text(P, F))
    obj = icr.load_object(p, center=None)
    m = trimesh.Trimesh(P, F, process=False)
    np.testing.assert_allclose(obj.normals, -m.vertex_normals, atol=1e-12)
    with_vn = tmp_path / "vn.obj"
    with_vn.write_text(_obj_text(P, F, N))
    np.testing.assert_array_equal(icr.load_object(with_vn, center=None).normals, N)


def test_load_object_inward_normals_validated(cup):
    path = data.path()
    raises(icr.InvalidMeshError, lambda: icr.load_object(path, inward_normals=np.ones(3)), "(3,)")
    raises(icr.InvalidMeshError, lambda: icr.load_object(path, inward_normals="in"), "'in'")
    raises(icr.InvalidMeshError, lambda: icr.load_object(path, inward_normals=2 * cup.normals), "length 2")


# ----------------------------------------------------------------------------- contact models and tasks

@pytest.mark.parametrize("make, needles", [
    (lambda: icr.Frictional(mu=-0.1), ["mu", "-0.1"]),
    (lambda: icr.Frictional(mu=float("nan")), ["mu", "nan"]),
    (lambda: icr.Frictional(mu=float("inf")), ["mu", "inf"]),
    (lambda: icr.Frictional(mu=np.float64("nan")), ["mu", "nan"]),
    (lambda: icr.Frictional(mu="0.5"), ["mu", "'0.5'"]),
    (lambda: icr.Frictional(mu=None), ["mu", "None"]),
    (lambda: icr.Frictional(mu=True), ["mu", "True"]),
    (lambda: icr.Frictional(mu=np.array([0.5])), ["mu", "array"]),
    (lambda: icr.Frictional(mu=0.5, edges=1), ["edges", "1", "2.."]),
    (lambda: icr.Frictional(mu=0.5, edges=0), ["edges", "0"]),
    (lambda: icr.Frictional(mu=0.5, edges=2).local_columns(3), ["edges=2", ">= 3"]),
    (lambda: icr.Frictional(mu=0.5, edges=4.0), ["edges", "4.0"]),
    (lambda: icr.Frictional(mu=0.5, edges=True), ["edges", "True"]),
    (lambda: icr.Frictional(mu=0.5, edges=10 ** 6), ["edges", "1000000"]),
    (lambda: icr.Frictional(mu=0.5, force=0.0), ["force", "0.0"]),
    (lambda: icr.Frictional(mu=0.5, force=-2), ["force", "-2"]),
    (lambda: icr.Frictionless(force=float("nan")), ["force", "nan"]),
    (lambda: icr.Frictionless(force="1"), ["force", "'1'"]),
    (lambda: icr.Frictional(mu=0.5, centre_wrench="yes"), ["centre_wrench", "'yes'"]),
    (lambda: icr.SoftFinger(mu=0.5, mu_t=-1.0), ["mu_t", "-1.0"]),
    (lambda: icr.SoftFinger(mu=0.5, mu_t=float("nan")), ["mu_t", "nan"]),
    (lambda: icr.SoftFinger(mu=0.5, edges=2, mu_t=0.1).num_columns(3), ["edges=2", ">= 3"]),
])
def test_bad_contacts(make, needles):
    raises(icr.InvalidContactError, make, *needles)


def test_numpy_numbers_are_accepted_and_normalised():
    c = icr.Frictional(mu=np.float32(0.5), edges=np.int64(6), force=np.float64(2.0), centre_wrench=np.bool_(True))
    assert c == icr.Frictional(mu=0.5, edges=6, force=2.0) and hash(c) == hash(icr.Frictional(0.5, 6, 2.0))
    assert type(c.mu) is float and type(c.edges) is int and type(c.centre_wrench) is bool
    import json
    json.dumps(c.describe())
    assert icr.SphereTWS(np.float32(0.25)).radius == 0.25
    assert icr.InsphereTWS(np.float64(0.5)) == icr.InsphereTWS(0.5)


@pytest.mark.parametrize("make, needles", [
    (lambda: icr.SphereTWS(-1e-3), ["radius", "-0.001"]),
    (lambda: icr.SphereTWS(float("nan")), ["radius", "nan"]),
    (lambda: icr.SphereTWS("big"), ["radius", "'big'"]),
    (lambda: icr.SphereTWS(True), ["radius", "True"]),
    (lambda: icr.InsphereTWS(1.5), ["scale", "1.5"]),
    (lambda: icr.InsphereTWS(-0.1), ["scale", "-0.1"]),
    (lambda: icr.InsphereTWS(float("nan")), ["scale", "nan"]),
    (lambda: icr.DiscreteTWS(np.full((3, 6), np.nan)), ["non-finite", "row 0"]),
    (lambda: icr.DiscreteTWS(np.vstack([np.zeros((2, 6)), [[0, 0, np.inf, 0, 0, 0]]])), ["non-finite", "row 2"]),
    (lambda: icr.DiscreteTWS(np.zeros(6)), ["(6,)"]),
    (lambda: icr.DiscreteTWS(np.zeros((0, 6))), ["(0, 6)"]),
    (lambda: icr.DiscreteTWS(np.zeros((3, 5))), ["(3, 5)"]),
    (lambda: icr.DiscreteTWS([[0.0] * 6, [0.0] * 5]), ["rectangular"]),
    (lambda: icr.DiscreteTWS([["a"] * 6]), ["dtype <U1"]),
    (lambda: icr.DiscreteTWS(np.zeros((3, 6), bool)), ["bool"]),
    (lambda: icr.DiscreteTWS(None), ["None"]),
])
def test_bad_tasks(make, needles):
    raises(icr.InvalidTaskError, make, *needles)


# ----------------------------------------------------------------------------- hulls

@pytest.fixture(scope="module")
def W(cup):
    return icr.primitive_wrenches(cup, icr.Frictional(mu=0.5, edges=8))


def test_degenerate_and_malformed_hulls(W):
    g = np.array(data.CUP_GRASP)
    raises(icr.HullError, lambda: icr.grasp_wrench_space(W[[5, 5, 5, 5]]), "spanning 3 of 6")    # repeated points
    raises(icr.HullError, lambda: icr.grasp_wrench_space(W[[5]]), "9 wrenches")
    raises(icr.HullError, lambda: icr.grasp_wrench_space(np.zeros((4, 9, 6))), "spanning 0 of 6")
    raises(icr.HullError, lambda: icr.grasp_wrench_space(np.zeros((0, 9, 6))), "0 wrenches")
    bad = W[g].copy()
    bad[2, 3, 4] = np.nan
    raises(icr.HullError, lambda: icr.grasp_wrench_space(bad), "non-finite")
    raises(icr.HullError, lambda: icr.grasp_wrench_space(W[g][0]), "(9, 6)")
    raises(icr.HullError, lambda: icr.grasp_wrench_space("wrenches"), "dtype <U")
    raises(icr.HullError, lambda: icr.grasp_wrench_space(W[g] * 1e300))   # Qhull's own failure, wrapped


def test_coplanar_contacts(cup):
    # frictionless contacts: 4 forces span at most a 4-D flat in 6-D
    raises(icr.HullError, lambda: icr.compute_icr(cup, data.CUP_GRASP, contact=icr.Frictionless()),
           "spanning", "coplanar")
    # mu = 0: every column is the normal force, the hull is flat
    raises(icr.HullError, lambda: icr.compute_icr(cup, data.CUP_GRASP, contact=icr.Frictional(mu=0.0)),
           "spanning 3 of 6")
    # four coplanar contacts with one normal (a flat patch): a full-dimensional hull, not force closure
    sq = trimesh.Trimesh([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]], [[0, 1, 2], [0, 2, 3]], process=False)
    flat = icr.from_arrays(sq.vertices, np.tile([0.0, 0.0, 1.0], (4, 1)), sq.faces, center=[0.5, 0.5, 0.0])
    raises(icr.NotForceClosureError, lambda: icr.compute_icr(flat, [0, 1, 2, 3]), "insphere radius")
    raises(icr.HullError, lambda: icr.compute_icr(flat, [0, 1, 2, 3], contact=icr.Frictionless()), "spanning")


# ----------------------------------------------------------------------------- compute_icr

NOT_FC = [10, 11, 12, 13]   # four neighbouring vertices on the cup's rim: not force closure


@pytest.mark.parametrize("grasp, needles", [
    ([573.5, 916, 1152, 1551], ["integers", "573.5"]),
    ([True, False, True, False], ["integers", "bool"]),
    (["573", "916", "1152", "1551"], ["integers", "'573'"]),
    ("573", ["'573'"]),
    ([[573, 916], [1152, 1551]], ["1-D", "(2, 2)"]),
    ([], ["(0,)"]),
    ([-1, 916, 1152, 1551], ["-1", "0..2910"]),
    ([573, 916, 1152, 2911], ["2911", "0..2910"]),
    ([573, 573, 1152, 1551], ["573", "repeated"]),
    (None, ["shape ()"]),
    ([[1, 2], [3]], ["[[1, 2], [3]]"]),
    ([np.nan, 1, 2, 3], ["nan"]),
    ([2 ** 70, 1, 2, 3], [str(2 ** 70)]),
    ([1j, 2, 3, 4], ["complex"]),
    (np.array([573, None, 1, 2], dtype=object), ["None"]),
    (np.array([2 ** 64 - 1, 1, 2, 3], dtype=np.uint64), [str(2 ** 64 - 1), "out of range"]),   # not "-1"
    ([1e30, 1, 2, 3], ["1e+30", "out of range"]),
    (np.array([True, False, True, False]), ["bool"]),
])
def test_bad_grasps(cup, grasp, needles):
    raises(icr.InvalidGraspError, lambda: icr.compute_icr(cup, grasp), *needles)


@pytest.mark.parametrize("ids, needles", [
    ([1.7], ["1.7"]), ([True, False], ["bool"]), (["3"], ["'3'"]), ([np.nan], ["nan"]),
    ([[1, 2], [3]], ["rectangular"]), ([10 ** 6], ["1000000", "out of range"]), ([-1], ["-1"]),
])
def test_vertex_id_conversions_refuse_what_is_not_an_id(cup, ids, needles):
    """to_file_ids and to_object_ids follow check_grasp's rule: nothing is cast silently."""
    for convert in (cup.to_file_ids, cup.to_object_ids):
        raises(icr.InvalidGraspError, lambda: convert(ids), *needles)
    np.testing.assert_array_equal(cup.to_object_ids(cup.to_file_ids([5.0, np.int32(7)])), [5, 7])


@pytest.mark.parametrize("kw, needles", [
    (dict(test="lps"), ["test", "'lps'"]),
    (dict(test=None), ["test", "None"]),
    (dict(explore="some"), ["explore", "'some'"]),
    (dict(strategy="fast"), ["strategy", "'fast'"]),
    (dict(dtype="int32"), ["dtype", "'int32'"]),
    (dict(dtype="no-such-type"), ["dtype", "'no-such-type'"]),
    (dict(dtype="float16"), ["dtype", "'float16'"]),
    (dict(chunk=0), ["chunk", "0"]),            # would never advance a queue: a hang, not an answer
    (dict(chunk=-3), ["chunk", "-3"]),
    (dict(chunk=2.5), ["chunk", "2.5"]),
])
def test_bad_options(cup, kw, needles):
    raises(icr.InvalidOptionError, lambda: icr.compute_icr(cup, data.CUP_GRASP, **kw), *needles)


def test_bad_objects_contacts_tasks(cup):
    raises(icr.InvalidMeshError, lambda: icr.compute_icr(None, data.CUP_GRASP), "GraspObject", "NoneType")
    raises(icr.InvalidMeshError, lambda: icr.compute_icr("cup", data.CUP_GRASP), "GraspObject", "str")
    raises(icr.InvalidContactError, lambda: icr.compute_icr(cup, data.CUP_GRASP, contact="frictional"),
           "'frictional'")
    raises(icr.InvalidTaskError, lambda: icr.compute_icr(cup, data.CUP_GRASP, tws=0.1), "0.1")
    raises(icr.InvalidTaskError, lambda: icr.compute_icr(cup, data.CUP_GRASP, tws=icr.DiscreteTWS(np.zeros((2, 3)))),
           "3 entries", "6")


def test_not_force_closure_reports_the_insphere_radius(cup, W):
    r = icr.grasp_wrench_space(W[NOT_FC]).insphere_radius
    assert r < 0
    e = raises(icr.NotForceClosureError, lambda: icr.compute_icr(cup, NOT_FC), "not force closure",
               "insphere radius", f"{r:.6g}", str(NOT_FC))
    assert e.insphere_radius == pytest.approx(r)
    res = icr.compute_icr(cup, NOT_FC, throw=False)
    assert res.status == Status.NOT_FORCE_CLOSURE and f"{r:.6g}" in res.message
    assert res.num_points == 0 and res.insphere_radius == pytest.approx(r)


def test_tws_not_contained_reports_the_worst_facet(cup, W):
    gws = icr.grasp_wrench_space(W[list(data.CUP_GRASP)])
    for tws, eps in [(icr.SphereTWS(0.2), np.full(gws.num_facets, 0.2)),
                     (icr.DiscreteTWS(np.eye(6) * 0.3), (-(gws.A @ (np.eye(6) * 0.3).T)).max(axis=1))]:
        viol = eps - gws.b
        h = int(np.argmax(viol))
        e = raises(icr.TWSNotContainedError, lambda: icr.compute_icr(cup, data.CUP_GRASP, tws=tws),
                   f"facet {h}", f"{viol[h]:.6g}", "not inside")
        assert e.worst_facet == h and e.violation == pytest.approx(viol[h])


# ----------------------------------------------------------------------------- batch mode

def test_batch_reports_a_status_per_grasp_and_never_raises(cup):
    rows = [list(data.CUP_GRASP), NOT_FC, [5, 5, 6, 7], [0, 1, 2, 2911], [0.5, 1, 2, 3], [-4, 1, 2, 3]]
    b = icr.compute_icr_batch(cup, rows)
    assert b.status.tolist() == [Status.OK, Status.NOT_FORCE_CLOSURE, Status.INVALID_GRASP,
                                 Status.INVALID_GRASP, Status.INVALID_GRASP, Status.INVALID_GRASP]
    assert "insphere radius" in b.messages[1] and "repeated" in b.messages[2]
    assert "2911" in b.messages[3] and "0.5" in b.messages[4] and "-4" in b.messages[5]
    assert b.sizes[0].tolist() == icr.compute_icr(cup, data.CUP_GRASP).sizes.tolist()
    assert not b.masks[1:].any() and (b.sizes[1:] == 0).all()
    # string / bool / nan rows: INVALID_GRASP, not an exception
    for bad in (["a", "b", "c", "d"], [True, False, True, False], [np.nan, 1, 2, 3], [2 ** 70, 1, 2, 3]):
        assert icr.compute_icr_batch(cup, [bad]).status.tolist() == [Status.INVALID_GRASP]
    big = icr.compute_icr_batch(cup, [list(data.CUP_GRASP), NOT_FC], tws=icr.SphereTWS(0.2))
    assert big.status.tolist() == [Status.TWS_NOT_CONTAINED, Status.NOT_FORCE_CLOSURE]
    assert "facet" in big.messages[0]
    with pytest.raises(icr.NotForceClosureError):
        icr.compute_icr_batch(cup, [NOT_FC], throw=True)
    with pytest.raises(icr.ICRError, match="insphere radius"):
        icr.compute_icr_batch(cup, [NOT_FC]).result(0, throw=True)


def test_batch_row_checks_at_once_match_check_grasp(cup):
    """Integer rows are checked for all rows at once (preparation._rows_ok); every row gets the verdict
    and message check_grasp gives it alone, with and without hulls."""
    from hypothesis import given, settings, strategies as st
    from icr_jax.engine import _preparation as batch
    from icr_jax.engine import _preparation as preparation
    from icr_jax.grasp._prepare import check_grasp

    S = cup.num_points

    @settings(max_examples=200, deadline=None)
    @given(st.lists(st.lists(st.integers(-3, S + 2) | st.sampled_from([0, 1, S - 1]), min_size=4, max_size=4),
                    min_size=1, max_size=6))
    def prop(rows):
        g = np.array(rows, np.int64)
        want = []
        for r in g:
            try:
                check_grasp(cup, r)
                want.append(True)
            except icr.InvalidGraspError:
                want.append(False)
        assert preparation._rows_ok(cup, g).tolist() == want

    prop()
    assert preparation._rows_ok(cup, np.array([[0.0, 1, 2, 3]])) is None     # floats: check_grasp's own path
    rows = np.array([list(data.CUP_GRASP), [5, 5, 6, 7], [0, 1, 2, S], [-4, 1, 2, 3]], np.int32)
    W = icr.primitive_wrenches(cup, icr.Frictional(0.5, 8))
    hull = icr.grasp_wrench_space(W[list(data.CUP_GRASP)])
    for hulls in (None, [hull, None, None, None]):
        b = icr.compute_icr_batch(cup, rows, hulls=hulls)
        assert b.status.tolist() == [Status.OK] + [Status.INVALID_GRASP] * 3
        assert "repeated" in b.messages[1] and str(S) in b.messages[2] and "-4" in b.messages[3]
        assert b.grasps.dtype == np.int64 and b.grasps[0].tolist() == list(data.CUP_GRASP)
    preps = batch.prepare_batch(cup, rows, icr.Frictional(0.5, 8), icr.InsphereTWS(0.75))
    assert preps[0].grasp.base is None or preps[0].grasp.base is not rows    # a copy, not a view
    rows[0, 0] = 7
    assert preps[0].grasp.tolist() == list(data.CUP_GRASP)


@pytest.mark.parametrize("grasps, kw, cls, needles", [
    ([[1, 2, 3, 4], [1, 2]], {}, icr.InvalidGraspError, ["equal length"]),
    ([1, 2, 3, 4], {}, icr.InvalidGraspError, ["(4,)"]),
    (np.zeros((0, 0), int), {}, icr.InvalidGraspError, ["(0, 0)"]),
    (np.zeros((1, 2, 4), int), {}, icr.InvalidGraspError, ["(1, 2, 4)"]),
    ([[1, 2, 3, 4]], dict(batch_size=0), icr.InvalidOptionError, ["batch_size", "0"]),
    ([[1, 2, 3, 4]], dict(lanes=0), icr.InvalidOptionError, ["lanes", "0"]),
    ([[1, 2, 3, 4]], dict(chunk=0), icr.InvalidOptionError, ["chunk", "0"]),
    ([[1, 2, 3, 4]], dict(test="x"), icr.InvalidOptionError, ["'x'"]),
    ([[1, 2, 3, 4]], dict(dtype="junk"), icr.InvalidOptionError, ["'junk'"]),
])
def test_batch_call_errors(cup, grasps, kw, cls, needles):
    """Errors of the call itself (not of one grasp) still raise, as ICRErrors."""
    raises(cls, lambda: icr.compute_icr_batch(cup, grasps, **kw), *needles)


@pytest.mark.parametrize("test", ["primitive", "lp"])
def test_empty_batch_gives_an_empty_result(cup, test):
    """What random_grasps(count=0) returns is a batch of no grasps, not an error; the functional
    core, whose capacities come from the grasps, says why it needs one."""
    from icr_jax.kernels import _functional as kernels
    b = icr.compute_icr_batch(cup, icr.random_grasps(cup, count=0), test=test)
    assert len(b) == 0 and b.masks.shape == (0, 4, cup.num_points) and b.sizes.shape == (0, 4)
    assert b.regions == () and b.messages == () and b.num_points.shape == (0,)
    raises(icr.InvalidGraspError, lambda: kernels.prepare(cup, np.zeros((0, 4), int), test=test),
           "at least one grasp")


@pytest.mark.parametrize("kw, cls, needles", [
    (dict(count=-1), icr.InvalidGraspError, ["count", "-1"]),
    (dict(count=1.5), icr.InvalidGraspError, ["count", "1.5"]),
    (dict(n_fingers=0), icr.InvalidGraspError, ["n_fingers", "0"]),
    (dict(n_fingers=10 ** 6), icr.InvalidGraspError, ["n_fingers", "1000000"]),
    (dict(n_fingers=True), icr.InvalidGraspError, ["n_fingers", "True"]),   # a bool is not a count
    (dict(count=np.bool_(True)), icr.InvalidGraspError, ["count", "True"]),
    (dict(hull_memory=True), icr.InvalidOptionError, ["hull_memory", "True"]),
    (dict(seed="x"), icr.InvalidOptionError, ["seed", "'x'"]),
    (dict(seed=-1), icr.InvalidOptionError, ["seed", "-1"]),
    (dict(seed=1.5), icr.InvalidOptionError, ["seed", "1.5"]),
    (dict(contact="frictional"), icr.InvalidContactError, ["'frictional'"]),
    (dict(tws="ball"), icr.InvalidTaskError, ["'ball'"]),
    (dict(contact=icr.Frictionless(), max_tries=40), icr.ICRError, ["found only 0 of 1", "40"]),
])
def test_random_grasps_errors(cup, kw, cls, needles):
    raises(cls, lambda: icr.random_grasps(cup, **kw), *needles)


@pytest.mark.parametrize("make, cls, needles", [
    (lambda: icr.Frictional(mu=0.5, edges=True), icr.InvalidContactError, ["edges", "2..", "True"]),
    (lambda: icr.Frictional(mu=0.5, edges=6.0), icr.InvalidContactError, ["edges", "6.0"]),
    (lambda: icr.Method(batch_size=np.bool_(True)), icr.InvalidOptionError, ["batch_size", "True"]),
    (lambda: icr.Method(lanes=2.0), icr.InvalidOptionError, ["lanes", "2.0"]),
    (lambda: icr.ellipse(2.0, 1.0, n=2), icr.InvalidMeshError, ["n", ">= 3", "2"]),
    (lambda: icr.EngineCache(maxsize=0), icr.InvalidOptionError, ["maxsize", "0"]),
])
def test_integer_arguments_refuse_bools_floats_and_small_values(make, cls, needles):
    raises(cls, make, *needles)


def test_integer_arguments_accept_numpy_integers():
    c = icr.Frictional(mu=0.5, edges=np.int64(6))
    assert c.edges == 6 and type(c.edges) is int
    assert icr.random_grasps(data.cup(), n_fingers=np.int32(4), count=np.int64(1)).shape == (1, 4)


@pytest.mark.parametrize("kw, needles", [
    (dict(max_tries=0.5), ["max_tries", "0.5"]), (dict(max_tries=True), ["max_tries", "True"]),
    (dict(max_tries=-5), ["max_tries", "-5"]), (dict(min_radius="x"), ["min_radius", "'x'"]),
    (dict(min_radius=float("nan")), ["min_radius", "nan"]),
])
def test_random_grasps_tries_and_radius(cup, kw, needles):
    raises(icr.InvalidOptionError, lambda: icr.random_grasps(cup, **kw), *needles)


def test_random_grasps_min_radius_minus_infinity_keeps_every_hull(cup):
    g = icr.random_grasps(cup, count=3, seed=4, min_radius=-np.inf)
    assert g.shape == (3, 4)


def test_real_parameters_take_numpy_and_jax_scalars():
    import jax.numpy as jnp
    for mu in (np.float32(0.5), np.array(0.5), jnp.float32(0.5)):
        assert icr.Frictional(mu=mu, edges=6).mu == 0.5
    assert icr.SphereTWS(np.array(1e-3)).radius == pytest.approx(1e-3)
    raises(icr.InvalidContactError, lambda: icr.Frictional(mu=np.array([0.5])), "mu")
    raises(icr.InvalidTaskError, lambda: icr.InsphereTWS(np.bool_(True)), "scale")
    raises(icr.InvalidContactError, lambda: icr.Frictional(mu=0.5, edges=np.timedelta64(6, "s")), "edges")
    assert icr.Frictional(mu=0.5, edges=np.array(6)).edges == 6


def test_call_options_of_the_wrong_kind(cup):
    from icr_jax.engine._preparation import prepare_batch
    g = [list(data.CUP_GRASP)]
    raises(icr.InvalidOptionError, lambda: icr.compute_icr(cup, g[0], engines={}), "EngineCache", "dict")
    raises(icr.InvalidOptionError, lambda: icr.compute_icr_batch(cup, g, throw="no"), "throw", "'no'")
    raises(icr.InvalidOptionError, lambda: icr.EngineCache(buffer_bytes="x"), "buffer_bytes")
    raises(icr.InvalidContactError, lambda: prepare_batch(cup, g, 0.5, icr.InsphereTWS()), "0.5")
    b = icr.compute_icr_batch(cup, g)
    import jax.numpy as jnp
    for i in (-1, np.int32(0), np.array(0), jnp.int32(0)):   # what indexing takes, bools apart
        assert b.result(i).grasp.tolist() == g[0]
    raises(icr.InvalidOptionError, lambda: b.result(0, throw="no"), "throw", "'no'")
    assert b.result(0, throw=np.array(True)).ok and b.result(0, throw=jnp.array(False)).ok
    for i in (True, 1.0, 1, -2):
        raises(icr.InvalidOptionError, lambda: b.result(i), "i must be an integer in -1..0")


def test_random_grasps_bad_object():
    raises(icr.InvalidMeshError, lambda: icr.random_grasps(None), "NoneType")
    raises(icr.InvalidMeshError, lambda: icr.random_grasps("cup"), "str")


# ----------------------------------------------------------------------------- task / planar helpers

def test_task_and_planar_errors(cup):
    raises(icr.InvalidTaskError, lambda: icr.ows_tws(cup, force=-1.0), "force", "-1")
    raises(icr.InvalidTaskError, lambda: icr.ows_tws(cup, force=float("nan")), "nan")
    raises(icr.InvalidTaskError, lambda: icr.minkowski_tws(), "at least one")
    raises(icr.InvalidTaskError, lambda: icr.minkowski_tws(np.zeros((3, 5))), "(3, 5)")
    raises(icr.InvalidMeshError, lambda: icr.ellipse(a=-1.0), "a=-1")
    raises(icr.InvalidMeshError, lambda: icr.ellipse(n=2), "n", "2")
    raises(icr.InvalidMeshError, lambda: icr.planar_object(np.zeros((3, 3)), np.zeros((3, 3))), "(3, 3)")
    el = icr.ellipse()
    raises(icr.InvalidContactError, lambda: icr.compute_icr(el, [0, 20, 40], contact=icr.SoftFinger(mu=0.5, mu_t=0.1)),
           "3-D")
    raises(icr.InvalidTaskError, lambda: icr.compute_icr(el, [0, 20, 40], tws=icr.DiscreteTWS(np.zeros((2, 6)))),
           "6 entries", "3")


def test_error_hierarchy():
    for cls in (icr.InvalidMeshError, icr.InvalidGraspError, icr.InvalidContactError, icr.InvalidTaskError,
                icr.InvalidOptionError, icr.NotForceClosureError, icr.TWSNotContainedError, icr.HullError,
                icr.CapacityError):
        assert issubclass(cls, icr.ICRError) and issubclass(cls, ValueError)


def test_soft_finger_needs_its_torsion_coefficient():
    # no silent default: mu_t = 0 would make the torsion columns copies of the centre column
    with pytest.raises(TypeError, match="mu_t"):
        icr.SoftFinger(mu=0.5, edges=6)
    assert icr.SoftFinger(mu=0.5, edges=6, mu_t=0.0).num_columns(3) == 9
