"""icr_jax's per-kernel XLA option (``icr_jax.xla_flags.KERNEL_OPTIONS``) against XLA's defaults.

The option (XLA CPU's elemental emitters instead of its fusion emitters) is fixed when
icr_jax is imported, so the script runs child processes with it (``ICR_JAX_KERNEL_OPTIONS=1``)
and without it (``=0``), interleaved, ``--processes`` of each.  Each child computes, for the
same 64 cup grasps (Frictional(0.5, 8), InsphereTWS(0.75), connected growth, float64), with
both kernels (native: ``use_native_loops()``; lanes: ``ICR_JAX_NATIVE_LOOPS=0``) and both
tests:

* compile: the seconds XLA spent compiling (JAX's ``backend_compile_duration`` events) in the
  first ``compute_icr_batch`` call, and that call's wall time;
* warm: the median wall time of ``--repeats`` further calls, per grasp.

Every child must give the same masks for the same (kernel, test) (checked by a hash).  Ratios
are formed within this run only.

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
CASES = [(k, t) for k in ("native", "lanes") for t in ("primitive", "lp")]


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
    out = {"native_loops": icr.native_loops(), "options": dict(icr.xla_flags.KERNEL_OPTIONS)}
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
    ap.add_argument("--child", choices=("native", "lanes"), help=argparse.SUPPRESS)
    a = ap.parse_args(argv)
    if a.child:
        print(json.dumps(child(a.child, a.repeats)))
        return 0
    runs = {k: {"0": [], "1": []} for k in ("native", "lanes")}
    for _ in range(a.processes):                          # interleaved: load drifts on a shared machine
        for kernel in ("native", "lanes"):
            for opt in ("1", "0"):
                runs[kernel][opt].append(_child_run(kernel, opt, a.repeats))
    summary, ratios, same = _summary(runs)
    from provenance import library_state, machine_info

    out = {"conditions": {"grasps": B, "fingers": N, "model": "cup (mass centre)", "contact": "Frictional(0.5, 8)",
                          "tws": "InsphereTWS(0.75)", "dtype": "float64", "repeats": a.repeats,
                          "processes_per_setting": a.processes},
           "summary": summary, "ratios_options_over_defaults": ratios, "masks_equal": same, "runs": runs,
           "library": library_state(), "machine": machine_info()}
    os.makedirs(a.out, exist_ok=True)
    with open(os.path.join(a.out, "compile_option.json"), "w") as fh:
        json.dump(out, fh, indent=1)
    for key, r in ratios.items():
        on, off = summary[f"{key}/options=1"], summary[f"{key}/options=0"]
        print(f"{key:16s} compile {on['compile_s']:.2f} s / {off['compile_s']:.2f} s = {r['compile_s']:.2f}x, "
              f"first call {r['first_call_s']:.2f}x, warm {on['warm_ms_per_grasp']:.3f} / "
              f"{off['warm_ms_per_grasp']:.3f} ms/grasp = {r['warm_ms_per_grasp']:.2f}x")
    print("masks equal in every process:", same)
    return 0 if same else 1


if __name__ == "__main__":
    sys.exit(main())
