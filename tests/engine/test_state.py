"""State stays explicit: a GraspObject holds only its dataclass fields, whatever is run on it."""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import trimesh

import icr_jax as icr
from icr_jax import analysis
from icr_jax.kernels import _functional as kernels
from icr_jax.plot import _render as plot
from icr_jax.grasp._wrenches import primitive_wrenches, wrench_table

from conftest import icr_obj, model_path


def _fields(obj) -> set:
    return {f.name for f in dataclasses.fields(obj)}


def _check_table(obj):
    """The neighbour table against the CSR lists, row by row (an independent loop)."""
    S = obj.num_points
    t = obj.neighbor_table()
    assert t.dtype == np.int32 and t.shape[0] == S and t.shape[1] == max(1, int(np.diff(obj.indptr).max()))
    assert t is obj.nbr_table and not t.flags.writeable
    for s in range(S):
        nb = list(obj.neighbors(s))
        assert t[s, :len(nb)].tolist() == nb and np.all(t[s, len(nb):] == S)


@pytest.mark.slow
def test_runs_leave_no_hidden_keys_on_the_object():
    obj = icr_obj("sphere")
    before = set(vars(obj))
    assert before == _fields(obj)
    c = icr.Frictional(0.5, 8)
    grasps = icr.random_grasps(obj, c, n_fingers=4, count=2, seed=3)
    icr.compute_icr(obj, grasps[0], contact=c)
    icr.compute_icr_batch(obj, grasps, contact=c)
    res = icr.compute_icr(obj, grasps[1], contact=c)
    kernels.prepare(obj, grasps, contact=c)
    analysis.snap_to_vertex(obj, obj.points[:3])
    analysis.region_radii(obj, res.masks, res.grasp)
    plot.region_views(obj, res.regions, res.grasp)
    assert set(vars(obj)) == before


def test_wrench_table_is_pure_and_read_only():
    obj = icr_obj("cup")
    c = icr.Frictional(0.5, 6)
    a, b = wrench_table(obj, c), wrench_table(obj, c)
    assert a is not b and not a.flags.writeable
    np.testing.assert_array_equal(a, primitive_wrenches(obj, c))
    np.testing.assert_array_equal(a, b)
    assert set(vars(obj)) == _fields(obj)


def test_random_grasps_takes_the_callers_table():
    obj = icr_obj("sphere")
    c = icr.Frictional(0.5, 8)
    want = icr.random_grasps(obj, c, count=3, seed=5)
    got = icr.random_grasps(obj, c, count=3, seed=5, wrenches=wrench_table(obj, c))
    np.testing.assert_array_equal(got, want)
    with pytest.raises(icr.InvalidOptionError, match="wrenches"):
        icr.random_grasps(obj, c, count=1, wrenches=wrench_table(obj, icr.Frictional(0.5, 4)))


def test_every_builder_makes_the_neighbour_table():
    loaded = icr.load_object(model_path("sphere"))
    _check_table(loaded)
    m = trimesh.creation.icosphere(subdivisions=1)
    arrays = icr.from_arrays(m.vertices, -m.vertex_normals, m.faces)
    _check_table(arrays)
    _check_table(icr.refine(arrays, 0.3))
    sq = np.array([[0, 0], [2, 0], [2, 2], [0, 2]], float)
    _check_table(icr.planar_object(sq, np.array([[1, 1], [-1, 1], [-1, -1], [1, -1]]) / np.sqrt(2)))
    moved = dataclasses.replace(arrays, origin_kind="custom")
    _check_table(moved)
    with pytest.raises((TypeError, ValueError)):
        dataclasses.replace(arrays, nbr_table=arrays.nbr_table)   # not an argument: always built
