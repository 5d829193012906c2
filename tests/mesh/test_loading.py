"""Meshes as users have them: every trap generated here with trimesh, loaded, and checked against
the same surface given cleanly through ``from_arrays`` (ids matched by position).

Traps: seams with per-corner normals, STL soups (binary, ASCII), 5-digit normals, outward
normals, unreferenced vertices, zero-area and repeated faces, several bodies, open surfaces,
PLY / OFF / GLB / GLTF round trips; and bad files.
"""
from __future__ import annotations

import warnings

import numpy as np
import pytest
import trimesh
from scipy.spatial import cKDTree

import icr_jax as icr
from icr_jax import data
from icr_jax.mesh import _welding as welding
from icr_jax.mesh._object import MeshWarning

import oracle as ref

CONTACT = icr.Frictional(mu=0.5, edges=8)
TWS = icr.InsphereTWS(0.75)


@pytest.fixture(scope="module")
def cup():
    """The clean cup: file points (S, 3), inward file normals (S, 3), faces (F, 3)."""
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        o = icr.load_object(data.path(), center=None, normals="file")
    return o.file_points(), o.normals, o.faces


@pytest.fixture(scope="module")
def clean_regions(cup):
    P, N, F = cup
    return regions_by_position(icr.from_arrays(P, N, F), data.CUP_GRASP)


def regions_by_position(obj, grasp_positions_or_ids, ids_of=None):
    """Regions as sets of rounded positions (so that any numbering compares)."""
    g = np.asarray(grasp_positions_or_ids)
    if g.ndim == 2:   # positions -> this object's ids
        g = cKDTree(obj.file_points()).query(g)[1]
    res = icr.compute_icr(obj, g, contact=CONTACT, tws=TWS, throw=False)
    assert res.ok, res.message
    P = obj.file_points()
    return [frozenset(map(tuple, np.round(P[r], 6))) for r in res.regions]


def write_obj(path, P, F, vn=None, corner=None, nfmt="%.17g"):
    lines = ["v %.17g %.17g %.17g" % tuple(p) for p in P]
    if vn is not None:
        lines += [("vn " + " ".join([nfmt] * 3)) % tuple(n) for n in vn]
        lines += ["f " + " ".join(f"{a + 1}//{b + 1}" for a, b in zip(f, c)) for f, c in zip(F, corner)]
    else:
        lines += ["f %d %d %d" % tuple(f + 1) for f in F]
    path.write_text("\n".join(lines) + "\n")
    return path


def split_seam(P, F, N=None):
    """A seam: vertices shared by faces with x-centroid > 0 and the others are repeated at the end,
    the x > 0 faces using the copies (what a UV seam does to a PLY/GLB vertex list)."""
    side = P[F].mean(axis=1)[:, 0] > 0
    a = np.zeros(len(P), bool)
    a[F[side].ravel()] = True
    b = np.zeros(len(P), bool)
    b[F[~side].ravel()] = True
    dup = np.flatnonzero(a & b)
    new = np.arange(len(P))
    new[dup] = len(P) + np.arange(len(dup))
    F2 = F.copy()
    F2[side] = new[F[side]]
    P2 = np.vstack([P, P[dup]])
    N2 = None if N is None else np.vstack([N, N[dup]])
    return P2, F2, N2, len(dup)


def geometric_inward(P, F):
    """Independent inward normals: trimesh's angle-weighted normals, turned by the volume's sign."""
    m = trimesh.Trimesh(P, F, process=False)
    n = np.asarray(m.vertex_normals)
    return n if m.volume < 0 else -n


def f32(x):
    return np.asarray(x, np.float32).astype(np.float64)


def load_quiet(path, **kw):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", MeshWarning)
        return icr.load_object(path, center=None, **kw)


def inward_fraction(n, want):
    return float(np.mean(np.einsum("ij,ij->i", n, want) > 0))


# ----------------------------------------------------------------------------- clean files

@pytest.mark.parametrize("path", [data.path()] + [f"models/{m}.obj" for m in ("Fish_5k", "sphere")])
def test_clean_files_change_nothing(path, request):
    if path.startswith("models/"):
        path = str(request.getfixturevalue("shared") / path)
    with warnings.catch_warnings():
        warnings.simplefilter("error")      # no MeshWarning: nothing was changed
        a = icr.load_object(path, center=None, normals="auto")
        b = icr.load_object(path, center=None, normals="file")
    for x, y in [(a.points, b.points), (a.normals, b.normals), (a.faces, b.faces), (a.indices, b.indices)]:
        np.testing.assert_array_equal(x, y)
    vn = np.array([l.split()[1:4] for l in open(path) if l.startswith("vn ")], float)
    np.testing.assert_array_equal(a.normals, vn)             # f i//i: vertex i has normal i, bit for bit
    assert not a.welded and a.num_bodies == 1 and a.info["changes"] == []
    np.testing.assert_array_equal(a.file_ids, np.arange(a.num_points))


