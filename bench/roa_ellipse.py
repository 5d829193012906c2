"""Roa-Suarez vs. our search zones on the paper's planar ellipse (Krug et al. 2010, Sec. III-A, Fig. 4).

The paper: on a 60-point ellipse with a 4-finger grasp and 2-edge friction cones, Roa and
Suarez's single search region per finger (the intersection of all its primitive search zones)
gives empty regions from mu >= 0.27 on; the primitive search zones (primitive test, LP test)
do not.  This script sweeps mu and records where the Roa-Suarez regions first collapse.

Conditions (also written to the JSON):
* object: ``icr.ellipse(a=2, b=1, n=60)`` (vertex k at parameter angle 2 pi k / 60, origin at
  the centre = centre of mass);
* grasp [8, 22, 38, 52]: two fingers on each long side, placed symmetrically at parameter
  angles 48, 132, 228, 312 degrees (the paper's grasp is not published; this one follows
  Roa & Suarez Sec. IV-A in spirit and is force closure over the whole mu range);
* contact: ``Frictional(mu, centre_wrench=False)``: the paper's "two edges" per cone, no centre
  column, F = 1;
* TWS: ``SphereTWS(1e-3)`` (a small ball: the regions are essentially force-closure regions);
* BFS growth (explore="connected"), float64.

"Collapse": every Roa-Suarez region holds nothing but its seed (the seed is always kept; we
also record whether the seeds themselves still pass the Roa-Suarez test).  The first collapsing
mu on the 0.01 grid is refined by bisection to 1e-4.

Run: ``python bench/roa_ellipse.py`` (about 10 s); writes ``bench/results/roa_ellipse.json``.
"""
from __future__ import annotations

import json
import os
import sys
import time

import jax

jax.config.update("jax_enable_x64", True)

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.join(HERE, ".."))
sys.path.insert(0, HERE)

import numpy as np  # noqa: E402

import icr_jax as icr  # noqa: E402

from provenance import library_state, machine_info  # noqa: E402

icr.use_native_loops()  # before any JAX computation
from host_devices import compile_cache  # noqa: E402

compile_cache()   # unless --no-compile-cache is given
from icr_jax.grasp._tws import epsilon  # noqa: E402
from icr_jax.grasp._wrenches import primitive_wrenches  # noqa: E402
from icr_jax.grasp._zones import zone_lists  # noqa: E402

GRASP = [8, 22, 38, 52]
TWS_RADIUS = 1e-3
MUS = [round(0.10 + 0.01 * k, 2) for k in range(51)]   # 0.10 .. 0.60
TESTS = ("primitive", "lp", "roa")
OUT = os.path.join(HERE, "results", "roa_ellipse.json")


def contact(mu: float) -> icr.Frictional:
    return icr.Frictional(mu=float(mu), centre_wrench=False)


def seeds_pass_roa(obj, grasp, mu, tws) -> list:
    """Per finger: does the seed itself pass the Roa-Suarez test (a primitive wrench strictly
    inside the intersection of all the finger's search zones)?"""
    W = primitive_wrenches(obj, contact(mu))
    gws = icr.grasp_wrench_space(W[np.asarray(grasp)])
    eps = epsilon(tws, gws.A, gws.b)
    out = []
    for n, zl in enumerate(zone_lists(gws, len(grasp))):
        rows = np.unique(np.concatenate([f for _, f in zl])) if zl else np.zeros(0, int)
        vals = gws.A[rows] @ W[grasp[n]].T + eps[rows][:, None]        # (R, M)
        out.append(bool(np.any(vals.max(axis=0) < 0.0)) if rows.size else True)
    return out


def roa_collapsed(obj, grasp, mu, tws) -> bool:
    r = icr.compute_icr(obj, grasp, contact=contact(mu), tws=tws, test="roa")
    return bool(np.all(r.sizes <= 1))


