"""Speed of icr_jax.compute_icr_batch against the literal baseline (bench/baseline.py).

Conditions (the issue's): the paper's cup (shared/models/cup.obj, file origin as in icrcpp),
frictional contact mu = 0.5, L = 8 edges plus the centre column, TWS = InsphereTWS(0.75),
connected growth (BFS), 4 fingers, grasps from ``icr.random_grasps`` (seed 0).

What is measured, all in one process run, interleaved (ours, baseline, hull, ... repeated),
medians over the repeats:

* main: per-grasp time and grasps/s of compute_icr_batch (primitive and LP) after a warm-up
  batch on the same grasps (its time, and the kernel compile time, reported apart); the literal
  baseline (primitive, ``inner="loop"``: Algorithm 3 with its early termination; and
  ``inner="zone"``: one numpy product per zone) on the same grasps; the LP baseline on a few of
  them; "hull alone": scipy Qhull of the same grasps in a thread pool on all cores.  Ratios:
  baseline_primitive / ours_primitive (target >= 5), ours_primitive / hull_alone (<= 1.3),
  ours_lp / ours_primitive (<= 3).  "Hull alone" is scipy's ConvexHull; the same Qhull run
  without the volume and area ConvexHull adds (icr_jax's own call) is timed too, and ours over
  it reported beside (no target).  Regions of ours and the baseline are compared grasp by grasp.
* scaling of the per-grasp time (ours primitive vs baseline primitive) with S (the cup
  subdivided 1..4 times with trimesh.remesh.subdivide, icospheres; each in a subprocess so that
  its peak RSS is its own), N (fingers), L (cone edges) and the batch size.
* memory: peak RSS (VmHWM) of each subprocess and of this process; tracemalloc peak (numpy host
  allocations) of one primitive batch and of the baseline on the main grasps; bytes of live
  JAX buffers after a batch.

Run:  python bench/speed.py --quick   (smoke run, about 40 s)
      python bench/speed.py           (full run, about 5 min on a 2-core machine; --skip-huge drops
                                       the two S >= 500k meshes)
Writes bench/results/speed.json and bench/results/speed.png (or --out DIR).
"""
from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import subprocess
import sys
import time
import tracemalloc

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.join(HERE, ".."))
sys.path.insert(0, HERE)

from host_devices import NO_CACHE_HELP, compile_cache, split_cpu  # noqa: E402

split_cpu()  # native loops, one XLA CPU device per core, before JAX starts (host_devices.py)
COMPILE_CACHE = compile_cache()   # unless --no-compile-cache (workers get the flag too)

import numpy as np  # noqa: E402

import icr_jax as icr  # noqa: E402
from icr_jax.engine._xla_flags import native_loops  # noqa: E402
from baseline import Baseline, compare_regions, hull_alone  # noqa: E402
from provenance import library_state, machine_info  # noqa: E402
from speed_report import plot, print_tables  # noqa: E402


CUP = icr.data.path("cup.obj")   # the paper's cup, as in icrcpp's models/
TWS = icr.InsphereTWS(0.75)


def contact_for(L=8, mu=0.5):
    return icr.Frictional(mu=mu, edges=L, centre_wrench=True)


def make_object(kind: str, k: int):
    """(GraspObject, description) for the cup subdivided k times or an icosphere of k subdivisions."""
    if kind == "cup" and k == 0:
        return icr.load_object(CUP, center=None), "cup.obj (file normals, file origin)"
    import trimesh
    if kind == "cup":
        m = trimesh.load(CUP, process=False, force="mesh")
        v, f = m.vertices, m.faces
        for _ in range(k):
            v, f = trimesh.remesh.subdivide(v, f)
        mesh = trimesh.Trimesh(v, f, process=False)
        desc = f"cup.obj subdivided {k}x (trimesh.remesh.subdivide), file origin"
    elif kind == "ico":
        mesh = trimesh.creation.icosphere(subdivisions=k, radius=0.05)
        desc = f"icosphere({k}) radius 0.05, origin at its centre"
    else:
        raise ValueError(kind)
    if mesh.volume < 0:
        # cup.obj is wound inward (negative volume): trimesh's vertex normals already point in.
        # Re-wind it outward so that the negated trimesh normals point into the object.
        mesh.invert()
        desc += "; faces re-wound outward (cup.obj is wound inward)"
    obj = icr.from_trimesh(mesh, center=None, name=f"{kind}{k}")   # normals = -trimesh vertex normals
    return obj, desc + "; normals = -trimesh vertex normals"