# ----------------------------------------------------------------------------- seams and round trips

def test_obj_seam_with_per_corner_normals(tmp_path, cup, clean_regions):
    """A Blender-style seam: the positions repeated, each copy with its own (equal) normal."""
    P, N, F = cup
    P2, F2, N2, k = split_seam(P, F, N)
    p = write_obj(tmp_path / "seam.obj", P2, F2, N2, F2)
    with pytest.warns(MeshWarning, match="welded"):
        obj = icr.load_object(p, center=None)
    assert k > 10 and obj.num_points == len(P) and obj.num_bodies == 1
    np.testing.assert_array_equal(obj.normals, N)           # used exactly as given
    np.testing.assert_array_equal(obj.faces, F)             # the copies came after: ids are the clean ones
    assert regions_by_position(obj, data.CUP_GRASP) == clean_regions
    np.testing.assert_array_equal(obj.to_object_ids(np.arange(len(P), len(P2))), obj.file_map[len(P):])


@pytest.mark.parametrize("ext", ["ply", "off", "glb", "gltf"])
def test_round_trips_with_split_seams(tmp_path, cup, ext):
    P, N, F = cup
    P2, F2, N2, _ = split_seam(P, F, N)
    m = trimesh.Trimesh(P2, F2, vertex_normals=-N2, process=False)   # trimesh's convention: outward
    p = tmp_path / f"cup.{ext}"
    m.export(p, **({"vertex_normal": True} if ext == "ply" else {}))
    obj = load_quiet(p)
    Pf = f32(P) if ext != "off" else np.asarray(trimesh.load(p, process=False).vertices)[:len(P)]
    assert obj.num_points == len(P) and obj.num_bodies == 1 and len(obj.faces) == len(F)
    assert inward_fraction(obj.normals, N) >= 0.95
    if obj.info["normals_source"] == "file":       # PLY keeps the normals: turned inwards, float32
        assert any("turned inwards" in c for c in obj.info["changes"])
        want = -f32(-N)
        ln = np.linalg.norm(want, axis=1, keepdims=True)
        np.testing.assert_array_equal(obj.normals, np.where(np.abs(ln - 1) > 1e-6, want / ln, want))
        Nref = obj.normals
    else:
        Nref = geometric_inward(Pf, F)
    clean = icr.from_arrays(Pf, Nref, F)
    assert regions_by_position(obj, Pf[list(data.CUP_GRASP)]) == regions_by_position(clean, data.CUP_GRASP)


@pytest.mark.parametrize("kind", ["stl", "stl_ascii"])
def test_stl_soup_is_one_surface(tmp_path, cup, kind):
    P, N, F = cup
    p = tmp_path / f"cup_{kind}.stl"
    trimesh.Trimesh(P, F, process=False).export(p, file_type=kind)
    with pytest.warns(MeshWarning, match="welded"):
        obj = icr.load_object(p, center=None)
    Pf = f32(P) if kind == "stl" else P
    assert obj.num_points == len(P) and obj.num_bodies == 1 and obj.info["normals_source"] == "geometry"
    assert len(np.asarray(trimesh.load(p, process=False).vertices)) == 3 * len(F)
    assert inward_fraction(obj.normals, N[cKDTree(P).query(obj.file_points())[1]]) >= 0.95
    clean = icr.from_arrays(Pf, geometric_inward(Pf, F), F)
    assert regions_by_position(obj, Pf[list(data.CUP_GRASP)]) == regions_by_position(clean, data.CUP_GRASP)


def test_stl_soup_matches_the_independent_reference(tmp_path, cup):
    """Regions on the welded soup equal tests/reference/oracle.py's on an independent welding (trimesh)."""
    P, N, F = cup
    p = tmp_path / "soup.stl"
    trimesh.Trimesh(P, F, process=False).export(p)
    obj = load_quiet(p)
    m = trimesh.load(p, process=True)       # trimesh's own merge_vertices, the independent welding
    Pm, Fm = np.asarray(m.vertices), np.asarray(m.faces)
    assert len(Pm) == obj.num_points
    nb = ref.neighbour_lists([tuple(f) for f in Fm], len(Pm))
    Nm = geometric_inward(Pm, Fm)
    robj = ref.RefObject("soup", Pm, Nm, [tuple(f) for f in Fm], nb, np.zeros(3), Pm, float(np.linalg.norm(Pm, axis=1).max()))
    g_pos = f32(P)[list(data.CUP_GRASP)]
    g_ref = cKDTree(Pm).query(g_pos)[1]
    rr = ref.compute(robj, g_ref, ref.Contact("frictional", mu=0.5, edges=8), ref.TWS("insphere", 0.75))
    want = [frozenset(map(tuple, np.round(Pm[r], 6))) for r in rr.regions]
    assert regions_by_position(obj, g_pos) == want


