"""What drawing Table I's grasps costs against the hulls it keeps (issue target: a little more).

Per Table I cell (cup, file origin, Frictional(mu, L) with the centre column, 4 fingers, 1000
grasps, seed 2010), on one thread, CPU seconds (``time.process_time``):

* ``draw``: ``icr.random_grasps`` as the sweep runs it (the certified screen on, Qhull on the
  candidates it leaves);
* ``draw_unscreened``: the same call with ``screen=False`` (Qhull on every candidate), the same
  grasps (checked);
* ``kept_hulls``: Qhull (``icr.grasp_wrench_space``) of the 1000 kept grasps alone, which the
  regions need whatever draws them: the floor of any drawing that keeps its hulls.

Ratios are within this run.  ``kept_hulls / cores`` is the least wall time the kept hulls
can take on this machine, beside everything else a Table I run does.

Run:  python bench/draw_cost.py [--count 1000]   (about 7 min, most of it the unscreened draws);
writes bench/results/draw_cost.json.
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.join(HERE, ".."))
sys.path.insert(0, HERE)

import numpy as np  # noqa: E402

import icr_jax as icr  # noqa: E402
from icr_jax.wrenches import wrench_table  # noqa: E402

from provenance import library_state, machine_info  # noqa: E402

OUT = os.path.join(HERE, "results", "draw_cost.json")
CELLS = [(L, mu) for L in (6, 8, 10) for mu in (0.2, 0.5, 0.8)]
SEED = 2010


def cpu_seconds(fn):
    """(fn(), CPU seconds of this process while it ran)."""
    t = time.process_time()
    out = fn()
    return out, time.process_time() - t


def cell(obj, L, mu, count):
    """The three CPU figures of one cell, and the hulls' mean facet count."""
    c = icr.Frictional(mu=mu, edges=L, centre_wrench=True)
    W = wrench_table(obj, c)
    grasps, draw = cpu_seconds(lambda: icr.random_grasps(obj, c, 4, count, seed=SEED, threads=1, wrenches=W))
    plain, unscreened = cpu_seconds(lambda: icr.random_grasps(obj, c, 4, count, seed=SEED, threads=1, wrenches=W,
                                                              screen=False))
    if not np.array_equal(grasps, plain):
        raise SystemExit(f"L={L} mu={mu}: the screen changed the grasps drawn")
    hulls, kept = cpu_seconds(lambda: [icr.grasp_wrench_space(W[g]) for g in grasps])
    return dict(L=L, mu=mu, draw_s=draw, draw_unscreened_s=unscreened, kept_hulls_s=kept,
                mean_facets=float(np.mean([h.num_facets for h in hulls])))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--count", type=int, default=1000, help="grasps per cell (default 1000, as Table I)")
    a = ap.parse_args(argv)
    obj = icr.data.cup(center=None)
    cpu_seconds(lambda: icr.random_grasps(obj, icr.Frictional(0.5, 6), 4, 64, seed=1, threads=1))   # warm-up
    rows = []
    for L, mu in CELLS:
        r = cell(obj, L, mu, a.count)
        rows.append(r)
        print(f"L={L:2d} mu={mu}: draw {r['draw_s']:5.2f} s, unscreened {r['draw_unscreened_s']:5.2f} s, "
              f"kept hulls {r['kept_hulls_s']:5.2f} s CPU ({r['mean_facets']:.0f} facets); "
              f"draw / kept hulls {r['draw_s'] / r['kept_hulls_s']:.2f}", flush=True)
    tot = {k: sum(r[k] for r in rows) for k in ("draw_s", "draw_unscreened_s", "kept_hulls_s")}
    cores = len(os.sched_getaffinity(0))
    summary = dict(tot, draw_over_kept=tot["draw_s"] / tot["kept_hulls_s"],
                   draw_over_unscreened=tot["draw_s"] / tot["draw_unscreened_s"], cores=cores,
                   kept_hulls_wall_floor_s=tot["kept_hulls_s"] / cores)
    print(f"all cells: draw {tot['draw_s']:.1f} s, unscreened {tot['draw_unscreened_s']:.1f} s, kept hulls "
          f"{tot['kept_hulls_s']:.1f} s CPU; draw / kept hulls {summary['draw_over_kept']:.2f}, draw / unscreened "
          f"{summary['draw_over_unscreened']:.2f}; the kept hulls alone take at least "
          f"{summary['kept_hulls_wall_floor_s']:.1f} s of wall time on {cores} cores")
    os.makedirs(os.path.dirname(OUT), exist_ok=True)
    with open(OUT, "w") as fh:
        json.dump(dict(machine=machine_info(), library=library_state(), count=a.count, seed=SEED,
                       cells=rows, summary=summary), fh, indent=1)
    print("wrote", OUT)


if __name__ == "__main__":
    main()
