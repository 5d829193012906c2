"""The streamed batch (kernels beside the host preparation) and its host-side fast paths.

* ``compute_icr_batch`` runs kernel calls while the pool prepares the next grasps: the regions
  equal those of ``compute_icr`` and of the plain lane kernel whatever the order of OK and
  failing grasps; the calls it plans depend only on the grasps (a second run compiles nothing
  and plans the same shapes); ``throw=True`` still raises the first failing grasp's error.
* ``zones.search_zones`` (one stable sort, a masked write) builds exactly the zones of the
  per-pair construction ``zones._incidence`` (kept for ``zone_lists``), on several models and
  contact models.
* ``zones.zone_table(..., out=)`` packs into reused buffers what a fresh table holds, wherever
  the kernels read; ``zones.host_buffer`` is aligned and filled.
* ``SearchZones.finger_real`` gives ``decide_host`` the decisions of the full ``finger``, and
  ``inclusion.primitive_host`` on ``SearchZones.finger_ids`` its primitive decisions.
* ``gws.grasp_wrench_space`` checks the rank only where it can matter: flat point sets still
  raise HullError naming the span.
"""
from __future__ import annotations

import threading

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import icr_jax as icr
from icr_jax.grasp import _gws as gmod
from icr_jax.grasp import _zones as zmod
from icr_jax.device import _zone_table as ztab
from icr_jax.finish._host import decide_host, primitive_host
from icr_jax.grasp._tws import epsilon
from icr_jax.grasp._wrenches import wrench_table
from icr_jax.engine._xla_flags import native_loops

from conftest import icr_obj

TWS = icr.InsphereTWS(0.75)
SETTINGS = dict(derandomize=True, deadline=None, database=None, print_blob=True,
                suppress_health_check=[HealthCheck.too_slow])


def _reference_zones(gws, eps, N):
    """The zones as the per-pair construction of _incidence places them (an independent check)."""
    fn, zn, slot, fid, count, _ = zmod._incidence(gws, N)
    Z, R = max(gws.num_columns, 1), ztab.bucket(int(slot.max(initial=0)) + 1)
    facets = np.full((N, Z, R), -1, np.int32)
    facets[fn, zn, slot] = fid
    return facets, count


@pytest.mark.parametrize("model,L,centre,N", [("cup", 8, True, 4), ("cup", 6, False, 3), ("Fish_5k", 4, True, 5)])
def test_search_zones_equal_the_per_pair_construction(model, L, centre, N):
    obj = icr_obj(model)
    c = icr.Frictional(mu=0.5, edges=L, centre_wrench=centre)
    W = wrench_table(obj, c)
    for g in icr.random_grasps(obj, c, N, 12, seed=1):
        h = icr.grasp_wrench_space(W[g])
        e = epsilon(TWS, h.A, h.b)
        z = zmod.search_zones(h, e, N)
        facets, count = _reference_zones(h, e, N)
        np.testing.assert_array_equal(z.facets, facets)
        np.testing.assert_array_equal(z.count, count)
        # and with a larger capacity given: the same zones, more padding
        zc = zmod.search_zones(h, e, N, capacity=(z.capacity[0], z.capacity[1] + 32))
        np.testing.assert_array_equal(zc.facets[:, :, :z.capacity[1]], z.facets)
        assert np.all(zc.facets[:, :, z.capacity[1]:] == -1)
    with pytest.raises(icr.CapacityError, match="capacity"):
        zmod.search_zones(h, e, N, capacity=(z.capacity[0], 1))


def test_host_buffer_is_aligned_and_filled():
    for shape, dtype, fill in (((3, 5), np.float32, 2.5), (7, np.int32, -1), ((2, 3, 4), np.int8, 0), (0, np.float64, 1)):
        a = ztab.host_buffer(shape, dtype, fill)
        assert a.size == 0 or a.ctypes.data % ztab.HOST_ALIGN == 0   # (an empty one has no data)
        assert a.dtype == np.dtype(dtype) and a.shape == ((shape,) if isinstance(shape, int) else shape)
        assert np.all(a == fill) and a.flags.writeable and a.flags.c_contiguous


