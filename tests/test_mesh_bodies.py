"""How many bodies a mesh file holds, and which of them a finger can reach.

* Welding covers float32: a binary STL whose shared corners were written through different
  float32 roundings (1 ULP apart) loads as one body at any unit and placement, while vertices
  genuinely apart (1e-5 x diagonal) stay apart.
"""
from __future__ import annotations

import warnings

import numpy as np
import pytest
import trimesh

import icr_jax as icr
from icr_jax import welding
from icr_jax.mesh import MeshWarning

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
