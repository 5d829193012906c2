"""Big meshes in bounded memory: compute_icr and compute_icr_batch on ~100k and ~1M vertices.

The mesh is the paper's cup refined with ``trimesh.remesh.subdivide``: whole subdivisions
while the count stays below the target, then the faces below a height threshold (found by
bisection, so the mesh has exactly the target's order of vertices and a graded density: a
fine bottom, a coarser top).  Normals: trimesh's vertex normals of the refined mesh (re-wound
outwards first: cup.obj is wound inwards), negated (as for any file without normals).  Torque origin: the centre of mass.

Conditions: Frictional(mu=0.5, L=8, centre column), InsphereTWS(0.75), primitive test,
connected growth, 4 fingers, grasps from ``icr.random_grasps(seed=0)``.

Each size runs in its own subprocess, so its peak resident memory
(``resource.getrusage(RUSAGE_SELF).ru_maxrss``) is its own; the peak is also recorded after
every stage (mesh, object, wrench table, first compute_icr, ...) to show where memory goes.
A warm ("again") time is the median of 3 calls.
Sizes up to 200k vertices also run explore="all" (the dense pass over every vertex).

Loading a file: the refined mesh is also written as a binary STL (a triangle soup: every face
has its own three corners) and read back with ``icr.load_object``, which welds the soup into the
surface (stage "stl_load"; the vertex count and the faces must come back).  ``--stl-only`` runs
just that.

Run:  python bench/big_mesh.py              (100k and 1M vertices; a few minutes on 2 cores)
      python bench/big_mesh.py --sizes 100000
      python bench/big_mesh.py --sizes 1000000 --stl-only
Writes bench/results/big_mesh.json (big_mesh_stl.json with --stl-only, or --out FILE).
"""
from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import time

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
LIMIT_GIB = 8.0
DENSE_MAX = 200_000     # sizes up to this also run explore="all" (every vertex tested)


def peak_gib() -> float:
    """Peak resident memory of this process so far (Linux: ru_maxrss is in KiB)."""
    kb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return kb / (1 << 20) if sys.platform != "darwin" else kb / (1 << 30)


