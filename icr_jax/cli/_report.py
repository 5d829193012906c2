"""What ``icr-jax compute`` prints and saves: the readable summary of a result and its JSON file.

The payload everywhere is the dict of :meth:`icr_jax.result.ICRResult.to_json`, in the object's
own vertex ids (the ones random grasps, sweeps and the pictures use); :func:`with_file_ids` adds
the file's ids beside them where welding or refining made the two differ.
"""
from __future__ import annotations

import json
import os
import textwrap

__all__ = ["write_json", "print_summary", "with_file_ids"]

def write_json(path: str, payload: dict) -> None:
    """Write ``payload`` as JSON, creating parent directories."""
    parent = os.path.dirname(os.path.abspath(path))
    os.makedirs(parent, exist_ok=True)
    tmp = path + ".tmp"
    with open(tmp, "w", encoding="utf-8") as fh:
        json.dump(payload, fh, indent=1)
        fh.write("\n")
    os.replace(tmp, path)


def say(args, text: str = "") -> None:
    if not getattr(args, "quiet", False):
        print(text)


def _ids_text(ids, width: int = 96, max_lines: int = 4, indent: str = "      ") -> str:
    lines = textwrap.wrap(" ".join(str(int(i)) for i in ids), width=width - len(indent))
    if len(lines) > max_lines:
        shown = " ".join(lines[:max_lines]).split()
        lines = lines[:max_lines]
        lines[-1] += f" ... (+{len(ids) - len(shown)} more)"
    return "\n".join(indent + ln for ln in lines)


def _describe_contact(c: dict) -> str:
    if c.get("kind") == "frictionless":
        return f"frictionless, F={c.get('force')}"
    s = f"{c.get('kind')} mu={c.get('mu')}, L={c.get('edges')}{' + centre' if c.get('centre_wrench') else ''}"
    if c.get("kind") == "soft_finger":
        s += f", mu_t={c.get('mu_t')}"
    return s + f", F={c.get('force')}"


def _describe_tws(t: dict, radius) -> str:
    if t.get("kind") == "insphere":
        r = f" = {radius:.4g}" if radius is not None else ""
        return f"ball of {t.get('scale')} x GWS insphere radius{r}"
    if t.get("kind") == "sphere":
        return f"ball of radius {t.get('radius'):g}"
    return str(t.get("kind"))


def _finger_line(n, seed, size, payload, unit, k) -> str:
    """One finger's line: its size, and its area and radius where the region is resolved."""
    resolved = (payload.get("resolved") or [None] * (n + 1))[n]
    a = (payload.get("areas") or [None] * (n + 1))[n]
    rad = (payload.get("radii") or [None] * (n + 1))[n]
    text = f"  finger {n + 1}  seed {seed:>6}  {size:5d} vertices"
    if payload.get("status") != "ok":
        return text + ":"
    if resolved is False:
        return text + ", not resolved at this resolution (no area or radius; refine: a smaller --resolution):"
    area = f", area {a * k * k:.4g} {unit + '^2' if unit else 'units^2'}" if a is not None else ""
    radius = f", radius {rad * k:.4g} {unit or 'units'}" if rad is not None else ", radius: the whole body"
    return text + area + radius + ":"


def print_summary(args, obj, payload: dict) -> None:
    """The readable account of one result (``ICRResult.to_json()`` layout, object ids)."""
    if getattr(args, "quiet", False):
        return
    c = payload.get("conditions", {})
    o = c.get("origin_point")
    origin = c.get("origin", "?") + (f" ({', '.join(f'{x:.4g}' for x in o)} in file coordinates)" if o else "")
    say(args, f"{c.get('model', obj.name)}: {obj.num_points} vertices, {len(obj.faces)} faces; "
               f"torque origin {origin}; lambda = {c.get('lambda', obj.lam):.6g}")
    say(args, f"contact {_describe_contact(c.get('contact', {}))}; TWS "
               f"{_describe_tws(c.get('tws', {}), payload.get('tws_radius'))}; test {c.get('test')}, "
               f"explore {c.get('explore')}, {c.get('dtype')}")
    ir = payload.get("insphere_radius")
    say(args, f"GWS: {payload.get('num_facets')} facets, insphere radius "
               f"{ir:.6g} ({payload.get('qhull_options')})" if ir is not None else "GWS: none")
    grasp = c.get("grasp", [])
    from icr_jax.analysis import display_units

    unit, k = display_units(obj)
    for n, r in enumerate(payload["regions"]):
        seed = grasp[n] if n < len(grasp) else "?"
        say(args, _finger_line(n, seed, len(r), payload, unit, k))
        say(args, _ids_text(r))
    t = payload.get("timing_s", {})
    extra = ""
    if payload.get("host_decisions"):
        extra = f"; {payload['host_decisions']} re-decided on the host, {payload.get('lp_solves', 0)} LP solves"
    say(args, f"{payload.get('num_points')} ICR points in {t.get('total', float('nan')):.3f} s "
               f"(hull {t.get('hull', 0):.3f} s, kernel {t.get('kernel', 0):.3f} s incl. compile, "
               f"host {t.get('host', 0):.3f} s){extra}")


def with_file_ids(obj, payload: dict) -> dict:
    """The to_json payload (object ids) plus, where the file's numbering differs, ``file_ids``:
    ``{"grasp": [...], "regions": [[...], ...]}``, the file vertex ids behind the grasp (-1 for
    a vertex refining added) and every file vertex welded into each region."""
    from icr_jax.analysis import file_regions

    if obj.welded or obj.num_points != len(obj.file_map):
        c = payload.get("conditions", {})
        grasp = c.get("grasp")
        payload["file_ids"] = {
            "grasp": None if grasp is None else [int(x) for x in obj.to_file_ids(grasp)],
            "regions": [[int(v) for v in r] for r in file_regions(obj, payload["regions"])],
        }
    return payload
