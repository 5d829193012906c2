"""The paper's Table I (Krug et al., IROS 2010, Sec. IV-A) with icr_jax.

Conditions: shared/models/cup.obj (the paper's cup, S = 2911) with ``center=None``: the file
origin is taken as the cup's centre of mass, per the issue (the paper puts the torque origin at
the centre of mass; the mesh's centre of mass, printed below, is within 0.1 mm of the file
origin).  Per cell (mu in {0.2, 0.5, 0.8} x L in {6, 8, 10}): ``count`` (default 1000) random
4-finger force-closure grasps from ``icr.random_grasps`` with a fixed seed (the same grasps for
both tests), frictional contact, TWS = InsphereTWS(0.75), connected growth (the paper's BFS),
primitive test (PW, Alg. 3) and LP test (LP, Alg. 2).  Run without and with the centre column
(``--centre both|on|off``); the paper does not say whether its cones had it.

Times: each cell's grasps go through ``compute_icr_batch`` in consecutive sub-batches of
``--sub`` grasps (default 256; batch_size 64 inside), prepared once for both tests
(``prepare_batch`` on the hulls ``random_grasps`` computed with ``return_hulls=True``, passed as
``prepared=``), so Qhull runs once per grasp for both tests (its time is in the grasp
generation) and the zones are built once per cell (their time is counted in full in each
test's time, as each test alone would need them).  Mean time per grasp = (zones + sum of the
sub-batch totals) / grasps (reported with and without the kernel compile time of first-seen
shapes).  Max time per grasp = the max over sub-batches (that compiled nothing) of (the
sub-batch total + its share of the zones) / its size: a per-sub-batch average, not a single
grasp's time.  A warm-up (16 grasps of the first mu of each L, both tests: the kernels depend
on L, not on mu) compiles the kernels; each L's runs in a background thread while the grasps of
the next L are drawn, and the cells of an L start when its kernels are ready (cells that ran
while a later L's warm-up was still going are marked ``beside_warm_up``: in a cold run their
times include that contention).  The time spent waiting for warm-ups is reported apart
("warm-up"); it, the generation (which the overlapping compiles slow down) and everything else
are in the variant's wall time.

Run:  python bench/table1.py            (1000 grasps per cell, both variants)
      python bench/table1.py --quick    (50 grasps per cell)
Writes bench/results/table1.json and bench/results/table1.md (after every cell, so a long run
leaves partial results).
"""
from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.join(HERE, ".."))
sys.path.insert(0, HERE)
from host_devices import split_cpu  # noqa: E402

split_cpu()  # one XLA CPU device per core, before JAX starts (bench/host_devices.py)

import numpy as np  # noqa: E402

import icr_jax as icr  # noqa: E402
from icr_jax.batch import prepare_batch  # noqa: E402
from icr_jax.zones import rows_needed  # noqa: E402

from provenance import library_state, machine_info  # noqa: E402

MUS = (0.2, 0.5, 0.8)
TARGET_S, TARGET_COUNT = 60.0, 1000   # the issue's bound on a variant's wall time, at 1000 grasps per cell


def target_verdict(var):
    """'met' or 'NOT met' for a finished full-size variant (the issue's bound), else None."""
    if "wall_s" not in var or var.get("count") != TARGET_COUNT:
        return None
    return "met" if var["wall_s"] < TARGET_S else "NOT met"
LS = (6, 8, 10)
SEED = 2010

# Table I of the paper (1000 random 4-finger force-closure grasps on the cup; Matlab on a Core 2
# Duo 2.9 GHz, GLPK, Qhull): mean total ICR points, mean and max time per grasp (s).
PAPER = {
    (6, 0.2): dict(icr_lp=18.74, icr_pw=15.35, t_lp=0.94, t_pw=0.08, max_lp=4.02, max_pw=0.12),
    (6, 0.5): dict(icr_lp=36.04, icr_pw=26.03, t_lp=1.47, t_pw=0.08, max_lp=4.77, max_pw=0.14),
    (6, 0.8): dict(icr_lp=47.78, icr_pw=31.76, t_lp=1.77, t_pw=0.09, max_lp=5.86, max_pw=0.19),
    (8, 0.2): dict(icr_lp=19.14, icr_pw=16.53, t_lp=1.61, t_pw=0.15, max_lp=6.48, max_pw=0.22),
    (8, 0.5): dict(icr_lp=40.52, icr_pw=31.96, t_lp=2.75, t_pw=0.16, max_lp=10.96, max_pw=0.27),
    (8, 0.8): dict(icr_lp=52.43, icr_pw=39.74, t_lp=3.68, t_pw=0.17, max_lp=12.10, max_pw=0.26),
    (10, 0.2): dict(icr_lp=19.59, icr_pw=17.49, t_lp=2.36, t_pw=0.25, max_lp=8.89, max_pw=0.47),
    (10, 0.5): dict(icr_lp=41.61, icr_pw=34.69, t_lp=4.96, t_pw=0.27, max_lp=16.53, max_pw=0.43),
    (10, 0.8): dict(icr_lp=54.80, icr_pw=44.00, t_lp=7.15, t_pw=0.29, max_lp=22.48, max_pw=0.44),
}