def test_zone_table_reused_buffers_match_a_fresh_table():
    obj = icr_obj("cup")
    c = icr.Frictional(mu=0.5, edges=8)
    W = wrench_table(obj, c)
    zs = []
    for g in icr.random_grasps(obj, c, 4, 5, seed=2):
        h = icr.grasp_wrench_space(W[g])
        zs.append(zmod.search_zones(h, epsilon(TWS, h.A, h.b), 4))
    Z = max(z.capacity[0] for z in zs)
    R = max(z.capacity[1] for z in zs) + 32          # every grasp padded: the partial-copy path
    F = 4 * 4
    first = ztab.zone_table(zs[:4], F, Z, R, np.float32)
    for batch in (zs[1:2], zs[2:5]):
        fresh = ztab.zone_table(batch, F, Z, R, np.float32)
        reused = ztab.zone_table(batch, F, Z, R, np.float32, out=first)
        assert reused.facets is first.facets           # packed in place
        np.testing.assert_array_equal(reused.facets, fresh.facets)
        np.testing.assert_array_equal(reused.base, fresh.base)
        # the rows the kernels read: every facet id's row (id + base) and the padding row
        used = np.unique(np.where(fresh.facets >= 0, fresh.facets + fresh.base[:, None, None], -1))
        used = np.append(used[used >= 0], fresh.normals.shape[0] - 1)
        np.testing.assert_array_equal(reused.normals[used], fresh.normals[used])
        np.testing.assert_array_equal(reused.offsets[used], fresh.offsets[used])
        assert reused.offsets[-1] == ztab.PAD and not reused.normals[-1].any()
    with pytest.raises(icr.InvalidOptionError, match="out"):
        ztab.zone_table(zs[:1], F, Z, R + 32, np.float32, out=first)


@settings(max_examples=25, **SETTINGS)
@given(seed=st.integers(0, 2**31 - 1), mu=st.sampled_from([0.2, 0.5, 0.8]))
def test_finger_real_decides_as_finger(seed, mu):
    obj = icr_obj("cup")
    c = icr.Frictional(mu=mu, edges=6)
    W = wrench_table(obj, c)
    g = icr.random_grasps(obj, c, 4, 1, seed=seed % 1000)[0]
    h = icr.grasp_wrench_space(W[g])
    z = zmod.search_zones(h, epsilon(TWS, h.A, h.b), 4)
    rng = np.random.default_rng(seed)
    for n in range(4):
        A, e = z.finger(n)
        Ar, er = z.finger_real(n)
        cnt = int(z.count[n])
        assert Ar.shape[0] == cnt and Ar.shape[1] <= A.shape[1]
        np.testing.assert_array_equal(Ar, A[:cnt, :Ar.shape[1]])
        np.testing.assert_array_equal(er, e[:cnt, :er.shape[1]])
        assert np.all(e[:cnt, er.shape[1]:] == ztab.PAD)      # nothing real was cut
        for s in np.append(rng.integers(0, obj.num_points, 12), g[n]):
            for test in ("primitive", "lp"):
                assert decide_host(test, A, e, W[s], cnt) == decide_host(test, Ar, er, W[s], cnt)


@pytest.mark.parametrize("mu,L,centre", [(0.5, 8, True), pytest.param(0.2, 6, False, marks=pytest.mark.slow),
                                         pytest.param(0.8, 4, True, marks=pytest.mark.slow)])
