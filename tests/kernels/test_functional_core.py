"""The functional core (icr_jax.kernels): jit + vmap of vertex_tests and grow, finished on the host,
gives exactly compute_icr_batch's regions, and the certified codes are the exact decisions.

The independent checks: compute_icr_batch (its own kernels, schedule and host re-decisions) for
the regions, its explore="all" masks and inclusion.decide_host (float64 numpy) for the codes.
The 64-grasp comparisons are marked slow (a vmapped batch runs every grasp for as many loop
steps as its slowest one, tens of seconds on 2 cores), and so are the tests that compile
kernels of their own shapes; the quick ones share one batch of 8 grasps.
"""
from __future__ import annotations

import jax
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import icr_jax as icr
from icr_jax import data
from icr_jax.kernels import _functional as kernels
from icr_jax.finish._host import decide_host
from icr_jax.result import Status
from icr_jax.grasp._wrenches import primitive_wrenches
from icr_jax.grasp._zones import SearchZones

# the module on one xdist worker (--dist loadgroup), so its module fixtures are built once
pytestmark = pytest.mark.xdist_group("test_kernels")

TWS = icr.InsphereTWS(0.75)
SMALL = icr.Frictional(mu=0.5, edges=4)      # the quick tests: smaller hulls, fewer columns
FULL = icr.Frictional(mu=0.5, edges=8)       # the paper's benchmark contact


def not_force_closure(obj, contact, rng):
    """A random 4-finger grasp that is not force closure (checked with Qhull)."""
    W = primitive_wrenches(obj, contact)
    while True:
        g = rng.choice(obj.num_points, 4, replace=False)
        if not icr.grasp_wrench_space(W[g]).force_closure:
            return g


def batch_of(obj, contact, count, seed):
    """``count`` random force-closure grasps with one that is not force closure in row 1."""
    g = icr.random_grasps(obj, contact, 4, count=count, seed=seed)
    g[1] = not_force_closure(obj, contact, np.random.default_rng(seed))
    return g


@pytest.fixture(scope="module")
def cup():
    return data.cup()


@pytest.fixture(scope="module")
def small(cup):
    """8 cup grasps, primitive test, float32 device dtype: prepared, codes, growth."""
    g = batch_of(cup, SMALL, 8, seed=3)
    p = kernels.prepare(cup, g, SMALL, TWS, test="primitive", dtype="float32")
    codes = np.asarray(jax.jit(jax.vmap(kernels.vertex_tests))(p))
    growth = jax.jit(jax.vmap(kernels.grow))(p)
    return g, p, codes, growth


def seed_mask(grasps, S):
    m = np.zeros(grasps.shape + (S,), bool)
    B, N = grasps.shape
    m[np.arange(B)[:, None], np.arange(N)[None, :], grasps] = True
    return m


def assert_same_batch(res, ref):
    np.testing.assert_array_equal(res.status, ref.status)
    np.testing.assert_array_equal(res.grasps, ref.grasps)
    np.testing.assert_array_equal(res.masks, ref.masks)
    np.testing.assert_array_equal(res.sizes, ref.sizes)
    assert res.messages == ref.messages
    assert res.qhull_options == ref.qhull_options
    np.testing.assert_array_equal(res.insphere_radius, ref.insphere_radius)
    assert [list(map(list, r)) for r in res.regions] == [list(map(list, r)) for r in ref.regions]


def assert_codes_exact(codes, grasps, exact_all):
    """Certified codes (not -1) equal the exact decisions (explore="all" masks; the seed, in
    every such mask, is not a decision)."""
    B, N, S = codes.shape
    assert codes.dtype == np.int8 and set(np.unique(codes)) <= {-1, 0, 1}
    certified = (codes != -1) & ~seed_mask(grasps, S)
    np.testing.assert_array_equal(codes[certified] == 1, exact_all.masks[certified])
    # too near the threshold to certify: a small minority
    assert (codes == -1).sum() <= 0.01 * codes.size


# ----------------------------------------------------------------------------- quick

def test_small_batch_equals_compute_icr_batch(cup, small):
    g, p, codes, growth = small
    assert growth.masks.shape == (8, 4, cup.num_points) and growth.overflow.shape == (8,)
    res = kernels.finish(p, growth)
    ref = icr.compute_icr_batch(cup, g, SMALL, TWS, test="primitive")
    assert_same_batch(res, ref)
    assert res.status[1] == Status.NOT_FORCE_CLOSURE and not res.masks[1].any()
    assert (ref.status == Status.OK).sum() == 7


def test_small_batch_codes_exact(cup, small):
    g, p, codes, _ = small
    assert codes.shape == (8, 4, cup.num_points)
    assert (codes[1] == 0).all()                      # not force closure: nothing qualifies
    exact = icr.compute_icr_batch(cup, g, SMALL, TWS, test="primitive", explore="all")
    assert_codes_exact(codes, g, exact)


