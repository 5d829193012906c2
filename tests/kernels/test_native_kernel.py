"""The sequential growth kernel (growth_native.grow_native) and the XLA setting it relies on.

* ``native_loops`` reports whether loops are really compiled natively: not where a user's own
  XLA_FLAGS sets a small threshold, where ICR_JAX_NATIVE_LOOPS=0, or where JAX started before
  ``use_native_loops()`` could ask for the option; "auto" then uses the lanes.  (How
  ``use_native_loops`` sets and merges the option: test_imports.py.)
* The native kernel's compiled program is one native call (what makes it fast; if a JAX
  version stopped hoisting it, ``native_loops`` and this test would disagree).
* Its masks, undecided sets and overflow flags equal the lane kernel's (grow_many) on real cup
  zones, for both kinds of run (optimistic / pessimistic), with random host overrides, in
  float32 and float64, on one device and split over two (shard_map).
* ``compute_icr_batch(kernel="native")`` gives the regions of ``kernel="lanes"`` (and of
  ``compute_icr``), including after a queue overflow (re-allocation) and on a mesh whose
  maximum vertex degree is larger than, and not a multiple of, the kernel's block of unrolled
  neighbour writes; option errors.
"""
from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import jax.numpy as jnp
import numpy as np
import pytest

import icr_jax as icr
from icr_jax.device import _growth as growth
from icr_jax.device import _growth_native as growth_native
from icr_jax.engine import _xla_flags as xla_flags
from icr_jax.engine._preparation import prepare_batch
from icr_jax.errors import InvalidOptionError
from icr_jax.kernels._tables import decision_band, device_tables
from icr_jax.device._zone_table import zone_table

from conftest import icr_obj

REPO = Path(__file__).resolve().parents[2]
TWS = icr.InsphereTWS(0.75)


def _run(code: str, env_extra: dict) -> str:
    env = dict(os.environ)
    env.pop("XLA_FLAGS", None)
    env.update(env_extra)
    env["PYTHONPATH"] = str(REPO) + os.pathsep + env.get("PYTHONPATH", "")
    r = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    return r.stdout.strip().splitlines()[-1]


PROBE = ("import os, icr_jax; from icr_jax.engine._xla_flags import native_loops; "
         "print(repr((os.environ.get('XLA_FLAGS'), native_loops())))")


@pytest.mark.slow   # a subprocess; test_imports checks the same (and a merged setting) in its slow tests
def test_request_leaves_a_users_own_setting_alone():
    given = f"--xla_backend_extra_options={xla_flags.OPTION}=100"
    flags, native = eval(_run(PROBE, {"XLA_FLAGS": given}))
    assert flags == given
    assert native is False          # 100 bytes: loops of real size are not compiled natively


@pytest.mark.slow
def test_turned_off_or_too_late_means_lanes():
    flags, native = eval(_run(PROBE, {"ICR_JAX_NATIVE_LOOPS": "0"}))
    assert flags is None and native is False
    code = ("import jax, jax.numpy as jnp; jnp.zeros(1); import os, icr_jax; "
            "from icr_jax.engine._xla_flags import native_loops; "
            "print(repr((os.environ.get('XLA_FLAGS'), native_loops(), "
            "icr_jax.Method().plan('primitive', 'connected').native)))")
    flags, native, chosen = eval(_run(code, {}))
    assert flags is None and native is False and chosen is False


@pytest.mark.skipif(os.environ.get("ICR_JAX_KERNEL_OPTIONS") == "0", reason="ICR_JAX_KERNEL_OPTIONS=0: XLA's defaults")
def test_kernel_jit_compiles_with_the_options():
    """kernel_jit's program is compiled with KERNEL_OPTIONS (its code differs from a plain jit's),
    and XLA accepts them."""
    import jax

    from icr_jax.engine import _runner as runner

    assert dict(xla_flags.KERNEL_OPTIONS) == {"xla_cpu_use_fusion_emitters": False}
    fun = lambda x, *, n: jnp.cumsum(jnp.sin(x) * n)   # noqa: E731
    x = jnp.arange(64.0)
    with_options = xla_flags.kernel_jit(fun, static_argnames=("n",))
    plain = jax.jit(fun, static_argnames=("n",))
    np.testing.assert_array_equal(with_options(x, n=3), plain(x, n=3))
    assert with_options.lower(x, n=3).compile().as_text() != plain.lower(x, n=3).compile().as_text()
    # the engine's lane-kernel calls are such programs; the native kernel keeps XLA's defaults
    assert runner._LANES.__wrapped__ is growth.grow_lanes.__wrapped__
    assert runner._SHARDED_LANES.__wrapped__ is runner.sharded_grow.__wrapped__


