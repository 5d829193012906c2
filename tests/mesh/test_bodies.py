"""How many bodies a mesh file holds, and which of them a finger can reach.

* Welding covers float32: a binary STL whose shared corners were written through different
  float32 roundings (1 ULP apart) loads as one body at any unit and placement, while vertices
  genuinely apart (1e-5 x diagonal) stay apart.
* Internal bodies: small closed bodies inside a shell (wound either way) are found by the
  winding number, reported once, not graspable (``random_grasps`` never draws them, also
  after refinement) and left oriented as written; bodies outside the shell, or poking out
  through it, are not internal.
"""
from __future__ import annotations

import warnings

import numpy as np
import pytest
import trimesh

import icr_jax as icr
from icr_jax.mesh import _normals as nmod
from icr_jax.mesh import _welding as welding
from icr_jax.mesh._object import MeshWarning

STL_TRIANGLE = np.dtype([("normal", "<f4", 3), ("corners", "<f4", (3, 3)), ("attr", "<u2")])


def write_binary_stl(path, corners):
    """A binary STL of triangles ``corners`` (F, 3, 3), stored as float32 (zero facet normals)."""
    rec = np.zeros(len(corners), STL_TRIANGLE)
    rec["corners"] = corners
    with open(path, "wb") as fh:
        fh.write(b"icr_jax test".ljust(80, b"\0"))
        fh.write(np.uint32(len(corners)).tobytes())
        fh.write(rec.tobytes())
    return path


def can(scale=1.0, offset=(0.0, 0.0, 0.0)):
    """A closed cylinder, 10 cm tall and 6.6 cm across at scale 1 (metres): (V, 3) float32 points, faces."""
    m = trimesh.creation.cylinder(radius=0.033, height=0.1, sections=40)
    P = ((np.asarray(m.vertices) + offset) * scale).astype(np.float32)
    return P, np.asarray(m.faces, np.int64)


def one_ulp_soup(P, F, every=3):
    """The STL soup of (P, F), every ``every``-th face's corners moved 1 float32 ULP along their
    largest coordinate (away from zero): a corner written once per face through different roundings.
    Returns (corners (F, 3, 3) float32, smallest distance moved, in float64)."""
    c = P[F].copy()
    moved = np.zeros(c.shape[:2], bool)
    moved[::every] = True
    axis = np.argmax(np.abs(c), axis=2)
    for f, k in zip(*np.nonzero(moved)):
        x = c[f, k, axis[f, k]]
        c[f, k, axis[f, k]] = np.nextafter(x, np.float32(np.inf) if x >= 0 else np.float32(-np.inf))
    gap = np.abs(c.astype(np.float64) - P[F].astype(np.float64)).max(axis=2)[moved]
    return c, float(gap.min())


SCALES = [pytest.param(1.0, (0, 0, 0), id="metres"), pytest.param(1000.0, (0, 0, 0), id="millimetres"),
          pytest.param(10.0, (0, 0, 0), id="metre-scale"), pytest.param(1.0, (0.4, 0.4, 0.0), id="off-origin")]


@pytest.mark.parametrize("scale, offset", SCALES)
def test_one_ulp_seams_weld_in_every_unit(tmp_path, scale, offset):
    P, F = can(scale, offset)
    corners, gap = one_ulp_soup(P, F)
    diag = float(np.linalg.norm(P.max(0).astype(float) - P.min(0)))
    # the premise: these corners are further apart than the relative tolerance alone welds
    assert gap > welding.WELD_TOL * diag, (gap, diag)
    p = write_binary_stl(tmp_path / "can.stl", corners)
    with pytest.warns(MeshWarning, match="float32 ULPs") as rec:
        obj = icr.load_object(p, center="mass")
    assert obj.num_bodies == 1 and obj.num_points == len(P) and len(obj.faces) == len(F)
    assert obj.info["welded_vertices"] == 3 * len(F) - len(P)
    assert trimesh.Trimesh(obj.points, obj.faces, process=False).is_watertight
    tol = welding.weld_tolerance(corners.reshape(-1, 3).astype(np.float64))[0]
    assert f"tolerance {tol:.3g} file units" in " ".join(str(w.message) for w in rec)


@pytest.mark.parametrize("scale, offset", SCALES)
def test_distinct_vertices_stay_apart(tmp_path, scale, offset):
    """A corner 1e-5 x diagonal away from its neighbours' copy is a vertex of its own."""
    P, F = can(scale, offset)
    corners, _ = one_ulp_soup(P, F)
    diag = float(np.linalg.norm(P.max(0).astype(float) - P.min(0)))
    f = len(F) // 2
    corners[f, 0] = corners[f, 0] + np.float32(1e-5 * diag)     # moved along x, y and z
    p = write_binary_stl(tmp_path / "can.stl", corners)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", MeshWarning)
        obj = icr.load_object(p, center=None)
    assert obj.num_points == len(P) + 1 and obj.num_bodies == 1


