"""Region centres (geodesic medoids), the uncertainty grasp index, snapping points to vertices."""
from __future__ import annotations

import types

import numpy as np
import pytest

import icr_jax as icr
from icr_jax import analysis, data


def grid(nx=3, ny=3, spacing=(1.0, 1.0)):
    """A flat nx x ny grid of vertices (id = j * nx + i at (i * sx, j * sy, 0)), triangulated."""
    xs, ys = np.meshgrid(np.arange(nx) * spacing[0], np.arange(ny) * spacing[1])
    P = np.stack([xs.ravel(), ys.ravel(), np.zeros(nx * ny)], axis=1)
    F = []
    for j in range(ny - 1):
        for i in range(nx - 1):
            a = j * nx + i
            F += [(a, a + 1, a + nx + 1), (a, a + nx + 1, a + nx)]
    N = np.tile([0.0, 0.0, 1.0], (nx * ny, 1))
    return icr.from_arrays(P, N, np.array(F))


def fake(regions, grasp):
    return types.SimpleNamespace(regions=[np.asarray(r) for r in regions], grasp=np.asarray(grasp))


def test_medoid_grid_centre():
    obj = grid()
    assert analysis.region_medoid(obj, range(9)) == 4
    assert analysis.region_medoid(obj, [0, 1, 2]) == 1
    assert analysis.region_medoid(obj, [7]) == 7
    assert analysis.region_medoid(obj, []) == -1


def test_medoid_is_geodesic_not_euclidean():
    """An L-shaped region on a 4 x 4 grid: the path along the region, not the straight line, counts."""
    obj = grid(4, 4)
    # the L: column i = 0 (ids 0, 4, 8, 12) and row j = 0 (ids 1, 2, 3); the corner 0 is the medoid:
    # sums of path lengths: corner 0 -> 1+2+3 + 1+2+3 = 12; vertex 4 -> 1+2+1+2+3+4 = 13
    assert analysis.region_medoid(obj, [0, 4, 8, 12, 1, 2, 3]) == 0


def test_medoid_uses_euclidean_edge_lengths():
    """Vertex 4 is one hop from every other vertex but far away; by length, vertex 1 is central."""
    P = np.array([[0, 0, 0], [1, 0, 0], [2, 0, 0], [3, 0, 0], [1.4, 5, 0]], float)
    F = np.array([[0, 1, 4], [1, 2, 4], [2, 3, 4]])
    obj = icr.from_arrays(P, np.tile([0.0, 0.0, 1.0], (5, 1)), F)
    assert analysis.region_medoid(obj, range(5)) == 1
    assert analysis.region_medoid(obj, [0, 3, 4]) == 4  # without the base, 4 is the hub


def test_medoid_disconnected_uses_seed_component():
    obj = grid(5, 1 + 1)  # two rows of 5
    region = [0, 1, 2, 4]  # {0, 1, 2} and {4} in row 0 (3 is missing)
    assert analysis.region_medoid(obj, region, seed=4) == 4
    assert analysis.region_medoid(obj, region, seed=0) == 1
    assert analysis.region_medoid(obj, region) == 1  # no seed: the largest component
    c = analysis.region_centres(obj, fake([region, [5, 6, 7]], [4, 5]))
    assert c.tolist() == [4, 6]


def test_index_zero_at_centres():
    cup = data.cup()
    res = icr.compute_icr(cup, data.CUP_GRASP)
    centres = analysis.region_centres(cup, res)
    assert centres.shape == (4,)
    for c, r in zip(centres, res.regions):
        assert c in r
    moved = fake(res.regions, centres)
    assert analysis.uncertainty_grasp_index(cup, moved) == 0.0
    u = analysis.uncertainty_grasp_index(cup, res)
    want = np.linalg.norm(cup.points[list(data.CUP_GRASP)] - cup.points[centres], axis=1).sum()
    assert u == pytest.approx(want)
    assert 0 <= u < 0.05  # metres: each seed is within a few mm of its region's centre
    assert analysis.uncertainty_grasp_index(cup, res.to_json()) == pytest.approx(u)


def test_index_explore_all():
    cup = data.cup()
    res = icr.compute_icr(cup, data.CUP_GRASP, explore="all")
    centres = analysis.region_centres(cup, res)
    for c, r in zip(centres, res.regions):
        assert c in r
    assert np.isfinite(analysis.uncertainty_grasp_index(cup, res))


def test_index_empty_region_raises():
    obj = grid()
    with pytest.raises(ValueError, match="non-empty"):
        analysis.uncertainty_grasp_index(obj, fake([[0, 1], []], [0, 5]))


def test_snap_exact_and_nearest():
    cup = data.cup()
    ids = np.arange(cup.num_points)
    assert np.array_equal(analysis.snap_to_vertex(cup, cup.points), ids)
    assert np.array_equal(analysis.snap_to_vertex(cup, cup.file_points(), frame="file"), ids)
    assert analysis.snap_to_vertex(cup, cup.points[1234]) == 1234
    assert isinstance(analysis.snap_to_vertex(cup, cup.points[7]), int)
    # offsets smaller than half the distance to the nearest other vertex keep the vertex
    from scipy.spatial import cKDTree
    d, _ = cKDTree(cup.points).query(cup.points, k=2)
    rng = np.random.default_rng(1)
    u = rng.normal(size=cup.points.shape)
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    off = cup.points + 0.45 * d[:, 1:2] * u
    assert np.array_equal(analysis.snap_to_vertex(cup, off), ids)
    # the object frame is relative to obj.origin; the file frame is not
    p = cup.points[100] + cup.origin
    assert analysis.snap_to_vertex(cup, p, frame="file") == 100


def test_snap_grid_nearest_and_ties():
    obj = grid()
    assert analysis.snap_to_vertex(obj, [0.9, 1.2, 0.3]) == 4
    assert analysis.snap_to_vertex(obj, [[1.6, 0.1, 0], [2.2, 2.4, -1]]).tolist() == [2, 8]
    assert analysis.snap_to_vertex(obj, [0.5, 0.0, 0.0]) == 0  # a tie goes to the smaller id
    with pytest.raises(ValueError):
        analysis.snap_to_vertex(obj, [1.0, 2.0])
    with pytest.raises(ValueError):
        analysis.snap_to_vertex(obj, [1.0, 2.0, 0.0], frame="world")