def test_engine_calls_the_lane_kernel_with_the_options_and_the_native_kernel_plainly():
    """compute_icr_batch's lane-kernel call compiles runner._LANES (not the public jit), and its
    native-kernel call the plain packed kernel."""
    import jax

    from icr_jax.engine import _runner as runner

    obj, c = icr_obj("cup"), icr.Frictional(mu=0.5, edges=4)
    g = icr.random_grasps(obj, c, 4, 2, seed=7)
    jax.clear_caches()
    lanes = icr.compute_icr_batch(obj, g, c, TWS, kernel="lanes")
    assert (runner._LANES._cache_size(), growth.grow_lanes._cache_size()) == (1, 0)
    native = icr.compute_icr_batch(obj, g, c, TWS, kernel="native")
    assert growth_native.grow_sequential_packed._cache_size() == 1 and runner._LANES._cache_size() == 1
    np.testing.assert_array_equal(lanes.masks, native.masks)


def test_public_kernels_stay_plain_jits():
    """The public kernels work inside other traces and with JAX's jit tools (static arguments)."""
    import jax

    W = jnp.zeros((5, 2, 3))
    A, e = jnp.zeros((1, 1, 2, 3)), jnp.full((1, 1, 2), -1.0)
    out = jax.eval_shape(growth.decide_all, W, A, e, jnp.zeros((1, 5), jnp.int8), 1e-6, test="primitive")
    assert [o.shape for o in out] == [(1, 5), (1, 5)]
    ok = jax.jit(lambda w: growth.decide_all(w, A, e, jnp.zeros((1, 5), jnp.int8), 1e-6, test="primitive"))(W)[0]
    assert ok.shape == (1, 5)


def test_an_unknown_compiler_option_is_named():
    """A JAX whose XLA no longer knows the kernels' option fails with what to do about it."""
    import jax

    from icr_jax.engine import _runner as runner

    bad = jax.jit(lambda x: x + 1, compiler_options={"xla_no_such_option_for_this_test": False})
    key = runner.ShapeKey(kernel="lanes", test="primitive", problems=1, zones=1, rows=1, dim=6, queue=1,
                          lanes=1, chunk=1, devices=1, dtype="float64")
    with pytest.raises(icr.ICRError, match="ICR_JAX_KERNEL_OPTIONS=0"):
        runner.ShapeRegistry().call(key, bad, lambda: bad(jnp.zeros(3)))


@pytest.mark.slow
def test_kernel_options_can_be_turned_off():
    code = "from icr_jax.engine import _xla_flags as xla_flags; print(repr(xla_flags.KERNEL_OPTIONS))"
    assert eval(_run(code, {"ICR_JAX_KERNEL_OPTIONS": "0"})) == ()


def _problems(name, mu, L, B, seed, dtype):
    obj = icr_obj(name)
    c = icr.Frictional(mu=mu, edges=L, centre_wrench=True)
    g, hulls = icr.random_grasps(obj, c, 4, B, seed=seed, return_hulls=True)
    preps = prepare_batch(obj, g, c, TWS, hulls=hulls)
    Wd, nbd, wscale = device_tables(obj, c, dtype)
    N, F = 4, 4 * B
    Z = max(p.zones.capacity[0] for p in preps)
    R = max(p.zones.capacity[1] for p in preps)
    table = zone_table([p.zones for p in preps], F, Z, R, dtype)
    seeds = np.concatenate([p.grasp for p in preps]).astype(np.int32)
    band = np.repeat([decision_band(dtype, wscale, p.eps) for p in preps], N).astype(dtype)
    rng = np.random.default_rng(seed)
    ov = np.zeros((F, obj.num_points + 1), np.int8)
    pick = rng.random(ov.shape) < 0.02
    ov[pick] = rng.integers(1, 3, int(pick.sum()))
    return Wd, nbd, seeds, table, ov, band