def ours(obj, grasps, contact, test="primitive", batch_size=64, kernel="auto"):
    r = icr.compute_icr_batch(obj, grasps, contact=contact, tws=TWS, test=test, explore="connected",
                              batch_size=batch_size, kernel=kernel)
    return r


def med(xs):
    return float(statistics.median(xs)) if xs else float("nan")


def per_grasp_timing(r, count):
    t = r.timing_s
    return {k: t[k] / count for k in ("hull", "kernel", "host", "total")}


def bench_config(obj, grasps, contact, reps, n_base, batch_size=64, test="primitive", label=""):
    """Warm-up + ``reps`` interleaved (ours, baseline) runs.  Per-grasp seconds, medians over reps."""
    B = len(grasps)
    t0 = time.perf_counter()
    warm = ours(obj, grasps, contact, test, batch_size)
    warm_wall = time.perf_counter() - t0
    base = Baseline(obj, contact, TWS, test=test, inner="loop") if n_base else None
    o_tot, b_tot, b_each, o_parts = [], [], [], []
    bres = None
    for _ in range(reps):
        r = ours(obj, grasps, contact, test, batch_size)
        o_tot.append(r.timing_s["total"] / B)
        o_parts.append(per_grasp_timing(r, B))
        if base is not None:
            bres, wall = base.run_many(grasps[:n_base])
            b_tot.append(wall / n_base)
            b_each.extend(x.timing_s["total"] for x in bres)
    mism = compare_regions(bres, warm) if bres is not None else []
    out = {
        "label": label, "S": obj.num_points, "N": int(grasps.shape[1]), "M": contact.num_columns(),
        "test": test, "batch_size": batch_size, "count": B, "baseline_count": n_base, "reps": reps,
        "warmup_s": warm_wall, "warmup_compile_s": warm.timing_s["compile"],
        "ours_s_per_grasp": med(o_tot), "ours_reps_s_per_grasp": o_tot,
        "ours_parts_s_per_grasp": {k: med([p[k] for p in o_parts]) for k in o_parts[0]} if o_parts else {},
        "ours_grasps_per_s": 1.0 / med(o_tot),
        "baseline_s_per_grasp": med(b_tot), "baseline_reps_s_per_grasp": b_tot,
        "baseline_median_single_grasp_s": med(b_each),
        "mean_icr_points": float(warm.sizes.sum(1)[warm.status == 0].mean()),
        "not_ok": int((warm.status != 0).sum()), "lp_solves": int(warm.lp_solves.sum()),
        "host_decisions": int(warm.host_decisions.sum()),
        "mismatches": mism,
    }
    if base is not None:
        out["baseline_tests_per_grasp"] = float(np.mean([x.tests for x in bres]))
    out["speedup"] = out["baseline_s_per_grasp"] / out["ours_s_per_grasp"] if n_base else float("nan")
    return out


def live_jax_bytes():
    import jax
    try:
        return int(sum(a.nbytes for a in jax.live_arrays()))
    except Exception:
        return -1


def rss_mb():
    """Peak resident set of this process in MB: VmHWM (ru_maxrss survives fork + exec on Linux, so a
    worker would report its parent's peak), else ru_maxrss."""
    try:
        with open("/proc/self/status") as fh:
            for line in fh:
                if line.startswith("VmHWM:"):
                    return int(line.split()[1]) / 1024.0
    except OSError:
        pass
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


# ---------------------------------------------------------------------------- sections

def _timed(fn, *args, **kw):
    t0 = time.perf_counter()
    r = fn(*args, **kw)
    return r, time.perf_counter() - t0


def _main_warmup(obj, grasps, lp_g, c, log):
    """The compiling first calls: primitive, LP, and primitive with the lane kernel; results and walls."""
    w = {}
    w["p"], w["p_wall"] = _timed(ours, obj, grasps, c, "primitive")
    w["l"], w["l_wall"] = _timed(ours, obj, lp_g, c, "lp")
    # the lane kernel (growth.grow_many) on the same grasps, for comparison with the default
    # one ("auto": growth.grow_native where XLA compiles its loops natively, see xla_flags)
    w["pl"], w["pl_wall"] = _timed(ours, obj, grasps, c, "primitive", kernel="lanes")
    log(f"  warm-up primitive {w['p_wall']:.2f} s (compile {w['p'].timing_s['compile']:.2f} s), "
        f"LP {w['l_wall']:.2f} s (compile {w['l'].timing_s['compile']:.2f} s), primitive with the lane kernel "
        f"{w['pl_wall']:.2f} s (compile {w['pl'].timing_s['compile']:.2f} s); default kernel: "
        f"{'native' if native_loops() else 'lanes'}")
    return w


