"""The paper's Table I (Krug et al., IROS 2010, Sec. IV-A) with icr_jax.

Conditions: shared/models/cup.obj (the paper's cup, S = 2911) with ``center=None``: the file
origin is taken as the cup's centre of mass, per the issue (the paper puts the torque origin at
the centre of mass; the mesh's centre of mass, printed below, is within 0.1 mm of the file
origin).  Per cell (mu in {0.2, 0.5, 0.8} x L in {6, 8, 10}): ``count`` (default 1000) random
4-finger force-closure grasps from ``icr.random_grasps`` with a fixed seed (the same grasps for
both tests), frictional contact, TWS = InsphereTWS(0.75), connected growth (the paper's BFS),
primitive test (PW, Alg. 3) and LP test (LP, Alg. 2).  Run without and with the centre column
(``--centre both|on|off``); the paper does not say whether its cones had it.

The run is one sweep per variant (icr_jax.sweep: 9 contact models x both tests, chunks of
``--sub`` grasps, default 256): chunk k of a cell draws its grasps from a seed derived from
(SEED, the cell's contact model, k), the hulls Qhull made while drawing serve both tests, and
the zones are built once per chunk for both tests.  Times, from the sweep's timing files: mean
time per grasp = (zones + sum of the chunk batch totals) / grasps, the zones counted in full in
each test's time (as each test alone would need them), reported with and without the kernel
compile time of first-seen shapes; max time per grasp = the max over chunks that compiled
nothing of (the chunk's batch total + its zones) / its size: a per-chunk average, not a single
grasp's time.  The variant's wall time is the whole sweep (drawing, compiles, regions, files).

Run:  python bench/table1.py            (1000 grasps per cell, both variants)
      python bench/table1.py --quick    (50 grasps per cell)
      python bench/table1.py --centre on --no-compile-cache   (one cold variant)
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

import tempfile  # noqa: E402

import numpy as np  # noqa: E402

import icr_jax as icr  # noqa: E402
from icr_jax.sweep import _driver as sweep

from provenance import library_state, machine_info  # noqa: E402

MUS = (0.2, 0.5, 0.8)
TARGET_S, TARGET_COUNT = 30.0, 1000   # the issue's bound on a variant's wall time, at 1000 grasps per cell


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


def _timings(folder):
    """The chunk timing files of a sweep folder: {(group, chunk): payload}."""
    out = {}
    for name in sorted(os.listdir(folder)):
        if name.startswith("timing-") and name[7:9].isdigit():
            with open(os.path.join(folder, name)) as fh:
                t = json.load(fh)
            out[(t["group"], t["chunk"])] = t
    return out


def cell_figures(r, ci, group_timings, n):
    """The Table I figures of condition ``ci`` (its SweepResult ``r``) from its chunks' timings:
    mean = (zones + sum of the chunk batch totals) / grasps, the zones (built once per chunk for
    both tests) counted in full in each test; max = the largest per-chunk average over the
    chunks that compiled nothing."""
    tot = comp = 0.0
    per_sub, lp, host = [], 0, 0
    for t in group_timings:
        reg = next(x for x in t["regions"] if x["condition"] == ci)
        size = t["size"]
        tot += reg["total"] + t["zones"]
        comp += reg["compile"]
        lp += reg["lp_solves"]
        host += reg["host_decisions"]
        if reg["compile"] == 0.0:
            per_sub.append((reg["total"] + t["zones"]) / size)
    ok = r.status == 0
    pts = r.sizes[ok].sum(axis=1)
    return {"mean_icr_points": float(pts.mean()) if pts.size else math.nan,
            "std_icr_points": float(pts.std()) if pts.size else math.nan,
            "ok": int(ok.sum()), "not_ok": int((~ok).sum()),
            "mean_s": tot / n, "mean_s_excl_compile": (tot - comp) / n, "compile_s": comp, "total_s": tot,
            "max_sub_batch_s_per_grasp": max(per_sub) if per_sub else math.nan,
            "sub_batches_timed_for_max": len(per_sub), "lp_solves": lp, "host_decisions": host}


def run_variant(obj, centre, count, sub, tests, log, save, out, folder, parallel=1):
    """One variant as one sweep (9 contact models x the tests, ``sub`` grasps per chunk) into
    ``folder``; fill ``out`` with its figures."""
    tws = icr.InsphereTWS(0.75)
    contacts = [icr.Frictional(mu=mu, edges=L, centre_wrench=centre) for L in LS for mu in MUS]
    conds = sweep.grid(contacts, [tws], list(tests))
    t_var = time.perf_counter()
    sweep.run_sweep(obj, folder, conditions=conds, count=count, seed=SEED, chunk_size=sub, zone_rows="chunk",
                    parallel=parallel, progress=lambda line: log("    " + line))
    wall = time.perf_counter() - t_var
    res = sweep.load_sweep(folder)
    timings = _timings(folder)
    groups = res.header["arguments"]["groups"]
    n_chunks = -(-count // sub)
    for t in timings.values():
        t["size"] = min(sub, count - t["chunk"] * sub)
    draw = sum(t["draw"] for t in timings.values())
    compile_s = sum(x["compile"] for t in timings.values() for x in t["regions"])
    for g, (L, mu) in enumerate((L, mu) for L in LS for mu in MUS):
        gt = [timings[(g, k)] for k in range(n_chunks) if (g, k) in timings]
        first = res[groups[g][0]]
        cell = {"L": L, "mu": mu, "M": contacts[g].num_columns(), "grasps_first": first.grasps[:3].tolist(),
                "zones_s": sum(t["zones"] for t in gt), "draw_s": sum(t["draw"] for t in gt)}
        for ci in groups[g]:
            cell[conds[ci].test] = cell_figures(res[ci], ci, gt, count)
        out["cells"][f"L{L}_mu{mu}"] = cell
        msg = " | ".join(f"{t}: {cell[t]['mean_icr_points']:6.2f} pts, {cell[t]['mean_s_excl_compile'] * 1e3:8.1f} "
                         f"ms/grasp ({cell[t]['mean_s'] * 1e3:.1f} with compile), max "
                         f"{cell[t]['max_sub_batch_s_per_grasp'] * 1e3:.1f}" for t in tests)
        log(f"  L {L:2d} mu {mu}: {msg}")
    out.update(centre_column=centre, count=count, grasp_generation_s=draw, warmup_compile_s=compile_s,
               wall_s=wall, cells_s=wall - draw)
    save()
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


def _md_header(res):
    """The run's conditions, machine and timing definitions."""
    m = res["machine"]
    return [
        "# Table I of Krug et al. (IROS 2010) with icr_jax",
        "",
        f"Model `{res['model']}` (S = {res['S']}), torque origin: the file origin (`center=None`), taken as the "
        f"cup's centre of mass per the issue; the mesh's centre of mass (`center=\"mass\"`) is at "
        f"{res['origin_mass_mm']} mm from it. {res['count']} random 4-finger force-closure grasps per cell "
        f"(one `icr_jax.sweep` per variant, seed {SEED}, chunks of {res['sub']} grasps, "
        f"{res.get('parallel', 1)} computed at once, the same grasps for both tests), frictional contact, "
        "TWS = InsphereTWS(0.75), connected growth (BFS), float32 device decisions re-decided in float64.",
        "",
        f"Machine: {m.get('cpu_model', '')}, {m['cpus_available']} CPUs, {m['platform']}, jax {m['jax']} "
        f"({m['jax_backend']}, {len(m.get('jax_devices', []))} JAX device(s): the LP batches are sharded over "
        f"them, see bench/host_devices.py; the primitive test's native kernel uses one); shared with other developers during the run, so times are noisy. "
        "Paper: Matlab, GLPK and Qhull on a Core 2 Duo 2.9 GHz.",
        "",
        "Times per grasp: ours = (the cell's zone building, done once per chunk for both tests and counted in "
        "each) + sum of the chunks' `compute_icr_batch` totals, / grasps, kernel compile "
        "excluded (the compiles are in the variant's wall time); max = the largest chunk "
        f"average over chunks of {res['sub']} grasps that compiled nothing (not a single grasp's time).",
        "",
    ]


