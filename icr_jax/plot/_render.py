"""Pictures of independent contact regions.

* :func:`render_png` writes a PNG without a display: the mesh with Lambert shading, every
  finger's region in its own colour, the seeds as large markers, several views side by side
  and a legend with the region sizes.  It draws on a ``matplotlib.figure.Figure`` with the Agg
  canvas directly, so it never touches pyplot or the user's interactive backend.
* :func:`show` (and :func:`plotly_figure`) give an interactive 3-D view in Jupyter through
  plotly (``pip install "icr-jax[plot]"``).

Both accept an :class:`~icr_jax.result.ICRResult`, the dict of ``ICRResult.to_json()`` (what
``icr-jax compute --json`` writes), or any object with ``regions`` and ``grasp``.  Planar
objects (``obj.dim == 2``) are drawn as a polygon in 2-D.  The camera views (:data:`VIEWS`,
:func:`region_views`) are chosen in :mod:`icr_jax.plot._views`.
"""
from __future__ import annotations

import os
import textwrap
from typing import Optional, Sequence, Union

import numpy as np

from icr_jax.analysis import display_units, region_areas, region_measures, region_resolved, regions_as_masks
from icr_jax.errors import InvalidOptionError
from icr_jax.plot._views import VIEWS, camera_axes, panel_height, view_dir, region_views, resolve_views

__all__ = ["render_png", "render_figure", "show", "plotly_figure", "VIEWS", "region_colours", "region_views"]


_MESH_RGB = np.array([0.80, 0.80, 0.82])
# colour-blind friendly, distinct from the grey mesh (Okabe-Ito, then tab10 extras)
_PALETTE = ["#D55E00", "#0072B2", "#009E73", "#CC79A7", "#E69F00", "#56B4E9", "#F0E442",
            "#8C564B", "#17BECF", "#BCBD22", "#7F7F7F", "#9467BD"]


def region_colours(n: int) -> list:
    """``n`` distinct colours (hex strings) for regions 1..n."""
    return [_PALETTE[i % len(_PALETTE)] for i in range(n)]


def _hex_rgb(c: str) -> np.ndarray:
    c = c.lstrip("#")
    return np.array([int(c[i:i + 2], 16) / 255.0 for i in (0, 2, 4)])


# ----------------------------------------------------------------------------- inputs

def _unpack(result):
    """(regions list of int arrays, grasp int array, conditions dict) of any accepted result."""
    if isinstance(result, dict):
        regions = result.get("regions")
        conds = result.get("conditions") or {}
        grasp = result.get("grasp", conds.get("grasp"))
    else:
        regions = getattr(result, "regions", None)
        grasp = getattr(result, "grasp", None)
        conds = getattr(result, "conditions", None) or {}
    if regions is None:
        raise InvalidOptionError("the result has no 'regions'")
    regions = [np.asarray(r, dtype=np.int64).reshape(-1) for r in regions]
    if grasp is None:
        grasp = np.full(len(regions), -1, np.int64)
    grasp = np.asarray(grasp, dtype=np.int64).reshape(-1)
    if len(grasp) != len(regions):
        raise InvalidOptionError(f"the result has {len(regions)} regions but a grasp of {len(grasp)} ids")
    return regions, grasp, dict(conds)


def _check_ids(obj, regions, grasp):
    S = obj.num_points
    for n, r in enumerate(regions):
        if r.size and (r.min() < 0 or r.max() >= S):
            raise InvalidOptionError(f"region {n + 1} holds vertex ids outside 0..{S - 1}: is the result "
                             f"from this mesh ({obj.name or 'unnamed'}, {S} vertices)?")
    if ((grasp >= S) | (grasp < -1)).any():
        raise InvalidOptionError(f"grasp ids {grasp.tolist()} are outside 0..{S - 1}")


