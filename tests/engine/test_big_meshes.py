"""Big meshes in bounded memory, and static capacities that are detected and re-allocated.

* A ~100k-vertex mesh (the cup refined, as in bench/big_mesh.py, which runs 1M) goes through
  compute_icr and a batch (an Engine's run) in a subprocess whose peak RSS (ru_maxrss) stays
  bounded; the batch of 3 runs as one call of 4 grasps, not padded to batch_size.
* Queue overflow: a tiny queue capacity makes the growth kernel report ``overflow``; the callers
  re-allocate and rerun, and the final regions equal those of an ample capacity (never a
  silently truncated region).
"""
from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import jax.numpy as jnp
import numpy as np
import pytest

import icr_jax as icr
from icr_jax import data
from icr_jax.device import _growth as growth
from icr_jax.grasp import _prepare as core
from icr_jax.kernels import _tables as tables
from icr_jax.grasp._wrenches import wrench_table

REPO = Path(__file__).resolve().parents[2]

BIG_SCRIPT = r"""
import json, resource, sys, time
sys.path.insert(0, sys.argv[1]); sys.path.insert(0, sys.argv[1] + "/bench")
from big_mesh import refined_cup
t0 = time.perf_counter()
mesh = refined_cup(int(sys.argv[2]))
import icr_jax as icr
obj = icr.from_trimesh(mesh, center="mass")
del mesh
t_build = time.perf_counter() - t0
contact = icr.Frictional(mu=0.5, edges=8)
grasps = icr.random_grasps(obj, contact, n_fingers=4, count=3, seed=1)
t0 = time.perf_counter()
one = icr.compute_icr(obj, grasps[0], contact=contact)
t_one = time.perf_counter() - t0
t0 = time.perf_counter()
with icr.Engine(obj, contact) as engine:
    b = engine.run(grasps)
    calls = [call.batch_size for call in engine.last_calls]
t_batch = time.perf_counter() - t0
print("RESULT " + json.dumps({
    "S": obj.num_points, "F": int(len(obj.faces)),
    "peak_gib": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2 ** 20,
    "sizes": one.sizes.tolist(), "batch_sizes": b.sizes.tolist(), "status": b.status.tolist(),
    "same": bool((b.masks[0] == one.masks).all()), "calls": calls,
    "t_build": t_build, "t_one": t_one, "t_batch": t_batch}))
"""


