"""Region centres (geodesic medoids), the uncertainty grasp index, snapping points to vertices."""
from __future__ import annotations

import types

import numpy as np
import pytest

import icr_jax as icr
from icr_jax import analysis
from icr_jax import data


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


# ----------------------------------------------------------------------------- areas and radii

def test_vertex_areas_are_a_third_of_each_face():
    obj = grid(3, 3, spacing=(2.0, 1.0))             # 8 triangles of area 1
    a = analysis.vertex_areas(obj)
    # corner 0 is on 2 faces, corner 2 on 1, the centre on 6
    assert a[0] == pytest.approx(2 / 3) and a[2] == pytest.approx(1 / 3) and a[4] == pytest.approx(2.0)
    assert a.sum() == pytest.approx(8.0)
    m = np.zeros((2, 3, 9), bool)
    m[0, 0, [0, 4]] = True
    m[1, 2, :] = True
    np.testing.assert_allclose(analysis.region_areas(obj, m), [[2 / 3 + 2.0, 0, 0], [0, 0, 8.0]])


def test_region_radii_along_the_edges():
    obj = grid(5, 5)                                 # unit spacing, diagonals (a, a + nx + 1)
    inner = np.zeros(25, bool)
    inner[[6, 7, 8, 11, 12, 13, 16, 17, 18]] = True  # the 3 x 3 block around the centre 12
    masks = np.stack([inner, np.eye(25, dtype=bool)[12], np.ones(25, bool), np.zeros(25, bool)])
    r = analysis.region_radii(obj, masks, [12, 12, 12, 12])
    # the boundary lies halfway along each edge leaving the region: from 12 the nearest such
    # midpoint is 1 + 1/2 away (one axis edge inside, half an axis edge out; a diagonal costs
    # more); a lone seed: half its shortest edge; the whole body: inf; an empty region: nan
    assert r[0] == pytest.approx(1.5) and r[1] == pytest.approx(0.5) and r[2] == np.inf and np.isnan(r[3])
    # shapes: (..., N)
    assert analysis.region_radii(obj, masks.reshape(2, 2, 25), [[12, 12], [12, 12]]).shape == (2, 2)


def test_radius_does_not_grow_with_the_spacing():
    """The same physical disc (radius 2.2) on grids of spacing 1 and 1/2: the vertex-to-vertex
    figure (the old definition) is larger on the coarse grid; the boundary-midpoint radius is
    never above the disc's radius plus half an edge and does not grow with the spacing."""
    out = []
    for n, h in ((9, 1.0), (17, 0.5)):
        obj = grid(n, n, spacing=(h, h))
        c = (n * n) // 2
        m = np.linalg.norm(obj.points - obj.points[c], axis=1) <= 2.2 + 1e-9
        r = float(analysis.region_radii(obj, m[None], [c])[0])
        assert r <= 2.2 + h / 2
        out.append(r)
    assert out[0] <= out[1]


def test_region_resolved_needs_a_vertex_two_rings_deep():
    obj = grid(9, 9)
    c = 40                                           # the centre
    T = obj.nbr_table

    def ring(ids):
        r = np.unique(np.concatenate([ids, T[ids].ravel()]))
        return r[r < 81]

    two = np.zeros(81, bool)
    two[ring(ring(np.array([c])))] = True            # the seed's 2-ring: resolved
    one = np.zeros(81, bool)
    one[ring(np.array([c]))] = True                  # its 1-ring only: not
    short = two.copy()
    short[ring(ring(np.array([c])))[0]] = False      # one vertex of the 2-ring missing: not
    line = np.zeros(81, bool)
    line[36:45] = True                               # a row of vertices through the seed: not
    side = np.zeros(81, bool)                        # a 2-ring around another vertex, the seed on its edge: yes
    side[ring(ring(np.array([c + 2])))] = True
    masks = np.stack([two, one, short, line, side, np.eye(81, dtype=bool)[c], np.zeros(81, bool),
                      np.ones(81, bool)])
    got = analysis.region_resolved(obj, masks, [c] * 8)
    assert got.tolist() == [True, False, False, False, True, False, False, True]
    assert analysis.region_resolved(obj, masks.reshape(2, 4, 81), [[c] * 4] * 2).shape == (2, 4)


def test_results_carry_areas_and_radii(tmp_path):
    obj = icr.refine(data.cup(), 0.004)            # the cup's own regions are a dozen vertices: unresolved
    res = icr.compute_icr(obj, data.CUP_GRASP)
    ok = analysis.region_resolved(obj, res.masks, res.grasp)
    np.testing.assert_array_equal(res.resolved, ok)
    assert ok.any()
    np.testing.assert_allclose(res.areas, np.where(ok, analysis.region_areas(obj, res.masks), np.nan))
    np.testing.assert_allclose(res.radii, np.where(ok, analysis.region_radii(obj, res.masks, res.grasp), np.nan))
    b = icr.compute_icr_batch(obj, [data.CUP_GRASP, data.CUP_GRASP[::-1]])
    np.testing.assert_allclose(b.areas[0], res.areas)
    np.testing.assert_allclose(b.radii[1], res.radii[::-1])
    np.testing.assert_array_equal(b.resolved[1], res.resolved[::-1])
    j = res.to_json()
    assert j["resolved"] == [bool(x) for x in ok]
    assert [a is None for a in j["areas"]] == [not x for x in ok]   # unresolved: no physical figure
    assert [a for a in j["areas"] if a is not None] == pytest.approx(list(res.areas[ok]))
    assert [r for r in j["radii"] if r is not None] == pytest.approx(list(res.radii[ok]))
    np.testing.assert_allclose(j["points"], obj.file_points()[res.grasp])
    assert ((res.radii[ok] > 0) & (res.radii[ok] < 0.05)).all() and ((res.areas[ok] > 0) & (res.areas[ok] < 1e-3)).all()