def _default_title(obj, conds, regions):
    parts = [obj.name or ("planar object" if obj.dim == 2 else "object")]
    c = conds.get("contact") or {}
    if c:
        kind = c.get("kind", "")
        if kind == "frictionless":
            parts.append("frictionless")
        else:
            s = f"{kind} μ={c.get('mu')}" + (f", L={c.get('edges')}" if obj.dim == 3 else "")
            if kind == "soft_finger":
                s += f", μt={c.get('mu_t')}"
            parts.append(s)
    t = conds.get("tws") or {}
    if t:
        if t.get("kind") == "insphere":
            parts.append(f"TWS {t.get('scale')}×insphere")
        elif t.get("kind") == "sphere":
            parts.append(f"TWS sphere r={t.get('radius'):g}")
        else:
            parts.append(f"TWS {t.get('kind')}")
    if conds.get("test"):
        parts.append(f"{conds['test']} test")
    parts.append(f"{sum(len(r) for r in regions)} ICR points")
    return " · ".join(parts)


# ----------------------------------------------------------------------------- drawing

def _outward_face_normals(P, faces, inward):
    """(F, 3) unit outward face normals, oriented against the mean inward vertex normal."""
    tri = P[faces]
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    ln = np.linalg.norm(n, axis=1, keepdims=True)
    n = n / np.where(ln > 0, ln, 1.0)
    ref = -inward[faces].sum(axis=1)
    flip = np.einsum("fk,fk->f", n, ref) < 0
    n[flip] *= -1
    return n


def _visible(P, faces, pts, d, eps):
    """(K,) bool: is each point in ``pts`` unoccluded when seen from direction ``d`` (orthographic)?

    A ray from the point towards the camera is cast against every triangle (Moller-Trumbore);
    triangles that contain the point itself are skipped by the ``eps`` offset.
    """
    if len(pts) == 0:
        return np.zeros(0, bool)
    v0, v1, v2 = P[faces[:, 0]], P[faces[:, 1]], P[faces[:, 2]]
    e1, e2 = v1 - v0, v2 - v0
    h = np.cross(d, e2)                          # (F, 3)
    a = np.einsum("fk,fk->f", e1, h)
    ok = np.abs(a) > 1e-18
    inv = np.where(ok, 1.0 / np.where(ok, a, 1.0), 0.0)
    out = np.ones(len(pts), bool)
    for i, p in enumerate(pts):
        o = p + eps * d
        s = o[None, :] - v0
        u = inv * np.einsum("fk,fk->f", s, h)
        q = np.cross(s, e1)
        v = inv * (q @ d)
        t = inv * np.einsum("fk,fk->f", e2, q)
        hit = ok & (u >= 0) & (v >= 0) & (u + v <= 1) & (t > eps)
        out[i] = not hit.any()
    return out



#: regions of fewer vertices get larger dots and a ring around their seed, so that they show
SMALL_REGION = 8


def _face_labels(faces, regions, S):
    """(F,) int: index of the first region holding all three vertices of each face, -1 if none."""
    lab = np.full(len(faces), -1, np.int64)
    for n, r in enumerate(regions):
        m = np.zeros(S, bool)
        m[r] = True
        inside = m[faces].all(axis=1) & (lab < 0)
        lab[inside] = n
    return lab


def _face_rgb(obj, lab, colours, view):
    """(F, 3) face colours: region colour (grey elsewhere) times Lambert shading for ``view``.

    The light comes from the camera's upper left, the same for every view.
    """
    elev, azim = view
    d = view_dir(elev, azim)
    right, up2 = camera_axes(elev, azim)
    light = d + 0.45 * up2 - 0.35 * right
    light /= np.linalg.norm(light)
    fn = _outward_face_normals(obj.points, obj.faces, obj.normals)
    lam = np.clip(fn @ light, 0.0, 1.0)
    # faces turned away from the light still get some of it (two-sided, dimmer): the cup's
    # inner wall seen from above is lit from behind
    lam = np.maximum(lam, 0.45 * np.clip(-(fn @ light), 0.0, 1.0))
    shade = 0.35 + 0.65 * lam
    base = np.tile(_MESH_RGB, (len(obj.faces), 1))
    for n, c in enumerate(colours):
        base[lab == n] = _hex_rgb(c)
    return np.clip(base * shade[:, None], 0, 1)


