"""Grasps per second on whatever JAX device is present: the functional core and compute_icr_batch.

For each batch size B (default 256, 1024, 4096, 8192) of random force-closure cup grasps
(``random_grasps(seed=0)``, Frictional(0.5, 8), InsphereTWS(0.75), primitive test):

* the functional core: ``kernels.prepare`` (host), ``jit(vmap(vertex_tests))`` and
  ``jit(vmap(grow))`` on the device, ``kernels.finish`` (host); the device part timed warm
  (a first call compiles), the host parts apart;
* ``compute_icr_batch`` (the engine), warm.

The regions are checked: the core's equal compute_icr_batch's, and, on an accelerator, the
first 64 grasps equal the same computation on the CPU device.  Ratios are against the first
batch size of the same run.  Writes bench/results/device.json.

Run:  python bench/device.py [--sizes 256,1024,4096,8192] [--out DIR]   (a few minutes on a GPU)
      python bench/device.py --sizes 4   (a smoke run on the CPU; tests/test_bench_device.py)
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import jax  # noqa: E402
import numpy as np  # noqa: E402

import icr_jax as icr  # noqa: E402
from icr_jax import data, kernels  # noqa: E402
from provenance import HERE, library_state, machine_info  # noqa: E402

CONTACT, TWS = icr.Frictional(mu=0.5, edges=8), icr.InsphereTWS(0.75)


def _timed(fn, *args):
    t = time.perf_counter()
    out = jax.block_until_ready(fn(*args))
    return out, time.perf_counter() - t


def core(obj, grasps):
    """(BatchResult, seconds by phase) of the functional core on ``grasps``, device part warm."""
    t = time.perf_counter()
    prepared = kernels.prepare(obj, grasps, CONTACT, TWS, test="primitive")
    host_prepare = time.perf_counter() - t
    tests, grow = jax.jit(jax.vmap(kernels.vertex_tests)), jax.jit(jax.vmap(kernels.grow))
    _, compile_tests = _timed(tests, prepared)
    _, warm_tests = _timed(tests, prepared)
    _, compile_grow = _timed(grow, prepared)
    growth, warm_grow = _timed(grow, prepared)
    t = time.perf_counter()
    res = kernels.finish(prepared, growth)
    return res, {"host_prepare": host_prepare, "vertex_tests_first": compile_tests, "vertex_tests": warm_tests,
                 "grow_first": compile_grow, "grow": warm_grow, "host_finish": time.perf_counter() - t}


def batch(obj, grasps):
    icr.compute_icr_batch(obj, grasps[:8], CONTACT, TWS)            # compiles
    t = time.perf_counter()
    res = icr.compute_icr_batch(obj, grasps, CONTACT, TWS)
    return res, time.perf_counter() - t


def on_cpu(obj, grasps):
    """The core's regions of ``grasps`` computed on the CPU device (the check for accelerators)."""
    with jax.default_device(jax.devices("cpu")[0]):
        return core(obj, grasps)[0]


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", default="256,1024,4096,8192")
    ap.add_argument("--out", default=os.path.join(HERE, "results"))
    a = ap.parse_args(argv)
    icr.use_native_loops()
    sizes = [int(x) for x in a.sizes.split(",")]
    obj = data.cup()
    grasps = icr.random_grasps(obj, CONTACT, n_fingers=4, count=max(sizes), seed=0, tws=TWS)
    device = jax.devices()[0]
    rows = []
    for B in sizes:
        g = grasps[:B]
        res, phases = core(obj, g)
        ref, batch_s = batch(obj, g)
        same = bool(np.array_equal(res.masks, ref.masks) and np.array_equal(res.status, ref.status))
        k = min(B, 64)
        same_cpu = None if device.platform == "cpu" else bool(np.array_equal(on_cpu(obj, g[:k]).masks, res.masks[:k]))
        device_s = phases["vertex_tests"] + phases["grow"]
        rows.append({"B": B, "core_s": phases, "core_device_grasps_per_s": B / device_s,
                     "core_grasps_per_s": B / (phases["host_prepare"] + device_s + phases["host_finish"]),
                     "batch_s": batch_s, "batch_grasps_per_s": B / batch_s, "core_equals_batch": same,
                     "equals_cpu_first_64": same_cpu})
        r = rows[-1]
        print(f"B={B:5d}: core device {r['core_device_grasps_per_s']:9.1f} grasps/s (whole core "
              f"{r['core_grasps_per_s']:8.1f}), compute_icr_batch {r['batch_grasps_per_s']:8.1f} grasps/s; "
              f"core == batch: {same}; == CPU: {same_cpu}", flush=True)
    base = rows[0]
    for r in rows:
        r["core_device_rate_over_first"] = r["core_device_grasps_per_s"] / base["core_device_grasps_per_s"]
        r["batch_rate_over_first"] = r["batch_grasps_per_s"] / base["batch_grasps_per_s"]
    out = {"what": "grasps per second on the JAX device present (bench/device.py)", "device": str(device),
           "platform": device.platform, "rows": rows, "library": library_state(), "machine": machine_info()}
    os.makedirs(a.out, exist_ok=True)
    with open(os.path.join(a.out, "device.json"), "w") as fh:
        json.dump(out, fh, indent=1)
    ok = all(r["core_equals_batch"] and r["equals_cpu_first_64"] in (None, True) for r in rows)
    print(f"wrote {os.path.join(a.out, 'device.json')}; regions checked: {ok}")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
