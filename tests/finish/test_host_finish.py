"""Host completion of the growth (``icr.finish_on_host``) and the kernel's data path.

After a pessimistic frontier run, the undecided vertices are decided on the host and the
growth goes on from those that pass, on the host, instead of a device rerun.  Checked here:

* against the exact region computed independently of the growth code (a plain BFS from the
  seed, each vertex it reaches decided by the float64 host test alone), from pessimistic
  states cut at the vertex whose loss cuts off the most of the region;
* the ``limit``: more host tests than allowed hands the problem back (None, with the decisions
  made so far, which the device rerun then uses as overrides);
* in ``compute_icr_batch`` and ``compute_icr``: with the host completion disabled (every
  problem with an undecided vertex rerun on the device) the regions are the same.
"""
from __future__ import annotations

from collections import deque

import numpy as np
import pytest

import icr_jax as icr
from icr_jax.grasp import _prepare as core
from icr_jax.finish import _certify as certify
from icr_jax.device import _zone_table as ztab
from icr_jax.finish._host import decide_host
from icr_jax.grasp._wrenches import wrench_table

from conftest import icr_obj

# the module on one xdist worker (--dist loadgroup), so its module fixtures are built once
pytestmark = pytest.mark.xdist_group("test_host_finish")

CONTACT = icr.Frictional(mu=0.5, edges=8, centre_wrench=True)
TWS = icr.InsphereTWS(0.75)


@pytest.fixture(scope="module")
def cup():
    return icr_obj("cup")


def _component(seed, ok, indptr, indices):
    """Plain BFS: the vertices of ``ok`` connected to ``seed`` (seed always in)."""
    seen = {seed}
    q = deque([seed])
    while q:
        v = q.popleft()
        for w in indices[indptr[v]:indptr[v + 1]]:
            w = int(w)
            if w not in seen and ok[w]:
                seen.add(w)
                q.append(w)
    m = np.zeros(ok.shape, bool)
    m[list(seen)] = True
    return m


def _decided_component(seed, passes, S, indptr, indices):
    """The plain BFS of ``_component``, deciding each vertex it reaches once (``passes(v)``):
    (ok, region), ``ok`` the decisions of the seed, the region and its boundary, False beyond.
    A BFS from the seed over ``ok``, or over ``ok`` with region vertices turned off, reads no
    other vertex, so it gives what the pass mask of every vertex would."""
    ok = np.zeros(S, bool)
    ok[seed] = passes(seed)
    seen, q = {seed}, deque([seed])
    while q:
        v = q.popleft()
        for w in indices[indptr[v]:indptr[v + 1]]:
            w = int(w)
            if w not in seen:
                seen.add(w)
                ok[w] = passes(w)
                if ok[w]:
                    q.append(w)
    region = np.zeros(S, bool)
    region[[v for v in seen if v == seed or ok[v]]] = True
    return ok, region


@pytest.fixture(scope="module")
def exact(cup):
    """(prep, W64, per finger: (pass mask of the region and its boundary, exact region)) for two
    cup grasps.  A plain BFS from the seed decides each vertex it reaches (the region and its
    boundary) by the float64 host test alone (decide_host); the region is what it reaches
    through passing vertices (checked against ``_component`` over the same decisions)."""
    W64 = wrench_table(cup, CONTACT)
    out = []
    for g in icr.random_grasps(cup, CONTACT, 4, 2, seed=5):
        prep = core.prepare_grasp(W64, g, TWS)
        fingers = []
        for n in range(4):
            A, e = prep.zones.finger(n)
            count = int(prep.zones.count[n])
            ok, region = _decided_component(int(g[n]), lambda s: decide_host("primitive", A, e, W64[s], count)[0],
                                            cup.num_points, cup.indptr, cup.indices)
            np.testing.assert_array_equal(region, _component(int(g[n]), ok, cup.indptr, cup.indices))
            fingers.append((ok, region))
        out.append((prep, W64, fingers))
    return out