def _draw_markers_3d(ax, obj, regions, grasp, lab, colours, d, marker_scale):
    """Region vertices (small) and seeds (large): filled where visible from ``d``, seeds hollow
    where occluded."""
    P, faces = obj.points, obj.faces
    size = float(np.linalg.norm(P.max(0) - P.min(0)))
    eps = 1e-6 * size
    for n, r in enumerate(regions):
        # dots for the region's vertices that no face painted in its colour covers (small
        # regions, thin strips, and vertices shared with a region painted first)
        covered = np.zeros(obj.num_points, bool)
        covered[faces[lab == n].ravel()] = True
        r = r[~covered[r]]
        if r.size == 0:
            continue
        vis = _visible(P, faces, P[r], d, eps)
        off = P[r] + 2e-3 * size * d  # nudge towards the camera so they sit on the surface
        small = len(regions[n]) < SMALL_REGION     # a few dots of the usual size would not show
        if vis.any():
            ax.scatter(*off[vis].T, s=(30 if small else 9) * marker_scale, c=colours[n], depthshade=False,
                       edgecolors="black" if small else "none", linewidths=0.5, zorder=3)
    for n, g in enumerate(grasp):
        if g < 0:
            continue
        vis = bool(_visible(P, faces, P[g][None], d, eps)[0])
        p = P[g] + 4e-3 * size * d
        if len(regions[n]) < SMALL_REGION and vis:   # a ring that shows where a small region is
            ax.scatter(*p, s=320 * marker_scale, facecolors="none", edgecolors=colours[n], marker="o",
                       linewidths=2.0, depthshade=False, zorder=4)
        if vis:
            ax.scatter(*p, s=70 * marker_scale, c=colours[n], marker="o", edgecolors="black",
                       linewidths=1.0, depthshade=False, zorder=5)
        else:
            ax.scatter(*p, s=70 * marker_scale, facecolors="none", edgecolors=colours[n], marker="o",
                       linewidths=1.3, linestyle="--", alpha=0.8, depthshade=False, zorder=4)


def _draw_3d(fig, ax_rect, obj, regions, grasp, colours, view, label, marker_scale, zoom=1.12):
    from mpl_toolkits.mplot3d import Axes3D  # noqa: F401  (registers the projection)
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    P = obj.points
    elev, azim = view
    ax = fig.add_axes(ax_rect, projection="3d", computed_zorder=False)
    ax.set_proj_type("ortho")
    ax.view_init(elev=elev, azim=azim)
    lab = _face_labels(obj.faces, regions, obj.num_points)
    coll = Poly3DCollection(P[obj.faces], facecolors=_face_rgb(obj, lab, colours, view), edgecolors="none",
                            linewidths=0.0)
    coll.set_antialiased(False)  # no hairline seams between faces
    ax.add_collection3d(coll)
    _draw_markers_3d(ax, obj, regions, grasp, lab, colours, view_dir(elev, azim), marker_scale)

    lo, hi = P.min(0), P.max(0)
    ext = np.maximum(hi - lo, 1e-3 * float((hi - lo).max()))
    ax.set_xlim(lo[0], lo[0] + ext[0])
    ax.set_ylim(lo[1], lo[1] + ext[1])
    ax.set_zlim(lo[2], lo[2] + ext[2])
    ax.set_box_aspect(tuple(ext), zoom=zoom)  # equal scale on every axis, tight around the mesh
    ax.set_axis_off()
    ax.set_title(label, fontsize=10, pad=0)
    return ax