def test_weld_tolerance_floor():
    """The float32 floor: 4 ULPs at the largest |coordinate|, wherever it exceeds the relative bound."""
    P = np.array([[0.0, 0.0, 0.0], [0.1, 0.0, 0.0], [0.0, 0.1, 0.0]]) + [0.4, 0.0, 0.0]
    tol, rule, diag = welding.weld_tolerance(P)
    assert rule == "float32" and tol == welding.FLOAT32_ULPS * float(np.spacing(np.float32(0.5)))
    assert diag == pytest.approx(np.sqrt(0.02))
    tol, rule, _ = welding.weld_tolerance(P - [0.4, 0.0, 0.0], 1e-6)
    assert rule == "diagonal" and tol == pytest.approx(1e-6 * np.sqrt(0.02))
    assert welding.unwelded(P, np.array([[0, 1, 2]])).tol == 0.0


# ----------------------------------------------------------------------------- internal bodies

def nested_scene():
    """Bodies, labelled in vertex order: 0 the shell (unit icosphere); 1 a small sphere inside
    wound inwards (negative volume); 2 one inside wound outwards; 3 a sphere outside; 4 a box
    whose bounding box lies in the shell's but whose far corner pokes out through it.
    Returns (P (V, 3), F (F, 3), body (V,), centres (5, 3))."""
    shell = trimesh.creation.icosphere(subdivisions=2, radius=1.0)
    small = trimesh.creation.icosphere(subdivisions=1, radius=0.15)
    box = trimesh.creation.box(bounds=[[0.3, 0.3, 0.3], [0.9, 0.9, 0.9]])
    centres = np.array([[0, 0, 0], [-0.4, 0, 0], [0, -0.4, 0.1], [3.0, 0, 0], [0.6, 0.6, 0.6]])
    parts = [(shell.vertices, shell.faces), (small.vertices + centres[1], small.faces[:, ::-1]),
             (small.vertices + centres[2], small.faces), (small.vertices + centres[3], small.faces),
             (box.vertices, box.faces)]
    P, F, body, off = [], [], [], 0
    for b, (v, f) in enumerate(parts):
        P.append(np.asarray(v, np.float64))
        F.append(np.asarray(f, np.int64) + off)
        body.append(np.full(len(v), b))
        off += len(v)
    return np.vstack(P), np.vstack(F), np.concatenate(body), centres


def write_obj(path, P, F, vn=None):
    lines = ["v %.17g %.17g %.17g" % tuple(p) for p in P]
    if vn is None:
        lines += ["f %d %d %d" % tuple(f + 1) for f in F]
    else:
        lines += ["vn %.17g %.17g %.17g" % tuple(n) for n in vn]
        lines += ["f " + " ".join(f"{i + 1}//{i + 1}" for i in f) for f in F]
    path.write_text("\n".join(lines) + "\n")
    return path


def load_one_warning(path, **kw):
    """Load, and the text of the single MeshWarning that mentions internal bodies."""
    with warnings.catch_warnings(record=True) as rec:
        warnings.simplefilter("always")
        obj = icr.load_object(path, center=None, **kw)
    texts = [str(w.message) for w in rec if issubclass(w.category, MeshWarning) and "internal bod" in str(w.message)]
    assert len(texts) == 1, [str(w.message) for w in rec]
    return obj, texts[0]


def as_written(P, F):
    """Inward normals taking each face's winding as outward (no orientation at all)."""
    return -nmod.angle_weighted_normals(P, F)


@pytest.mark.parametrize("policy", ["auto", "geometry"])
def test_internal_bodies_geometric_normals(tmp_path, policy):
    P, F, body, centres = nested_scene()
    obj, text = load_one_warning(write_obj(tmp_path / "nested.obj", P, F), normals=policy)
    assert obj.num_bodies == 5 and np.array_equal(obj.body, body)
    assert obj.info["internal_bodies"] == [1, 2]
    nv = int(np.isin(body, [1, 2]).sum())
    assert f"2 internal bodies (bodies 1, 2: {nv} vertices)" in text and "orientation left" in text
    assert any("internal bodies" in c for c in obj.info["changes"])
    np.testing.assert_array_equal(obj.graspable, ~np.isin(body, [1, 2]))
    # the internal bodies keep their winding as written: body 1 (wound inwards) gets normals
    # pointing away from its centre, where orienting it by its own volume would turn them in
    inner = np.isin(body, [1, 2])
    np.testing.assert_allclose(obj.normals[inner], as_written(P, F)[inner], atol=1e-12)
    away = np.einsum("ij,ij->i", obj.normals, P - centres[body])
    assert (away[body == 1] > 0).all() and (away[body == 2] < 0).all()
    # the other bodies are oriented as before: inwards
    for b in (0, 3, 4):
        assert (away[body == b] < 0).mean() > 0.95, b


