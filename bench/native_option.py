"""The growth kernels with and without XLA's native-loop option (``icr_jax.use_native_loops``).

The option is read once per process, when JAX starts, so the script runs child processes
with and without it, interleaved (``--processes`` of each), and measures in each, on the same 32 cup grasps (file origin, Frictional(0.5, 8)
plus the centre column, InsphereTWS(0.75), primitive test, connected growth, float32):

* the native kernel ``growth.grow_native`` (one problem and vertex at a time);
* the lane kernel ``growth.grow_many`` (16 lanes, 8 vertices per step).

Only the kernel call is timed (host preparation excluded): the medians over repeats of the
jitted call's wall time and of the process's CPU time (all threads; steadier than wall time on
a loaded machine) after a compile, divided by the number of grasps.  Both kernels must
give the same masks in both processes (checked).  Ratios are formed within this run only.

Run:  python bench/native_option.py [--repeats 7] [--processes 2] [--out bench/results]
Writes bench/results/native_option.json.
"""
from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.join(HERE, ".."))
sys.path.insert(0, HERE)

B, N, LANES, CHUNK = 32, 4, 16, 8


def _problems(dtype):
    import numpy as np

    import icr_jax as icr
    from icr_jax.device import _growth as growth
    from icr_jax.kernels._tables import decision_band
    from icr_jax.grasp._prepare import prepare_grasp
    from icr_jax.device._zone_table import zone_table

    obj = icr.data.cup(center=None)
    contact = icr.Frictional(mu=0.5, edges=8)
    tws = icr.InsphereTWS(0.75)
    grasps, hulls = icr.random_grasps(obj, contact, N, B, seed=0, return_hulls=True)
    W64 = icr.primitive_wrenches(obj, contact)
    preps = [prepare_grasp(W64, np.asarray(g), tws, gws=h) for g, h in zip(grasps, hulls)]
    assert all(p.zones is not None for p in preps)
    S, M, K = W64.shape
    W = np.concatenate([W64, np.zeros((1, M, K))], axis=0).astype(dtype)
    nb = obj.neighbor_table()
    nbr = np.concatenate([nb, np.full((1, nb.shape[1]), S, np.int32)], axis=0)
    wscale = float(np.linalg.norm(W64, axis=-1).max())
    Z = max(p.zones.capacity[0] for p in preps)
    R = max(p.zones.capacity[1] for p in preps)
    table = zone_table([p.zones for p in preps], N * B, Z, R, dtype)
    seeds = np.concatenate([p.grasp for p in preps]).astype(np.int32)
    band = np.repeat([decision_band(dtype, wscale, p.eps) for p in preps], N).astype(dtype)
    ov = np.zeros((N * B, S + 1), np.int8)
    return growth, W, nbr, seeds, table, ov, band, S + 1


def _time(fn, repeats):
    """Medians of (wall, process CPU) seconds of ``fn()`` after one compiling call."""
    out = fn()
    wall, cpu = [], []
    for _ in range(repeats):
        t0, c0 = time.perf_counter(), time.process_time()
        out = fn()
        wall.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
    return statistics.median(wall), statistics.median(cpu), out


def child(repeats: int) -> dict:
    """Measure both kernels in this process (XLA_FLAGS as the parent set it)."""
    import jax
    import jax.numpy as jnp
    import numpy as np

    import icr_jax as icr

    growth, W, nbr, seeds, table, ov, band, Q = _problems(np.float32)
    args = [jnp.asarray(x) for x in (W, nbr, seeds)]
    tj = growth.ZoneTable(*(jnp.asarray(x) for x in table))
    ovj, bandj = jnp.asarray(ov), jnp.asarray(band)

    def native():
        g = growth.grow_native(*args, tj, ovj, bandj, queue_capacity=Q)
        return jax.block_until_ready(g.member)

    def lanes():
        g = growth.grow_many(*args, tj, None, ovj, bandj, test="primitive", lanes=LANES,
                             queue_capacity=Q, chunk=CHUNK)
        return jax.block_until_ready(g.member)

    t_native, c_native, m_native = _time(native, repeats)
    t_lanes, c_lanes, m_lanes = _time(lanes, repeats)
    same = bool(np.array_equal(np.asarray(m_native), np.asarray(m_lanes)))
    return {"native_loops": icr.native_loops(), "xla_flags": os.environ.get("XLA_FLAGS", ""),
            "native_ms_per_grasp": 1e3 * t_native / B, "lanes_ms_per_grasp": 1e3 * t_lanes / B,
            "native_cpu_ms_per_grasp": 1e3 * c_native / B, "lanes_cpu_ms_per_grasp": 1e3 * c_lanes / B,
            "masks_equal": same, "region_points": int(np.asarray(m_native).sum())}


