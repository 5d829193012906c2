"""Where the time of a cold and of a warm process goes, with the persistent compilation cache.

Each measurement runs two child processes in one fresh temporary cache folder (their
``XDG_CACHE_HOME``, so that ``icr.enable_compilation_cache()`` takes its default folder there):
the first finds it empty (cold), the second finds what the first left (warm).  The children:

* ``first``: ``import icr_jax``, ``use_native_loops()``, ``enable_compilation_cache()``, the cup
  (``icr.data.cup()``), then the first ``compute_icr`` of the process (``data.CUP_GRASP``,
  ``Frictional(mu=0.5, edges=8)``, ``InsphereTWS(0.75)``, primitive test) and a second one;
* ``cli``: ``icr-jax compute cup --json`` (``icr_jax.cli.main`` in the child): its JSON
  ``timing_s`` ("kernel": the kernel calls, their compiles or loads included) and the process's
  wall time;
* ``table1`` (unless ``--skip-table1``): ``bench/table1.py --centre on`` (one Table I variant,
  ``--count`` grasps per cell): its own compile figure (the kernel time of the calls that compiled
  or loaded a program, their run included) and its wall time.

Every child counts JAX's compile events (``jax.monitoring``): tracing, lowering, XLA compiles
(``backend_compile_duration``, which covers JAX's persistent-cache loads; its hits are counted
apart).  "Compiling" is their sum,
over every thread, within the measured call (for ``table1``: within the variant's sweep).  Ratios
are warm / cold of the same repeat, then medians over the repeats; the repeats interleave.

Run:  python bench/compile_cache.py [--repeats 3] [--count 1000] [--skip-table1]
Writes bench/results/compile_cache.json.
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

T_START = time.perf_counter()
HERE = os.path.dirname(os.path.abspath(__file__))
REPO = os.path.abspath(os.path.join(HERE, ".."))
sys.path.insert(0, REPO)
sys.path.insert(0, HERE)

TARGETS = {"first_compute_icr_s": 0.3, "cli_kernel_s": 0.1, "table1_compiling_s": 1.0}   # warm, from the issue
EVENTS = {"/jax/core/compile/jaxpr_trace_duration": "tracing",
          "/jax/core/compile/jaxpr_to_mlir_module_duration": "lowering",
          "/jax/core/compile/backend_compile_duration": "xla_compile_or_jax_cache_load"}
COUNTS = {"/jax/compilation_cache/compile_requests_use_cache": "jax_cache_requests",
          "/jax/compilation_cache/cache_hits": "jax_cache_hits"}


class Listener:
    """jax.monitoring events with the time they were recorded (perf_counter), from every thread."""

    def __init__(self):
        from jax import monitoring

        self.durations, self.counts = [], []
        monitoring.register_event_duration_secs_listener(
            lambda name, secs, **kw: self.durations.append((time.perf_counter(), name, secs)))
        monitoring.register_event_listener(lambda name, **kw: self.counts.append((time.perf_counter(), name)))

    def summary(self, t0: float, t1: float) -> dict:
        """Seconds per phase and event counts recorded between t0 and t1."""
        out = {v: 0.0 for v in EVENTS.values()}
        out.update({v: 0 for v in COUNTS.values()})
        out.update({f"{v}_events": 0 for v in EVENTS.values()})
        for t, name, secs in self.durations:
            if t0 <= t <= t1 and name in EVENTS:
                out[EVENTS[name]] += secs
                out[f"{EVENTS[name]}_events"] += 1
        for t, name in self.counts:
            if t0 <= t <= t1 and name in COUNTS:
                out[COUNTS[name]] += 1
        out["compiling"] = sum(out[v] for v in EVENTS.values())
        out["xla_compiles"] = out["xla_compile_or_jax_cache_load_events"] - out["jax_cache_hits"]
        return out


def child_first() -> dict:
    import icr_jax as icr
    icr.use_native_loops()
    folder = icr.enable_compilation_cache()
    ev = Listener()
    t_ready = time.perf_counter()
    obj = icr.data.cup()
    contact, tws = icr.Frictional(mu=0.5, edges=8), icr.InsphereTWS(0.75)
    t0 = time.perf_counter()
    r = icr.compute_icr(obj, icr.data.CUP_GRASP, contact=contact, tws=tws, test="primitive")
    t1 = time.perf_counter()
    icr.compute_icr(obj, icr.data.CUP_GRASP, contact=contact, tws=tws, test="primitive")
    t2 = time.perf_counter()
    return {"cache": str(folder), "import_and_cache_s": t_ready - T_START, "first_compute_icr_s": t1 - t0,
            "second_compute_icr_s": t2 - t1, "first_timing_s": {k: float(v) for k, v in r.timing_s.items()},
            "events": ev.summary(t0, t1), "sizes": r.sizes.tolist(), "native_loops": icr.native_loops()}


def child_cli() -> dict:
    from jax import monitoring  # noqa: F401 - JAX imported before the listener, as cli.main would
    ev = Listener()
    from icr_jax import cli

    out = os.path.join(os.environ["XDG_CACHE_HOME"], "cup.json")
    t0 = time.perf_counter()
    rc = cli.main(["compute", "cup", "-q", "--json", out])
    t1 = time.perf_counter()
    with open(out) as fh:
        res = json.load(fh)
    return {"rc": rc, "main_s": t1 - t0, "timing_s": res["timing_s"], "events": ev.summary(t0, t1),
            "regions": [len(x) for x in res["regions"]]}


def child_table1(count: int) -> dict:
    sys.argv = [os.path.join(HERE, "table1.py")]
    import table1                     # sets up XLA (bench/host_devices.py) before JAX starts
    ev = Listener()
    window = []
    run_variant = table1.run_variant

    def timed(*args, **kw):
        window.append(time.perf_counter())
        try:
            return run_variant(*args, **kw)
        finally:
            window.append(time.perf_counter())
    table1.run_variant = timed
    out = os.path.join(os.environ["XDG_CACHE_HOME"], "table1")
    table1.main(["--centre", "on", "--count", str(count), "--out", out])
    with open(os.path.join(out, "table1.json")) as fh:
        var = json.load(fh)["variants"]["on"]
    return {"variant_wall_s": var["wall_s"], "table1_compile_figure_s": var["warmup_compile_s"],
            "events": ev.summary(*window), "cells": {k: c["primitive"]["mean_icr_points"] for k, c in var["cells"].items()}}


def run_child(kind: str, cache_home: str, count: int) -> dict:
    env = {k: v for k, v in os.environ.items()
           if k not in ("XLA_FLAGS", "JAX_COMPILATION_CACHE_DIR")}
    env.update(XDG_CACHE_HOME=cache_home, PYTHONPATH=REPO + os.pathsep + env.get("PYTHONPATH", ""))
    t0 = time.perf_counter()
    p = subprocess.run([sys.executable, os.path.abspath(__file__), "--child", kind, "--count", str(count)],
                       env=env, capture_output=True, text=True, cwd=REPO)
    wall = time.perf_counter() - t0
    if p.returncode:
        raise SystemExit(f"child {kind} failed (exit {p.returncode}):\n{p.stderr[-3000:]}")
    rec = json.loads(p.stdout.strip().splitlines()[-1])
    rec["process_wall_s"] = wall
    return rec


def pair(kind: str, count: int, log) -> dict:
    """A cold and a warm child of ``kind`` in a fresh cache folder (removed afterwards)."""
    home = tempfile.mkdtemp(prefix=f"compile-cache-{kind}-")
    try:
        cold = run_child(kind, home, count)
        warm = run_child(kind, home, count)
    finally:
        shutil.rmtree(home, ignore_errors=True)
    f = FIGURES[kind]
    log(f"  {kind}: " + ", ".join(f"{name} {f[name](cold):.3f} -> {f[name](warm):.3f} s" for name in f))
    return {"cold": cold, "warm": warm}


FIGURES = {   # the figures compared, per child kind
    "first": {"first_compute_icr_s": lambda r: r["first_compute_icr_s"],
              "first_call_compiling_s": lambda r: r["events"]["compiling"],
              "process_wall_s": lambda r: r["process_wall_s"]},
    "cli": {"cli_kernel_s": lambda r: r["timing_s"]["kernel"], "cli_total_s": lambda r: r["timing_s"]["total"],
            "cli_compiling_s": lambda r: r["events"]["compiling"], "process_wall_s": lambda r: r["process_wall_s"]},
    "table1": {"table1_compiling_s": lambda r: r["events"]["compiling"],
               "table1_compile_figure_s": lambda r: r["table1_compile_figure_s"],
               "variant_wall_s": lambda r: r["variant_wall_s"]},
}


def summarise(runs: dict) -> dict:
    """Per kind and figure: cold and warm medians, and the median of the warm / cold ratios."""
    out = {}
    for kind, pairs in runs.items():
        for name, f in FIGURES[kind].items():
            cold = [f(p["cold"]) for p in pairs]
            warm = [f(p["warm"]) for p in pairs]
            out[f"{kind}/{name}"] = {"cold": statistics.median(cold), "warm": statistics.median(warm),
                                     "warm_over_cold": statistics.median(w / c for w, c in zip(warm, cold) if c)}
    return out


def breakdown(runs: dict) -> dict:
    """Medians of where the measured call's time went (seconds), cold and warm."""
    out = {}
    for kind, pairs in runs.items():
        for state in ("cold", "warm"):
            keys = [k for k, v in pairs[0][state]["events"].items() if not isinstance(v, list)]
            out[f"{kind}/{state}"] = {k: statistics.median(p[state]["events"][k] for p in pairs) for k in keys}
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=3, help="cold/warm pairs of the first and cli children")
    ap.add_argument("--table1-repeats", type=int, default=1, dest="table1_repeats")
    ap.add_argument("--count", type=int, default=1000, help="grasps per Table I cell (default 1000)")
    ap.add_argument("--skip-table1", action="store_true", dest="skip_table1")
    ap.add_argument("--out", default=os.path.join(HERE, "results"))
    ap.add_argument("--child", choices=("first", "cli", "table1"), help=argparse.SUPPRESS)
    a = ap.parse_args(argv)
    if a.child:
        rec = {"first": child_first, "cli": child_cli}.get(a.child, lambda: child_table1(a.count))()
        print(json.dumps(rec))
        return 0

    def log(msg):
        print(f"[{time.perf_counter() - T_START:7.1f} s] {msg}", flush=True)

    runs = {"first": [], "cli": []}
    for rep in range(a.repeats):                          # interleaved: load drifts on a shared machine
        log(f"repeat {rep + 1}/{a.repeats}")
        for kind in ("first", "cli"):
            runs[kind].append(pair(kind, a.count, log))
    if not a.skip_table1:
        runs["table1"] = []
        for rep in range(a.table1_repeats):
            log(f"Table I variant, repeat {rep + 1}/{a.table1_repeats}")
            runs["table1"].append(pair("table1", a.count, log))
    same = all(p["cold"]["sizes"] == p["warm"]["sizes"] for p in runs["first"]) and \
        all(p["cold"]["regions"] == p["warm"]["regions"] for p in runs["cli"]) and \
        all(p["cold"]["cells"] == p["warm"]["cells"] for p in runs.get("table1", []))
    summary = summarise(runs)
    verdicts = {k: ("met" if summary[k2]["warm"] < v else "NOT met")
                for k, v in TARGETS.items() for k2 in summary if k2.endswith("/" + k)}
    from provenance import library_state, machine_info

    res = {"conditions": {"repeats": a.repeats, "table1_repeats": 0 if a.skip_table1 else a.table1_repeats,
                          "table1_count": a.count, "first": "cup, CUP_GRASP, Frictional(0.5, 8), InsphereTWS(0.75), primitive",
                          "cli": "icr-jax compute cup -q --json", "table1": "bench/table1.py --centre on",
                          "PYTHONDONTWRITEBYTECODE": os.environ.get("PYTHONDONTWRITEBYTECODE", "")},
           "targets_warm_s": TARGETS, "verdicts": verdicts, "same_results": same, "summary": summary,
           "breakdown_s": breakdown(runs), "runs": runs, "machine": machine_info(), "library": library_state(),
           "loadavg_end": list(os.getloadavg())}
    os.makedirs(a.out, exist_ok=True)
    with open(os.path.join(a.out, "compile_cache.json"), "w") as fh:
        json.dump(res, fh, indent=1)
    print(f"\n{'figure':38s} {'cold':>9s} {'warm':>9s} {'warm/cold':>10s}")
    for k, v in summary.items():
        print(f"{k:38s} {v['cold']:9.3f} {v['warm']:9.3f} {v['warm_over_cold']:10.3f}")
    print("\nwhere the measured call's time went (s, medians):")
    for k, v in res["breakdown_s"].items():
        print(f"  {k:12s} " + ", ".join(f"{n} {v[n]:.3f}" for n in ("tracing", "lowering",
              "xla_compile_or_jax_cache_load")) + f"; XLA compiles {v['xla_compiles']:.0f}, "
              f"JAX cache hits {v['jax_cache_hits']:.0f}")
    print("targets (warm):", verdicts, "| same results cold and warm:", same)
    return 0 if same else 1


if __name__ == "__main__":
    sys.exit(main())