# ----------------------------------------------------------------------------- normals in the file

def test_five_digit_normals_are_renormalised(tmp_path, cup, clean_regions):
    P, N, F = cup
    p = write_obj(tmp_path / "five.obj", P, F, N, F, nfmt="%.5f")
    with pytest.warns(MeshWarning, match="renormalised"):
        obj = icr.load_object(p, center=None)
    n5 = np.array([l.split()[1:4] for l in open(p) if l.startswith("vn ")], float)
    ln = np.linalg.norm(n5, axis=1, keepdims=True)
    want = np.where(np.abs(ln - 1) > 1e-6, n5 / ln, n5)
    np.testing.assert_array_equal(obj.normals, want)
    np.testing.assert_array_equal(obj.faces, F)
    with pytest.raises(icr.InvalidMeshError, match="length"):
        icr.load_object(p, center=None, normals="file")
    assert regions_by_position(icr.from_arrays(P, want, F), data.CUP_GRASP) == regions_by_position(obj, data.CUP_GRASP)


def test_outward_normals_are_turned_in(tmp_path, cup):
    P, N, F = cup
    p = write_obj(tmp_path / "out.obj", P, F, -N, F)
    with pytest.warns(MeshWarning, match="turned inwards"):
        obj = icr.load_object(p, center="mass")
    np.testing.assert_array_equal(obj.normals, N)
    assert np.array_equal(icr.load_object(p, center=None, normals="file").normals, -N)   # strict: as given
    # with a directional task the direction matters (the two downward loads)
    tws = icr.DiscreteTWS(np.array([[0, 0, -0.05, 0, 0, 0], [0, 0, -0.1, 0.01, 0, 0]]))
    good = icr.compute_icr(obj, data.CUP_GRASP, contact=CONTACT, tws=tws, throw=False)
    clean = icr.compute_icr(icr.from_arrays(P, N, F, center="mass"), data.CUP_GRASP, contact=CONTACT, tws=tws,
                            throw=False)
    assert [list(r) for r in good.regions] == [list(r) for r in clean.regions]


def test_sharp_edges_fall_back_to_geometry(tmp_path):
    """Per-corner face normals (a cylinder with sharp rims, as Blender writes it): geometry normals."""
    m = trimesh.creation.cylinder(radius=0.03, height=0.08, sections=48)
    m = trimesh.Trimesh(*trimesh.remesh.subdivide(m.vertices, m.faces), process=False)
    fn = np.asarray(m.face_normals)
    p = write_obj(tmp_path / "cyl.obj", m.vertices, m.faces, fn, np.repeat(np.arange(len(fn))[:, None], 3, 1))
    with pytest.warns(MeshWarning, match="several different normals"):
        obj = icr.load_object(p, center="mass")
    assert obj.info["normals_source"] == "geometry" and obj.num_bodies == 1
    assert inward_fraction(obj.normals, -obj.points) >= 0.95          # convex: inward = towards the centre
    np.testing.assert_allclose(obj.normals, -np.asarray(m.vertex_normals), atol=1e-12)
    with pytest.raises(icr.InvalidMeshError, match="several different normals"):
        icr.load_object(p, normals="file")


def test_geometry_policy_on_the_cup(cup):
    P, N, F = cup
    obj = icr.load_object(data.path(), center=None, normals="geometry")
    assert obj.info["normals_source"] == "geometry"
    np.testing.assert_allclose(obj.normals, geometric_inward(P, F), atol=1e-12)
    assert inward_fraction(obj.normals, N) >= 0.95


# ----------------------------------------------------------------------------- cleaning and bodies