def main(argv=None):
    from host_devices import NO_CACHE_HELP, compile_cache

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--processes", type=int, default=2, help="child processes per setting")
    ap.add_argument("--out", default=os.path.join(HERE, "results"))
    ap.add_argument("--no-compile-cache", action="store_true", help=NO_CACHE_HELP)
    ap.add_argument("--child", choices=("on", "off"), help=argparse.SUPPRESS)
    a = ap.parse_args(argv)
    if a.child:
        if a.child == "on":
            import icr_jax
            icr_jax.use_native_loops()
        if not a.no_compile_cache:
            compile_cache([])
        print(json.dumps(child(a.repeats)))
        return 0
    runs = {}
    for mode in ("on", "off") * a.processes:              # interleaved: load drifts on a shared machine
        env = {k: v for k, v in os.environ.items() if k != "XLA_FLAGS"}
        r = subprocess.run([sys.executable, __file__, "--child", mode, "--repeats", str(a.repeats)]
                           + (["--no-compile-cache"] if a.no_compile_cache else []),
                           env=env, capture_output=True, text=True, check=True)
        runs.setdefault(mode, []).append(json.loads(r.stdout.strip().splitlines()[-1]))
    from provenance import library_state, machine_info

    summary = {}
    for mode, rs in runs.items():
        summary[mode] = {k: statistics.median(r[k] for r in rs) for k in (
            "native_ms_per_grasp", "lanes_ms_per_grasp", "native_cpu_ms_per_grasp", "lanes_cpu_ms_per_grasp")}
        summary[mode]["native_loops"] = rs[0]["native_loops"]
        summary[mode]["masks_equal"] = all(r["masks_equal"] for r in rs)
    on, off = summary["on"], summary["off"]
    ratios = {"native_off / native_on": off["native_ms_per_grasp"] / on["native_ms_per_grasp"],
              "lanes_off / native_on": off["lanes_ms_per_grasp"] / on["native_ms_per_grasp"],
              "lanes_on / lanes_off": on["lanes_ms_per_grasp"] / off["lanes_ms_per_grasp"],
              "cpu: native_off / native_on": off["native_cpu_ms_per_grasp"] / on["native_cpu_ms_per_grasp"],
              "cpu: lanes_off / native_on": off["lanes_cpu_ms_per_grasp"] / on["native_cpu_ms_per_grasp"]}
    out = {"conditions": {"grasps": B, "fingers": N, "model": "cup (file origin)", "contact": "Frictional(0.5, 8) + centre",
                          "tws": "InsphereTWS(0.75)", "dtype": "float32", "lanes": LANES, "chunk": CHUNK,
                          "repeats": a.repeats, "processes_per_setting": len(runs["on"])},
           "summary": summary, "ratios": ratios, "runs": runs,
           "library": library_state(), "machine": machine_info()}
    os.makedirs(a.out, exist_ok=True)
    with open(os.path.join(a.out, "native_option.json"), "w") as fh:
        json.dump(out, fh, indent=1)
    for mode in ("on", "off"):
        s = summary[mode]
        print(f"option {mode:3s}: native {s['native_ms_per_grasp']:.3f} ms/grasp "
              f"({s['native_cpu_ms_per_grasp']:.3f} CPU), lanes {s['lanes_ms_per_grasp']:.3f} ms/grasp "
              f"({s['lanes_cpu_ms_per_grasp']:.3f} CPU); native loops in force: {s['native_loops']}, "
              f"masks equal: {s['masks_equal']}")
    print("ratios:", {k: round(v, 2) for k, v in ratios.items()})
    return 0


if __name__ == "__main__":
    sys.exit(main())
