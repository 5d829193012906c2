"""Camera views of the pictures: named directions, one view per region, and the panel shape.

A view is an (elevation, azimuth) pair in degrees in matplotlib's convention; :func:`resolve_views`
turns what a caller passes as ``views`` into labelled views, which :mod:`icr_jax.plot` draws.
"""
from __future__ import annotations

from typing import Sequence, Union

import numpy as np

from icr_jax.errors import InvalidOptionError

__all__ = ["VIEWS", "region_views", "resolve_views"]

#: Named camera directions (elevation, azimuth) in degrees, matplotlib's convention: the camera
#: looks from the direction (cos e cos a, cos e sin a, sin e) towards the object (z is up).
VIEWS = {
    "front": (8.0, -90.0),    # from -y
    "back": (8.0, 90.0),      # from +y
    "side": (8.0, 0.0),       # from +x
    "left": (8.0, 180.0),     # from -x
    "top": (89.9, -90.0),     # from +z
    "bottom": (-89.9, -90.0),  # from -z
    "iso": (28.0, -55.0),
}


def view_dir(elev: float, azim: float) -> np.ndarray:
    e, a = np.radians(elev), np.radians(azim)
    return np.array([np.cos(e) * np.cos(a), np.cos(e) * np.sin(a), np.sin(e)])


def region_views(obj, regions, grasp=None) -> list:
    """One (elev, azim) view per non-empty region, looking at it along its mean outward normal.

    The camera sits on the side the region faces (against the mean of its vertices' inward
    normals), so every region is seen face on.  Regions whose normals cancel are looked at from
    the direction of their centre as seen from the origin.
    """
    out = []
    for n, r in enumerate(regions):
        r = np.asarray(r, dtype=np.int64).reshape(-1)
        if r.size == 0:
            continue
        d = -obj.normals[r].mean(axis=0)
        if np.linalg.norm(d) < 1e-9:
            d = obj.points[r].mean(axis=0)
        if np.linalg.norm(d) < 1e-12:
            d = np.array([0.0, -1.0, 0.0])
        d = d / np.linalg.norm(d)
        elev = float(np.degrees(np.arcsin(np.clip(d[2], -0.9998, 0.9998))))
        azim = float(np.degrees(np.arctan2(d[1], d[0])))
        out.append((f"finger {n + 1}", (elev, azim)))
    return out or [_resolve_view(v) for v in ("front", "side", "top")]


def _resolve_view(v):
    if isinstance(v, str):
        if v not in VIEWS:
            raise InvalidOptionError(f"unknown view {v!r}; use one of {', '.join(VIEWS)} or an (elev, azim) pair")
        return v, VIEWS[v]
    try:
        elev, azim = (float(x) for x in v)
    except Exception:
        raise InvalidOptionError(f"a view is a name ({', '.join(VIEWS)}) or an (elev, azim) pair, got {v!r}") from None
    return f"elev {elev:g}°, azim {azim:g}°", (elev, azim)


def resolve_views(obj, regions, grasp, views: Union[str, Sequence] = "regions") -> list:
    """[(label, (elev, azim))] to draw: ``[("plane", None)]`` for a planar object, else
    :func:`region_views` for ``"regions"`` or each named view / (elev, azim) pair of ``views``."""
    if obj.dim == 2:
        resolved = [("plane", None)]
    elif isinstance(views, str) and views == "regions":
        resolved = region_views(obj, regions, grasp)
    else:
        resolved = [_resolve_view(v) for v in views]
    if not resolved:
        raise InvalidOptionError("views must name at least one view")
    return resolved


def camera_axes(elev, azim):
    """(right, up) unit vectors of the image plane for a camera at (elev, azim)."""
    d = view_dir(elev, azim)
    up = np.array([0.0, 0.0, 1.0]) if abs(d[2]) < 0.95 else np.array([0.0, 1.0, 0.0])
    right = np.cross(up, d)
    right /= np.linalg.norm(right)
    return right, np.cross(d, right)


def panel_height(P, views):
    """Panel height / width that fits the mesh's bounding box in every view (0.6 .. 1)."""
    lo, hi = P.min(0), P.max(0)
    corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
    ratio = 0.0
    for elev, azim in views:
        right, up = camera_axes(elev, azim)
        w = np.ptp(corners @ right)
        h = np.ptp(corners @ up)
        ratio = max(ratio, h / max(w, 1e-300))
    return float(np.clip(ratio + 0.12, 0.6, 1.0))