def test_primitive_host_decides_as_decide_host(mu, L, centre):
    """The id-based primitive decision equals decide_host's on the padded zones, on every vertex
    of each region and its neighbours (where the decisions are close) and on random ones."""
    obj = icr_obj("cup")
    c = icr.Frictional(mu=mu, edges=L, centre_wrench=centre)
    W = wrench_table(obj, c)
    rng = np.random.default_rng(3)
    passed = failed = 0
    for g in icr.random_grasps(obj, c, 4, 6, seed=2):
        h = icr.grasp_wrench_space(W[g])
        z = zmod.search_zones(h, epsilon(TWS, h.A, h.b), 4)
        regions = icr.compute_icr(obj, g, contact=c, tws=TWS).regions
        for n in range(4):
            A, e = z.finger(n)
            cnt = int(z.count[n])
            ids, starts = z.finger_ids(n)
            assert len(starts) == cnt and ids.size == int((z.facets[n] >= 0).sum())
            ring = obj.indices[np.concatenate([np.arange(obj.indptr[v], obj.indptr[v + 1]) for v in regions[n]])]
            for s in np.unique(np.concatenate([regions[n], ring, rng.integers(0, obj.num_points, 8)])):
                want = decide_host("primitive", A, e, W[s], cnt)[0]
                assert primitive_host(z.normals, z.offsets, ids, starts, W[s]) == want, (g.tolist(), n, s)
                passed += want
                failed += not want
    assert passed and failed


def test_flat_point_sets_still_raise_naming_the_span():
    obj = icr_obj("cup")
    W = icr.primitive_wrenches(obj, icr.Frictional(0.5, 8))
    for pts, span in ((W[[5, 5, 5, 5]], "spanning 3 of 6"), (np.zeros((4, 9, 6)), "spanning 0 of 6")):
        with pytest.raises(icr.HullError, match=span):
            icr.grasp_wrench_space(pts)
    # a joggled (QJ) hull of a flat set is a sliver that Qhull accepts: only the rank check,
    # run because no facet clears the origin, can refuse it
    with pytest.raises(icr.HullError, match="spanning 3 of 6"):
        icr.grasp_wrench_space(W[[5, 5, 5, 5]], attempts=(("QJ Qt", "QJ"),))
    # a force-closure grasp is never rank-checked, and a full-rank non-force-closure one passes it
    h = icr.grasp_wrench_space(W[icr.random_grasps(obj, icr.Frictional(0.5, 8), 4, 1, seed=0)[0]])
    assert h.force_closure
    gmod._check_rank(h.wrenches, [])


