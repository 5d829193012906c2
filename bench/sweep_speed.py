"""Speed of ``icr-jax sweep`` with and without its two speed features, on the same grasps.

The sweep (icr_jax.sweep, the ``icr-jax sweep`` command) draws random force-closure grasps and
computes them in chunks.  Two things make it faster without changing a byte of its result files:

* ``reuse``: the hulls Qhull made while drawing go to the chunks' batches (``HULL_MEMORY``), so
  Qhull runs once per kept grasp instead of twice;
* ``devices``: ``--host-devices N`` splits the CPU into one XLA device per core before JAX starts,
  so the kernels run on every core.

Each configuration runs as its own ``icr-jax sweep`` process (the device split can only be set
before JAX starts), interleaved over the repeats, after one untimed run that fills the
persistent compilation cache (so no configuration pays the compiles the others load).  Figures
per run: the chunk loop (``timing-summary.json``), the grasp drawing (``timing-draw.json``) and
the process wall time; medians over the repeats.  The result files of every run are compared
byte for byte with the first run's.

Run:  python bench/sweep_speed.py            (2048 cup grasps, LP test, 3 repeats: about 4 min)
      python bench/sweep_speed.py --count 512 --repeats 1 --test primitive
Writes bench/results/sweep_speed.json (or --out DIR).
"""
from __future__ import annotations

import argparse
import json
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time

HERE = os.path.dirname(os.path.abspath(__file__))
REPO = os.path.dirname(HERE)
sys.path.insert(0, HERE)

from provenance import library_state, machine_info  # noqa: E402

# (name, HULL_MEMORY override or None for the default, --host-devices)
CONFIGS = [("neither (hulls twice, 1 device)", 0, 1),
           ("reuse hulls, 1 device", None, 1),
           ("reuse hulls, 1 device per CPU (the default)", None, len(os.sched_getaffinity(0)))]

RUNNER = ("import sys, icr_jax.sweep as s\n"
          "if sys.argv[1] != 'default': s.HULL_MEMORY = int(sys.argv[1])\n"
          "from icr_jax.cli import main\n"
          "sys.exit(main(sys.argv[2:]))\n")


def result_files(folder: str) -> dict:
    return {n: open(os.path.join(folder, n), "rb").read() for n in sorted(os.listdir(folder))
            if not n.startswith("timing-")}


def run_one(out: str, hull_memory, devices: int, args) -> dict:
    cmd = [sys.executable, "-c", RUNNER, "default" if hull_memory is None else str(hull_memory),
           "sweep", "cup", "--out", out, "--count", str(args.count), "--seed", str(args.seed),
           "--chunk-size", str(args.chunk_size), "--test", args.test, "--host-devices", str(devices), "-q"]
    env = dict(os.environ, PYTHONPATH=REPO + os.pathsep + os.environ.get("PYTHONPATH", ""))
    env.pop("XLA_FLAGS", None)   # the device split is the variable here
    t0 = time.perf_counter()
    r = subprocess.run(cmd, cwd=REPO, env=env, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    if r.returncode != 0:
        raise SystemExit(f"sweep failed ({r.returncode}): {r.stderr[-2000:]}")
    chunks = json.load(open(os.path.join(out, "timing-summary.json")))["seconds"]
    draw = json.load(open(os.path.join(out, "timing-draw.json")))["random_grasps"]
    return {"wall_s": wall, "chunks_s": chunks, "draw_s": draw}


def main() -> None:
    ap = argparse.ArgumentParser(description="icr-jax sweep: hull reuse and host devices")
    ap.add_argument("--count", type=int, default=2048)
    ap.add_argument("--chunk-size", type=int, default=256, dest="chunk_size")
    ap.add_argument("--test", default="lp", choices=("primitive", "lp"))
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--out", default=os.path.join(HERE, "results"))
    args = ap.parse_args()
    t_all = time.perf_counter()
    load0 = os.getloadavg()
    tmp = tempfile.mkdtemp(prefix="icr-sweep-bench-")
    try:
        print("warm-up run (fills the compilation cache; not timed) ...", flush=True)
        run_one(os.path.join(tmp, "warm"), None, CONFIGS[-1][2], args)
        reference = result_files(os.path.join(tmp, "warm"))
        runs = {name: [] for name, _, _ in CONFIGS}
        same = True
        for rep in range(args.repeats):
            for name, hm, dev in CONFIGS:
                out = os.path.join(tmp, f"r{rep}")
                shutil.rmtree(out, ignore_errors=True)
                m = run_one(out, hm, dev, args)
                same &= result_files(out) == reference
                runs[name].append(m)
                print(f"repeat {rep}: {name}: chunks {m['chunks_s']:.2f} s, draw {m['draw_s']:.2f} s, "
                      f"process {m['wall_s']:.2f} s", flush=True)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    med = {name: {k: statistics.median(m[k] for m in ms) for k in ("chunks_s", "draw_s", "wall_s")}
           for name, ms in runs.items()}
    base = med[CONFIGS[0][0]]
    print(f"\n{args.count} cup grasps, {args.test} test, mu 0.5, L 8 + centre, InsphereTWS(0.75), "
          f"chunks of {args.chunk_size}; medians of {args.repeats}")
    print(f"{'configuration':48s} {'chunks s':>9s} {'ms/grasp':>9s} {'draw s':>7s} {'process s':>10s} {'speed-up':>9s}")
    for name, m in med.items():
        print(f"{name:48s} {m['chunks_s']:9.2f} {m['chunks_s'] / args.count * 1e3:9.2f} {m['draw_s']:7.2f} "
              f"{m['wall_s']:10.2f} {base['chunks_s'] / m['chunks_s']:8.2f}x")
    print(f"result files identical in every run: {same}")
    os.makedirs(args.out, exist_ok=True)
    payload = {"count": args.count, "chunk_size": args.chunk_size, "test": args.test, "seed": args.seed,
               "repeats": args.repeats, "model": "bundled cup (icr_jax.data), centre of mass",
               "contact": "Frictional(mu=0.5, edges=8, centre_wrench=True)", "tws": "InsphereTWS(0.75)",
               "configs": [{"name": n, "hull_memory": hm, "host_devices": d} for n, hm, d in CONFIGS],
               "runs": runs, "medians": med, "result_files_identical": same,
               "machine": dict(machine_info(), jax_devices="per configuration (each sweep is a subprocess)"),
               "library": library_state(),
               "loadavg_start": load0, "loadavg_end": os.getloadavg(),
               "wall_s": time.perf_counter() - t_all}
    path = os.path.join(args.out, "sweep_speed.json")
    with open(path, "w") as f:
        json.dump(payload, f, indent=1)
    print(f"wrote {path}")
    if not same:
        raise SystemExit("result files differ between configurations")


if __name__ == "__main__":
    main()