def _main_repeats(p, obj, c, grasps, lp_g, W, bl, bz, warm, log):
    """``p['reps']`` interleaved repeats of every method on the main grasps; per-grasp seconds per method."""
    rec = {k: [] for k in ("ours_primitive", "ours_primitive_lanes", "ours_primitive_lpset", "ours_lp", "baseline_loop",
                           "baseline_zone", "hull_alone", "hull_alone_bare")}
    rr = {"rec": rec, "parts_p": [], "parts_l": [], "each_loop": [], "each_zone": [], "res_loop": None,
          "res_zone": None, "same_lanes": bool(np.array_equal(warm["pl"].masks, warm["p"].masks))}
    for rep in range(p["reps"]):
        r = ours(obj, grasps, c, "primitive")
        rec["ours_primitive"].append(r.timing_s["total"] / len(grasps))
        rr["parts_p"].append(per_grasp_timing(r, len(grasps)))
        r = ours(obj, grasps, c, "primitive", kernel="lanes")
        rec["ours_primitive_lanes"].append(r.timing_s["total"] / len(grasps))
        rr["same_lanes"] &= bool(np.array_equal(r.masks, warm["p"].masks))
        rr["res_loop"], w = bl.run_many(grasps)
        rec["baseline_loop"].append(w / len(grasps))
        rr["each_loop"].extend(x.timing_s["total"] for x in rr["res_loop"])
        rr["res_zone"], w = bz.run_many(grasps)
        rec["baseline_zone"].append(w / len(grasps))
        rr["each_zone"].extend(x.timing_s["total"] for x in rr["res_zone"])
        rec["hull_alone"].append(hull_alone(W, grasps) / len(grasps))
        rec["hull_alone_bare"].append(hull_alone(W, grasps, bare=True) / len(grasps))
        r = ours(obj, lp_g, c, "lp")
        rec["ours_lp"].append(r.timing_s["total"] / len(lp_g))
        rr["parts_l"].append(per_grasp_timing(r, len(lp_g)))
        r = ours(obj, lp_g, c, "primitive")
        rec["ours_primitive_lpset"].append(r.timing_s["total"] / len(lp_g))
        log(f"  rep {rep}: ours prim {rec['ours_primitive'][-1] * 1e3:.2f} ms, baseline loop "
            f"{rec['baseline_loop'][-1] * 1e3:.2f} ms, zone {rec['baseline_zone'][-1] * 1e3:.2f} ms, hull alone "
            f"{rec['hull_alone'][-1] * 1e3:.2f} ms (bare {rec['hull_alone_bare'][-1] * 1e3:.2f}), ours LP {rec['ours_lp'][-1] * 1e3:.1f} ms per grasp")
    return rr


def _main_ratios(m, res_lp, w_lp):
    """(ratios, targets, target_met) from the per-method medians ``m`` and the LP baseline."""
    ratios = {
        "baseline_primitive_over_ours_primitive": m["baseline_loop"] / m["ours_primitive"],
        "baseline_zone_over_ours_primitive": m["baseline_zone"] / m["ours_primitive"],
        "ours_primitive_over_hull_alone": m["ours_primitive"] / m["hull_alone"],
        # against the Qhull call icr_jax itself makes (no volume / area): no target, for scale
        "ours_primitive_over_bare_qhull_alone": m["ours_primitive"] / m["hull_alone_bare"],
        "ours_primitive_lanes_over_hull_alone": m["ours_primitive_lanes"] / m["hull_alone"],
        "ours_lp_over_ours_primitive": m["ours_lp"] / m["ours_primitive_lpset"],
        "baseline_lp_over_ours_lp": (w_lp / len(res_lp)) / m["ours_lp"] if res_lp else float("nan"),
    }
    targets = {"baseline_primitive_over_ours_primitive": ">= 5", "ours_primitive_over_hull_alone": "<= 1.3",
               "ours_lp_over_ours_primitive": "<= 3"}
    met = {"baseline_primitive_over_ours_primitive": ratios["baseline_primitive_over_ours_primitive"] >= 5,
           "ours_primitive_over_hull_alone": ratios["ours_primitive_over_hull_alone"] <= 1.3,
           "ours_lp_over_ours_primitive": ratios["ours_lp_over_ours_primitive"] <= 3}
    return ratios, targets, met