def _mixed_rows(obj, c, count, seed):
    """Force-closure grasps interleaved with rows that fail (repeated id, out of range, not FC)."""
    g = icr.random_grasps(obj, c, 4, count, seed=seed)
    bad = [np.array([0, 0, 1, 2]), np.array([1, 2, 3, obj.num_points + 5])]
    rows = []
    for i, r in enumerate(g):
        rows.append(r)
        if i % 5 == 2:
            rows.append(bad[(i // 5) % 2])
    return np.stack(rows)


@pytest.mark.parametrize("kernel", [pytest.param("auto", marks=pytest.mark.slow), "lanes"])
def test_streamed_batch_equals_compute_icr(kernel):
    obj = icr_obj("cup")
    c = icr.Frictional(mu=0.5, edges=6)
    rows = _mixed_rows(obj, c, 21, seed=11)
    # small calls: many of them, planned while the pool still prepares the rest
    r = icr.compute_icr_batch(obj, rows, contact=c, tws=TWS, batch_size=4, kernel=kernel, threads=2)
    assert (r.status != 0).sum() == 4 and (r.status == 0).sum() == 21
    for i, row in enumerate(rows):
        if r.status[i] != 0:
            assert not r.masks[i].any() and not r.sizes[i].any()
            continue
        one = icr.compute_icr(obj, row, contact=c, tws=TWS)
        for n in range(4):
            np.testing.assert_array_equal(r.regions[i][n], one.regions[n])
        np.testing.assert_array_equal(r.sizes[i], r.masks[i].sum(axis=1))
    with pytest.raises(icr.InvalidGraspError, match="repeated"):
        icr.compute_icr_batch(obj, rows, contact=c, tws=TWS, batch_size=4, kernel=kernel, throw=True)


@pytest.mark.slow
@pytest.mark.skipif(not native_loops(), reason="the native kernel needs XLA's loop option (icr_jax.engine._xla_flags)")
def test_native_schedule_depends_only_on_the_grasps():
    """The calls planned (their shapes and grasps) are the same in two runs; the second compiles
    nothing.  Near the end of the batch the calls are smaller but keep the shape."""
    obj = icr_obj("cup")
    c = icr.Frictional(mu=0.5, edges=8)
    g = icr.random_grasps(obj, c, 4, 40, seed=6)
    with icr.Engine(obj, c, icr.Method(batch_size=16)) as engine:
        first = engine.run(g, TWS)
        plan1 = engine.last_calls
        second = engine.run(g, TWS)
        assert engine.last_calls == plan1
    assert second.timing_s["compile"] == 0.0
    np.testing.assert_array_equal(first.masks, second.masks)
    sizes = [len(call.grasps) for call in plan1]
    # full calls of 16, then (fewer than 16 grasps left to prepare) a call as soon as 4 are ready
    assert sizes[0] == 16 and max(sizes) == 16 and sizes[-1] <= 4 and len(sizes) >= 4, sizes
    assert {call.batch_size for call in plan1} == {16}                  # one shape throughout
    assert sorted(i for call in plan1 for i in call.grasps) == list(range(40))
    lanes = icr.compute_icr_batch(obj, g, contact=c, tws=TWS, kernel="lanes")
    np.testing.assert_array_equal(first.masks, lanes.masks)


def test_engine_hands_its_buffers_on_and_keeps_its_pools():
    """A run takes the host buffers the run before gave back (the same arrays, the same
    regions), a failed run leaves the next one right, and the thread pools are kept (lent to
    one run at a time)."""
    from icr_jax.engine._engine import BufferCache, _Pools

    obj = icr_obj("cup")
    c = icr.Frictional(mu=0.5, edges=6)
    g = icr.random_grasps(obj, c, 4, 12, seed=8)
    engine = icr.Engine(obj, c, icr.Method(batch_size=4))
    first = engine.run(g, TWS)
    kept = engine.buffers.keys()
    assert any(k[0] == "zones" for k in kept) and any(k[0] == "overrides" for k in kept)
    bad = np.vstack([g[:5], [[0, 0, 1, 2]], g[5:]])
    with pytest.raises(icr.InvalidGraspError):
        engine.run(bad, TWS, throw=True)
    assert set(kept) <= set(engine.buffers.keys())     # given back after the failure too
    second = engine.run(g, TWS)
    np.testing.assert_array_equal(first.masks, second.masks)
    engine.close()
    # pools are lent, not shared: two runs at once get two, and both are kept
    lent = _Pools(keep=2)
    with lent.lease("kernel", 1) as a, lent.lease("kernel", 1) as b:
        assert a is not b
    with lent.lease("kernel", 1) as c2:
        assert c2 in (a, b)
    assert len(lent._free[("kernel", 1)]) == 2
    lent.close()
    # the cache keeps at most its byte budget
    small = BufferCache(1000)
    small.give("a", np.zeros(600, np.uint8))
    small.give("b", np.zeros(600, np.uint8))
    assert small.take("b") is None and small.take("a") is not None and small.take("a") is None


def test_engine_cache_gives_threads_asking_at_once_one_engine():
    cup = icr.data.cup()
    cache = icr.EngineCache()
    start = threading.Barrier(4)
    got = []

    def ask():
        start.wait()
        got.append(cache.get(cup, icr.Frictional(mu=0.3, edges=5)))

    threads = [threading.Thread(target=ask) for _ in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert len(got) == 4 and len({id(e) for e in got}) == 1 and len(cache) == 1


def test_compute_icr_runs_one_grasp_calls_with_a_method_of_the_callers():
    """A Method that leaves batch_size open gives compute_icr one-grasp kernel calls (not 64-grasp
    ones padded with 63 empty grasps); one that sets it is obeyed.  compute_icr and
    compute_icr_batch share the engine of a Method (one copy of the wrench tables per object
    and contact model), each with its own calls."""
    cup = icr.data.cup()
    cache = icr.EngineCache()
    assert icr.Method().batch_size is None
    for n, (method, want) in enumerate(((icr.Method(min_zone_rows=256), 1),
                                        (icr.Method(min_zone_rows=256, batch_size=2), 2))):
        r = icr.compute_icr(cup, icr.data.CUP_GRASP, method=method, engines=cache)
        assert r.status == icr.Status.OK
        eng = cache.get(cup, None, method)
        assert eng.last_calls and {c.batch_size for c in eng.last_calls} == {want}
        assert len(cache) == n + 1   # the engine that ran is the one looked up
    method = icr.Method(min_zone_rows=256)
    b = icr.compute_icr_batch(cup, np.stack([icr.data.CUP_GRASP] * 3), method=method, engines=cache)
    assert len(cache) == 2 and (b.masks[1] == r.masks).all()
    calls = cache.get(cup, None, method).last_calls   # one call of the batch's size, not three of one
    assert len(calls) == 1 and calls[0].grasps == (0, 1, 2) and calls[0].batch_size > 1


def test_engine_cache_is_bounded_and_keyed_by_method():
    """compute_icr_batch takes its engine from the EngineCache it is given: one per (object,
    contact, Method), at most maxsize, the oldest closed."""
    obj = icr_obj("cup")
    c = icr.Frictional(mu=0.5, edges=6)
    g = icr.random_grasps(obj, c, 4, 3, seed=8)
    cache = icr.EngineCache(maxsize=2)
    a = icr.compute_icr_batch(obj, g, contact=c, tws=TWS, engines=cache)
    e1 = cache.get(obj, c)
    assert len(cache) == 1 and cache.get(obj, c, icr.Method()) is e1
    # two more Methods of one kernel shape between them (host threads change no shape)
    b = icr.compute_icr_batch(obj, g, contact=c, tws=TWS, engines=cache, batch_size=4)
    icr.compute_icr_batch(obj, g, contact=c, tws=TWS, engines=cache, batch_size=4, threads=1)
    assert len(cache) == 2 and cache.get(obj, c) is not e1          # the first was evicted
    assert cache.get(obj, c).buffers is cache.buffers                # one buffer budget for all
    np.testing.assert_array_equal(a.masks, b.masks)
    with pytest.raises(icr.InvalidOptionError, match="unknown option"):
        icr.compute_icr_batch(obj, g, contact=c, engines=cache, batchsize=2)
    cache.clear()
    assert len(cache) == 0


def test_results_are_pytrees_with_cached_regions():
    """BatchResult and ICRResult are frozen pytrees of their arrays; regions are built once;
    result(i) is grasp i's ICRResult, equal to compute_icr's, and throw=True raises the status's
    own ICRError subclass."""
    import dataclasses

    import jax

    obj = icr_obj("cup")
    c = icr.Frictional(mu=0.5, edges=6)
    g = icr.random_grasps(obj, c, 4, 2, seed=8)
    not_fc = [10, 11, 12, 13]                        # neighbouring vertices on the rim: not force closure
    b = icr.compute_icr_batch(obj, np.vstack([g, [not_fc]]), contact=c, tws=TWS)
    assert b.regions is b.regions
    with pytest.raises(dataclasses.FrozenInstanceError):
        b.masks = None
    leaves = jax.tree_util.tree_leaves(b)
    # array leaves: ndarrays, and the timings as float64 scalars
    assert {type(x) for x in leaves} == {np.ndarray, np.float64} and any(x is b.masks for x in leaves)
    doubled = jax.tree_util.tree_map(lambda x: x, b)
    assert isinstance(doubled, icr.BatchResult) and doubled.messages == b.messages
    assert doubled.timing_s == b.timing_s and doubled.conditions == b.conditions
    # the same computation again (other timings): the same tree, so one trace of a jitted
    # function, and results that stack leaf by leaf
    again = icr.compute_icr_batch(obj, np.vstack([g, [not_fc]]), contact=c, tws=TWS)
    assert jax.tree.structure(again) == jax.tree.structure(b)
    traces = []
    total = jax.jit(lambda r: traces.append(1) or r.sizes.sum())
    assert int(total(b)) == int(total(again)) == int(b.sizes.sum()) and len(traces) == 1
    stacked = jax.tree.map(lambda *x: np.stack(x), b, again)
    assert stacked.masks.shape == (2,) + b.masks.shape and stacked.timing_s["total"].shape == (2,)
    # static data equal only where it is the same: a tuple and a list (one JSON text) are not
    ident = jax.jit(lambda r: r)
    assert ident(dataclasses.replace(b, conditions={"g": (1, 2)})).conditions == {"g": (1, 2)}
    assert ident(dataclasses.replace(b, conditions={"g": [1, 2]})).conditions == {"g": [1, 2]}
    # a BatchResult-shaped in_axes spec: vmap over the grasps, the timings unmapped
    axes = jax.tree.unflatten(jax.tree.structure(b), [0 if np.ndim(x) else None for x in jax.tree.leaves(b)])
    np.testing.assert_array_equal(jax.vmap(lambda r: r.sizes.sum(), in_axes=(axes,))(b), b.sizes.sum(axis=1))
    one = b.result(0)
    direct = icr.compute_icr(obj, g[0], contact=c, tws=TWS)
    assert isinstance(one, icr.ICRResult) and one.status == icr.Status.OK
    for x, y in zip(one.regions, direct.regions):
        np.testing.assert_array_equal(x, y)
    assert (one.num_facets, one.qhull_options) == (direct.num_facets, direct.qhull_options)
    np.testing.assert_array_equal(one.num_zones, direct.num_zones)
    assert one.conditions == direct.conditions
    # array leaves: ndarrays, the radii and timings as float64 and the counts as int64 scalars
    assert {type(x) for x in jax.tree_util.tree_leaves(direct)} == {np.ndarray, np.float64, np.int64}
    # the hull is static by identity (its arrays cannot be compared): a result with its hull
    # goes through jit, pickled too, and comes back with the same hull and strings
    import pickle
    for r in (direct, pickle.loads(pickle.dumps(direct))):
        back = jax.jit(lambda r: r)(r)
        assert back.gws is r.gws and back.message == r.message and back.conditions == r.conditions
        assert int(back.num_facets) == r.num_facets and int(total(r)) == r.num_points
    assert b.status[2] == icr.Status.NOT_FORCE_CLOSURE
    assert b.result(2).status == icr.Status.NOT_FORCE_CLOSURE and b.result(2).num_points == 0
    with pytest.raises(icr.NotForceClosureError) as ei:
        b.result(2, throw=True)
    assert ei.value.insphere_radius == b.insphere_radius[2]


def test_clear_caches_keeps_compile_timing_and_planning_right():
    """After jax.clear_caches() the engine's registry forgets the shapes, and the next run's
    compile time is reported again."""
    import jax

    obj = icr_obj("cup")
    c = icr.Frictional(mu=0.5, edges=6)
    g = icr.random_grasps(obj, c, 4, 4, seed=8)
    with icr.Engine(obj, c, icr.Method(batch_size=4)) as engine:
        first = engine.run(g, TWS)
        assert engine.registry.shapes()
        assert engine.run(g, TWS).timing_s["compile"] == 0.0
        jax.clear_caches()
        assert not engine.registry.shapes()
        again = engine.run(g, TWS)
        assert again.timing_s["compile"] > 0.0 and engine.registry.shapes()
    np.testing.assert_array_equal(first.masks, again.masks)
