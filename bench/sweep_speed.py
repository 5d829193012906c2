"""Throughput of ``icr-jax sweep`` in one process and on a Dask LocalCluster of 1 and 2 workers.

The same grid (the cup, mu 0.5 and 0.8 at L = 6, primitive and LP tests: 2 contact models x 2
tests) runs as its own ``icr-jax sweep`` process per configuration, interleaved over the
repeats, after one untimed one-process run that fills the persistent compilation cache:

* ``one process``: no Dask (the driver computes the chunks, two at once on two or more CPUs:
  ``run_sweep``'s default ``parallel``);
* ``workers 1``, ``workers 2``: ``--workers N``, a LocalCluster of N single-threaded worker
  processes started by the command (its start is in the process wall time, not in the sweep's).

Figures per run: the sweep's own seconds (``timing-summary.json``: from the header to the last
chunk file, the workers' kernel compiles included), the process wall time, and grasps/s =
grasps drawn (count x contact models; each is computed under both tests) / sweep seconds.  The
result files of every run are compared byte for byte with the first run's.  Then the
scheduler's overhead per task: the round trip of trivial tasks on a LocalCluster of 1 and of 2
workers (submit to result, per task, over ``--tasks`` tasks in flight at once).

Run:  python bench/sweep_speed.py                   (4096 grasps per contact model in chunks of 256:
                                                     32 tasks of about a second each, 1 repeat)
      python bench/sweep_speed.py --count 128 --chunk-size 32 --repeats 2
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

GRID = ["--mu", "0.5", "0.8", "--edges", "6", "--test", "primitive", "lp"]
CONTACT_MODELS = 2
CONFIGS = [("one process", []), ("workers 1", ["--workers", "1"]), ("workers 2", ["--workers", "2"])]


def env():
    return dict(os.environ, PYTHONPATH=REPO + os.pathsep + os.environ.get("PYTHONPATH", ""))


def result_files(folder: str) -> dict:
    return {n: open(os.path.join(folder, n), "rb").read() for n in sorted(os.listdir(folder))
            if not n.startswith("timing-")}


def run_one(out: str, extra, args) -> dict:
    cmd = [sys.executable, "-m", "icr_jax", "sweep", "cup", *GRID, "--out", out, "--count", str(args.count),
           "--seed", str(args.seed), "--chunk-size", str(args.chunk_size), "-q", *extra]
    t0 = time.perf_counter()
    r = subprocess.run(cmd, cwd=REPO, env=env(), capture_output=True, text=True)
    wall = time.perf_counter() - t0
    if r.returncode:
        raise SystemExit(f"{' '.join(cmd)} failed:\n{r.stderr}")
    with open(os.path.join(out, "timing-summary.json")) as fh:
        t = json.load(fh)
    grasps = args.count * CONTACT_MODELS
    return {"sweep_s": t["seconds"], "process_wall_s": wall, "grasps_per_s": grasps / t["seconds"]}


def task_overhead(n_workers: int, n_tasks: int) -> dict:
    """Seconds per trivial task (submit to result, all in flight at once) on a fresh LocalCluster."""
    os.environ["PYTHONPATH"] = env()["PYTHONPATH"]
    from dask.distributed import Client, LocalCluster, wait

    with LocalCluster(n_workers=n_workers, threads_per_worker=1, processes=True, dashboard_address=None) as cl, \
            Client(cl) as client:
        client.submit(int, 0, pure=False).result()       # the workers are up
        rounds = []
        for _ in range(3):
            t0 = time.perf_counter()
            futs = [client.submit(int, i, pure=False) for i in range(n_tasks)]
            wait(futs)
            rounds.append((time.perf_counter() - t0) / n_tasks)
            del futs
        t0 = time.perf_counter()
        for i in range(20):
            client.submit(int, i, pure=False).result()
        latency = (time.perf_counter() - t0) / 20
    return {"workers": n_workers, "per_task_in_flight_s": statistics.median(rounds), "one_at_a_time_s": latency}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--count", type=int, default=4096, help="grasps per contact model (default 4096)")
    ap.add_argument("--chunk-size", type=int, default=256, dest="chunk_size")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--repeats", type=int, default=1)
    ap.add_argument("--tasks", type=int, default=500, help="trivial tasks for the scheduler overhead")
    ap.add_argument("--out", default=os.path.join(HERE, "results"))
    a = ap.parse_args(argv)
    tmp = tempfile.mkdtemp(prefix="sweep-speed-")
    res = {"grid": GRID, "count_per_contact_model": a.count, "contact_models": CONTACT_MODELS,
           "chunk_size": a.chunk_size, "seed": a.seed, "repeats": a.repeats, "machine": machine_info(),
           "library": library_state(), "loadavg_start": list(os.getloadavg()), "runs": {n: [] for n, _ in CONFIGS}}
    try:
        print("untimed warm-up run (fills the compilation cache) ...", flush=True)
        first = os.path.join(tmp, "warm")
        run_one(first, [], a)
        ref = result_files(first)
        for rep in range(a.repeats):
            for name, extra in CONFIGS:
                out = os.path.join(tmp, f"{name.replace(' ', '-')}-{rep}")
                r = run_one(out, extra, a)
                r["same_bytes"] = result_files(out) == ref
                res["runs"][name].append(r)
                print(f"  {name:12s}: sweep {r['sweep_s']:6.1f} s, process {r['process_wall_s']:6.1f} s, "
                      f"{r['grasps_per_s']:6.1f} grasps/s, same bytes: {r['same_bytes']}", flush=True)
                shutil.rmtree(out)
        med = {n: statistics.median(x["grasps_per_s"] for x in runs) for n, runs in res["runs"].items()}
        res["median_grasps_per_s"] = med
        res["ratio_to_one_process"] = {n: v / med["one process"] for n, v in med.items()}
        res["all_same_bytes"] = all(x["same_bytes"] for runs in res["runs"].values() for x in runs)
        res["scheduler_overhead"] = [task_overhead(n, a.tasks) for n in (1, 2)]
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    res["loadavg_end"] = list(os.getloadavg())
    print()
    print(f"{'configuration':14s} {'grasps/s':>9s} {'x one process':>14s}")
    for n, v in res["median_grasps_per_s"].items():
        print(f"{n:14s} {v:9.1f} {res['ratio_to_one_process'][n]:14.2f}")
    for o in res["scheduler_overhead"]:
        print(f"scheduler, {o['workers']} worker(s): {o['per_task_in_flight_s'] * 1e3:.2f} ms per task in flight, "
              f"{o['one_at_a_time_s'] * 1e3:.2f} ms per task one at a time")
    print(f"result files identical in every run: {res['all_same_bytes']}")
    os.makedirs(a.out, exist_ok=True)
    with open(os.path.join(a.out, "sweep_speed.json"), "w") as fh:
        json.dump(res, fh, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
