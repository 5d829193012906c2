"""Region areas against edge length: do they converge on low-poly meshes?

Meshes made here (trimesh.creation): cylinders of 8, 12 and 16 sides, a low UV sphere
(8 x 8), a rounded box, a coarse torus (12 x 8) and a thin bar (a 300 x 20 x 10 mm box), 8 to
98 welded vertices.  For each, random
force-closure grasps (4 fingers, Frictional(0.5, 8), InsphereTWS(0.75), primitive test: the
command line's defaults) are drawn on the grasp sites of the mesh refined at the default
resolution (``obj.sites``: the same points and ids at every resolution), so one grasp is
computed at every edge length.

Two figures:

- the halving check: each region's area at the default resolution (``"auto"``:
  sqrt(surface area / AUTO_CELLS)) against half that edge length; the relative change of the regions
  resolved at both, median and 90th percentile, and the share of regions resolved at the default;
- the curve: the areas of a few regions at edge lengths diagonal / 25, 50, 100, 200 with the
  smooth and the flat surface model (the flat one shrinks with the edge length).

Writes bench/results/convergence.json.  Run: ``python bench/convergence.py [--grasps 8]``
(about 5 minutes on 2 cores).
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import time
import warnings

import numpy as np
import trimesh

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import icr_jax as icr  # noqa: E402
from icr_jax.mesh._refinement import AUTO_CELLS, auto_max_edge  # noqa: E402
from provenance import HERE, library_state, machine_info  # noqa: E402


def rounded_box(ext=(0.08, 0.05, 0.03), r=0.01):
    """A box with rounded edges and corners (a subdivided cube pushed onto the rounded shape)."""
    m = trimesh.creation.box(extents=np.array(ext)).subdivide()
    h = np.array(ext) / 2 - r
    p = m.vertices * (np.array(ext) / 2) / np.abs(m.vertices).max(0)
    c = np.clip(p, -h, h)
    d = p - c
    return trimesh.Trimesh(c + r * d / np.linalg.norm(d, axis=1, keepdims=True), m.faces, process=False)


def meshes():
    for n in (8, 12, 16):
        yield f"cylinder_{n}", trimesh.creation.cylinder(radius=0.03, height=0.1, sections=n)
    yield "uv_sphere_8x8", trimesh.creation.uv_sphere(radius=0.04, count=[8, 8])
    yield "rounded_box", rounded_box()
    yield "torus_12x8", trimesh.creation.torus(major_radius=0.04, minor_radius=0.015, major_sections=12,
                                               minor_sections=8)
    yield "thin_bar", trimesh.creation.box(extents=(0.3, 0.02, 0.01))   # long and thin, flat faces


def regions_at(obj, grasps, h, surface, contact, tws):
    r = icr.refine(obj, h, surface=surface)
    b = icr.compute_icr_batch(r, grasps, contact=contact, tws=tws)
    ok = b.resolved & (np.asarray(b.status) == 0)[:, None]
    return icr.analysis.region_areas(r, b.masks), ok, r.num_points


def halving(name, obj, contact, tws, count, seed):
    h = auto_max_edge(obj)
    base = icr.refine(obj, h)
    grasps = icr.random_grasps(base, contact, n_fingers=4, count=count, seed=seed, tws=tws, among=base.sites)
    a1, ok1, s1 = regions_at(obj, grasps, h, "smooth", contact, tws)
    a2, ok2, s2 = regions_at(obj, grasps, h / 2, "smooth", contact, tws)
    both = ok1 & ok2
    rel = np.abs(a2 - a1)[both] / a1[both]
    return {"mesh": name, "vertices": obj.num_points, "vertices_refined": [s1, s2], "max_edge": [h, h / 2],
            "grasps": grasps.tolist(), "resolved_at_default": ok1.tolist(), "resolved_at_half": ok2.tolist(),
            "areas_default_mm2": (a1 * 1e6).round(4).tolist(), "areas_half_mm2": (a2 * 1e6).round(4).tolist(),
            "relative_changes": rel.round(5).tolist()}


def curve(obj, contact, tws, seed):
    diag = float(np.linalg.norm(np.ptp(obj.points, axis=0)))
    base = icr.refine(obj, auto_max_edge(obj))
    grasps = icr.random_grasps(base, contact, n_fingers=4, count=2, seed=seed, tws=tws, among=base.sites)
    out = {"grasps": grasps.tolist(), "fractions": [1 / 25, 1 / 50, 1 / 100, 1 / 200]}
    for surface in ("smooth", "flat"):
        rows = []
        for f in out["fractions"]:
            a, ok, _ = regions_at(obj, grasps, f * diag, surface, contact, tws)
            rows.append({"max_edge": f * diag, "areas_mm2": (a * 1e6).round(4).tolist(), "resolved": ok.tolist()})
        out[surface] = rows
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--grasps", type=int, default=8, help="grasps per mesh (default 8)")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--out", default=os.path.join(HERE, "results", "convergence.json"))
    a = ap.parse_args(argv)
    warnings.simplefilter("ignore", icr.MeshWarning)
    contact, tws = icr.Frictional(0.5, 8), icr.InsphereTWS(0.75)
    t0 = time.time()
    rows, objs = [], {}
    for name, m in meshes():
        objs[name] = icr.from_trimesh(m, center="mass", name=name)
        rows.append(halving(name, objs[name], contact, tws, a.grasps, a.seed))
        r = rows[-1]
        print(f"{name:14s} {r['vertices']:4d} -> {r['vertices_refined'][0]:6d} vertices (edges <= "
              f"{1e3 * r['max_edge'][0]:.3g} mm): resolved "
              f"{np.mean(r['resolved_at_default']):.2f}, area change median {np.median(r['relative_changes']):.4f}, "
              f"90th pct {np.percentile(r['relative_changes'], 90):.4f}", flush=True)
    rel = np.concatenate([r["relative_changes"] for r in rows])
    res = np.concatenate([np.ravel(r["resolved_at_default"]) for r in rows])
    summary = {"regions": int(res.size), "resolved_share": float(res.mean()), "compared": int(rel.size),
               "median_change": float(np.median(rel)), "p90_change": float(np.percentile(rel, 90))}
    print(f"all: {summary['resolved_share']:.3f} of {summary['regions']} regions resolved at the default; "
          f"area change on halving: median {summary['median_change']:.4f}, 90th pct {summary['p90_change']:.4f} "
          f"(targets 0.05, 0.15)")
    c = curve(objs["cylinder_8"], contact, tws, a.seed)
    for surface in ("smooth", "flat"):
        print(f"cylinder_8, {surface}: region areas (mm^2) at diagonal/25, /50, /100, /200: " +
              "; ".join(" ".join(f"{row['areas_mm2'][0][k]:.3g}" for row in c[surface]) for k in range(4)))
    out = {"what": "region areas against edge length on generated low-poly meshes (bench/convergence.py)",
           "contact": "Frictional(mu=0.5, edges=8)", "tws": "InsphereTWS(0.75)", "test": "primitive",
           "auto_cells": AUTO_CELLS, "summary": summary, "meshes": rows, "curve_cylinder_8": c,
           "wall_s": round(time.time() - t0, 1), "library": library_state(), "machine": machine_info()}
    os.makedirs(os.path.dirname(a.out), exist_ok=True)
    with open(a.out, "w") as fh:
        json.dump(out, fh, indent=1)
    print(f"wrote {a.out}")


if __name__ == "__main__":
    main()