def _md_cell_row(L, mu, p, cell):
    """One table row: ours next to the paper for both tests; a missing figure prints as '–'."""
    lp, pw = cell.get("lp", {}), cell.get("primitive", {})

    def f(d, k, fmt):
        v = d.get(k, math.nan)
        return "–" if v != v else format(v, fmt)
    return (f"| {L} | {mu} | {f(lp, 'mean_icr_points', '.2f')} | {p['icr_lp']:.2f} | "
            f"{f(pw, 'mean_icr_points', '.2f')} | {p['icr_pw']:.2f} | "
            f"{f(lp, 'mean_s_excl_compile', '.4f')} | {p['t_lp']:.2f} | "
            f"{f(pw, 'mean_s_excl_compile', '.4f')} | {p['t_pw']:.2f} | "
            f"{f(lp, 'max_sub_batch_s_per_grasp', '.4f')} | {p['max_lp']:.2f} | "
            f"{f(pw, 'max_sub_batch_s_per_grasp', '.4f')} | {p['max_pw']:.2f} |")


def _md_variant(name, var):
    """A variant's section: its wall time and match score, then its cells against the paper."""
    s, n = var.get("match", (math.nan, 0))
    lines = [f"## Centre column {name}", "",
             f"Wall time of the variant: {var.get('wall_s', var.get('wall_s_so_far', math.nan)):.1f} s "
             + (f"(the issue's target, under {TARGET_S:.0f} s: {target_verdict(var)}) "
                if target_verdict(var) else "")
             + f"(summed over the chunks, which overlap: grasp drawing {var['grasp_generation_s']:.1f} s, in a "
             f"thread beside the regions, and kernel compiles {var['warmup_compile_s']:.1f} s)"
             f"{'' if 'wall_s' in var else ' (unfinished)'}. "
             + f"Mean |relative difference| of the mean ICR points vs the paper over {n} cell-tests: {s:.3f}.",
             "",
             "| L | μ | ICR LP | paper | ICR PW | paper | t LP (s) | paper | t PW (s) | paper | max t LP | paper "
             "| max t PW | paper |",
             "|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for (L, mu), p in PAPER.items():
        cell = var["cells"].get(f"L{L}_mu{mu}")
        if cell is not None:
            lines.append(_md_cell_row(L, mu, p, cell))
    lines.append("")
    return lines


def _md_reference(res):
    """The comparison with icrcpp's 50-grasp means and with icr_jax on icrcpp's own grasps."""
    lines = ["## Against the icrcpp 50-grasp means (centre column on, primitive test)", "",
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
    return lines


def markdown(res):
    lines = _md_header(res)
    for name, var in res["variants"].items():
        lines += _md_variant(name, var)
    if res.get("reference_comparison"):
        lines += _md_reference(res)
    if res.get("better_match"):
        lines += [f"**Better match to the paper's ICR counts: centre column {res['better_match']}** "
                  f"(scores: {res['match_scores']}).", ""]
    cache = res.get("compile_cache")
    lines.append(f"Whole run: {res.get('wall_s', math.nan):.1f} s wall. JAX persistent compilation cache: "
                 f"{'`' + cache + '`' if cache else 'off'} (see each variant's compile figure).")
    return "\n".join(lines) + "\n"


def _parse_args(argv):
    ap = argparse.ArgumentParser(description="Table I of the paper with icr_jax")
    ap.add_argument("--count", type=int, default=1000, help="grasps per cell (default 1000)")
    ap.add_argument("--quick", action="store_true", help="50 grasps per cell")
    ap.add_argument("--centre", choices=("both", "on", "off"), default="both", help="centre column variant(s)")
    ap.add_argument("--sub", type=int, default=None,
                    help="grasps per sweep chunk (default 256: four kernel calls of 64)")
    ap.add_argument("--sweep-dir", default=None,
                    help="keep the sweep folders here (DIR/centre-on, DIR/centre-off; an existing one resumes); "
                         "default: a temporary folder, removed at the end")
    ap.add_argument("--parallel", type=int, default=1,
                    help="chunks computed at once (run_sweep's parallel=; default 1, so that each chunk's "
                         "time and compile figures are its own; 2 shortens the wall time, and the chunks "
                         "then share the cores)")
    ap.add_argument("--tests", default="primitive,lp", help=argparse.SUPPRESS)
    ap.add_argument("--out", default=os.path.join(HERE, "results"))
    ap.add_argument("--host-devices", type=int, default=None,
                    help="XLA CPU devices to split the CPU into (default: one per CPU; read before JAX starts, "
                         "see bench/host_devices.py)")
    ap.add_argument("--no-compile-cache", action="store_true",
                    help="do not use JAX's persistent compilation cache (~/.cache/icr_jax/jax); every kernel "
                         "then compiles in this run")
    return ap.parse_args(argv)


def _load_cup():
    """The cup with the file origin as torque origin, and with its mesh centre of mass for comparison."""
    path = os.path.join(SHARED, "models", "cup.obj")
    obj = icr.load_object(path, center=None)
    obj_mass = icr.load_object(path, center="mass")
    print("Torque origin: the file origin (center=None), taken as the cup's centre of mass per the issue.")
    print(f"For comparison, center='mass' gives obj.origin = {obj_mass.origin.tolist()} (file coordinates, m), "
          f"|origin| = {np.linalg.norm(obj_mass.origin) * 1e3:.4f} mm; lambda {obj.lam:.6f} (file) vs "
          f"{obj_mass.lam:.6f} (mass).")
    return obj, obj_mass


def _result_header(obj, obj_mass, count, sub, tests, cache):
    """The result record before any variant has run."""
    return {"model": "shared/models/cup.obj", "S": obj.num_points, "count": count, "sub": sub, "seed": SEED,
            "tests": list(tests), "origin": "file (center=None), taken as the centre of mass per the issue",
            "origin_mass": obj_mass.origin.tolist(),
            "origin_mass_mm": round(float(np.linalg.norm(obj_mass.origin)) * 1e3, 4),
            "tws": icr.InsphereTWS(0.75).describe(), "explore": "connected", "machine": machine_info(), "library": library_state(),
            "compile_cache": str(cache) if cache else None,
            "loadavg_start": list(os.getloadavg()), "paper": {f"L{L}_mu{mu}": v for (L, mu), v in PAPER.items()},
            "timing_note": "mean = (the chunks' zones, counted in each test, + their batch totals) / grasps "
                           "(also without compile); max = max over compile-free chunks of (total + zones) / size",
            "variants": {}}


def _run_variants(obj, a, count, tests, res, log, save):
    """Each requested centre-column variant into ``res['variants']``, then the match scores."""
    variants = {"both": (False, True), "on": (True,), "off": (False,)}[a.centre]
    for centre in variants:
        name = "on" if centre else "off"
        var = {"cells": {}, "grasp_generation_s": math.nan, "warmup_compile_s": math.nan}
        res["variants"][name] = var
        with tempfile.TemporaryDirectory(prefix="table1-") as tmp:
            folder = os.path.join(a.sweep_dir or tmp, f"centre-{name}")
            run_variant(obj, centre, count, a.sub, tests, log, save, var, folder, a.parallel)
        var["match"] = match_score(var, tests)
        verdict = f" (target < {TARGET_S:.0f} s: {target_verdict(var)})" if target_verdict(var) else ""
        log(f"variant centre {name}: wall {var['wall_s']:.1f} s{verdict}; mean |rel diff| vs paper {var['match'][0]:.3f}")
        save()
    scores = {k: v["match"][0] for k, v in res["variants"].items()}
    res["match_scores"] = scores
    if len(scores) == 2:
        res["better_match"] = min(scores, key=scores.get)


def _reference_rows(obj, cells, log):
    """The centre-on primitive cells against icrcpp's 50-grasp means and icr_jax on icrcpp's grasps."""
    ref = reference_means()
    rows = []
    log("icr_jax on icrcpp's own grasps (the 50 of shared/ref/icrcpp_cup.json):")
    own = icrcpp_check(obj, log)
    for (L, mu), v in sorted(ref.items()):
        cell = cells.get(f"L{L}_mu{mu}")
        if cell:
            pw = cell["primitive"]
            se50 = pw["std_icr_points"] / math.sqrt(50)
            o = own.get((L, mu), {})
            rows.append({"L": L, "mu": mu, "ours": pw["mean_icr_points"], "ours_std": pw["std_icr_points"],
                         "icrcpp_50": v, "diff_in_se50": (v - pw["mean_icr_points"]) / se50,
                         "paper_pw": PAPER[(L, mu)]["icr_pw"],
                         "ours_on_icrcpp_grasps": o.get("ours_mean", math.nan),
                         "identical_regions_on_icrcpp_grasps": f"{o.get('identical_regions', 0)}/{o.get('grasps', 0)}"})
    return rows


def main(argv=None):
    a = _parse_args(argv)
    cache = None if a.no_compile_cache else icr.enable_compilation_cache()
    count = 50 if a.quick else a.count
    a.sub = a.sub or min(count, 256)
    tests = tuple(a.tests.split(","))
    t_start = time.perf_counter()

    def log(msg):
        print(f"[{time.perf_counter() - t_start:7.1f} s] {msg}", flush=True)

    obj, obj_mass = _load_cup()
    res = _result_header(obj, obj_mass, count, a.sub, tests, cache)
    res["parallel"] = a.parallel
    os.makedirs(a.out, exist_ok=True)

    def save():
        res["wall_s_so_far"] = time.perf_counter() - t_start
        with open(os.path.join(a.out, "table1.json"), "w") as fh:
            json.dump(res, fh, indent=1, default=float)
        with open(os.path.join(a.out, "table1.md"), "w") as fh:
            fh.write(markdown(res))

    _run_variants(obj, a, count, tests, res, log, save)
    if "on" in res["variants"] and "primitive" in tests:
        res["reference_comparison"] = _reference_rows(obj, res["variants"]["on"]["cells"], log)
    res["loadavg_end"] = list(os.getloadavg())
    res["wall_s"] = time.perf_counter() - t_start
    save()
    print()
    print(markdown(res))
    return 0


if __name__ == "__main__":
    sys.exit(main())