@pytest.mark.slow
@pytest.mark.skipif(sys.platform != "linux", reason="ru_maxrss units differ")
def test_100k_vertices_bounded_memory():
    env = dict(os.environ, PYTHONPATH=str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    r = subprocess.run([sys.executable, "-c", BIG_SCRIPT, str(REPO), "100000"], cwd=REPO, env=env,
                       capture_output=True, text=True, timeout=600)
    line = [ln for ln in r.stdout.splitlines() if ln.startswith("RESULT ")]
    assert r.returncode == 0 and line, r.stderr[-3000:]
    res = json.loads(line[-1][7:])
    assert 100_000 <= res["S"] < 101_000
    assert res["status"] == [0, 0, 0] and res["same"]
    assert res["batch_sizes"][0] == res["sizes"] and min(res["sizes"]) >= 1
    # 3 grasps, one call of 4 rather than of batch_size 64: padding would carry 64 x 4 x 100k
    # entries per (problem, vertex) array (schedule.group_batch_size)
    assert res["calls"] == [4], res["calls"]
    # measured 0.6 GiB (bench/results/big_mesh.json; 2.1 GiB at 1M): 3 GiB catches a blow-up
    # (e.g. an (F, S) array per batch x S, or a dense pass) long before the 8 GiB budget
    assert res["peak_gib"] < 3.0, res


# ----------------------------------------------------------------------------- queue overflow

@pytest.fixture(scope="module")
def cup():
    return data.cup()


@pytest.fixture(scope="module")
def ref(cup):
    """The cup's default grasp and regions (queue capacity min(S, 2048): no overflow)."""
    contact = icr.Frictional(mu=0.5, edges=8)
    tws = icr.InsphereTWS(0.75)
    res = icr.compute_icr(cup, data.CUP_GRASP, contact=contact, tws=tws)
    assert res.sizes.min() >= 10
    return contact, tws, res


# kernels compile once per queue capacity: the tests below share Q = 16 -> 64 -> ... with
# lanes = N = 4 and chunk = 8 (compute_icr's layout), so each capacity compiles once
TINY_Q = 16


@pytest.mark.slow
def test_compute_icr_reallocates_a_tiny_queue(cup, ref):
    contact, tws, want = ref
    with icr.Engine(cup, contact, icr.Method(batch_size=1, kernel="lanes", lanes=4, queue_capacity=TINY_Q)) as eng:
        res = eng.icr(data.CUP_GRASP, tws)
        assert eng.queue_capacity > TINY_Q                # the tiny queue overflowed and grew
        shapes = eng.registry.shapes()
    assert {k.queue for k in shapes} >= {TINY_Q, eng.queue_capacity}   # both capacities ran
    np.testing.assert_array_equal(res.masks, want.masks)   # the final regions are exact


@pytest.mark.slow
def test_grow_many_flags_overflow_instead_of_truncating(cup, ref):
    contact, tws, want = ref
    prep = core.prepare_grasp(wrench_table(cup, contact), np.asarray(data.CUP_GRASP), tws)
    dtype = tables.float_dtype(None)
    Wd, nbd, wscale = tables.device_tables(cup, contact, dtype)
    N, S = len(prep.grasp), cup.num_points
    args = (Wd, nbd, jnp.asarray(prep.grasp, jnp.int32), jnp.asarray(prep.zones.A, dtype),
            jnp.asarray(prep.zones.e, dtype), jnp.zeros((N, S + 1), jnp.int8),
            jnp.full((N,), tables.decision_band(dtype, wscale, prep.eps), dtype))
    small = growth.grow_many(*args, test="primitive", lanes=N, queue_capacity=TINY_Q, chunk=8)
    ample = growth.grow_many(*args, test="primitive", lanes=N, queue_capacity=S, chunk=8)
    over = np.asarray(small.overflow)
    assert over.any() and not np.asarray(ample.overflow).any()
    m_small, m_ample = np.asarray(small.member), np.asarray(ample.member)
    # problems that did not overflow are complete; the overflowed ones are flagged (and partial)
    np.testing.assert_array_equal(m_small[~over], m_ample[~over])
    assert all(m_small[n].sum() < m_ample[n].sum() for n in np.flatnonzero(over))
    # every seed is in its region, whatever the capacity
    assert m_small[np.arange(N), prep.grasp].all()
    if not np.asarray(ample.undecided).any():   # exact decisions: the ample run is final
        np.testing.assert_array_equal(m_ample, want.masks)


def test_batch_reallocates_a_tiny_queue(cup, ref):
    contact, tws, want = ref
    engine = icr.Engine(cup, contact, icr.Method(batch_size=1, lanes=4, queue_capacity=TINY_Q))
    b = engine.run([list(data.CUP_GRASP)], tws)
    assert engine.queue_capacity > TINY_Q, "the engine never grew its queue"
    np.testing.assert_array_equal(b.masks[0], want.masks)
    engine.close()


@pytest.mark.parametrize("name, value", [("queue_capacity", 0), ("lanes", 0), ("chunk", 0), ("chunk", 1.5)])
def test_grow_many_rejects_empty_capacities(cup, name, value):
    Wd, nbd, _ = tables.device_tables(cup, icr.Frictional(mu=0.5, edges=8), tables.float_dtype(None))
    kw = dict(test="primitive", lanes=1, queue_capacity=8, chunk=2)
    kw[name] = value
    with pytest.raises(icr.InvalidOptionError, match=name):
        growth.grow_many(Wd, nbd, jnp.zeros(1, jnp.int32), jnp.zeros((1, 1, 1, 6), jnp.float32),
                         jnp.zeros((1, 1, 1), jnp.float32), jnp.zeros((1, cup.num_points + 1), jnp.int8),
                         jnp.zeros(1, jnp.float32), **kw)


@pytest.mark.slow
def test_dense_pass_skips_padding_problems_exactly(cup):
    """decide_all skips problems whose zones are all padding; the skipped answer (all pass, all
    decided) is what the full test gives (here forced with a padding value just above the skip
    threshold), and the batch's dense path equals compute_icr's."""
    contact = icr.Frictional(mu=0.5, edges=8)
    prep = core.prepare_grasp(wrench_table(cup, contact), np.asarray(data.CUP_GRASP), icr.InsphereTWS(0.75))
    dtype = tables.float_dtype(None)
    Wd, _, wscale = tables.device_tables(cup, contact, dtype)
    A = np.concatenate([prep.zones.A, np.zeros((2,) + prep.zones.A.shape[1:])])
    e = np.concatenate([prep.zones.e, np.full((1,) + prep.zones.e.shape[1:], -1e30),
                        np.full((1,) + prep.zones.e.shape[1:], -1e28)])
    band = jnp.full((6,), tables.decision_band(dtype, wscale, prep.eps), dtype)
    ok, und = growth.decide_all(Wd, jnp.asarray(A, dtype), jnp.asarray(e, dtype),
                                jnp.zeros((6, cup.num_points + 1), jnp.int8), band, test="primitive")
    ok, und = np.asarray(ok), np.asarray(und)
    assert ok[4:].all() and not und[4:].any()
    b = icr.compute_icr_batch(cup, [list(data.CUP_GRASP)], contact=contact, explore="all")
    r = icr.compute_icr(cup, data.CUP_GRASP, contact=contact, explore="all")
    np.testing.assert_array_equal(b.masks[0], r.masks)
    assert (r.sizes >= icr.compute_icr(cup, data.CUP_GRASP, contact=contact).sizes).all()