def find_shared():
    for p in (os.environ.get("ICR_SHARED", ""), os.path.join(HERE, "..", "..", "shared"), "/work/shared"):
        if p and os.path.exists(os.path.join(p, "models", "cup.obj")):
            return os.path.abspath(p)
    raise SystemExit("cannot find shared/models/cup.obj (set ICR_SHARED)")


SHARED = find_shared()


def reference_means():
    """The 50-grasp icrcpp means (centre column, primitive test) of shared/ref/icrcpp_cup.json."""
    try:
        with open(os.path.join(SHARED, "ref", "icrcpp_cup.json")) as fh:
            d = json.load(fh)["paper_table1_comparison"]["values"]
    except (OSError, KeyError):
        return {}
    out = {}
    for k, v in d.items():
        L, mu = k.split("_")
        out[(int(L[1:]), float(mu[2:]))] = v["mean_icr_points_here"]
    return out


def icrcpp_check(obj, log):
    """icr_jax on icrcpp's own 50 grasps (shared/ref/icrcpp_cup.json, alpha 0.75, frictional, centre column)."""
    try:
        with open(os.path.join(SHARED, "ref", "icrcpp_cup.json")) as fh:
            entries = json.load(fh)["grasps"]
    except (OSError, KeyError):
        return {}
    out = {}
    for L in (6, 8):
        for mu in MUS:
            es = [e for e in entries if e["set"] == "4finger_random" and e["contact_type"] == "Frictional"
                  and e["L"] == L and e["mu"] == mu and e["tws"] == "alpha_0.75" and e["status"] == "ok"]
            if not es:
                continue
            c = icr.Frictional(mu=mu, edges=L, centre_wrench=True)
            g = np.array([e["centerpoints"] for e in es])
            r = icr.compute_icr_batch(obj, g, contact=c, tws=icr.InsphereTWS(0.75), test="primitive")
            same = sum(all(set(map(int, reg)) == set(ref) for reg, ref in zip(r.regions[i], e["regions"]))
                       for i, e in enumerate(es))
            out[(L, mu)] = {"grasps": len(es), "ours_mean": float(r.sizes.sum(1).mean()),
                            "icrcpp_mean": float(np.mean([e["num_icr_points"] for e in es])),
                            "identical_regions": int(same)}
            log(f"  icrcpp's {len(es)} grasps, L {L} mu {mu}: ours {out[(L, mu)]['ours_mean']:.2f}, icrcpp "
                f"{out[(L, mu)]['icrcpp_mean']:.2f}, identical regions {same}/{len(es)}")
    return out


def run_cell(obj, grasps, preps, prep_s, contact, tws, test, sub, rows):
    """Sub-batched compute_icr_batch over a cell's grasps, with their zones prepared once for both
    tests (``preps``, from the hulls random_grasps computed; ``prep_s`` seconds, counted in full
    in each test's time, as each test alone would need it).

    Returns a dict of figures."""
    n = len(grasps)
    tot = prep_s
    comp = 0.0
    per_sub, points, status, lp_solves, host = [], [], [], 0, 0
    for s0 in range(0, n, sub):
        g = grasps[s0:s0 + sub]
        r = icr.compute_icr_batch(obj, g, contact=contact, tws=tws, test=test, explore="connected",
                                  prepared=preps[s0:s0 + sub], min_zone_rows=rows)
        t = r.timing_s
        tot += t["total"]
        comp += t["compile"]
        if t["compile"] == 0.0:
            per_sub.append((t["total"] + prep_s * len(g) / n) / len(g))
        points.append(r.sizes.sum(axis=1)[r.status == 0])
        status.append(r.status)
        lp_solves += int(r.lp_solves.sum())
        host += int(r.host_decisions.sum())
    pts = np.concatenate(points)
    st = np.concatenate(status)
    return {"mean_icr_points": float(pts.mean()) if pts.size else math.nan,
            "std_icr_points": float(pts.std()) if pts.size else math.nan,
            "ok": int((st == 0).sum()), "not_ok": int((st != 0).sum()),
            "mean_s": tot / n, "mean_s_excl_compile": (tot - comp) / n, "compile_s": comp, "total_s": tot,
            "max_sub_batch_s_per_grasp": max(per_sub) if per_sub else math.nan,
            "sub_batches_timed_for_max": len(per_sub), "lp_solves": lp_solves, "host_decisions": host}