def test_growth_contains_regions_and_flags_undecided(cup, small):
    g, p, codes, growth = small
    res = kernels.finish(p, growth)
    masks, und = np.asarray(growth.masks), np.asarray(growth.undecided)
    assert not np.asarray(growth.overflow).any()
    assert (res.masks <= masks).all()                 # optimistic growth holds every region
    # the growth's certain members are certified passes, its undecided ones undecided codes
    seeds = seed_mask(g, cup.num_points)
    assert (codes[masks & ~und & ~seeds] == 1).all()
    assert (codes[und] == -1).all()


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.data())
def test_codes_match_float64_host_decisions(small, draw):
    """Any certified code of a (grasp, finger, vertex) is the float64 host decision (decide_host)."""
    g, p, codes, _ = small
    b = draw.draw(st.sampled_from([0, 2, 3, 4, 5, 6, 7]), label="grasp")
    n = draw.draw(st.integers(0, 3), label="finger")
    s = draw.draw(st.integers(0, codes.shape[2] - 1), label="vertex")
    zones = SearchZones(p.facets[b], p.count[b].astype(np.int64), p.normals[b], p.offsets[b])
    A, e = zones.finger_real(n)
    W = primitive_wrenches(p.setup.obj, SMALL)
    passes, _ = decide_host("primitive", A, e, W[s], int(zones.count[n]))
    if codes[b, n, s] != -1:
        assert codes[b, n, s] == int(passes)


def test_prepared_is_a_batched_pytree(cup, small):
    g, p, _, _ = small
    for name, leaf in zip(kernels.Prepared._fields, jax.tree.leaves(p)):
        assert np.shape(leaf)[0] == 8, name
    # the object's tables are shared on the host (broadcast views, no copy per grasp)
    assert p.W.strides[0] == 0 and p.nbr.strides[0] == 0
    one = jax.tree.map(lambda x: x[0], p)
    assert jax.eval_shape(kernels.grow, one).masks.shape == (4, cup.num_points)
    assert jax.eval_shape(kernels.vertex_tests, one).shape == (4, cup.num_points)


@pytest.mark.slow
def test_capacity_shares_shapes_and_compiles(cup):
    a = batch_of(cup, SMALL, 3, seed=5)
    b = batch_of(cup, SMALL, 3, seed=6)
    need = kernels.prepare(cup, np.concatenate([a, b]), SMALL, TWS).setup.capacity
    cap = need._replace(rows=need.rows + 7)
    pa = kernels.prepare(cup, a, SMALL, TWS, capacity=cap)
    pb = kernels.prepare(cup, b, SMALL, TWS, capacity=cap)
    assert jax.tree.structure(pa) == jax.tree.structure(pb)
    assert [x.shape for x in jax.tree.leaves(pa)] == [x.shape for x in jax.tree.leaves(pb)]
    assert pa.facets.shape[2:] == (cap.zones, cap.rows)
    # a larger capacity is padding only: the same decisions
    small_cap = kernels.prepare(cup, a, SMALL, TWS)
    f = jax.jit(jax.vmap(kernels.vertex_tests))
    np.testing.assert_array_equal(f(pa), f(small_cap))


def test_capacity_too_small_names_the_need(cup):
    g = batch_of(cup, SMALL, 2, seed=5)
    need = kernels.prepare(cup, g, SMALL, TWS).setup.capacity
    with pytest.raises(icr.CapacityError, match=r"rows \d+ > 8"):
        kernels.prepare(cup, g, SMALL, TWS, capacity=need._replace(rows=8))
    with pytest.raises(icr.CapacityError, match=r"facets \d+ > 10"):
        kernels.prepare(cup, g, SMALL, TWS, capacity=need._replace(facets=10))
    with pytest.raises(icr.InvalidOptionError, match="capacity.queue"):
        kernels.prepare(cup, g, SMALL, TWS, capacity=need._replace(queue=0))
    with pytest.raises(icr.InvalidOptionError, match=f"capacity.queue must be an integer in 1..{cup.num_points}"):
        kernels.prepare(cup, g, SMALL, TWS, capacity=need._replace(queue=cup.num_points + 1))
    with pytest.raises(icr.InvalidOptionError, match="kernels.Capacity"):
        kernels.prepare(cup, g, SMALL, TWS, capacity=(9, 64, 512, 100))


@pytest.mark.slow
def test_queue_overflow_is_flagged_and_finish_refuses(cup):
    g = icr.random_grasps(cup, SMALL, 4, count=2, seed=8)
    need = kernels.prepare(cup, g, SMALL, TWS).setup.capacity
    p = kernels.prepare(cup, g, SMALL, TWS, capacity=need._replace(queue=2))
    growth = jax.jit(jax.vmap(kernels.grow))(p)
    assert np.asarray(growth.overflow).all()
    with pytest.raises(icr.CapacityError, match="overflowed a queue of capacity 2"):
        kernels.finish(p, growth)