def _draw_2d(fig, ax_rect, obj, regions, grasp, colours, marker_scale):
    from matplotlib.collections import LineCollection

    P = obj.points
    edges = np.asarray(obj.faces, dtype=np.int64)
    ax = fig.add_axes(ax_rect)
    ax.add_collection(LineCollection(P[edges], colors="0.45", linewidths=1.2, zorder=1))
    try:  # fill the polygon if the ring edges form one cycle
        from matplotlib.patches import Polygon
        order = _ring_order(edges, obj.num_points)
        if order is not None:
            ax.add_patch(Polygon(P[order], closed=True, facecolor="0.88", edgecolor="none", zorder=0))
    except Exception:  # pragma: no cover - a picture without fill is still a picture
        pass
    for n, r in enumerate(regions):
        if r.size == 0:
            continue
        m = np.zeros(obj.num_points, bool)
        m[r] = True
        inside = m[edges].all(axis=1)
        if inside.any():
            ax.add_collection(LineCollection(P[edges[inside]], colors=colours[n], linewidths=4.0, zorder=2))
        ax.scatter(*P[r].T, s=10 * marker_scale, c=colours[n], zorder=3, edgecolors="none")
    for n, g in enumerate(grasp):
        if g >= 0:
            ax.scatter(*P[g], s=110 * marker_scale, c=colours[n], edgecolors="black", linewidths=1.3, zorder=5)
    ax.plot([0], [0], marker="+", color="black", ms=8, zorder=4)  # the torque origin
    ax.set_aspect("equal")
    ax.autoscale_view()
    ax.margins(0.05)
    ax.set_axis_off()
    return ax


def _ring_order(edges, S):
    """Vertex order around a single closed ring given by its edges, or None."""
    nb = [[] for _ in range(S)]
    for a, b in edges:
        nb[a].append(b)
        nb[b].append(a)
    if any(len(x) != 2 for x in nb):
        return None
    order, prev, cur = [0], -1, 0
    while True:
        nxt = nb[cur][0] if nb[cur][0] != prev else nb[cur][1]
        if nxt == 0:
            break
        order.append(nxt)
        prev, cur = cur, nxt
        if len(order) > S:
            return None
    return order if len(order) == S else None


# ----------------------------------------------------------------------------- public

