"""Drawing Table I's grasps against Qhull of the grasps it keeps (target: little more than those hulls).

Table I's grasps exactly: per cell (cup, file origin, Frictional(mu, L) with the centre column,
4 fingers, 1000 grasps), the chunks of 256 that ``bench/table1.py``'s sweep draws, each from
``sweep.chunk_seed(2010, contact, k)`` (checked against ``results/table1.json`` where it has
the cell).  On one thread (no JAX work), CPU seconds (``time.process_time``):

* ``draw``: ``icr.random_grasps`` as the sweep calls it (the certified screen first, Qhull on
  the candidates it leaves);
* ``kept_hulls``: Qhull (``icr.grasp_wrench_space``) of the kept grasps alone, which the
  regions need whatever draws them: the floor of any drawing that keeps its hulls;
* ``draw_unscreened``: the same draws with ``screen=False`` (Qhull on every candidate), the same
  grasps (checked); run once, in the first repeat (it is most of the run).

``draw`` and ``kept_hulls`` are medians of ``--repeats`` interleaved runs.  ``kept_hulls /
cores`` is the least wall time the kept hulls can take on this machine.

Run:  python bench/draw_cost.py [--repeats 3]   (about 9 min, most of it the unscreened draws);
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
from icr_jax.sweep._driver import chunk_seed  # noqa: E402
from icr_jax.grasp._wrenches import wrench_table  # noqa: E402

from provenance import library_state, machine_info  # noqa: E402

OUT = os.path.join(HERE, "results", "draw_cost.json")
TABLE1 = os.path.join(HERE, "results", "table1.json")
CELLS = [(L, mu) for L in (6, 8, 10) for mu in (0.2, 0.5, 0.8)]
SEED, COUNT, CHUNK = 2010, 1000, 256      # bench/table1.py's defaults


def cpu_seconds(fn):
    """(fn(), CPU seconds of this process while it ran)."""
    t = time.process_time()
    out = fn()
    return out, time.process_time() - t


def draw_cell(obj, c, W, screen=True):
    """The cell's grasps (COUNT, 4), drawn chunk by chunk as the sweep draws them, on one thread."""
    return np.concatenate([
        icr.random_grasps(obj, c, 4, min(CHUNK, COUNT - k), seed=chunk_seed(SEED, c, k // CHUNK), threads=1,
                          wrenches=W, screen=screen)
        for k in range(0, COUNT, CHUNK)])


def table1_first_grasps():
    """{(L, mu): first grasps} of the centre-column variant in results/table1.json, if there."""
    try:
        with open(TABLE1) as fh:
            cells = json.load(fh)["variants"]["on"]["cells"]
    except (OSError, KeyError, ValueError):
        return {}
    return {(c["L"], c["mu"]): np.array(c["grasps_first"]) for c in cells.values()}


def measure(obj, repeats):
    """Per cell: the CPU seconds of every repeat, the unscreened draw's and the mean facet count."""
    setups = {cell: icr.Frictional(mu=cell[1], edges=cell[0], centre_wrench=True) for cell in CELLS}
    tables = {cell: wrench_table(obj, c) for cell, c in setups.items()}
    first = table1_first_grasps()
    rows = {cell: dict(L=cell[0], mu=cell[1], draw_s=[], kept_hulls_s=[]) for cell in CELLS}
    for rep in range(repeats):
        for cell in CELLS:
            c, W, r = setups[cell], tables[cell], rows[cell]
            grasps, t = cpu_seconds(lambda: draw_cell(obj, c, W))
            r["draw_s"].append(t)
            hulls, t = cpu_seconds(lambda: [icr.grasp_wrench_space(W[g]) for g in grasps])
            r["kept_hulls_s"].append(t)
            if rep == 0:
                if cell in first and not np.array_equal(grasps[:len(first[cell])], first[cell]):
                    raise SystemExit(f"L={cell[0]} mu={cell[1]}: not the grasps of results/table1.json")
                plain, r["draw_unscreened_s"] = cpu_seconds(lambda: draw_cell(obj, c, W, screen=False))
                if not np.array_equal(grasps, plain):
                    raise SystemExit(f"L={cell[0]} mu={cell[1]}: the screen changed the grasps drawn")
                r["mean_facets"] = float(np.mean([h.num_facets for h in hulls]))
                r["checked_against_table1"] = cell in first
            print(f"repeat {rep + 1}, L={cell[0]:2d} mu={cell[1]}: draw {r['draw_s'][-1]:5.2f} s, kept hulls "
                  f"{r['kept_hulls_s'][-1]:5.2f} s, unscreened {r['draw_unscreened_s']:6.2f} s CPU", flush=True)
    return list(rows.values())


def summarise(rows):
    """Medians per cell and the sums over the cells (CPU seconds) with their ratios."""
    for r in rows:
        r["draw_median_s"] = float(np.median(r["draw_s"]))
        r["kept_hulls_median_s"] = float(np.median(r["kept_hulls_s"]))
        r["draw_over_kept"] = r["draw_median_s"] / r["kept_hulls_median_s"]
    tot = {k: sum(r[k] for r in rows) for k in ("draw_median_s", "kept_hulls_median_s", "draw_unscreened_s")}
    cores = len(os.sched_getaffinity(0))
    return dict(tot, cores=cores, draw_over_kept=tot["draw_median_s"] / tot["kept_hulls_median_s"],
                unscreened_over_draw=tot["draw_unscreened_s"] / tot["draw_median_s"],
                per_cell_draw_over_kept=[min(r["draw_over_kept"] for r in rows),
                                         max(r["draw_over_kept"] for r in rows)],
                kept_hulls_wall_floor_s=tot["kept_hulls_median_s"] / cores)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--repeats", type=int, default=3, help="interleaved repeats of draw and kept hulls (default 3)")
    a = ap.parse_args(argv)
    obj = icr.data.cup(center=None)
    cpu_seconds(lambda: icr.random_grasps(obj, icr.Frictional(0.5, 6), 4, 64, seed=1, threads=1))   # warm-up
    rows = measure(obj, a.repeats)
    s = summarise(rows)
    lo, hi = s["per_cell_draw_over_kept"]
    print(f"all cells, CPU: draw {s['draw_median_s']:.1f} s, kept hulls {s['kept_hulls_median_s']:.1f} s "
          f"(draw / kept hulls {s['draw_over_kept']:.2f}, per cell {lo:.2f}-{hi:.2f}), unscreened "
          f"{s['draw_unscreened_s']:.1f} s ({s['unscreened_over_draw']:.1f}x the draw); the kept hulls alone "
          f"take at least {s['kept_hulls_wall_floor_s']:.1f} s of wall time on {s['cores']} cores")
    os.makedirs(os.path.dirname(OUT), exist_ok=True)
    with open(OUT, "w") as fh:
        json.dump(dict(machine=machine_info(), library=library_state(), seed=SEED, count=COUNT, chunk=CHUNK,
                       repeats=a.repeats, cells=rows, summary=s), fh, indent=1)
    print("wrote", OUT)


if __name__ == "__main__":
    main()