def test_unreferenced_vertices_are_dropped(tmp_path, cup, clean_regions):
    P, N, F = cup
    extra = np.array([[1.0, 1.0, 1.0], [2.0, 0.0, 0.0], [0.0, 3.0, 0.0]])
    P2 = np.vstack([extra, P])
    N2 = np.vstack([[[0, 0, 1.0]] * 3, N])
    p = write_obj(tmp_path / "unref.obj", P2, F + 3, N2, F + 3)
    with pytest.warns(MeshWarning, match="3 file vertices dropped"):
        obj = icr.load_object(p, center=None)
    assert obj.num_points == len(P) and obj.welded and obj.info["numbering"] == "object"
    np.testing.assert_array_equal(obj.file_ids, np.arange(3, 3 + len(P)))
    np.testing.assert_array_equal(obj.to_object_ids([3, 10]), [0, 7])
    np.testing.assert_array_equal(obj.to_file_ids([0, 7]), [3, 10])
    with pytest.raises(icr.InvalidGraspError, match="dropped"):
        obj.to_object_ids([1])
    with pytest.raises(icr.InvalidGraspError, match="out of range"):
        obj.to_object_ids([len(P2)])
    np.testing.assert_array_equal(obj.normals, N)
    assert regions_by_position(obj, data.CUP_GRASP) == clean_regions
    with pytest.raises(icr.InvalidMeshError, match="vertex 0 is used by no face"):   # strict: file ids or nothing
        icr.load_object(p, normals="file")


def test_zero_area_and_repeated_faces_are_removed(tmp_path, cup, clean_regions):
    P, N, F = cup
    bad = np.array([F[0], F[5][::-1], [F[9][0], F[9][0], F[9][1]]])
    P2 = np.vstack([P, (P[0] + P[1]) / 2])           # a collinear sliver on edge (0, 1)
    N2 = np.vstack([N, N[0]])
    F2 = np.vstack([F, bad, [[0, 1, len(P)]]])
    with pytest.warns(MeshWarning) as rec:
        obj = icr.load_object(write_obj(tmp_path / "faces.obj", P2, F2, N2, F2), center=None)
    msg = str(rec[0].message)
    assert "repeat a vertex" in msg and "zero area" in msg and "2 faces repeated" in msg
    np.testing.assert_array_equal(obj.faces, F)
    assert obj.num_points == len(P)
    assert regions_by_position(obj, data.CUP_GRASP) == clean_regions


def test_several_bodies_stay_apart(tmp_path, cup):
    P, N, F = cup
    shift = np.array([0.3, 0.0, 0.0])
    P2, N2, F2 = np.vstack([P, P + shift]), np.vstack([N, N]), np.vstack([F, F + len(P)])
    p = write_obj(tmp_path / "two.obj", P2, F2, N2, F2)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        obj = icr.load_object(p, center="mass")
    assert obj.num_bodies == 2 and np.bincount(obj.body).tolist() == [len(P), len(P)]
    np.testing.assert_allclose(obj.origin, icr.load_object(data.path()).origin + shift / 2, atol=1e-12)
    grasp = (data.CUP_GRASP[0], data.CUP_GRASP[1], data.CUP_GRASP[2] + len(P), data.CUP_GRASP[3] + len(P))
    res = icr.compute_icr(obj, grasp, contact=CONTACT, tws=icr.SphereTWS(1e-3), throw=False)
    clean = icr.compute_icr(icr.from_arrays(P2, N2, F2, center="mass"), grasp, contact=CONTACT,
                            tws=icr.SphereTWS(1e-3), throw=False)
    assert [list(r) for r in res.regions] == [list(r) for r in clean.regions]
    for r, g in zip(res.regions, grasp):
        assert (obj.body[r] == obj.body[g]).all()


def test_open_surface(tmp_path, cup):
    """The cup with its top faces removed: oriented by the winding number; mass falls back."""
    P, N, F = cup
    keep = P[F].mean(axis=1)[:, 2] < np.quantile(P[:, 2], 0.8)
    F2 = F[keep]
    used = np.unique(F2)
    p = tmp_path / "open.stl"
    trimesh.Trimesh(P, F2, process=False).export(p)
    with pytest.warns(MeshWarning) as rec:
        obj = icr.load_object(p, center="mass")
    text = " ".join(str(w.message) for w in rec)
    assert "surface centroid" in text and obj.origin_kind == "surface_centroid"
    assert inward_fraction(obj.normals, N[used][cKDTree(P[used]).query(obj.file_points())[1]]) >= 0.95
    res = icr.compute_icr(obj, cKDTree(obj.file_points()).query(P[list(data.CUP_GRASP)])[1], contact=CONTACT,
                          tws=TWS, throw=False)
    assert "surface centroid" in res.conditions["center_fallback"] and res.conditions["origin"] == "surface_centroid"
    # the same surface flipped is told apart
    flipped = tmp_path / "open_flipped.stl"
    trimesh.Trimesh(P, F2[:, ::-1], process=False).export(flipped)
    other = load_quiet(flipped)
    same = cKDTree(obj.file_points()).query(other.file_points())[1]
    np.testing.assert_allclose(other.normals, obj.normals[same], atol=1e-12)


