"""Search zones and kernel capacities.

* ``zones.SearchZones`` gathers its padded arrays on demand (``A``, ``e``, ``finger``, ``gather``).
* The capacity plan: every grasp runs at a capacity >= its own, ``min_zone_rows`` pads zones to
  one shape (same regions), and small groups on big meshes run unpadded.
* A ``prepared=`` batch gives the plain calls' regions for both the primitive and the LP test,
  and is refused for other grasps, contact model, TWS or hulls.
"""
from __future__ import annotations

import numpy as np
import pytest

import icr_jax as icr
from icr_jax.grasp import _zones as zmod
from icr_jax.device import _zone_table as ztab
from icr_jax.engine._preparation import prepare_batch

from conftest import icr_obj

TWS = icr.InsphereTWS(0.75)


# ----------------------------------------------------------------------------- SearchZones

def test_search_zones_gather_on_demand():
    obj = icr_obj("cup")
    c = icr.Frictional(0.5, 8)
    g = icr.random_grasps(obj, c, 4, 2, seed=4)
    preps = prepare_batch(obj, g, c, TWS, threads=1)
    for p in preps:
        z = p.zones
        A, e = z.A, z.e
        N, Z, R = z.facets.shape
        assert A.shape == (N, Z, R, z.normals.shape[1]) and e.shape == (N, Z, R)
        assert z.capacity == (Z, R) and A.dtype == e.dtype == np.float64
        pad = z.facets < 0
        assert pad.any() and (~pad).any()
        assert np.all(e[pad] == ztab.PAD) and np.all(A[pad] == 0.0)
        np.testing.assert_array_equal(A[~pad], z.normals[z.facets[~pad]])
        np.testing.assert_array_equal(e[~pad], z.offsets[z.facets[~pad]])
        np.testing.assert_array_equal(z.offsets, p.eps)
        np.testing.assert_array_equal(z.normals, p.gws.A)
        # zones beyond count are entirely padding; real ones are not
        for n in range(N):
            assert np.all(pad[n, z.count[n]:]) and not np.any(np.all(pad[n, :z.count[n]], axis=-1))
            An, en = z.finger(n)
            np.testing.assert_array_equal(An, A[n])
            np.testing.assert_array_equal(en, e[n])
        A64, e64 = z.gather(np.float64)
        np.testing.assert_array_equal(A64, A)
        np.testing.assert_array_equal(e64, e)
        A32, e32 = z.gather(np.float32)
        assert A32.dtype == e32.dtype == np.float32
        np.testing.assert_array_equal(A32, A.astype(np.float32))
        np.testing.assert_array_equal(e32, e.astype(np.float32))
        # into (non-contiguous) slices of bigger arrays, as the batch runner does when it
        # runs a grasp in a bucket with more rows
        outA = np.full((N + 2, Z, R + 5, A.shape[-1]), 7.0, np.float32)
        oute = np.full((N + 2, Z, R + 5), 7.0, np.float32)
        rA, re = z.gather(np.float32, outA[1:N + 1, :, :R], oute[1:N + 1, :, :R])
        np.testing.assert_array_equal(outA[1:N + 1, :, :R], A32)
        np.testing.assert_array_equal(oute[1:N + 1, :, :R], e32)
        np.testing.assert_array_equal(rA, A32)
        np.testing.assert_array_equal(re, e32)
        untouched = np.ones(oute.shape, bool)
        untouched[1:N + 1, :, :R] = False
        assert np.all(oute[untouched] == 7.0) and np.all(outA[untouched] == 7.0)


# ----------------------------------------------------------------------------- capacities

def test_plan_capacities_merges_only_upwards():
    """Every grasp runs at a capacity >= its own; rare small buckets merge up; compiled shapes are preferred."""
    from icr_jax.engine._schedule import plan_capacities

    groups = {(9, 256): [1, 2], (9, 384): list(range(10, 400)), (9, 512): [5, 6], (7, 96): [0]}
    for compiled in (lambda z, r: False, lambda z, r: r == 384, lambda z, r: True):
        plan = plan_capacities(groups, compiled)
        placed = sorted(i for v in plan.values() for i in v)
        assert placed == sorted(i for v in groups.values() for i in v)
        for (z, r), idx in plan.items():
            for i in idx:
                (own,) = [k for k, v in groups.items() if i in v]
                assert own[0] == z and own[1] <= r
        assert max(r for z, r in plan if z == 9) == 512   # the largest need is always served
    # nothing compiled: one compile beats four; everything compiled: no padding at all
    assert len([k for k in plan_capacities(groups) if k[0] == 9]) == 1
    assert set(plan_capacities(groups, lambda z, r: True)) == set(groups)


