"""``icr-jax compute`` (the regions of one grasp: the mesh refined, the grasp typed, snapped from
points or drawn, printed, saved and drawn) and ``icr-jax render`` (a saved result drawn)."""
from __future__ import annotations

import argparse
import json

import numpy as np

from icr_jax.cli._main import (MODEL_HELP, CLIError, Command, add_contact_arguments, add_picture_arguments,
                               add_ids_argument, add_model_arguments, add_output_arguments,
                               add_resolution_arguments, add_test_arguments, add_tws_arguments, contact_from_args,
                               enable_x64_if, is_bundled, load_model, number_type, point_type, tws_from_args,
                               vertex_id_type)
from icr_jax.cli._report import print_summary, say, with_file_ids, write_json

__all__ = ["COMMANDS", "refinement_line"]


# ----------------------------------------------------------------------------- compute

def _configure_compute(p: argparse.ArgumentParser) -> None:
    add_model_arguments(p)
    add_resolution_arguments(p)
    g = p.add_argument_group("the grasp (default: a random force-closure grasp; CUP_GRASP for the cup)")
    g.add_argument("--grasp", type=vertex_id_type, nargs="+", metavar="ID",
                   help="one 0-based vertex id per finger (numbering: --ids), at the resolution used")
    g.add_argument("--points", type=point_type, nargs="+", metavar="X,Y,Z",
                   help="one contact point per finger, in the mesh's units and file coordinates; each is "
                        "snapped to the nearest vertex at the resolution used (the distance is printed)")
    g.add_argument("--fingers", type=number_type("int", 1), default=4, metavar="N",
                   help="fingers of a drawn grasp (default: %(default)s)")
    g.add_argument("--seed", type=number_type("int", 0), default=0,
                   help="seed of the drawn grasp: the same seed gives the same grasp at every resolution "
                        "(default: %(default)s)")
    g.add_argument("--best", type=number_type("int", 1), default=1, metavar="K",
                   help="draw K force-closure grasps and keep the most forgiving one (the largest smallest "
                        "region radius; ties: the earliest draw) (default: %(default)s, a random grasp)")
    add_ids_argument(g)
    add_contact_arguments(p)
    add_tws_arguments(p)
    add_test_arguments(p)
    add_output_arguments(p)


def _choose_grasp(args, obj, contact, tws):
    """(object ids, how they were chosen: a line for stdout or "", its ICRResult if computed)."""
    from icr_jax import data

    given = [x is not None for x in (args.grasp, args.points)]
    if sum(given) > 1:
        raise CLIError("give the grasp one way: --grasp or --points")
    if args.grasp is not None:
        if args.ids == "file":
            ids = obj.to_object_ids(args.grasp).tolist()
            return ids, (f"grasp typed as file ids {' '.join(map(str, args.grasp))}: object ids "
                         f"{' '.join(map(str, ids))}"), None
        return list(args.grasp), "", None
    if args.points is not None:
        return (*_snap_points(obj, args.points), None)
    drawn = args.best > 1 or args.fingers != 4 or args.seed != 0
    if is_bundled(args.model) and not drawn:   # original vertices keep their ids at every resolution
        return list(data.CUP_GRASP), "", None
    from icr_jax.search import best_grasp

    b = best_grasp(obj, contact, tws, n_fingers=args.fingers, count=args.best, seed=args.seed, test=args.test,
                   explore=args.explore)
    what = (f"random force-closure grasp (seed {args.seed})" if args.best == 1 else
            f"the most forgiving of {args.best} random force-closure grasps (seed {args.seed}; draw "
            f"{b.index + 1}, smallest region radius {_length(obj, b.min_radius)})")
    pts = "; ".join(", ".join(f"{c:.6g}" for c in p) for p in obj.file_points()[b.grasp])
    return (b.grasp.tolist(), f"{what}: vertex ids {' '.join(map(str, b.grasp.tolist()))}, contact points "
            f"(file coordinates, mesh units) {pts}", b.result)


def _length(obj, x) -> str:
    from icr_jax.analysis import display_units

    unit, k = display_units(obj)
    return f"{x * k:.4g} {unit or 'units'}"


def _snap_points(obj, points):
    """Each point to the nearest vertex: (ids, a line giving the snap distances)."""
    from scipy.spatial import cKDTree

    P = obj.file_points()
    d, ids = cKDTree(P).query(np.asarray(points, dtype=np.float64))
    ids = [int(i) for i in np.atleast_1d(ids)]
    if len(set(ids)) < len(ids):
        raise CLIError(f"two --points snap to one vertex ({ids}); give points farther apart or refine")
    text = ", ".join(f"{i} ({_length(obj, x)} away)" for i, x in zip(ids, np.atleast_1d(d)))
    return ids, f"--points snapped to vertices {text}"