def sweep(obj=None, grasp=GRASP, mus=MUS, tws=None):
    """Rows {mu, sizes: {test: [N sizes]}, totals: {test: int}, roa_seeds_pass: [N bools]}."""
    obj = icr.ellipse() if obj is None else obj
    tws = icr.SphereTWS(TWS_RADIUS) if tws is None else tws
    rows = []
    for mu in mus:
        row = {"mu": float(mu), "sizes": {}, "totals": {}}
        for test in TESTS:
            r = icr.compute_icr(obj, grasp, contact=contact(mu), tws=tws, test=test)
            row["sizes"][test] = [int(s) for s in r.sizes]
            row["totals"][test] = int(r.num_points)
        row["insphere_radius"] = float(r.insphere_radius)
        row["roa_seeds_pass"] = seeds_pass_roa(obj, grasp, mu, tws)
        rows.append(row)
    return rows


def first_collapse(rows):
    for i, row in enumerate(rows):
        if all(s <= 1 for s in row["sizes"]["roa"]):
            return i
    return None


def refine(obj, grasp, lo, hi, tws, tol=1e-4):
    """Bisection between a non-collapsed ``lo`` and a collapsed ``hi``."""
    while hi - lo > tol:
        mid = 0.5 * (lo + hi)
        if roa_collapsed(obj, grasp, mid, tws):
            hi = mid
        else:
            lo = mid
    return lo, hi


def main():
    t0 = time.perf_counter()
    obj = icr.ellipse()
    tws = icr.SphereTWS(TWS_RADIUS)
    rows = sweep(obj, GRASP, MUS, tws)
    i = first_collapse(rows)
    refined = None
    if i is not None and i > 0:
        lo, hi = refine(obj, GRASP, rows[i - 1]["mu"], rows[i]["mu"], tws)
        refined = {"last_not_collapsed": round(lo, 5), "first_collapsed": round(hi, 5)}
    ours_collapse = [row["mu"] for row in rows
                     if all(s <= 1 for s in row["sizes"]["primitive"]) or all(s <= 1 for s in row["sizes"]["lp"])]
    print(f"ellipse a=2 b=1 n=60, grasp {GRASP}, 2-edge cones (no centre column), SphereTWS({TWS_RADIUS:g})")
    print(f"{'mu':>5} | {'primitive':>18} {'tot':>4} | {'lp':>18} {'tot':>4} | {'roa':>18} {'tot':>4} | seeds pass roa")
    for row in rows:
        s = row["sizes"]
        print(f"{row['mu']:5.2f} | {str(s['primitive']):>18} {row['totals']['primitive']:4d} | "
              f"{str(s['lp']):>18} {row['totals']['lp']:4d} | {str(s['roa']):>18} {row['totals']['roa']:4d} | "
              f"{row['roa_seeds_pass']}")
    mu_c = rows[i]["mu"] if i is not None else None
    print(f"Roa-Suarez regions first collapse to the seeds at mu = {mu_c} on the 0.01 grid"
          + (f" (bisection: between {refined['last_not_collapsed']} and {refined['first_collapsed']})"
             if refined else "") + "; the paper reports mu >= 0.27.")
    print(f"primitive/LP regions collapse at: {ours_collapse or 'never'}")
    result = {
        "description": "Roa-Suarez (test='roa') vs primitive and LP search zones on the paper's planar ellipse "
                       "(Krug et al. 2010, Sec. III-A / Fig. 4); collapse = every Roa region is only its seed",
        "conditions": {
            "object": "icr.ellipse(a=2.0, b=1.0, n=60)", "origin": obj.origin_kind, "lambda": obj.lam,
            "grasp": GRASP,
            "grasp_rule": "two fingers on each long side, symmetric, parameter angles 48/132/228/312 deg",
            "contact": {"kind": "frictional", "edges": 2, "centre_wrench": False, "force": 1.0},
            "tws": {"kind": "sphere", "radius": TWS_RADIUS}, "explore": "connected",
            "mu_grid": [MUS[0], MUS[-1], 0.01], "dtype": "float64",
        },
        "roa_collapse_mu": mu_c,
        "roa_collapse_mu_refined": refined,
        "paper_roa_collapse_mu": 0.27,
        "ours_collapse_mu": ours_collapse or None,
        "rows": rows,
        "seconds": round(time.perf_counter() - t0, 2),
        "library": library_state(), "machine": machine_info(),
    }
    os.makedirs(os.path.dirname(OUT), exist_ok=True)
    with open(OUT, "w") as fh:
        json.dump(result, fh, indent=1)
    print(f"wrote {OUT} ({result['seconds']} s)")
    return result


if __name__ == "__main__":
    main()
