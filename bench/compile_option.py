"""icr_jax's per-kernel XLA option (``icr_jax.engine._xla_flags.KERNEL_OPTIONS``) against XLA's defaults.

The option (XLA CPU's elemental emitters instead of its fusion emitters) is fixed when
icr_jax is imported, so the script runs child processes with it (``ICR_JAX_KERNEL_OPTIONS=1``)
and without it (``=0``), interleaved, ``--processes`` of each.  Each child computes, for the
same 64 cup grasps (Frictional(0.5, 8), InsphereTWS(0.75), connected growth, float64), with
both kernels (native: ``use_native_loops()``; lanes: ``ICR_JAX_NATIVE_LOOPS=0``) and both
tests (the LP test always runs the lane kernel; the native kernel keeps XLA's defaults in both
settings, so its row measures the run's noise):

* compile: the seconds XLA spent compiling (JAX's ``backend_compile_duration`` events) in the
  first ``compute_icr_batch`` call, and that call's wall time;
* warm: the median wall time of ``--repeats`` further calls, per grasp.

Every child must give the same masks for the same (kernel, test) (checked by a hash).  A third
kind of child calls the native kernel itself on one grasp of the cup subdivided 3 times
(186,304 vertices, float32): its plain jit against ``xla_flags.kernel_jit`` of it, calls
interleaved, the same packed result required (why the native kernel keeps XLA's defaults).
Ratios are formed within this run only.

Run:  python bench/compile_option.py [--repeats 5] [--processes 2] [--out bench/results]
Writes bench/results/compile_option.json.
"""
from __future__ import annotations

import argparse
import hashlib
import json
import os
import statistics
import subprocess
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.join(HERE, ".."))
sys.path.insert(0, HERE)

B, N = 64, 4


def child(kernel: str, repeats: int) -> dict:
    """Measure both tests with one kernel in this process."""
    import icr_jax as icr
    if kernel == "native":
        icr.use_native_loops()
    import jax
    import numpy as np
    from jax import monitoring

    jax.config.update("jax_enable_x64", True)
    compile_s = []
    monitoring.register_event_duration_secs_listener(
        lambda name, d, **kw: compile_s.append(d) if name == "/jax/core/compile/backend_compile_duration" else None)
    obj = icr.data.cup()
    contact = icr.Frictional(mu=0.5, edges=8)
    grasps = icr.random_grasps(obj, contact, N, B, seed=0)
    out = {"native_loops": icr.native_loops(), "options": dict(icr.engine.KERNEL_OPTIONS)}
    for test in ("primitive", "lp"):
        def run():
            return icr.compute_icr_batch(obj, grasps, contact, tws=icr.InsphereTWS(0.75), test=test)
        del compile_s[:]
        t0 = time.perf_counter()
        r = run()
        first, comp = time.perf_counter() - t0, sum(compile_s)
        warm = []
        for _ in range(repeats):
            t0 = time.perf_counter()
            run()
            warm.append(time.perf_counter() - t0)
        masks = np.ascontiguousarray(np.asarray(r.masks, bool))
        out[test] = {"compile_s": comp, "first_call_s": first, "warm_ms_per_grasp": 1e3 * statistics.median(warm) / B,
                     "masks_sha256": hashlib.sha256(masks.tobytes()).hexdigest(), "region_points": int(masks.sum())}
    return out


def big_native(repeats: int) -> dict:
    """The native kernel with and without KERNEL_OPTIONS on one grasp of a 186k-vertex cup."""
    import icr_jax as icr
    icr.use_native_loops()
    import jax
    import numpy as np

    import speed
    from icr_jax.device import _growth as growth
    from icr_jax.engine import _xla_flags as xla_flags
    from icr_jax.engine._preparation import prepare_batch
    from icr_jax.kernels._tables import decision_band, device_tables
    from icr_jax.device._zone_table import zone_table

    obj, _ = speed.make_object("cup", 3)
    contact, dtype = speed.contact_for(), np.float32
    g, hulls = icr.random_grasps(obj, contact, N, 1, seed=0, return_hulls=True)
    preps = prepare_batch(obj, g, contact, icr.InsphereTWS(0.75), hulls=hulls)
    Wd, nbd, wscale = device_tables(obj, contact, dtype)
    Z, R = (max(p.zones.capacity[i] for p in preps) for i in (0, 1))
    table = zone_table([p.zones for p in preps], N, Z, R, dtype)
    band = np.repeat([decision_band(dtype, wscale, p.eps) for p in preps], N).astype(dtype)
    args = (Wd, nbd, preps[0].grasp.astype(np.int32), table, np.zeros((N, obj.num_points + 1), np.int8), band,
            np.bool_(True))
    statics = ("queue_capacity", "key_rows", "row_chunk")
    kw = dict(queue_capacity=obj.num_points + 1, key_rows=growth.NATIVE_KEY_ROWS, row_chunk=growth.NATIVE_ROW_CHUNK)
    fns = {"plain": growth.grow_sequential_packed, "options": xla_flags.kernel_jit(growth.grow_sequential_packed,
                                                                               static_argnames=statics)}
    out, first, warm = {}, {}, {k: [] for k in fns}
    for k, f in fns.items():
        t0 = time.perf_counter()
        out[k] = np.asarray(jax.block_until_ready(f(*args, **kw)))
        first[k] = time.perf_counter() - t0
    for _ in range(repeats):
        for k, f in fns.items():
            t0 = time.perf_counter()
            jax.block_until_ready(f(*args, **kw))
            warm[k].append(time.perf_counter() - t0)
    return {"vertices": obj.num_points, "first_call_s": first, "warm_ms": {k: 1e3 * statistics.median(v) for k, v in warm.items()},
            "same_result": bool(np.array_equal(out["plain"], out["options"])), "region_points": int((out["plain"] & 1).sum())}