def test_flat_sheet_orientation_is_reported(tmp_path):
    sheet = trimesh.creation.box(extents=(1.0, 1.0, 0.1))
    top = sheet.faces[sheet.face_normals[:, 2] > 0.5]
    p = tmp_path / "sheet.obj"
    write_obj(p, sheet.vertices, top)
    with pytest.warns(MeshWarning, match="orientation undetermined"):
        obj = icr.load_object(p, center=None)
    np.testing.assert_allclose(obj.normals, [[0, 0, -1.0]] * obj.num_points)   # winding taken as outward


def test_weld_tolerance_is_relative(cup):
    P, N, F = cup
    diag = np.linalg.norm(P.max(0) - P.min(0))
    for scale in (1.0, 1000.0):
        for gap, merged in ((0.3 * welding.WELD_TOL, True), (30 * welding.WELD_TOL, False)):
            Q = np.vstack([P, P[:1] + [gap * diag, 0, 0]]) * scale
            G = F.copy()
            G[np.flatnonzero((F == 0).any(1))[0]] = np.where(G[np.flatnonzero((F == 0).any(1))[0]] == 0, len(P),
                                                             G[np.flatnonzero((F == 0).any(1))[0]])
            w = welding.weld(Q, G)
            assert (len(w.points) == len(P)) == merged, (scale, gap)


# ----------------------------------------------------------------------------- bad files

@pytest.mark.parametrize("name, content, needle", [
    ("nan.obj", "v nan 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n", "non-finite"),
    ("beyond.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 4\n", "outside 1..3"),
    ("beyond.off", "OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 5\n", "beyond.off"),
    ("empty.obj", "", "no vertices"),
    ("empty.stl", "", "empty"),
    ("empty.ply", "", "empty"),
    ("empty.glb", "", "empty"),
    ("garbage.glb", "\x00\x01garbage" * 50, "garbage.glb"),
    ("garbage.ply", "ply\nnonsense\n", "garbage.ply"),
    ("mesh.xyz3", "1 2 3\n", "unknown mesh format"),
    ("flat.obj", "v 0 0 0\nv 1 0 0\nv 2 0 0\nf 1 2 3\n", "no face is left"),
])
def test_bad_files_are_named(tmp_path, name, content, needle):
    p = tmp_path / name
    p.write_text(content)
    with pytest.raises(icr.InvalidMeshError, match=needle) as e:
        icr.load_object(p)
    assert name in str(e.value)


# ----------------------------------------------------------------------------- refine

def test_refine_bounds_edges_and_keeps_ids():
    box = trimesh.creation.box(extents=(0.2, 0.1, 0.15))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", MeshWarning)
        obj = icr.from_trimesh(box, center="mass")
    r = icr.refine(obj, 0.02)
    e = r.points[r.faces]
    assert np.linalg.norm(e - np.roll(e, 1, axis=1), axis=2).max() <= 0.02
    np.testing.assert_array_equal(r.points[:obj.num_points], obj.points)
    np.testing.assert_array_equal(r.normals[:obj.num_points], obj.normals)
    assert r.lam == obj.lam and r.origin_kind == "mass" and np.array_equal(r.origin, obj.origin)
    m = trimesh.Trimesh(r.points, r.faces, process=False)
    assert m.is_watertight and m.area == pytest.approx(box.area) and r.num_bodies == 1
    assert (r.file_ids[obj.num_points:] == -1).all()
    # a new vertex inside a flat face has that face's inward normal
    inner = np.flatnonzero(np.isclose(np.abs(r.points[:, 2] - r.points[:, 2].mean()), 0.075)
                           & (np.abs(r.points[:, 0]) < 0.09) & (np.abs(r.points[:, 1]) < 0.04))
    inner = inner[inner >= obj.num_points]
    assert inner.size and np.allclose(np.abs(r.normals[inner, 2]), 1.0)
    assert (r.normals[inner, 2] * r.points[inner, 2] < 0).all()
    res = icr.compute_icr(r, icr.random_grasps(r, CONTACT, n_fingers=4, count=1, seed=0)[0], contact=CONTACT)
    assert res.ok and res.sizes.sum() > 8
    with pytest.raises(icr.InvalidOptionError):
        icr.refine(obj, -1.0)