def _main_memory(obj, grasps, c, bl):
    """Tracemalloc peaks (numpy host allocations) of one untimed run each, and live JAX bytes after ours."""
    tracemalloc.start()
    r = ours(obj, grasps, c, "primitive")
    tm_ours = tracemalloc.get_traced_memory()[1]
    jax_live = live_jax_bytes()   # with r's buffers still live: they are what is counted
    tracemalloc.stop()
    tracemalloc.start()
    bl.run_many(grasps)
    tm_base = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    del r
    return {"tracemalloc_peak_ours_primitive_MB": tm_ours / 2**20,
            "tracemalloc_peak_baseline_MB": tm_base / 2**20,
            "jax_live_buffers_after_batch_MB": jax_live / 2**20}


def _main_record(p, obj, desc, c, grasps, lp_g, warm, rr, res_lp, w_lp, mism, memory):
    """The main section's JSON record."""
    m = {k: med(v) for k, v in rr["rec"].items()}
    ratios, targets, met = _main_ratios(m, res_lp, w_lp)
    res_loop, parts_p, parts_l = rr["res_loop"], rr["parts_p"], rr["parts_l"]
    warm_p, warm_l, warm_pl = warm["p"], warm["l"], warm["pl"]
    return {
        "object": desc, "S": obj.num_points, "contact": c.describe(), "tws": TWS.describe(),
        "explore": "connected", "count": len(grasps), "lp_count": len(lp_g), "lp_baseline_count": len(res_lp),
        "reps": p["reps"],
        "default_primitive_kernel": "native" if native_loops() else "lanes",
        "lanes_regions_identical": rr["same_lanes"],
        "warmup": {"primitive_s": warm["p_wall"], "primitive_compile_s": warm_p.timing_s["compile"],
                   "primitive_lanes_s": warm["pl_wall"], "primitive_lanes_compile_s": warm_pl.timing_s["compile"],
                   "lp_s": warm["l_wall"], "lp_compile_s": warm_l.timing_s["compile"]},
        "s_per_grasp_median": m, "s_per_grasp_reps": rr["rec"],
        "grasps_per_s": {k: 1.0 / v for k, v in m.items()},
        "ours_primitive_parts_s_per_grasp": {k: med([q[k] for q in parts_p]) for k in parts_p[0]},
        "ours_lp_parts_s_per_grasp": {k: med([q[k] for q in parts_l]) for k in parts_l[0]},
        "baseline_loop_median_single_grasp_s": med(rr["each_loop"]),
        "baseline_zone_median_single_grasp_s": med(rr["each_zone"]),
        "baseline_loop_parts_median_s": {k: med([x.timing_s[k] for x in res_loop]) for k in res_loop[0].timing_s},
        "baseline_tests_per_grasp": float(np.mean([x.tests for x in res_loop])),
        "baseline_lp_s_per_grasp": w_lp / len(res_lp) if res_lp else float("nan"),
        "baseline_lp_solves_per_grasp": float(np.mean([x.lp_solves for x in res_lp])) if res_lp else float("nan"),
        "ours_lp_host_lp_solves_per_grasp": float(warm_l.lp_solves.mean()),
        "ours_lp_host_decisions_per_grasp": float(warm_l.host_decisions.mean()),
        "mean_icr_points": {"primitive": float(warm_p.sizes.sum(1).mean()), "lp": float(warm_l.sizes.sum(1).mean())},
        "ratios": ratios, "targets": targets, "target_met": met, "mismatches": mism,
        "memory": memory,
    }


def section_main(p, log):
    obj, desc = make_object("cup", 0)
    c = contact_for()
    grasps = icr.random_grasps(obj, c, n_fingers=4, count=p["main_count"], seed=0)
    lp_g = grasps[:p["lp_count"]]
    W = icr.primitive_wrenches(obj, c)
    log(f"main: {len(grasps)} grasps ({len(lp_g)} for LP), {p['reps']} interleaved repeats")
    warm = _main_warmup(obj, grasps, lp_g, c, log)
    bl = Baseline(obj, c, TWS, "primitive", "loop")
    bz = Baseline(obj, c, TWS, "primitive", "zone")
    rr = _main_repeats(p, obj, c, grasps, lp_g, W, bl, bz, warm, log)
    # LP baseline (slow: thousands of linprog calls per grasp): a few grasps, once
    blp = Baseline(obj, c, TWS, "lp")
    res_lp, w_lp = blp.run_many(lp_g[:p["lp_base_count"]])
    log(f"  baseline LP on {len(res_lp)} grasps: {w_lp / max(len(res_lp), 1):.2f} s per grasp")
    mism = {"primitive_loop": compare_regions(rr["res_loop"], warm["p"]),
            "primitive_zone": compare_regions(rr["res_zone"], warm["p"]),
            "lp": compare_regions(res_lp, warm["l"])}
    memory = _main_memory(obj, grasps, c, bl)
    return _main_record(p, obj, desc, c, grasps, lp_g, warm, rr, res_lp, w_lp, mism, memory)