def _child_run(kernel: str, options: str, repeats: int) -> dict:
    env = {k: v for k, v in os.environ.items() if k not in ("XLA_FLAGS", "JAX_COMPILATION_CACHE_DIR")}
    env["ICR_JAX_KERNEL_OPTIONS"] = options
    if kernel == "lanes":
        env["ICR_JAX_NATIVE_LOOPS"] = "0"
    r = subprocess.run([sys.executable, __file__, "--child", kernel, "--repeats", str(repeats)],
                       env=env, capture_output=True, text=True, check=True)
    return json.loads(r.stdout.strip().splitlines()[-1])


def _summary(runs: dict) -> tuple[dict, dict, bool]:
    summary, ratios, same = {}, {}, True
    for kernel in ("native", "lanes"):
        for test in ("primitive", "lp"):
            for opt in ("0", "1"):
                rs = [r[test] for r in runs[kernel][opt]]
                summary[f"{kernel}/{test}/options={opt}"] = {
                    k: statistics.median(r[k] for r in rs) for k in ("compile_s", "first_call_s", "warm_ms_per_grasp")}
            hashes = {r[test]["masks_sha256"] for opt in ("0", "1") for r in runs[kernel][opt]}
            same &= len(hashes) == 1
            on, off = summary[f"{kernel}/{test}/options=1"], summary[f"{kernel}/{test}/options=0"]
            ratios[f"{kernel}/{test}"] = {k: on[k] / off[k] for k in on}
    return summary, ratios, same


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--processes", type=int, default=2, help="child processes per setting and kernel")
    ap.add_argument("--out", default=os.path.join(HERE, "results"))
    ap.add_argument("--child", choices=("native", "lanes", "big"), help=argparse.SUPPRESS)
    a = ap.parse_args(argv)
    if a.child:
        print(json.dumps(big_native(a.repeats) if a.child == "big" else child(a.child, a.repeats)))
        return 0
    runs = {k: {"0": [], "1": []} for k in ("native", "lanes")}
    big = []
    for _ in range(a.processes):                          # interleaved: load drifts on a shared machine
        for kernel in ("native", "lanes"):
            for opt in ("1", "0"):
                runs[kernel][opt].append(_child_run(kernel, opt, a.repeats))
        big.append(_child_run("big", "1", a.repeats))
    summary, ratios, same = _summary(runs)
    same &= all(b["same_result"] for b in big)
    big_ratio = statistics.median(b["warm_ms"]["options"] / b["warm_ms"]["plain"] for b in big)
    from provenance import library_state, machine_info

    out = {"conditions": {"grasps": B, "fingers": N, "model": "cup (mass centre)", "contact": "Frictional(0.5, 8)",
                          "tws": "InsphereTWS(0.75)", "dtype": "float64", "repeats": a.repeats,
                          "processes_per_setting": a.processes},
           "summary": summary, "ratios_options_over_defaults": ratios, "masks_equal": same, "runs": runs,
           "big_native": big, "big_native_warm_options_over_plain": big_ratio,
           "library": library_state(), "machine": machine_info()}
    os.makedirs(a.out, exist_ok=True)
    with open(os.path.join(a.out, "compile_option.json"), "w") as fh:
        json.dump(out, fh, indent=1)
    for key, r in ratios.items():
        on, off = summary[f"{key}/options=1"], summary[f"{key}/options=0"]
        print(f"{key:16s} compile {on['compile_s']:.2f} s / {off['compile_s']:.2f} s = {r['compile_s']:.2f}x, "
              f"first call {r['first_call_s']:.2f}x, warm {on['warm_ms_per_grasp']:.3f} / "
              f"{off['warm_ms_per_grasp']:.3f} ms/grasp = {r['warm_ms_per_grasp']:.2f}x")
    print("native kernel, 186k-vertex cup, one grasp: warm ms with the option / plain "
          + ", ".join(f"{b['warm_ms']['options']:.1f} / {b['warm_ms']['plain']:.1f}" for b in big)
          + f" (median ratio {big_ratio:.2f}x)")
    print("masks equal in every process:", same)
    return 0 if same else 1


if __name__ == "__main__":
    sys.exit(main())