def run_variant(obj, centre, count, sub, tests, log, save, out):
    """Fill ``out`` (saved after every cell) with the variant's figures."""
    tws = icr.InsphereTWS(0.75)
    t_var = time.perf_counter()
    cells = out["cells"]
    t0 = time.perf_counter()
    grasps, hulls, rows = {}, {}, {}
    warm_compile = []

    def warm_up(L):
        # compile the kernels of L's shape (both tests): they depend on L (columns, zone
        # capacity), not on mu, so 16 grasps of the first mu do it
        c = icr.Frictional(mu=MUS[0], edges=L, centre_wrench=centre)
        for test in tests:
            k = min(16, count)
            r = icr.compute_icr_batch(obj, grasps[(L, MUS[0])][:k], contact=c, tws=tws, test=test,
                                      hulls=hulls[(L, MUS[0])][:k], min_zone_rows=rows[L])
            warm_compile.append(r.timing_s["compile"])
            if r.timing_s["compile"]:
                log(f"    warm-up L {L} {test}: {r.timing_s['total']:.2f} s (compile {r.timing_s['compile']:.2f} s)")

    # the warm-up of each L runs in a background thread while the grasps of the next L are
    # drawn (Qhull threads), so that the compiles (one core each) overlap the generation; the
    # cells of an L start once its kernels are ready (a later L's warm-up may still be running
    # then: such cells are marked, their times include that contention)
    from concurrent.futures import ThreadPoolExecutor
    with ThreadPoolExecutor(1) as bg:
        warm = {}
        for L in LS:
            for mu in MUS:
                c = icr.Frictional(mu=mu, edges=L, centre_wrench=centre)
                # the hulls random_grasps computed to check force closure serve both tests
                grasps[(L, mu)], hulls[(L, mu)] = icr.random_grasps(obj, c, n_fingers=4, count=count, seed=SEED,
                                                                     return_hulls=True)
            # one zone capacity per L (the largest any of its grasps needs), so every cell of that
            # L runs on one compiled kernel per test instead of one per capacity bucket
            rows[L] = max(rows_needed(h) for mu in MUS for h in hulls[(L, mu)])
            warm[L] = bg.submit(warm_up, L)
        t_grasps = time.perf_counter() - t0
        log(f"variant centre={'on' if centre else 'off'}: {9 * count} grasps generated in {t_grasps:.1f} s")
        out.update(centre_column=centre, count=count, grasp_generation_s=t_grasps,
                   zone_rows={str(L): r for L, r in rows.items()})
        t_warm = 0.0
        order = [(L, mu) for L in LS for mu in MUS]

        def prepare(L, mu):
            # eps and search zones of a cell, once for both tests (compute_icr_batch(prepared=...));
            # built in a second background thread while the previous cell's kernels run, since
            # those leave about 0.4 of the 2 cores idle (host steps between kernel calls); the
            # time counted is this call's own wall time, contention included
            c = icr.Frictional(mu=mu, edges=L, centre_wrench=centre)
            t0 = time.perf_counter()
            preps = prepare_batch(obj, grasps[(L, mu)], c, tws, hulls=hulls[(L, mu)])
            return preps, time.perf_counter() - t0

        with ThreadPoolExecutor(1) as prep_bg:
            pending = prep_bg.submit(prepare, *order[0])
            for i, (L, mu) in enumerate(order):
                if mu == MUS[0]:
                    t1 = time.perf_counter()
                    warm[L].result()
                    t_warm += time.perf_counter() - t1
                c = icr.Frictional(mu=mu, edges=L, centre_wrench=centre)
                cell = {"L": L, "mu": mu, "M": c.num_columns(), "grasps_first": grasps[(L, mu)][:3].tolist(),
                        "beside_warm_up": not all(f.done() for f in warm.values())}
                preps, prep_s = pending.result()
                if i + 1 < len(order):
                    pending = prep_bg.submit(prepare, *order[i + 1])
                cell["zones_s"] = prep_s
                for test in tests:
                    cell[test] = run_cell(obj, grasps[(L, mu)], preps, prep_s, c, tws, test, sub, rows[L])
                cells[f"L{L}_mu{mu}"] = cell
                msg = " | ".join(f"{t}: {cell[t]['mean_icr_points']:6.2f} pts, {cell[t]['mean_s_excl_compile'] * 1e3:8.1f} "
                                 f"ms/grasp ({cell[t]['mean_s'] * 1e3:.1f} with compile), max "
                                 f"{cell[t]['max_sub_batch_s_per_grasp'] * 1e3:.1f}" for t in tests)
                log(f"  L {L:2d} mu {mu}: {msg}{' (beside a warm-up)' if cell['beside_warm_up'] else ''}")
                out["warmup_s"] = t_warm
                out["warmup_compile_s"] = sum(warm_compile)
                out["wall_s_so_far"] = time.perf_counter() - t_var
                save()
    log(f"  waited {t_warm:.1f} s for warm-ups (compile {sum(warm_compile):.1f} s in all, each from the end of "
        f"its L's generation on)")
    out["wall_s"] = time.perf_counter() - t_var
    out["cells_s"] = out["wall_s"] - t_grasps - t_warm
    return out