def test_native_kernel_is_one_native_call():
    assert xla_flags.native_loops()
    Wd, nbd, seeds, table, ov, band = _problems("cup", 0.5, 6, 2, 1, np.float64)
    tj = growth.ZoneTable(*(jnp.asarray(x) for x in table))
    text = growth_native.grow_sequential.lower(Wd, nbd, jnp.asarray(seeds), tj, jnp.asarray(ov), jnp.asarray(band),
                                     jnp.bool_(True), queue_capacity=256, key_rows=growth_native.NATIVE_KEY_ROWS,
                                     row_chunk=growth_native.NATIVE_ROW_CHUNK).compile().as_text()
    entry = text[text.index("ENTRY"):]
    assert "xla_cpu_small_call" in entry and " while(" not in entry


@pytest.mark.parametrize("native", [True, pytest.param(False, marks=pytest.mark.slow)])
def test_sharded_kernel_on_one_device_equals_the_kernel(native):
    """runner.sharded_grow (the kernel every engine uses over several devices; the two-device run
    is in test_sharding.py) on this process's one device: the plain kernel's masks and flags."""
    from icr_jax.engine._runner import sharded_grow
    Wd, nbd, seeds, table, ov, band = _problems("cup", 0.5, 6, 2, 1, np.float64)
    got = sharded_grow(Wd, nbd, seeds, table, ov, band, np.bool_(True), devices=1, native=native,
                       test="primitive", lanes=8, Q=512, chunk=8)
    if native:
        want = growth_native.grow_native(Wd, nbd, jnp.asarray(seeds), table, jnp.asarray(ov), jnp.asarray(band), True,
                                  queue_capacity=512)
    else:
        want = growth.grow_many(Wd, nbd, jnp.asarray(seeds), table, None, jnp.asarray(ov), jnp.asarray(band),
                                test="primitive", lanes=8, queue_capacity=512, chunk=8)
    for x, y in zip(got, want[:3]):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))
    assert np.asarray(got[0]).sum() > len(seeds)          # the regions grew beyond the seeds


@pytest.mark.slow   # the quick suite compares the two kernels through compute_icr_batch
# each cone once, the device dtypes in turn (a lane kernel compiles per cone and dtype)
@pytest.mark.parametrize("mu, L, seed, dtype", [(0.5, 8, 3, np.float64), (0.2, 6, 4, np.float32),
                                                (0.8, 10, 5, np.float64)])
def test_native_equals_lanes(mu, L, seed, dtype):
    Wd, nbd, seeds, table, ov, band = _problems("cup", mu, L, 12, seed, dtype)
    for optimistic in (True, False):
        for o in (np.zeros_like(ov), ov):
            a = growth.grow_many(Wd, nbd, jnp.asarray(seeds), table, None, jnp.asarray(o), jnp.asarray(band),
                                 test="primitive", lanes=16, queue_capacity=2048, optimistic=optimistic)
            b = growth_native.grow_native(Wd, nbd, jnp.asarray(seeds), table, jnp.asarray(o), jnp.asarray(band),
                                   optimistic, queue_capacity=2048)
            for x, y in zip(a[:3], b[:3]):
                np.testing.assert_array_equal(np.asarray(x), np.asarray(y))
            assert np.asarray(b.member).sum() > len(seeds)        # regions grew beyond the seeds


@pytest.mark.slow
def test_native_overflow_matches_lanes():
    # a queue far too small: both kernels flag the same problems (the caller re-allocates)
    Wd, nbd, seeds, table, ov, band = _problems("cup", 0.8, 8, 6, 7, np.float64)
    z = jnp.zeros_like(jnp.asarray(ov))
    a = growth.grow_many(Wd, nbd, jnp.asarray(seeds), table, None, z, jnp.asarray(band), test="primitive",
                         lanes=16, queue_capacity=12)
    b = growth_native.grow_native(Wd, nbd, jnp.asarray(seeds), table, z, jnp.asarray(band), True, queue_capacity=12)
    assert np.asarray(b.overflow).any()
    np.testing.assert_array_equal(np.asarray(a.overflow), np.asarray(b.overflow))


@pytest.mark.parametrize("name, mu, L", [("cup", 0.5, 8), pytest.param("Fish_5k", 0.8, 6, marks=pytest.mark.slow),
                                         pytest.param("sphere", 0.3, 4, marks=pytest.mark.slow)])