def test_internal_bodies_file_normals_kept(tmp_path):
    """File normals pointing outwards everywhere: "auto" turns the reachable bodies in and
    leaves the internal ones exactly as given; "file" changes no normal but still reports."""
    P, F, body, centres = nested_scene()
    out = -as_written(P, F)                    # outward for bodies wound outwards, inward for body 1
    p = write_obj(tmp_path / "nested_vn.obj", P, F, out)
    obj, text = load_one_warning(p)
    assert obj.info["normals_source"] == "file" and obj.info["internal_bodies"] == [1, 2]
    inner = np.isin(body, [1, 2])
    np.testing.assert_array_equal(obj.normals[inner], out[inner])
    np.testing.assert_array_equal(obj.normals[~inner], -out[~inner])
    strict, text = load_one_warning(p, normals="file")
    np.testing.assert_array_equal(strict.normals, out)
    assert strict.info["internal_bodies"] == [1, 2] and "orientation" not in text
    np.testing.assert_array_equal(strict.graspable, ~inner)


def test_random_grasps_avoid_internal_bodies(tmp_path):
    P, F, body, _ = nested_scene()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", MeshWarning)
        obj = icr.load_object(write_obj(tmp_path / "nested.obj", P, F), center=None)
    contact = icr.Frictional(mu=0.5, edges=8)
    g = icr.random_grasps(obj, contact, n_fingers=4, count=150, seed=3)
    assert g.shape == (150, 4) and obj.graspable[g].all()
    np.testing.assert_array_equal(g, icr.random_grasps(obj, contact, n_fingers=4, count=150, seed=3))
    # 30% of the vertices are internal: uniform draws over all of them would hit some
    assert (~obj.graspable).mean() > 0.25
    # refinement keeps the labels and the info, hence graspable
    r = icr.refine(obj, 0.1)
    assert r.num_points > obj.num_points and r.info["internal_bodies"] == [1, 2]
    np.testing.assert_array_equal(r.graspable[:obj.num_points], obj.graspable)
    assert not r.graspable[obj.num_points:][np.isin(r.body[obj.num_points:], [1, 2])].any()
    assert r.graspable[icr.random_grasps(r, contact, n_fingers=4, count=50, seed=1)].all()


def test_too_few_graspable_vertices(tmp_path):
    shell = trimesh.creation.icosphere(subdivisions=0, radius=1.0)          # 12 vertices
    small = trimesh.creation.icosphere(subdivisions=1, radius=0.2)          # 42 vertices
    P = np.vstack([shell.vertices, small.vertices])
    F = np.vstack([shell.faces, small.faces + len(shell.vertices)])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", MeshWarning)
        obj = icr.load_object(write_obj(tmp_path / "few.obj", P, F), center=None)
    assert obj.info["internal_bodies"] == [1] and obj.graspable.sum() == 12
    with pytest.raises(icr.InvalidGraspError, match="only 12 of 54 vertices are graspable"):
        icr.random_grasps(obj, n_fingers=13, seed=0)


def test_one_body_and_side_by_side_bodies_are_not_internal(tmp_path):
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        cup = icr.load_object(icr.data.path(), center=None)
    assert cup.info["internal_bodies"] == [] and cup.graspable.all()
    P, F = cup.file_points(), cup.faces
    two = write_obj(tmp_path / "two.obj", np.vstack([P, P + [0.3, 0, 0]]), np.vstack([F, F + len(P)]))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", MeshWarning)
        obj = icr.load_object(two, center=None)
    assert obj.num_bodies == 2 and obj.info["internal_bodies"] == [] and obj.graspable.all()


def test_from_arrays_reports_internal_bodies():
    P, F, body, _ = nested_scene()
    with pytest.warns(MeshWarning, match="2 internal bodies"):
        obj = icr.from_arrays(P, as_written(P, F), F)
    assert obj.info["internal_bodies"] == [1, 2]
    np.testing.assert_array_equal(obj.graspable, ~np.isin(body, [1, 2]))


def test_fast_winding_number_matches_the_exact_sum():
    """The clustered (far-field dipole) winding number against every solid angle summed."""
    m = trimesh.creation.icosphere(subdivisions=4)                # 5120 faces: the clustered path
    tri = np.asarray(m.vertices)[m.faces]
    assert len(tri) > nmod._EXACT_MAX
    rng = np.random.default_rng(0)
    q = np.vstack([rng.uniform(-1.5, 1.5, (200, 3)), m.vertices[:50] * (1 + rng.normal(0, 1e-3, (50, 1)))])
    exact = nmod._solid_angle_sum(q, tri).sum(axis=1) / (4 * np.pi)
    np.testing.assert_allclose(nmod._winding_at(q, tri), exact, atol=1e-2)
    inside = np.linalg.norm(q, axis=1) < 0.99
    outside = np.linalg.norm(q, axis=1) > 1.01
    assert np.allclose(exact[inside], 1.0, atol=1e-9) and np.allclose(exact[outside], 0.0, atol=1e-9)