def _states(region, seed, ok, indptr, indices):
    """Pessimistic states (vertices lost, member, undecided) a device run may leave: every
    neighbour of the seed undecided (the host grows the whole region), and one region vertex u
    undecided, for the three u whose loss cuts off the most."""
    nb = indices[indptr[seed]:indptr[seed + 1]]
    member = np.zeros_like(region)
    member[seed] = True
    und = np.zeros_like(region)
    und[nb] = True
    states = [(int(region.sum()) - 1, member, und)]
    cuts = []
    for u in np.flatnonzero(region):
        if u == seed:
            continue
        okc = ok.copy()
        okc[u] = False
        member = _component(seed, okc, indptr, indices)
        und = np.zeros_like(region)
        und[u] = True
        cuts.append((int(region.sum() - member.sum()), member, und))
    cuts.sort(key=lambda t: -t[0])
    return states + cuts[:3]


@pytest.mark.slow
def test_finish_on_host_recovers_the_exact_region(cup, exact):
    checked = 0
    for prep, W64, fingers in exact:
        for n, (ok, region) in enumerate(fingers):
            seed = int(prep.grasp[n])
            for lost, member, und in _states(region, seed, ok, cup.indptr, cup.indices):
                m, decided, _ = certify.finish_on_host("primitive", W64, prep.zones, n, member, und,
                                                    cup.indptr, cup.indices, limit=10_000)
                assert m is not None
                np.testing.assert_array_equal(m, region)
                first = {v for v, _ in decided[:int(und.sum())]}
                assert first == set(np.flatnonzero(und).tolist())    # the undecided ones first
                # every lost vertex was decided (passed) on the host, and nothing twice
                assert sum(p for _, p in decided) == lost
                assert len({v for v, _ in decided}) == len(decided)
                checked += 1
    assert checked >= 20


def test_finish_on_host_hands_back_over_the_limit(cup, exact):
    # the largest region of these grasps
    prep, W64, fingers, n = max(((p, w, f, n) for p, w, f in exact for n in range(4)),
                                key=lambda t: t[2][t[3]][1].sum())
    ok, region = fingers[n]
    seed = int(prep.grasp[n])
    lost, member, und = _states(region, seed, ok, cup.indptr, cup.indices)[0]
    assert lost >= 3
    limit = int(und.sum()) + 1
    m, decided, _ = certify.finish_on_host("primitive", W64, prep.zones, n, member, und,
                                        cup.indptr, cup.indices, limit=limit)
    assert m is None and len(decided) == limit
    m, decided, _ = certify.finish_on_host("primitive", W64, prep.zones, n, member, und,
                                        cup.indptr, cup.indices, limit=0)
    assert m is None and decided == []


def test_failing_undecided_vertex_changes_nothing(cup, exact):
    prep, W64, fingers = exact[0]
    ok, region = fingers[0]
    # a boundary vertex of the region (a neighbour that fails), reported undecided
    nb = np.zeros_like(region)
    for v in np.flatnonzero(region):
        nb[cup.indices[cup.indptr[v]:cup.indptr[v + 1]]] = True
    u = int(np.flatnonzero(nb & ~region)[0])
    und = np.zeros_like(region)
    und[u] = True
    m, decided, _ = certify.finish_on_host("primitive", W64, prep.zones, 0, region, und, cup.indptr, cup.indices)
    np.testing.assert_array_equal(m, region)
    assert decided == [(u, False)]


@pytest.mark.parametrize("test", ["primitive", pytest.param("lp", marks=pytest.mark.slow)])
def test_regions_same_without_host_completion(cup, monkeypatch, test):
    """Every problem with undecided vertices rerun on the device (limit 0) gives the same regions."""
    grasps = icr.random_grasps(cup, CONTACT, 4, 48, seed=0)
    kw = dict(contact=CONTACT, tws=TWS, test=test)
    with_host = icr.compute_icr_batch(cup, grasps, **kw)
    assert with_host.host_decisions.sum() > 0      # these grasps do have undecided vertices
    monkeypatch.setattr(certify, "HOST_GROWTH_LIMIT", 0)
    rerun = icr.compute_icr_batch(cup, grasps, **kw)
    np.testing.assert_array_equal(with_host.masks, rerun.masks)
    i = int(np.argmax(with_host.host_decisions))
    single = icr.compute_icr(cup, grasps[i], **kw)
    for n, reg in enumerate(single.regions):
        assert set(np.flatnonzero(with_host.masks[i, n])) == set(int(v) for v in reg)


# ----------------------------------------------------------------------------- the zone table