def test_batch_native_equals_lanes_and_compute_icr(name, mu, L):
    obj = icr_obj(name)
    c = icr.Frictional(mu=mu, edges=L, centre_wrench=True)
    g = icr.random_grasps(obj, c, 4, 10, seed=11)
    a = icr.compute_icr_batch(obj, g, contact=c, tws=TWS, kernel="lanes")
    b = icr.compute_icr_batch(obj, g, contact=c, tws=TWS, kernel="native")
    assert (b.status == 0).all()
    np.testing.assert_array_equal(a.masks, b.masks)
    for i in range(3):
        r = icr.compute_icr(obj, g[i], contact=c, tws=TWS)
        assert [set(map(int, x)) for x in r.regions] == [set(map(int, x)) for x in b.regions[i]]


@pytest.mark.slow   # two kernels of their own shapes; the quick suite's meshes have degree <= 8
def test_batch_native_on_high_degree_vertices():
    # a UV sphere's poles have 36 neighbours: the native kernel queues them in a loop over
    # blocks of PUSH_BLOCK writes, the last block padded (cup's degree is 8: one unrolled block)
    import trimesh
    from icr_jax.device._growth_native import PUSH_BLOCK
    obj = icr.from_trimesh(trimesh.creation.uv_sphere(radius=0.05, count=[12, 18]), normals="geometry")
    D = obj.nbr_table.shape[1]
    assert D > PUSH_BLOCK and D % PUSH_BLOCK          # several blocks, and padding in the last
    poles = np.flatnonzero(np.diff(obj.indptr) == D)
    c = icr.Frictional(mu=0.8, edges=6, centre_wrench=True)
    g = icr.random_grasps(obj, c, 4, 8, seed=0)
    g[:, 0] = poles[1]                        # a finger on a pole
    tws = icr.InsphereTWS(0.3)
    a = icr.compute_icr_batch(obj, g, contact=c, tws=tws, kernel="lanes", throw=False)
    b = icr.compute_icr_batch(obj, g, contact=c, tws=tws, kernel="native", throw=False)
    np.testing.assert_array_equal(a.status, b.status)
    np.testing.assert_array_equal(a.masks, b.masks)
    assert (a.masks[:, 0].sum(axis=-1) > 10).sum() >= 4     # regions around the pole


@pytest.mark.slow
def test_batch_native_after_reallocation():
    obj = icr_obj("cup")
    c = icr.Frictional(mu=0.8, edges=8, centre_wrench=True)
    g = icr.random_grasps(obj, c, 4, 6, seed=2)
    a = icr.compute_icr_batch(obj, g, contact=c, tws=TWS, kernel="lanes")
    # a queue of 8 overflows at once: the engine must grow it and rerun
    with icr.Engine(obj, c, icr.Method(kernel="native", queue_capacity=8)) as engine:
        b = engine.run(g, TWS)
        assert engine.queue_capacity > 8
    np.testing.assert_array_equal(a.masks, b.masks)
    # a bound the caller fixed too small is reported, not silently exceeded
    with pytest.raises(icr.CapacityError, match="max_queue_capacity"):
        icr.compute_icr_batch(obj, g, contact=c, tws=TWS, kernel="native", queue_capacity=8,
                              max_queue_capacity=8)


def test_kernel_option_errors():
    obj = icr_obj("cup")
    g = np.array([[0, 500, 1000, 1500]])
    with pytest.raises(InvalidOptionError, match="kernel must be one of"):
        icr.compute_icr_batch(obj, g, kernel="fast")
    with pytest.raises(InvalidOptionError, match="primitive test"):
        icr.compute_icr_batch(obj, g, test="lp", kernel="native")
    with pytest.raises(InvalidOptionError, match="primitive test"):
        icr.compute_icr_batch(obj, g, explore="all", kernel="native")
    with pytest.raises(InvalidOptionError, match="queue_capacity"):
        growth_native.grow_native(jnp.zeros((3, 1, 6)), jnp.zeros((3, 1), jnp.int32), jnp.zeros((1,), jnp.int32),
                           zone_table([], 1, 1, 1, np.float64), jnp.zeros((1, 3), jnp.int8), jnp.zeros(1),
                           queue_capacity=0)