def _run_compute(args: argparse.Namespace) -> int:
    from icr_jax.errors import ICRError
    from icr_jax.api import compute_icr

    views = args.views
    enable_x64_if(args)
    contact = contact_from_args(args)
    tws = tws_from_args(args)
    resolution = args.resolution or ("none" if is_bundled(args.model) else "auto")
    obj = load_model(args.model, args.center, args.normals, resolution, args.surface, args.crease_angle)
    refined = refinement_line(obj)
    if refined:
        say(args, refined)
    grasp, how, res = _choose_grasp(args, obj, contact, tws)
    if how:
        say(args, how)
    try:
        if res is None:
            res = compute_icr(obj, grasp, contact=contact, tws=tws, test=args.test, explore=args.explore)
    except ICRError as exc:
        if args.grasp is not None and args.ids == "file":
            raise CLIError(f"grasp {' '.join(map(str, args.grasp))} (file ids; object ids "
                           f"{' '.join(map(str, grasp))}): {exc}") from None
        raise
    payload = with_file_ids(obj, res.to_json())
    print_summary(args, obj, payload)
    if args.json:
        write_json(args.json, payload)
        say(args, f"wrote {args.json}")
    if args.png:
        _render(obj, res, args.png, views, args.dpi, args.title)
        say(args, f"wrote {args.png}")
    return 0


def refinement_line(obj) -> str:
    """What refining did, for stdout ("" for a mesh used as given)."""
    r = obj.info.get("refined")
    if not r:
        return ""
    crease = f", creases above {r['crease_angle']:g} deg kept" if r["surface"] == "smooth" else ""
    return (f"refined to edges of at most {_length(obj, r['max_edge'])}: {r['original_vertices']} -> "
            f"{obj.num_points} vertices, {r['surface']} surface{crease} (--resolution none: the mesh as given)")


def _render(obj, result, path, views, dpi, title):
    try:
        import matplotlib  # noqa: F401
    except ImportError:  # pragma: no cover - matplotlib missing
        raise CLIError("drawing a PNG needs matplotlib: pip install \"icr-jax[plot]\"") from None
    from icr_jax.plot._render import render_png

    render_png(obj, result, path, views=views, dpi=dpi, title=title)


# ----------------------------------------------------------------------------- render

def _configure_render(p: argparse.ArgumentParser) -> None:
    p.add_argument("result", metavar="RESULT.json", help="a result written by 'icr-jax compute --json'")
    p.add_argument("--model", required=True, metavar="MODEL",
                   help="the mesh the result was computed on: " + MODEL_HELP)
    p.add_argument("--png", required=True, metavar="OUT.png",
                   help="the PNG to write; parent directories are created")
    add_picture_arguments(p)
    p.add_argument("--normals", choices=("auto", "file", "geometry"), default=None,
                   help="normals policy to load MODEL with (default: the result's conditions.normals)")
    p.add_argument("-q", "--quiet", action="store_true", help="print nothing on success")


def _run_render(args: argparse.Namespace) -> int:
    views = args.views
    try:
        with open(args.result, "r", encoding="utf-8") as fh:
            payload = json.load(fh)
    except FileNotFoundError:
        raise CLIError(f"no such result file: {args.result}") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise CLIError(f"{args.result} is not a JSON result: {exc}") from None
    if not isinstance(payload, dict) or not isinstance(payload.get("regions"), list):
        raise CLIError(f"{args.result} has no 'regions' list (write it with 'icr-jax compute --json')")
    conds = payload.get("conditions") or {}
    center = conds.get("origin", "mass")
    pol = args.normals or (conds.get("normals") if conds.get("normals") in ("auto", "file", "geometry") else "auto")
    obj = load_model(args.model, center if center in ("mass", "centroid", "file") else "mass", pol,
                     conds.get("resolution"), conds.get("surface") or "smooth", conds.get("crease_angle"))
    nv = conds.get("num_vertices")
    if nv is not None and nv != obj.num_points:
        raise CLIError(f"{args.result} was computed on a mesh with {nv} vertices; {args.model} has "
                       f"{obj.num_points}")
    grasp = conds.get("grasp")
    if payload.get("numbering", conds.get("numbering")) == "file" and obj.welded:
        import numpy as np

        payload = dict(payload, regions=[np.unique(obj.to_object_ids(r)).tolist() for r in payload["regions"]],
                       conditions=dict(conds, grasp=None if grasp is None else obj.to_object_ids(grasp).tolist()))
    try:
        ids = [int(v) for r in payload["regions"] for v in r]
    except (TypeError, ValueError):
        raise CLIError(f"{args.result}: regions must be lists of vertex ids") from None
    if ids and (min(ids) < 0 or max(ids) >= obj.num_points):
        raise CLIError(f"{args.result} holds vertex ids outside 0..{obj.num_points - 1} of {args.model}")
    if grasp is not None and len(grasp) != len(payload["regions"]):
        raise CLIError(f"{args.result}: {len(payload['regions'])} regions but a grasp of {len(grasp)} ids")
    _render(obj, payload, args.png, views, args.dpi, args.title)
    say(args, f"wrote {args.png}")
    return 0


#: This module's own subcommands (compute, render); :func:`default_commands` gives all of icr-jax's.
COMMANDS = (
    Command(
        "compute", "independent contact regions of one grasp (print, --json, --png)", _configure_compute,
        _run_compute,
        description="Compute the independent contact regions of one grasp on a mesh: one region of vertex "
                    "ids per finger such that any choice of one vertex per region is still a force-closure "
                    "grasp that resists the task wrench space. Prints the regions; --json saves them, --png "
                    "draws them. Example: icr-jax compute cup --json out/cup.json --png out/cup.png"),
    Command(
        "render", "draw a saved result (from compute --json) into a PNG", _configure_render, _run_render,
        description="Draw the regions of a result saved by 'icr-jax compute --json' on its mesh. Example: "
                    "icr-jax render out/cup.json --model cup --png out/cup.png"),
)
