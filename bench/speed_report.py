"""The tables and the figure of bench/speed.py's results (its ``speed.json`` dictionary).

    python bench/speed_report.py [bench/results/speed.json]   prints the tables again
"""
from __future__ import annotations

import json
import os
import sys


def fmt_ms(x):
    return "     n/a" if x != x else f"{x * 1e3:8.2f}"


def print_tables(res):
    m = res["main"]
    md = m["s_per_grasp_median"]
    print("\n=== main: cup, frictional mu 0.5, L 8 + centre, InsphereTWS(0.75), connected "
          f"({m['count']} grasps, LP {m['lp_count']}; medians of {m['reps']} interleaved repeats) ===")
    print(f"{'method':36s} {'ms/grasp':>9s} {'grasps/s':>9s}")
    rows = [(f"icr_jax primitive ({m.get('default_primitive_kernel', '?')} kernel)", md["ours_primitive"]),
            ("icr_jax primitive, lane kernel", md.get("ours_primitive_lanes", float("nan"))),
            ("icr_jax LP", md["ours_lp"]),
            ("icr_jax primitive (LP grasps)", md["ours_primitive_lpset"]),
            ("baseline primitive (Alg.3, loop)", md["baseline_loop"]),
            ("baseline primitive (numpy per zone)", md["baseline_zone"]),
            (f"baseline LP (Alg.2, {m['lp_baseline_count']} grasps)", m["baseline_lp_s_per_grasp"]),
            ("scipy Qhull alone (thread pool)", md["hull_alone"]),
            ("  the same, bare (no volume/area)", md["hull_alone_bare"])]
    for name, v in rows:
        print(f"{name:36s} {fmt_ms(v):>9s} {1.0 / v:9.1f}")
    w = m["warmup"]
    print(f"warm-up (compile) batches: primitive {w['primitive_s']:.2f} s (compile {w['primitive_compile_s']:.2f} s), "
          f"LP {w['lp_s']:.2f} s (compile {w['lp_compile_s']:.2f} s)")
    print("ratios:")
    for k, v in m["ratios"].items():
        t = m["targets"].get(k)
        flag = "" if t is None else f"  target {t}: {'met' if m['target_met'][k] else 'NOT met'}"
        print(f"  {k:42s} {v:8.2f}{flag}")
    print(f"region mismatches ours vs baseline: {m['mismatches']}; lane kernel's regions identical to the "
          f"default's: {m.get('lanes_regions_identical')}")
    print(f"memory: {m['memory']}")
    for name, key, col in (("batch size", "batch", "batch_size"), ("N fingers", "N", "N"),
                           ("L edges", "L", "L"), ("S vertices", "S", "S")):
        print(f"\n--- per-grasp time vs {name} ---")
        print(f"{col:>10s} {'ours ms':>9s} {'base ms':>9s} {'speedup':>8s} {'compile s':>9s} {'ICR pts':>8s} "
              f"{'peakRSS MB':>10s}  mismatches")
        for r in res[key]:
            if "error" in r:
                print(f"{r['kind']}{r['k']}: failed")
                continue
            print(f"{r[col] if col in r else r['label']:>10} {fmt_ms(r['ours_s_per_grasp']):>9s} "
                  f"{fmt_ms(r['baseline_s_per_grasp']):>9s} {r['speedup']:8.2f} {r['warmup_compile_s']:9.2f} "
                  f"{r['mean_icr_points']:8.1f} {r.get('peak_rss_MB', float('nan')):10.0f}  {r['mismatches']}")


def plot(res, path):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, axes = plt.subplots(2, 2, figsize=(11, 8))
    specs = [(axes[0, 0], "S", "S (mesh vertices)", True), (axes[0, 1], "N", "N (fingers)", False),
             (axes[1, 0], "L", "L (cone edges)", False), (axes[1, 1], "batch", "batch size", True)]
    for ax, key, xl, logx in specs:
        rows = [r for r in res.get(key, []) if "error" not in r]
        if not rows:  # section not run (--only)
            ax.set_visible(False)
            continue
        col = {"S": "S", "N": "N", "L": "L", "batch": "batch_size"}[key]
        if key == "S":
            for kind, mk in (("cup", "o"), ("ico", "s")):
                rr = sorted([r for r in rows if r["kind"] == kind], key=lambda r: r["S"])
                if rr:
                    ax.plot([r["S"] for r in rr], [r["ours_s_per_grasp"] * 1e3 for r in rr], "-" + mk,
                            color="C0", label=f"icr_jax ({kind})")
                    ax.plot([r["S"] for r in rr], [r["baseline_s_per_grasp"] * 1e3 for r in rr], "--" + mk,
                            color="C3", label=f"baseline ({kind})")
        else:
            x = [r[col] for r in rows]
            ax.plot(x, [r["ours_s_per_grasp"] * 1e3 for r in rows], "-o", color="C0", label="icr_jax primitive")
            if key == "batch":
                b = res["main"]["s_per_grasp_median"]["baseline_loop"] * 1e3
                ax.axhline(b, color="C3", ls="--", label="baseline primitive (main)")
                ax.axhline(res["main"]["s_per_grasp_median"]["hull_alone"] * 1e3, color="C2", ls=":",
                           label="Qhull alone (main)")
            else:
                ax.plot(x, [r["baseline_s_per_grasp"] * 1e3 for r in rows], "--o", color="C3",
                        label="baseline primitive")
        ax.set_xlabel(xl)
        ax.set_ylabel("ms per grasp")
        ax.set_yscale("log")
        if logx:
            ax.set_xscale("log")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=8)
    mi = res["machine"]
    fig.suptitle(f"ICR per-grasp time, cup mu 0.5 (L 8 + centre unless varied), InsphereTWS(0.75), connected\n"
                 f"{mi.get('cpu_model', mi['processor'])}, {mi['cpus_available']} CPUs, jax {mi['jax']} "
                 f"({mi['jax_backend']}); shared machine, medians", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


if __name__ == "__main__":
    with open(sys.argv[1] if len(sys.argv) > 1 else os.path.join(os.path.dirname(__file__), "results", "speed.json")) as fh:
        print_tables(json.load(fh))