def match_score(var, tests):
    """Mean absolute relative difference of mean ICR points against the paper, over cells x tests."""
    key = {"lp": "icr_lp", "primitive": "icr_pw"}
    d = []
    for (L, mu), p in PAPER.items():
        cell = var["cells"].get(f"L{L}_mu{mu}")
        if cell is None:
            continue
        for t in tests:
            if t in cell:
                d.append(abs(cell[t]["mean_icr_points"] - p[key[t]]) / p[key[t]])
    return float(np.mean(d)) if d else math.nan, len(d)


def markdown(res):
    m = res["machine"]
    lines = [
        "# Table I of Krug et al. (IROS 2010) with icr_jax",
        "",
        f"Model `{res['model']}` (S = {res['S']}), torque origin: the file origin (`center=None`), taken as the "
        f"cup's centre of mass per the issue; the mesh's centre of mass (`center=\"mass\"`) is at "
        f"{res['origin_mass_mm']} mm from it. {res['count']} random 4-finger force-closure grasps per cell "
        f"(`random_grasps`, seed {SEED}, the same grasps for both tests), frictional contact, "
        "TWS = InsphereTWS(0.75), connected growth (BFS), float32 device decisions re-decided in float64.",
        "",
        f"Machine: {m.get('cpu_model', '')}, {m['cpus_available']} CPUs, {m['platform']}, jax {m['jax']} "
        f"({m['jax_backend']}, {len(m.get('jax_devices', []))} JAX device(s): the LP batches are sharded over "
        f"them, see bench/host_devices.py; the primitive test's native kernel uses one); shared with other developers during the run, so times are noisy. "
        "Paper: Matlab, GLPK and Qhull on a Core 2 Duo 2.9 GHz.",
        "",
        "Times per grasp: ours = (the cell's zone building, done once for both tests and counted in each) + "
        "sum of the sub-batch `compute_icr_batch` totals, / grasps, kernel compile "
        "excluded (the warm-up and compile are in the variant's wall time); max = the largest sub-batch "
        f"average over sub-batches of {res['sub']} grasps that compiled nothing (not a single grasp's time).",
        "",
    ]
    for name, var in res["variants"].items():
        s, n = var.get("match", (math.nan, 0))
        lines += [f"## Centre column {name}", "",
                  f"Wall time of the variant: {var.get('wall_s', var.get('wall_s_so_far', math.nan)):.1f} s "
                  + (f"(the issue's target, under {TARGET_S:.0f} s: {target_verdict(var)}) "
                     if target_verdict(var) else "")
                  + f"(grasp generation {var['grasp_generation_s']:.1f} s, waiting for warm-ups {var['warmup_s']:.1f} s "
                  f"(kernel compiles {var['warmup_compile_s']:.1f} s in all, from the end of each L's generation on), "
                  f"cells {var.get('cells_s', math.nan):.1f} s)"
                  f"{'' if 'wall_s' in var else ' (unfinished)'}. "
                  + (f"Cells that ran beside a later L's warm-up (their times include that contention): "
                     f"{', '.join(k for k, c in var['cells'].items() if c.get('beside_warm_up'))}. "
                     if any(c.get('beside_warm_up') for c in var['cells'].values()) else "")
                  + f"Mean |relative difference| of the mean ICR points vs the paper over {n} cell-tests: {s:.3f}.",
                  "",
                  "| L | μ | ICR LP | paper | ICR PW | paper | t LP (s) | paper | t PW (s) | paper | max t LP | paper "
                  "| max t PW | paper |",
                  "|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
        for (L, mu), p in PAPER.items():
            cell = var["cells"].get(f"L{L}_mu{mu}")
            if cell is None:
                continue
            lp, pw = cell.get("lp", {}), cell.get("primitive", {})

            def f(d, k, fmt):
                v = d.get(k, math.nan)
                return "–" if v != v else format(v, fmt)
            lines.append(f"| {L} | {mu} | {f(lp, 'mean_icr_points', '.2f')} | {p['icr_lp']:.2f} | "
                         f"{f(pw, 'mean_icr_points', '.2f')} | {p['icr_pw']:.2f} | "
                         f"{f(lp, 'mean_s_excl_compile', '.4f')} | {p['t_lp']:.2f} | "
                         f"{f(pw, 'mean_s_excl_compile', '.4f')} | {p['t_pw']:.2f} | "
                         f"{f(lp, 'max_sub_batch_s_per_grasp', '.4f')} | {p['max_lp']:.2f} | "
                         f"{f(pw, 'max_sub_batch_s_per_grasp', '.4f')} | {p['max_pw']:.2f} |")
        lines.append("")
    if res.get("reference_comparison"):
        lines += ["## Against the icrcpp 50-grasp means (centre column on, primitive test)", "",
                  "`shared/ref/icrcpp_cup.json` lists icrcpp's mean ICR points over its own 50 grasps (drawn with "
                  "mt19937 and kept only if force closure under all six (μ, L) conditions). \"(icrcpp − ours) / SE\" "
                  "uses the standard error of a 50-grasp mean from our standard deviation; the last two "
                  "columns run icr_jax on icrcpp's own grasps.", "",
                  f"| L | μ | ours, {res['count']} grasps (sd) | icrcpp, its 50 grasps | (icrcpp − ours) / SE₅₀ | paper PW "
                  "| ours on icrcpp's 50 grasps | identical regions |",
                  "|---|---|---:|---:|---:|---:|---:|---:|"]
        for row in res["reference_comparison"]:
            lines.append(f"| {row['L']} | {row['mu']} | {row['ours']:.2f} ({row['ours_std']:.1f}) | "
                         f"{row['icrcpp_50']:.2f} | {row['diff_in_se50']:+.1f} | {row['paper_pw']:.2f} | "
                         f"{row['ours_on_icrcpp_grasps']:.2f} | {row['identical_regions_on_icrcpp_grasps']} |")
        lines.append("")
    if res.get("better_match"):
        lines += [f"**Better match to the paper's ICR counts: centre column {res['better_match']}** "
                  f"(scores: {res['match_scores']}).", ""]
    cache = res.get("compile_cache")
    lines.append(f"Whole run: {res.get('wall_s', math.nan):.1f} s wall. JAX persistent compilation cache: "
                 f"{'`' + cache + '`' if cache else 'off'} (a warm cache makes the warm-up compile near 0; "
                 "see each variant's compile figure).")
    return "\n".join(lines) + "\n"


def main(argv=None):
    ap = argparse.ArgumentParser(description="Table I of the paper with icr_jax")
    ap.add_argument("--count", type=int, default=1000, help="grasps per cell (default 1000)")
    ap.add_argument("--quick", action="store_true", help="50 grasps per cell")
    ap.add_argument("--centre", choices=("both", "on", "off"), default="both", help="centre column variant(s)")
    ap.add_argument("--sub", type=int, default=None,
                    help="grasps per compute_icr_batch call (default 256: four kernel calls of 64)")
    ap.add_argument("--tests", default="primitive,lp", help=argparse.SUPPRESS)
    ap.add_argument("--out", default=os.path.join(HERE, "results"))
    ap.add_argument("--host-devices", type=int, default=None,
                    help="XLA CPU devices to split the CPU into (default: one per CPU; read before JAX starts, "
                         "see bench/host_devices.py)")
    ap.add_argument("--no-compile-cache", action="store_true",
                    help="do not use JAX's persistent compilation cache (~/.cache/icr_jax/jax); every kernel "
                         "then compiles in this run")
    a = ap.parse_args(argv)
    cache = None if a.no_compile_cache else icr.enable_compilation_cache()
    count = 50 if a.quick else a.count
    a.sub = a.sub or min(count, 256)
    tests = tuple(a.tests.split(","))
    t_start = time.perf_counter()

    def log(msg):
        print(f"[{time.perf_counter() - t_start:7.1f} s] {msg}", flush=True)

    path = os.path.join(SHARED, "models", "cup.obj")
    obj = icr.load_object(path, center=None)
    obj_mass = icr.load_object(path, center="mass")
    print("Torque origin: the file origin (center=None), taken as the cup's centre of mass per the issue.")
    print(f"For comparison, center='mass' gives obj.origin = {obj_mass.origin.tolist()} (file coordinates, m), "
          f"|origin| = {np.linalg.norm(obj_mass.origin) * 1e3:.4f} mm; lambda {obj.lam:.6f} (file) vs "
          f"{obj_mass.lam:.6f} (mass).")
    res = {"model": "shared/models/cup.obj", "S": obj.num_points, "count": count, "sub": a.sub, "seed": SEED,
           "tests": list(tests), "origin": "file (center=None), taken as the centre of mass per the issue",
           "origin_mass": obj_mass.origin.tolist(),
           "origin_mass_mm": round(float(np.linalg.norm(obj_mass.origin)) * 1e3, 4),
           "tws": icr.InsphereTWS(0.75).describe(), "explore": "connected", "machine": machine_info(), "library": library_state(),
           "compile_cache": str(cache) if cache else None,
           "loadavg_start": list(os.getloadavg()), "paper": {f"L{L}_mu{mu}": v for (L, mu), v in PAPER.items()},
           "timing_note": "mean = (cell zones_s, counted in each test) + sum of sub-batch totals) / grasps "
                          "(also without compile); max = max over compile-free sub-batches of (total + their "
                          "share of zones_s) / size", "variants": {}}
    os.makedirs(a.out, exist_ok=True)

    def save():
        res["wall_s_so_far"] = time.perf_counter() - t_start
        with open(os.path.join(a.out, "table1.json"), "w") as fh:
            json.dump(res, fh, indent=1, default=float)
        with open(os.path.join(a.out, "table1.md"), "w") as fh:
            fh.write(markdown(res))

    variants = {"both": (False, True), "on": (True,), "off": (False,)}[a.centre]
    for centre in variants:
        name = "on" if centre else "off"
        var = {"cells": {}, "grasp_generation_s": math.nan, "warmup_s": math.nan, "warmup_compile_s": math.nan}
        res["variants"][name] = var
        run_variant(obj, centre, count, a.sub, tests, log, save, var)
        var["match"] = match_score(var, tests)
        verdict = f" (target < {TARGET_S:.0f} s: {target_verdict(var)})" if target_verdict(var) else ""
        log(f"variant centre {name}: wall {var['wall_s']:.1f} s{verdict}; mean |rel diff| vs paper {var['match'][0]:.3f}")
        save()
    scores = {k: v["match"][0] for k, v in res["variants"].items()}
    res["match_scores"] = scores
    if len(scores) == 2:
        res["better_match"] = min(scores, key=scores.get)
    ref = reference_means()
    if "on" in res["variants"] and "primitive" in tests:
        rows = []
        log("icr_jax on icrcpp's own grasps (the 50 of shared/ref/icrcpp_cup.json):")
        own = icrcpp_check(obj, log)
        for (L, mu), v in sorted(ref.items()):
            cell = res["variants"]["on"]["cells"].get(f"L{L}_mu{mu}")
            if cell:
                pw = cell["primitive"]
                se50 = pw["std_icr_points"] / math.sqrt(50)
                o = own.get((L, mu), {})
                rows.append({"L": L, "mu": mu, "ours": pw["mean_icr_points"], "ours_std": pw["std_icr_points"],
                             "icrcpp_50": v, "diff_in_se50": (v - pw["mean_icr_points"]) / se50,
                             "paper_pw": PAPER[(L, mu)]["icr_pw"],
                             "ours_on_icrcpp_grasps": o.get("ours_mean", math.nan),
                             "identical_regions_on_icrcpp_grasps": f"{o.get('identical_regions', 0)}/{o.get('grasps', 0)}"})
        res["reference_comparison"] = rows
    res["loadavg_end"] = list(os.getloadavg())
    res["wall_s"] = time.perf_counter() - t_start
    save()
    print()
    print(markdown(res))
    return 0


if __name__ == "__main__":
    sys.exit(main())