def section_batch(p, log):
    obj, _ = make_object("cup", 0)
    c = contact_for()
    grasps = icr.random_grasps(obj, c, n_fingers=4, count=p["bs_count"], seed=0)
    out = []
    for bs in p["batch_sizes"]:
        r = bench_config(obj, grasps, c, p["scale_reps"], 0, batch_size=bs, label=f"batch_size={bs}")
        log(f"  batch {bs:4d}: ours {r['ours_s_per_grasp'] * 1e3:8.2f} ms/grasp (warm-up {r['warmup_s']:.1f} s)")
        out.append(r)
    return out


def section_N(p, log):
    obj, _ = make_object("cup", 0)
    c = contact_for()
    out = []
    for N in p["Ns"]:
        grasps = icr.random_grasps(obj, c, n_fingers=N, count=p["scale_count"], seed=0)
        r = bench_config(obj, grasps, c, p["scale_reps"], p["scale_base"], label=f"N={N}")
        log(f"  N {N}: ours {r['ours_s_per_grasp'] * 1e3:8.2f} ms, baseline {r['baseline_s_per_grasp'] * 1e3:8.2f} ms "
            f"per grasp, mismatches {r['mismatches']}")
        out.append(r)
    return out


def section_L(p, log):
    obj, _ = make_object("cup", 0)
    out = []
    for L in p["Ls"]:
        c = contact_for(L)
        grasps = icr.random_grasps(obj, c, n_fingers=4, count=p["scale_count"], seed=0)
        r = bench_config(obj, grasps, c, p["scale_reps"], p["scale_base"], label=f"L={L}")
        r["L"] = L
        log(f"  L {L}: ours {r['ours_s_per_grasp'] * 1e3:8.2f} ms, baseline {r['baseline_s_per_grasp'] * 1e3:8.2f} ms "
            f"per grasp, mismatches {r['mismatches']}")
        out.append(r)
    return out


def worker_S(spec):
    """One S configuration, in its own process (so ru_maxrss is its own)."""
    t0 = time.perf_counter()
    obj, desc = make_object(spec["kind"], spec["k"])
    c = contact_for()
    t_obj = time.perf_counter() - t0
    t0 = time.perf_counter()
    grasps = icr.random_grasps(obj, c, n_fingers=4, count=spec["count"], seed=0)
    t_grasps = time.perf_counter() - t0
    rss_before = rss_mb()
    r = bench_config(obj, grasps, c, spec["reps"], spec["base"], label=f"{spec['kind']}{spec['k']}")
    r.update(object=desc, kind=spec["kind"], k=spec["k"], object_build_s=t_obj, random_grasps_s=t_grasps,
             rss_before_bench_MB=rss_before, peak_rss_MB=rss_mb(), jax_live_buffers_MB=live_jax_bytes() / 2**20)
    return r


def section_S(p, log):
    out = []
    for kind, k in p["S_specs"]:
        big = kind == "cup" and k >= 3 or kind == "ico" and k >= 7          # S >= 100k
        if p.get("skip_huge") and (kind == "cup" and k >= 4 or kind == "ico" and k >= 8):
            log(f"  {kind}{k}: skipped (--skip-huge)")
            continue
        spec = {"kind": kind, "k": k, "count": p["S_count_big"] if big else p["scale_count"],
                "base": p["S_base_big"] if big else p["scale_base"], "reps": 1 if big else p["scale_reps"]}
        t0 = time.perf_counter()
        proc = subprocess.run([sys.executable, os.path.abspath(__file__), "--worker", json.dumps(spec)]
                              + ([] if COMPILE_CACHE else ["--no-compile-cache"]),
                              capture_output=True, text=True, timeout=p["worker_timeout"])
        wall = time.perf_counter() - t0
        if proc.returncode != 0:
            log(f"  {kind}{k}: worker failed (rc {proc.returncode}): {proc.stderr.strip().splitlines()[-3:]}")
            out.append({"kind": kind, "k": k, "error": proc.stderr[-2000:], "worker_wall_s": wall})
            continue
        r = json.loads(proc.stdout.strip().splitlines()[-1])
        r["worker_wall_s"] = wall
        log(f"  {kind}{k} S={r['S']:7d}: ours {r['ours_s_per_grasp'] * 1e3:9.2f} ms, baseline "
            f"{r['baseline_s_per_grasp'] * 1e3:9.2f} ms per grasp, peak RSS {r['peak_rss_MB']:.0f} MB, "
            f"ICR points {r['mean_icr_points']:.0f}, mismatches {r['mismatches']} ({wall:.0f} s)")
        out.append(r)
    return out