def _problems(cup, count, seed, dtype=np.float32):
    from icr_jax.engine._preparation import prepare_batch
    from icr_jax.kernels._tables import device_tables
    grasps = icr.random_grasps(cup, CONTACT, 4, count, seed=seed)
    preps = prepare_batch(cup, grasps, CONTACT, TWS, None, None)
    Wd, nbd, wscale = device_tables(cup, CONTACT, dtype)
    Z = max(p.zones.capacity[0] for p in preps)
    R = max(p.zones.capacity[1] for p in preps)
    return preps, Wd, nbd, wscale, Z, R


@pytest.mark.slow
def test_zone_table_gives_the_dense_zones_growth(cup):
    """grow_many from a ZoneTable (facet ids, gathered per lane) equals grow_many from the padded
    (F, Z, R, K) zones, including padding problems and the overrides."""
    import jax.numpy as jnp
    from icr_jax.device import _growth as growth
    from icr_jax.kernels._tables import decision_band
    preps, Wd, nbd, wscale, Z, R = _problems(cup, 5, 3)
    N, S = 4, cup.num_points
    F = len(preps) * N + 3                        # three padding problems
    K = preps[0].zones.normals.shape[1]
    A = np.zeros((F, Z, R, K), np.float32)
    e = np.full((F, Z, R), ztab.PAD, np.float32)
    seeds = np.full(F, S, np.int32)
    band = np.zeros(F, np.float32)
    for j, p in enumerate(preps):
        z, r = p.zones.capacity
        a, ee = p.zones.gather(np.float32)
        A[j * N:(j + 1) * N, :z, :r], e[j * N:(j + 1) * N, :z, :r] = a, ee
        seeds[j * N:(j + 1) * N] = p.grasp
        band[j * N:(j + 1) * N] = decision_band(np.float32, wscale, p.eps)
    overrides = np.zeros((F, S + 1), np.int8)
    overrides[1, cup.indices[cup.indptr[seeds[1]]]] = growth.FAIL     # one forced decision
    table = ztab.zone_table([p.zones for p in preps], F, Z, R, np.float32)
    assert sum(p.zones.normals.shape[0] for p in preps) < ztab.table_rows(F, Z, R, K)
    kw = dict(test="primitive", lanes=6, queue_capacity=S, chunk=8, optimistic=False)
    dense = growth.grow_many(Wd, nbd, jnp.asarray(seeds), jnp.asarray(A), jnp.asarray(e), jnp.asarray(overrides),
                             jnp.asarray(band), **kw)
    tab = growth.grow_many(Wd, nbd, jnp.asarray(seeds), table, None, jnp.asarray(overrides), jnp.asarray(band), **kw)
    for a, b in zip(dense[:3], tab[:3]):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    assert np.asarray(dense.member)[:len(preps) * N].sum() > len(preps) * N      # regions beyond the seeds
    with pytest.raises(icr.InvalidOptionError, match="e must be None"):
        growth.grow_many(Wd, nbd, jnp.asarray(seeds), table, jnp.asarray(e), jnp.asarray(overrides),
                         jnp.asarray(band), **kw)


@pytest.mark.parametrize("n_fingers,edges", [(3, 4), (3, 6), (4, 8), (5, 10)])
def test_table_rows_bound_is_the_zone_row_count(n_fingers, edges):
    """A grasp's facets fill exactly H K zone rows (each facet is a simplex of K GWS vertices),
    which is what table_rows relies on; checked on cup grasps of several sizes."""
    cup = icr_obj("cup")
    contact = icr.Frictional(mu=0.6, edges=edges, centre_wrench=True)
    from icr_jax.engine._preparation import prepare_batch
    grasps = icr.random_grasps(cup, contact, n_fingers, 4, seed=n_fingers)
    for p in prepare_batch(cup, grasps, contact, TWS, None, None):
        H, K = p.zones.normals.shape
        assert int((p.zones.facets >= 0).sum()) == H * K


def test_zone_table_rejects_zones_that_do_not_fit(cup):
    preps, *_, Z, R = _problems(cup, 2, 4)
    with pytest.raises(icr.CapacityError, match="do not fit"):
        ztab.zone_table([p.zones for p in preps], 4, Z, R, np.float32)      # 8 problems into 4
    with pytest.raises(icr.CapacityError, match="do not fit"):
        ztab.zone_table([p.zones for p in preps], 8, Z, R // 2, np.float32)  # rows too few