def test_min_zone_rows_same_regions_one_shape():
    """min_zone_rows pads zones (same regions) and makes grasps with different hulls share one kernel shape."""
    obj = icr_obj("cup")
    c = icr.Frictional(mu=0.5, edges=6)
    g, h = icr.random_grasps(obj, c, 4, 6, seed=4, return_hulls=True)
    need = max(zmod.rows_needed(x) for x in h)
    assert need == max(int(np.bincount(x.simplices.ravel()).max()) for x in h)
    plain = icr.compute_icr_batch(obj, g, contact=c, tws=TWS, test="primitive", hulls=h)

    def rows_run(min_zone_rows):
        """(masks, the R of every kernel call) of a run on an engine of its own."""
        with icr.Engine(obj, c, icr.Method(min_zone_rows=min_zone_rows)) as eng:
            out = eng.run(g, TWS, hulls=h)
            return out.masks, {k.rows for k in eng.registry.shapes()} | {call.rows for call in eng.last_calls}

    masks, used = rows_run(need + 200)
    np.testing.assert_array_equal(plain.masks, masks)
    assert used == {-(-(need + 200) // 32) * 32}
    # below the grasps' own buckets: each grasp that fits runs at exactly that capacity (its
    # zones trimmed), the others at their own bucket; the regions do not change
    sizes = sorted(zmod.rows_needed(x) for x in h)
    cut = sizes[len(sizes) // 2]
    r_min = -(-cut // 32) * 32
    assert r_min < ztab.bucket(cut)   # not vacuous: the grasps at the cut are trimmed
    masks, used = rows_run(cut)
    np.testing.assert_array_equal(plain.masks, masks)
    assert used <= {r_min} | {ztab.bucket(n) for n in sizes if n > r_min}
    for bad in (0, -3, 2.5, True):
        with pytest.raises(icr.InvalidOptionError, match="min_zone_rows"):
            icr.compute_icr_batch(obj, g, contact=c, tws=TWS, min_zone_rows=bad)


def test_small_groups_on_big_meshes_run_unpadded():
    """A capacity group smaller than batch_size runs at the next power of two of its size where
    padding would carry large (problems x vertices) arrays (the engine's calls on a 100k-vertex
    mesh: test_big.py)."""
    from icr_jax.engine import _schedule as smod

    assert smod.group_batch_size(3, 64, 4, 2911) == 64             # 64 * 4 * 2912 entries: padded
    assert smod.group_batch_size(3, 64, 4, 186303) == 4            # a 186k-vertex mesh: 4 grasps
    assert smod.group_batch_size(1, 64, 4, 186303) == 1
    assert smod.group_batch_size(17, 64, 4, 186303) == 32
    assert smod.group_batch_size(64, 64, 4, 186303) == 64          # full calls keep their shape
    assert smod.group_batch_size(100, 64, 4, 186303) == 64


@pytest.mark.slow
def test_prepared_reused_across_tests():
    """prepared= (prepare_batch once) gives the regions of the plain calls for both tests, and
    is refused for other grasps, another contact model or another TWS."""
    obj = icr_obj("cup")
    c = icr.Frictional(mu=0.5, edges=6)
    g, h = icr.random_grasps(obj, c, 4, 5, seed=8, return_hulls=True)
    bad_row = np.array([[0, 0, 1, 2]])                          # repeated vertex: INVALID_GRASP
    grasps = np.concatenate([g, bad_row])
    preps = prepare_batch(obj, grasps, c, TWS)
    for test in ("primitive", "lp"):
        plain = icr.compute_icr_batch(obj, grasps, contact=c, tws=TWS, test=test)
        reused = icr.compute_icr_batch(obj, grasps, contact=c, tws=TWS, test=test, prepared=preps)
        np.testing.assert_array_equal(plain.masks, reused.masks)
        np.testing.assert_array_equal(plain.status, reused.status)
        assert reused.status[-1] == int(icr.Status.INVALID_GRASP)
    bad = {
        "other grasps": dict(grasps=grasps[::-1]),
        "other contact": dict(contact=icr.Frictional(mu=0.6, edges=6)),
        "other TWS": dict(tws=icr.InsphereTWS(0.5)),
        "both": dict(hulls=list(h) + [None]),
        "length": dict(prepared=preps[:-1]),
        "type": dict(prepared=[None] * len(preps)),
    }
    for name, kw in bad.items():
        args = dict(grasps=grasps, contact=c, tws=TWS, prepared=preps)
        args.update(kw)
        with pytest.raises(icr.InvalidOptionError, match="prepared|hulls"):
            icr.compute_icr_batch(obj, args.pop("grasps"), **args)