PRESETS = {
    "quick": dict(main_count=8, lp_count=4, lp_base_count=1, reps=2, scale_reps=1, scale_count=4, scale_base=2,
                  bs_count=8, batch_sizes=[8], Ns=[3], Ls=[6], S_specs=[("cup", 1)], S_count_big=1,
                  S_base_big=1, worker_timeout=600),
    "full": dict(main_count=128, lp_count=128, lp_base_count=2, reps=15, scale_reps=2, scale_count=16, scale_base=8,
                 bs_count=256, batch_sizes=[1, 8, 64, 256], Ns=[3, 4, 5, 6, 7, 8], Ls=[4, 6, 8, 10, 12, 16],
                 S_specs=[("cup", 0), ("cup", 1), ("cup", 2), ("cup", 3), ("cup", 4), ("ico", 4), ("ico", 6),
                          ("ico", 8)], S_count_big=1, S_base_big=1, worker_timeout=1800),
}
# The S >= 100k meshes run 1 grasp (ours and baseline), a warm-up call and one timed repeat.


def main(argv=None):
    ap = argparse.ArgumentParser(description="icr_jax speed vs the literal baseline")
    ap.add_argument("--quick", action="store_true", help="small counts for a smoke run (< 2 min)")
    ap.add_argument("--out", default=os.path.join(HERE, "results"))
    ap.add_argument("--only", default="main,batch,N,L,S", help="sections to run (comma list)")
    ap.add_argument("--skip-huge", action="store_true", help="skip the S >= 500k meshes (cup x4, icosphere(8))")
    ap.add_argument("--host-devices", type=int, default=None,
                    help="XLA CPU devices to split the CPU into (default: one per CPU; read before JAX starts, "
                         "see bench/host_devices.py)")
    ap.add_argument("--no-compile-cache", action="store_true", help=NO_CACHE_HELP)
    ap.add_argument("--worker", help=argparse.SUPPRESS)
    a = ap.parse_args(argv)
    if a.worker:
        print(json.dumps(worker_S(json.loads(a.worker))))
        return 0
    preset = "quick" if a.quick else "full"
    p = dict(PRESETS[preset], skip_huge=a.skip_huge)
    t_start = time.perf_counter()

    def log(msg):
        print(f"[{time.perf_counter() - t_start:7.1f} s] {msg}", flush=True)

    res = {"preset": preset, "params": p, "machine": machine_info(), "library": library_state(), "loadavg_start": list(os.getloadavg()),
           "note": "shared 2-core machine: timings are noisy; every comparison is measured in the same run, "
                   "interleaved, medians over repeats. Per-grasp time = wall time of a call / grasps. "
                   "Warm-up (compile) batches are reported apart and excluded from the steady-state figures."}
    log(f"machine: {res['machine']}")
    sections = a.only.split(",")
    if "main" in sections:
        res["main"] = section_main(p, log)
    for key, fn in (("batch", section_batch), ("N", section_N), ("L", section_L), ("S", section_S)):
        if key in sections:
            log(f"section {key}")
            res[key] = fn(p, log)
        else:
            res[key] = []
    res["loadavg_end"] = list(os.getloadavg())
    res["peak_rss_main_process_MB"] = rss_mb()
    res["wall_s"] = time.perf_counter() - t_start
    os.makedirs(a.out, exist_ok=True)
    with open(os.path.join(a.out, "speed.json"), "w") as fh:
        json.dump(res, fh, indent=1, default=float)
    if "main" in res:
        print_tables(res)
        plot(res, os.path.join(a.out, "speed.png"))
    log(f"done: wall {res['wall_s']:.1f} s; wrote {os.path.join(a.out, 'speed.json')} and speed.png")
    return 0


if __name__ == "__main__":
    sys.exit(main())