def render_figure(obj, result, views: Union[str, Sequence] = "regions", title: Optional[str] = None,
                  panel_inches: float = 4.0, colours: Optional[Sequence[str]] = None,
                  marker_scale: float = 1.0):
    """A ``matplotlib.figure.Figure`` (Agg canvas, no pyplot) of the regions; see :func:`render_png`."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    regions, grasp, conds = _unpack(result)
    _check_ids(obj, regions, grasp)
    colours = list(colours) if colours is not None else region_colours(len(regions))
    if len(colours) < len(regions):
        raise InvalidOptionError(f"{len(regions)} regions need {len(regions)} colours, got {len(colours)}")
    planar = obj.dim == 2
    resolved = resolve_views(obj, regions, grasp, views)
    k = len(resolved)
    pin = panel_inches * (1.5 if planar else 1.0)
    W = max(pin * k, 6.0)
    n_handles = len(regions) + (0 if planar else 1)
    ncol = max(1, min(n_handles, int(W // 4.2)))   # entries with area and radius are ~4 in wide
    rows = int(np.ceil(n_handles / ncol))
    legend_h = 0.15 + 0.25 * rows
    title_h = 0.45
    ph = pin if planar else panel_inches * panel_height(obj.points, [v for _, v in resolved])
    H = ph + legend_h + title_h
    fig = Figure(figsize=(W, H))
    FigureCanvasAgg(fig)
    fig.patch.set_facecolor("white")
    bottom, top = legend_h / H, 1.0 - title_h / H
    pw = pin / W
    x0 = 0.5 * (1.0 - pw * k)
    for i, (label, view) in enumerate(resolved):
        rect = (x0 + i * pw + 0.005, bottom, pw - 0.01, top - bottom)
        if planar:
            _draw_2d(fig, rect, obj, regions, grasp, colours, marker_scale)
        else:
            _draw_3d(fig, rect, obj, regions, grasp, colours, view, label, marker_scale)
    fig.legend(handles=_legend_handles(obj, result, regions, grasp, colours, planar), loc="lower center",
               ncol=ncol, fontsize=8.5, frameon=False, bbox_to_anchor=(0.5, 0.0), borderaxespad=0.3,
               handletextpad=0.5, columnspacing=1.5)
    _add_title(fig, title if title is not None else _default_title(obj, conds, regions), W, H, title_h, legend_h)
    return fig


def _legend_handles(obj, result, regions, grasp, colours, planar) -> list:
    """One legend entry per region (seed, size, area, radius), plus the hidden-seed marker in 3-D."""
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    if (grasp >= 0).all():
        areas, radii = region_measures(obj, result)
        resolved = region_resolved(obj, regions_as_masks(obj, regions), grasp)
    else:   # no seeds: no radii, and nothing tells whether a region is resolved
        areas, radii = region_areas(obj, regions_as_masks(obj, regions)), np.full(len(regions), np.nan)
        resolved = np.ones(len(regions), bool)
    unit, k_len = display_units(obj)
    handles = []
    for n, r in enumerate(regions):
        seed = f"seed {int(grasp[n])}, " if grasp[n] >= 0 else ""
        size = (f"{_measure(areas[n] * k_len ** 2, unit + '²' if unit else 'units²')}, "
                f"radius {_measure(radii[n] * k_len, unit or 'units')}") if resolved[n] else \
            "not resolved at this resolution (refine)"
        handles.append(Patch(facecolor=colours[n], edgecolor="black",
                             label=f"finger {n + 1}: {seed}{len(r)} vertices, {size}"))
    if not planar:
        handles.append(Line2D([], [], marker="o", ls="none", mfc="none", mec="0.3", ms=9,
                              label="seed hidden in this view"))
    return handles


def _add_title(fig, text, W, H, title_h, legend_h) -> None:
    """The figure title, wrapped to the figure's width; a wrapped title makes the figure taller
    and moves the panels down (``W``, ``H``, ``title_h``, ``legend_h`` in inches)."""
    lines = textwrap.wrap(text, width=max(20, int(W * 10.5))) or [""]
    if len(lines) > 1:
        H += 0.2 * (len(lines) - 1)
        fig.set_size_inches(W, H)
        top = 1.0 - (title_h + 0.2 * (len(lines) - 1)) / H
        bottom = legend_h / H
        for ax in fig.axes:
            x, _, w, _ = ax.get_position().bounds
            ax.set_position((x, bottom, w, top - bottom))
    fig.suptitle("\n".join(lines), fontsize=11, y=1.0 - 0.12 / H, va="top")


def _measure(x: float, unit: str) -> str:
    if not np.isfinite(x):
        return "whole body" if x == np.inf else "n/a"
    return f"{x:.3g} {unit}"


def render_png(obj, result, path: Union[str, os.PathLike], views: Union[str, Sequence] = "regions",
               dpi: int = 110, title: Optional[str] = None, panel_inches: float = 4.0,
               colours: Optional[Sequence[str]] = None, marker_scale: float = 1.0) -> str:
    """Write a PNG of the regions of ``result`` on ``obj``; headless (Agg), pyplot untouched.

    Args:
      obj: the GraspObject the result was computed on.
      result: an ICRResult, its ``to_json()`` dict, or anything with ``regions`` and ``grasp``.
      path: the PNG file (parent directories are created).
      views: ``"regions"`` (default: one view per finger, looking at its region along the
        region's mean outward normal, :func:`region_views`, so that no region hides), or camera
        views side by side: names from :data:`VIEWS` ("front", "back", "side", "left", "top",
        "bottom", "iso") or (elevation, azimuth) pairs in degrees.  Ignored for planar objects
        (one 2-D panel).  The legend gives each region's size, area and radius (the distance
        along the surface from the seed to the region's border), in mm and mm² for a mesh in
        metres (:func:`icr_jax.analysis.display_units`).
      dpi: resolution; the image is ``panel_inches * len(views) * dpi`` pixels wide.
      title: figure title (default: model, contact, TWS, test and number of ICR points).
      panel_inches: width and height of one view.
      colours: one matplotlib colour per region (default: a colour-blind friendly palette).
      marker_scale: multiplies marker sizes.

    Each region's faces (all three vertices in the region) are painted in its colour (the first
    region's colour where regions overlap), and its vertices on no such face are dotted; seeds
    are large black-rimmed dots, drawn hollow and dashed when the
    surface hides them in that view.  Returns the path written.
    """
    fig = render_figure(obj, result, views=views, title=title, panel_inches=panel_inches,
                        colours=colours, marker_scale=marker_scale)
    path = os.fspath(path)
    parent = os.path.dirname(os.path.abspath(path))
    os.makedirs(parent, exist_ok=True)
    fig.savefig(path, dpi=dpi, format="png", facecolor="white")
    return path


def plotly_figure(obj, result, colours: Optional[Sequence[str]] = None, title: Optional[str] = None):
    """An interactive ``plotly.graph_objects.Figure`` of the regions (needs plotly)."""
    try:
        import plotly.graph_objects as go
    except ImportError:
        raise ImportError("icr_jax.plot.show needs plotly for interactive 3-D views: "
                          "pip install plotly  (or pip install \"icr-jax[plot]\"); "
                          "icr_jax.plot.render_png works without it") from None
    regions, grasp, conds = _unpack(result)
    _check_ids(obj, regions, grasp)
    colours = list(colours) if colours is not None else region_colours(len(regions))
    P = obj.points
    fig = go.Figure()
    if obj.dim == 2:
        E = np.asarray(obj.faces)
        xs, ys = [], []
        for a, b in E:
            xs += [P[a, 0], P[b, 0], None]
            ys += [P[a, 1], P[b, 1], None]
        fig.add_trace(go.Scatter(x=xs, y=ys, mode="lines", line=dict(color="grey"), name=obj.name or "object"))
        for n, r in enumerate(regions):
            fig.add_trace(go.Scatter(x=P[r, 0], y=P[r, 1], mode="markers", marker=dict(color=colours[n], size=6),
                                     name=f"finger {n + 1}: {len(r)} vertices"))
        fig.add_trace(go.Scatter(x=P[grasp, 0], y=P[grasp, 1], mode="markers", name="seeds",
                                 marker=dict(color=colours[:len(grasp)], size=14, line=dict(color="black", width=2))))
        fig.update_yaxes(scaleanchor="x", scaleratio=1)
    else:
        F = np.asarray(obj.faces)
        lab = _face_labels(F, regions, obj.num_points)
        fc = np.array(["#cfcfd4"] * len(F), dtype=object)
        for n, c in enumerate(colours[:len(regions)]):
            fc[lab == n] = c
        fig.add_trace(go.Mesh3d(x=P[:, 0], y=P[:, 1], z=P[:, 2], i=F[:, 0], j=F[:, 1], k=F[:, 2],
                                facecolor=list(fc), flatshading=True, name=obj.name or "mesh",
                                lighting=dict(ambient=0.45, diffuse=0.8, specular=0.1), hoverinfo="skip"))
        for n, r in enumerate(regions):
            fig.add_trace(go.Scatter3d(x=P[r, 0], y=P[r, 1], z=P[r, 2], mode="markers",
                                       marker=dict(color=colours[n], size=3),
                                       name=f"finger {n + 1}: {len(r)} vertices", text=[f"vertex {v}" for v in r]))
        fig.add_trace(go.Scatter3d(x=P[grasp, 0], y=P[grasp, 1], z=P[grasp, 2], mode="markers", name="seeds",
                                   text=[f"finger {n + 1}: seed {g}" for n, g in enumerate(grasp)],
                                   marker=dict(color=colours[:len(grasp)], size=9, line=dict(color="black", width=2))))
        fig.update_layout(scene=dict(aspectmode="data", xaxis_visible=False, yaxis_visible=False,
                                     zaxis_visible=False))
    fig.update_layout(title=title if title is not None else _default_title(obj, conds, regions),
                      margin=dict(l=0, r=0, t=40, b=0), legend=dict(itemsizing="constant"))
    return fig


def show(obj, result, colours: Optional[Sequence[str]] = None, title: Optional[str] = None):
    """Interactive 3-D view (rotate, zoom, hover for vertex ids) in Jupyter; needs plotly.

    Raises ImportError with install instructions when plotly is missing.  Returns None (the
    figure is displayed); use :func:`plotly_figure` to get the figure object itself.
    """
    plotly_figure(obj, result, colours=colours, title=title).show()