def refined_cup(target: int):
    """The cup (icr_jax.data) refined to about ``target`` vertices (trimesh.Trimesh)."""
    import numpy as np
    import trimesh
    from trimesh.remesh import subdivide

    sys.path.insert(0, REPO)
    from icr_jax import data

    m = trimesh.load(data.path(), process=False, force="mesh")
    v, f = np.asarray(m.vertices), np.asarray(m.faces)
    while True:   # whole subdivisions: each adds one vertex per edge (about 1.5 x faces)
        if len(v) + len(f) * 3 // 2 > target:
            break
        v, f = subdivide(v, f)
    if len(v) < target:
        z = v[f].mean(axis=1)[:, 2]
        lo, hi = float(z.min()) - 1.0, float(z.max()) + 1.0
        best = None
        for _ in range(40):   # bisection on the height below which faces are subdivided
            mid = 0.5 * (lo + hi)
            idx = np.flatnonzero(z < mid)
            n = len(subdivide(v, f, face_index=idx)[0]) if idx.size else len(v)
            if n >= target:
                best, hi = idx, mid
                if n - target < max(target // 1000, 10):
                    break
            else:
                lo = mid
        if best is not None:
            v, f = subdivide(v, f, face_index=best)
    return trimesh.Trimesh(v, f, process=False)


def stl_load(mesh, stage) -> dict:
    """Write ``mesh`` as a binary STL and time icr.load_object on it (welding the soup)."""
    import tempfile
    import warnings

    import icr_jax as icr

    with tempfile.TemporaryDirectory() as d:
        path = os.path.join(d, "big.stl")
        mesh.export(path)
        size = os.path.getsize(path)
        t0 = time.perf_counter()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", icr.mesh.MeshWarning)
            obj = icr.load_object(path, center="mass")
        stage("stl_load", t0, file_mib=round(size / 2 ** 20, 1), corners=3 * len(mesh.faces),
              vertices=obj.num_points, faces=int(len(obj.faces)), bodies=obj.num_bodies)
        ok = obj.num_points == len(mesh.vertices) and len(obj.faces) == len(mesh.faces)
    return {"stl_load_s": round(time.perf_counter() - t0, 3), "stl_vertices_match": ok}


def _stage_recorder(rec):
    """``stage(name, t0, **extra)``: record a stage's seconds since ``t0`` and the peak RSS so far in ``rec``."""
    def stage(name, t0, seconds=None, **extra):
        s = time.perf_counter() - t0 if seconds is None else seconds
        rec["stages"][name] = {"seconds": round(s, 3), "peak_rss_gib": round(peak_gib(), 3), **extra}
    return stage


def _mesh_stage(target, stage):
    t0 = time.perf_counter()
    mesh = refined_cup(target)
    if mesh.volume < 0:  # cup.obj is wound inwards: re-wind so that negated trimesh normals point in
        mesh.invert()
    stage("mesh", t0, vertices=len(mesh.vertices), faces=len(mesh.faces))
    return mesh


def _setup_stages(obj, contact, batch_count, stage):
    """The wrench table and the grasps (one for compute_icr, ``batch_count`` for the batch)."""
    import icr_jax as icr

    t0 = time.perf_counter()
    from icr_jax.grasp._wrenches import wrench_table
    wrench_table(obj, contact)
    stage("wrench_table", t0)
    t0 = time.perf_counter()
    grasps = icr.random_grasps(obj, contact, n_fingers=4, count=1 + batch_count, seed=0)
    stage("random_grasps", t0)
    return grasps


def _timing(r):
    return {k: round(v, 3) for k, v in r.timing_s.items()}


def _again(call, stage, name, repeats=3):
    """Run ``call`` (warm) ``repeats`` times; record the median seconds (one call varies by tens of
    per cent on a shared VM) and every repeat.  Returns the last result."""
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        r = call()
        times.append(time.perf_counter() - t0)
    stage(name, 0.0, seconds=sorted(times)[repeats // 2], repeats_s=[round(t, 3) for t in times],
          timing_s=_timing(r))
    return r


def _compute_stages(obj, grasps, contact, tws, batch_count, stage):
    """compute_icr and compute_icr_batch, each first (compiling) and again; their results."""
    import icr_jax as icr

    t0 = time.perf_counter()
    r1 = icr.compute_icr(obj, grasps[0], contact=contact, tws=tws)
    stage("compute_icr_first", t0, sizes=r1.sizes.tolist(), timing_s=_timing(r1))
    r2 = _again(lambda: icr.compute_icr(obj, grasps[0], contact=contact, tws=tws), stage, "compute_icr_again")
    assert [list(a) for a in r1.regions] == [list(a) for a in r2.regions]

    t0 = time.perf_counter()
    b = icr.compute_icr_batch(obj, grasps[1:], contact=contact, tws=tws)
    stage("compute_icr_batch_first", t0, count=batch_count, sizes=b.sizes.tolist(), status=b.status.tolist(),
          timing_s=_timing(b))
    b2 = _again(lambda: icr.compute_icr_batch(obj, grasps[1:], contact=contact, tws=tws), stage,
                "compute_icr_batch_again")
    assert (b.masks == b2.masks).all()
    # the batch agrees with single-grasp calls
    one = icr.compute_icr(obj, grasps[1], contact=contact, tws=tws)
    assert (one.masks == b.masks[0]).all()
    return [r1, r2, b, b2, one]


def _dense_stages(obj, grasps, contact, tws, stage):
    """explore="all" tests every vertex (the dense pass): bounded memory, time ~ S; its results."""
    import icr_jax as icr

    t0 = time.perf_counter()
    d1 = icr.compute_icr(obj, grasps[0], contact=contact, tws=tws, explore="all")
    stage("compute_icr_all_first", t0, sizes=d1.sizes.tolist())
    t0 = time.perf_counter()
    d2 = icr.compute_icr_batch(obj, grasps[:1], contact=contact, tws=tws, explore="all")
    stage("compute_icr_batch_all_first", t0, sizes=d2.sizes.tolist())
    assert (d2.masks[0] == d1.masks).all()
    return [d1, d2]


def worker(target: int, batch_count: int, stl_only: bool = False) -> dict:
    sys.path.insert(0, REPO)
    import jax  # noqa: F401  (JAX's own import, about a second, outside the timed stages)

    rec = {"target": target, "stages": {}}
    stage = _stage_recorder(rec)
    mesh = _mesh_stage(target, stage)
    rec.update(stl_load(mesh, stage))
    if stl_only:
        rec["num_vertices"], rec["num_faces"] = len(mesh.vertices), len(mesh.faces)
        rec["peak_rss_gib"] = round(peak_gib(), 3)
        return rec

    import icr_jax as icr

    t0 = time.perf_counter()
    obj = icr.from_trimesh(mesh, center="mass", name=f"cup refined to {len(mesh.vertices)} vertices")
    del mesh
    stage("object", t0)
    rec["num_vertices"] = obj.num_points
    rec["num_faces"] = int(len(obj.faces))

    contact = icr.Frictional(mu=0.5, edges=8)
    tws = icr.InsphereTWS(0.75)
    grasps = _setup_stages(obj, contact, batch_count, stage)
    # results held to the end: each stage's peak RSS includes those of the stages before it
    held = _compute_stages(obj, grasps, contact, tws, batch_count, stage)
    if obj.num_points <= DENSE_MAX:
        held += _dense_stages(obj, grasps, contact, tws, stage)

    rec["peak_rss_gib"] = round(peak_gib(), 3)
    rec["under_limit"] = rec["peak_rss_gib"] < LIMIT_GIB
    rec["compute_icr_s"] = rec["stages"]["compute_icr_again"]["seconds"]
    rec["compute_icr_first_s"] = rec["stages"]["compute_icr_first"]["seconds"]
    rec["batch_s"] = rec["stages"]["compute_icr_batch_again"]["seconds"]
    rec["batch_first_s"] = rec["stages"]["compute_icr_batch_first"]["seconds"]
    del held
    return rec


def main(argv=None) -> int:
    from host_devices import NO_CACHE_HELP, compile_cache
    from provenance import library_state, machine_info

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[100_000, 1_000_000])
    ap.add_argument("--batch", type=int, default=4, help="grasps in the compute_icr_batch call (default 4)")
    ap.add_argument("--out", default=None,
                    help="output file (default bench/results/big_mesh.json, big_mesh_stl.json with --stl-only)")
    ap.add_argument("--stl-only", action="store_true", help="only time loading the mesh from a binary STL")
    ap.add_argument("--no-compile-cache", action="store_true", help=NO_CACHE_HELP)
    ap.add_argument("--worker", type=int, help=argparse.SUPPRESS)
    a = ap.parse_args(argv)
    if a.out is None:
        a.out = os.path.join(REPO, "bench", "results", "big_mesh_stl.json" if a.stl_only else "big_mesh.json")
    if a.worker:
        if not a.no_compile_cache:
            sys.path.insert(0, REPO)   # this checkout's icr_jax, as the stages import it
            compile_cache([])
        print("RESULT " + json.dumps(worker(a.worker, a.batch, a.stl_only)), flush=True)
        return 0
    runs = []
    for n in a.sizes:
        t0 = time.perf_counter()
        p = subprocess.run([sys.executable, os.path.abspath(__file__), "--worker", str(n), "--batch", str(a.batch)]
                           + (["--stl-only"] if a.stl_only else []) + (["--no-compile-cache"] if a.no_compile_cache else []),
                           capture_output=True, text=True, cwd=REPO)
        wall = time.perf_counter() - t0
        line = [ln for ln in p.stdout.splitlines() if ln.startswith("RESULT ")]
        if p.returncode != 0 or not line:
            print(f"size {n}: worker failed (exit {p.returncode})\n{p.stderr[-3000:]}", file=sys.stderr)
            runs.append({"target": n, "error": p.stderr[-3000:], "exit": p.returncode})
            continue
        rec = json.loads(line[-1][7:])
        rec["process_wall_s"] = round(wall, 2)
        runs.append(rec)
        st = rec["stages"]
        sl = st["stl_load"]
        print(f"{rec['num_vertices']:>9} vertices: binary STL ({sl['file_mib']} MiB, {sl['corners']} corners) loaded "
              f"and welded in {sl['seconds']:.1f} s into {sl['vertices']} vertices, {sl['faces']} faces "
              f"(match: {rec['stl_vertices_match']})")
        if a.stl_only:
            continue
        print(f"{rec['num_vertices']:>9} vertices, {rec['num_faces']:>9} faces: peak RSS {rec['peak_rss_gib']:.2f} GiB "
              f"(limit {LIMIT_GIB:g}); mesh {st['mesh']['seconds']:.1f} s, object {st['object']['seconds']:.1f} s, "
              f"wrenches {st['wrench_table']['seconds']:.1f} s; compute_icr {rec['compute_icr_s']:.2f} s "
              f"(first call {rec['compute_icr_first_s']:.2f} s, sizes {st['compute_icr_first']['sizes']}); "
              f"batch of {a.batch} {rec['batch_s']:.2f} s (first {rec['batch_first_s']:.2f} s)")
        for name, s in st.items():
            print(f"    {name:<26} {s['seconds']:8.2f} s   peak RSS so far {s['peak_rss_gib']:.2f} GiB")
    payload = {
        "what": "peak resident memory and time of compute_icr / compute_icr_batch on the cup refined to big sizes",
        "conditions": {"contact": "Frictional(mu=0.5, edges=8, centre)", "tws": "InsphereTWS(0.75)",
                       "test": "primitive", "explore": "connected", "fingers": 4, "seed": 0,
                       "batch": a.batch, "dtype": "float32 (default)"},
        "machine": dict(machine_info(), load_average_1min=round(os.getloadavg()[0], 2)),
        "library": library_state(),
        "limit_gib": LIMIT_GIB,
        "runs": runs,
    }
    os.makedirs(os.path.dirname(os.path.abspath(a.out)), exist_ok=True)
    with open(a.out, "w") as fh:
        json.dump(payload, fh, indent=1)
        fh.write("\n")
    print(f"wrote {a.out}")
    return 0 if all("error" not in r and r.get("under_limit", True) and r["stl_vertices_match"] for r in runs) else 1


if __name__ == "__main__":
    sys.exit(main())