def test_statuses_instead_of_exceptions(cup):
    """A TWS that fits no grasp: every grasp gets TWS_NOT_CONTAINED and the batch's message."""
    g = icr.random_grasps(cup, SMALL, 4, count=3, seed=9)
    g[1] = not_force_closure(cup, SMALL, np.random.default_rng(9))
    tws = icr.SphereTWS(radius=1.0)
    p = kernels.prepare(cup, g, SMALL, tws)
    none = np.zeros((3, 4, cup.num_points), bool)
    res = kernels.finish(p, kernels.Growth(none, none, np.zeros(3, bool)))
    ref = icr.compute_icr_batch(cup, g, SMALL, tws)
    assert list(res.status) == [Status.TWS_NOT_CONTAINED, Status.NOT_FORCE_CLOSURE, Status.TWS_NOT_CONTAINED]
    assert_same_batch(res, ref)
    np.testing.assert_array_equal(res.tws_radius, ref.tws_radius)


def test_bad_input(cup, small):
    _, p, _, growth = small
    with pytest.raises(icr.InvalidGraspError, match=r"grasps\[1\].*out of range"):
        kernels.prepare(cup, [[0, 1, 2, 3], [0, 1, 2, cup.num_points]], SMALL, TWS)
    with pytest.raises(icr.InvalidGraspError, match="repeated"):
        kernels.prepare(cup, [[0, 1, 1, 3]], SMALL, TWS)
    with pytest.raises(icr.InvalidGraspError, match="shape"):
        kernels.prepare(cup, [0, 1, 2, 3], SMALL, TWS)
    with pytest.raises(icr.InvalidOptionError, match="supports test"):
        kernels.prepare(cup, [[0, 1, 2, 3]], SMALL, TWS, test="roa")
    with pytest.raises(icr.InvalidOptionError, match="test must be"):
        kernels.prepare(cup, [[0, 1, 2, 3]], SMALL, TWS, test="lps")
    with pytest.raises(icr.InvalidOptionError, match=r"jax.vmap\(kernels.grow\)"):
        kernels.grow(p)
    with pytest.raises(icr.InvalidOptionError, match="vertex_tests takes a kernels.Prepared"):
        kernels.vertex_tests((1, 2))
    with pytest.raises(icr.InvalidOptionError, match="growth.masks must have shape"):
        kernels.finish(p, growth._replace(masks=growth.masks[:3]))
    with pytest.raises(icr.InvalidOptionError, match="float64"):
        kernels.finish(p._replace(normals=p.normals.astype(np.float32)), growth)


# ----------------------------------------------------------------------------- 64 grasps

@pytest.fixture(scope="module")
def grasps64(cup):
    return batch_of(cup, FULL, 64, seed=11)


@pytest.mark.slow
def test_64_grasps_primitive(cup, grasps64):
    """The paper's contact (M = 9), float32 on the device: regions and certified codes."""
    p = kernels.prepare(cup, grasps64, FULL, TWS, test="primitive", dtype="float32")
    growth = jax.jit(jax.vmap(kernels.grow))(p)
    assert_same_batch(kernels.finish(p, growth), icr.compute_icr_batch(cup, grasps64, FULL, TWS))
    codes = np.asarray(jax.jit(jax.vmap(kernels.vertex_tests))(p))
    assert_codes_exact(codes, grasps64, icr.compute_icr_batch(cup, grasps64, FULL, TWS, explore="all"))


@pytest.mark.slow
def test_64_grasps_lp(cup, grasps64):
    p = kernels.prepare(cup, grasps64, FULL, TWS, test="lp", dtype="float32")
    growth = jax.jit(jax.vmap(kernels.grow))(p)
    assert_same_batch(kernels.finish(p, growth), icr.compute_icr_batch(cup, grasps64, FULL, TWS, test="lp"))


@pytest.mark.slow
@pytest.mark.parametrize("test", ["primitive", "lp"])
def test_float64_device_dtype(cup, test):
    """float64 on the device (a narrower band, other undecided vertices): the same regions, and
    for the primitive test certified codes that are the exact decisions (the LP's vmapped
    interior-point loops are slowest in float64; its codes are checked in float32 below)."""
    g = batch_of(cup, SMALL, 8, seed=12)
    p = kernels.prepare(cup, g, SMALL, TWS, test=test, dtype="float64")
    growth = jax.jit(jax.vmap(kernels.grow))(p)
    assert_same_batch(kernels.finish(p, growth), icr.compute_icr_batch(cup, g, SMALL, TWS, test=test))
    if test == "primitive":
        codes = np.asarray(jax.jit(jax.vmap(kernels.vertex_tests))(p))
        assert_codes_exact(codes, g, icr.compute_icr_batch(cup, g, SMALL, TWS, explore="all"))


@pytest.mark.slow
def test_lp_codes_exact_float32(cup):
    """The LP test's certified codes in float32 (its vmapped full test is the costliest kernel)."""
    g = batch_of(cup, SMALL, 8, seed=13)
    p = kernels.prepare(cup, g, SMALL, TWS, test="lp", dtype="float32")
    codes = np.asarray(jax.jit(jax.vmap(kernels.vertex_tests))(p))
    assert_codes_exact(codes, g, icr.compute_icr_batch(cup, g, SMALL, TWS, test="lp", explore="all"))
