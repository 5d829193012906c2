"""Mesh stage, refining: subdivide a coarse mesh until every edge is at most ``max_edge`` long.

Regions are sets of vertices, so on a coarse mesh (a 54-vertex box) they are too coarse to
mean much.  :func:`refine` splits every edge longer than ``max_edge`` at its midpoint and
re-triangulates each face by how many of its edges were split (1: two faces, 2: three, 3:
four), repeating until no edge is too long.  The positions stay on the original faces, so the
centre of mass, lambda and the bodies stay the same.  What the new vertices' normals are is the
*surface model*:

- ``surface="smooth"`` (default): the surface a smooth-shaded asset stands for.  A new vertex
  inside an original face gets the barycentric blend of that face's three *corner normals*,
  renormalised (as smooth shading interpolates them).  A corner normal is the vertex's own
  normal where no crease meets the vertex; on a crease it is the angle-weighted normal of the
  faces on the corner's own side of the crease.  An edge is a *crease* when the inward normals
  of its two faces differ by more than ``crease_angle`` degrees (default
  :data:`CREASE_ANGLE`, 60: above the 45 degree steps of an 8-sided cylinder or a coarse UV
  sphere, which approximate a smooth surface, and below the 90 degree edges of a box, which are
  real edges), or when it has one face or more than two.  A new vertex exactly on an original
  edge blends on each of the edge's faces; on a crease the two sides differ, and it gets their
  normalised mean (the choice a vertex normal makes for an original vertex on a crease).
  The normal field is then continuous away from creases, so the regions, and their areas,
  converge as the edge length goes down.
- ``surface="flat"``: a new vertex inside a face gets that face's normal, one on an original
  edge the mean of its sides' (the angle-weighted normals of the refined surface).  Every
  original edge is then a crease, no region grows across one, and region areas shrink with the
  edge length.

The first pass splits every edge, however short, so that every original edge's midpoint is a
vertex at every resolution, with the same id: S + the edge's rank in (lo, hi) order.

Vertex ids: every existing vertex keeps its id, position and normal, so a grasp given on the
original mesh keeps its meaning; new vertices get the ids S, S+1, ... in the order they are
made.  New vertices have no file id (``file_ids`` -1), and ``file_map`` is unchanged.

Grasp sites (``obj.sites``): the vertices that are the same point of the original surface, with
the same id and normal, at every resolution: the original vertices and the first pass's edge
midpoints, less (``"smooth"``) those on a crease, where a finger's normal is not defined.
Grasp samplers (:func:`icr_jax.search.best_grasp`, the command line) draw fingers from them,
so one seed gives one grasp at every resolution and its regions can be compared.
"""
from __future__ import annotations

import dataclasses
import math
from typing import NamedTuple, Optional, Union

import numpy as np

from icr_jax.errors import InvalidMeshError, InvalidOptionError
from icr_jax.mesh._object import GraspObject, build

__all__ = ["refine", "resolve_resolution", "check_surface", "SURFACES", "CREASE_ANGLE", "AUTO_CELLS", "auto_max_edge"]

SURFACES = ("smooth", "flat")
#: degrees between two faces' normals above which their edge is a crease (module docstring)
CREASE_ANGLE = 60.0
#: the ``"auto"`` resolution cuts the surface into about this many squares of the edge length
#: (max_edge = sqrt(area / AUTO_CELLS)): the same spacing relative to the surface for a ball, a
#: can or a thin bar, about 5 x AUTO_CELLS vertices after refining.  bench/convergence.py
#: measures region areas against it.
AUTO_CELLS = 20000


def _split_once(P, N, F, parent, max_edge, every=False):
    """One pass: (P, N, F, parent, changed).

    ``parent`` (F,): the original face of every face.  ``N``: a new vertex gets the mean of its
    edge's endpoint normals (opposite normals: the first endpoint's), the flat model's reference
    direction.  ``every``: split every edge, whatever its length."""
    e = np.stack([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]], axis=1)          # (F, 3, 2)
    lo, hi = np.minimum(e[..., 0], e[..., 1]), np.maximum(e[..., 0], e[..., 1])
    key = lo * len(P) + hi
    uk, inv = np.unique(key.ravel(), return_inverse=True)
    a, b = uk // len(P), uk % len(P)
    long = np.ones(len(uk), bool) if every else np.linalg.norm(P[a] - P[b], axis=1) > max_edge
    if not long.any():
        return P, N, F, parent, False
    mid_id = np.full(len(uk), -1, np.int64)
    mid_id[long] = len(P) + np.arange(int(long.sum()))
    P = np.vstack([P, 0.5 * (P[a[long]] + P[b[long]])])
    N = np.vstack([N, _unit(N[a[long]] + N[b[long]], N[a[long]])])
    m = mid_id[inv].reshape(-1, 3)                                          # midpoint of edge k of face, or -1
    split = m >= 0
    cnt = split.sum(axis=1)
    out, par = [F[cnt == 0]], [parent[cnt == 0]]
    for r in range(3):   # rotate each face so that its pattern is canonical
        v = np.roll(F, -r, axis=1)
        mm = np.roll(m, -r, axis=1)
        s = np.roll(split, -r, axis=1)
        one = (cnt == 1) & s[:, 0]                                           # edge (v0, v1) split
        out.append(np.stack([v[one, 0], mm[one, 0], v[one, 2]], 1))
        out.append(np.stack([mm[one, 0], v[one, 1], v[one, 2]], 1))
        par += [parent[one]] * 2
        two = (cnt == 2) & ~s[:, 2]                                          # (v0, v1), (v1, v2) split
        out.append(np.stack([mm[two, 0], v[two, 1], mm[two, 1]], 1))
        out.append(np.stack([v[two, 0], mm[two, 0], mm[two, 1]], 1))
        out.append(np.stack([v[two, 0], mm[two, 1], v[two, 2]], 1))
        par += [parent[two]] * 3
    all3 = cnt == 3
    out += [np.stack([F[all3, 0], m[all3, 0], m[all3, 2]], 1), np.stack([m[all3, 0], F[all3, 1], m[all3, 1]], 1),
            np.stack([m[all3, 2], m[all3, 1], F[all3, 2]], 1), np.stack([m[all3, 0], m[all3, 1], m[all3, 2]], 1)]
    par += [parent[all3]] * 4
    return P, N, np.concatenate(out).astype(np.int64), np.concatenate(par), True


def _unit(v, fallback=None):
    """Rows of ``v`` normalised; rows of (near) zero length take ``fallback``'s rows (or stay 0)."""
    ln = np.linalg.norm(v, axis=-1, keepdims=True)
    u = np.divide(v, ln, out=np.zeros_like(v), where=ln > 1e-12)
    return u if fallback is None else np.where(ln > 1e-12, u, fallback)


def _inward_face_normals(P, F, N):
    """(F, 3) unit face normals, each turned to agree with the mean of its corners' normals."""
    fn = _unit(np.cross(P[F[:, 1]] - P[F[:, 0]], P[F[:, 2]] - P[F[:, 0]]))
    sign = np.where(np.einsum("fi,fi->f", fn, N[F].sum(axis=1)) < 0, -1.0, 1.0)
    return fn * sign[:, None]


class _Edges(NamedTuple):
    """The original mesh's edges: ``key`` (E,) sorted ``lo * S + hi`` (the order in which the
    first pass numbers their midpoints), ``smooth`` (E,) bool (two faces, not a crease), and the
    smooth edges' face corners ``f1, k1, f2, k2`` (edge k of face f runs F[f, k] -> F[f, k+1])."""

    key: np.ndarray
    smooth: np.ndarray
    f1: np.ndarray
    k1: np.ndarray
    f2: np.ndarray
    k2: np.ndarray


def _edge_table(P, F, fn, crease_angle) -> _Edges:
    nf, S = len(F), len(P)
    ea, eb = F, np.roll(F, -1, axis=1)
    lo, hi = np.minimum(ea, eb).ravel(), np.maximum(ea, eb).ravel()
    face, k = np.repeat(np.arange(nf), 3), np.tile(np.arange(3), nf)
    order = np.lexsort((face, hi, lo))
    lo, hi, face, k = lo[order], hi[order], face[order], k[order]
    start = np.ones(len(lo), bool)
    start[1:] = (lo[1:] != lo[:-1]) | (hi[1:] != hi[:-1])
    run = np.cumsum(start) - 1
    count = np.bincount(run)[run]
    second = np.flatnonzero(~start & (count == 2))        # a manifold edge: the second of a run of two
    f1, k1, f2, k2 = face[second - 1], k[second - 1], face[second], k[second]
    cos = np.clip(np.einsum("ei,ei->e", fn[f1], fn[f2]), -1.0, 1.0)
    ok = np.degrees(np.arccos(cos)) <= crease_angle
    smooth = np.zeros(int(run[-1]) + 1 if len(run) else 0, bool)
    smooth[run[second[ok]]] = True
    return _Edges(lo[start] * S + hi[start], smooth, f1[ok], k1[ok], f2[ok], k2[ok])


def _corner_normals(P, F, N, fn, edges: _Edges):
    """(F, 3, 3) the corner normals of every original face (module docstring).

    Corners (f, v) and (g, v) are on one side when f and g share a smooth edge at v; the sides
    are the connected components of that relation over the 3F corners.
    """
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    nf = len(F)
    corner = np.arange(3 * nf).reshape(nf, 3)
    f1, k1, f2, k2 = edges.f1, edges.k1, edges.f2, edges.k2
    # the edge joins, at each of its two ends, f1's corner with f2's corner at the same vertex
    same = F[f2, k2] == F[f1, k1]
    src = np.concatenate([corner[f1, k1], corner[f1, (k1 + 1) % 3]])
    dst = np.concatenate([corner[f2, np.where(same, k2, (k2 + 1) % 3)], corner[f2, np.where(same, (k2 + 1) % 3, k2)]])
    g = coo_matrix((np.ones(len(src), np.int8), (src, dst)), shape=(3 * nf, 3 * nf))
    side = connected_components(g, directed=False)[1]
    verts = F.ravel()
    pairs = np.unique(np.stack([verts, side]), axis=1)
    sides_per_vertex = np.bincount(pairs[0], minlength=len(P))
    p = P[F]
    u, w = np.roll(p, -1, axis=1) - p, np.roll(p, -2, axis=1) - p
    cosang = np.einsum("fki,fki->fk", u, w) / np.maximum(
        np.linalg.norm(u, axis=2) * np.linalg.norm(w, axis=2), 1e-300)
    ang = np.arccos(np.clip(cosang, -1.0, 1.0)).ravel()
    acc = np.zeros((3 * nf, 3))
    np.add.at(acc, side, np.repeat(fn, 3, axis=0) * ang[:, None])      # angle-weighted, per side
    side_n = _unit(acc[side], N[verts])
    keep = (sides_per_vertex[verts] == 1)[:, None]                      # no crease at the vertex
    return np.where(keep, N[verts], side_n).reshape(nf, 3, 3)


def _sites(S, F, edges: _Edges, surface) -> np.ndarray:
    """Ids of the vertices on the original surface at every resolution: the original vertices
    and the midpoints the first pass makes (ids S + edge rank), less those on a crease."""
    if surface == "flat":
        return np.arange(S + len(edges.key), dtype=np.int64)
    crease_vertex = np.zeros(S, bool)
    bad = edges.key[~edges.smooth]
    crease_vertex[bad // S] = True
    crease_vertex[bad % S] = True
    return np.concatenate([np.flatnonzero(~crease_vertex), S + np.flatnonzero(edges.smooth)]).astype(np.int64)


def _barycentric(q, tri):
    """(K, 3) barycentric coordinates of points q (K, 3) in triangles tri (K, 3, 3) (their plane)."""
    a, b, c = tri[:, 0], tri[:, 1], tri[:, 2]
    v0, v1, v2 = b - a, c - a, q - a
    d00, d01, d11 = (np.einsum("ki,ki->k", x, y) for x, y in ((v0, v0), (v0, v1), (v1, v1)))
    d20, d21 = np.einsum("ki,ki->k", v2, v0), np.einsum("ki,ki->k", v2, v1)
    den = d00 * d11 - d01 * d01
    den = np.where(den != 0, den, 1.0)
    y = (d11 * d20 - d01 * d21) / den
    z = (d00 * d21 - d01 * d20) / den
    return np.stack([1.0 - y - z, y, z], axis=1)


def _smooth_normals(P, F, parent, P0, F0, N0, fn, edges):
    """(S' - S, 3) the new vertices' normals: each face it is on blends its original face's
    corner normals; the distinct original faces' blends are averaged (they differ on a crease)."""
    S = len(N0)
    cn = _corner_normals(P0, F0, N0, fn, edges)
    vert, par = F.ravel(), np.repeat(parent, 3)
    new = vert >= S
    pairs = np.unique(np.stack([vert[new], par[new]], axis=1), axis=0)     # (vertex, original face)
    bary = _barycentric(P[pairs[:, 0]], P0[F0[pairs[:, 1]]])
    n = _unit(np.einsum("kc,kci->ki", bary, cn[pairs[:, 1]]))
    acc = np.zeros((len(P) - S, 3))
    np.add.at(acc, pairs[:, 0] - S, n)
    first = np.zeros((len(P) - S, 3))
    first[pairs[::-1, 0] - S] = n[::-1]                                      # one side's blend, if they cancel
    return _unit(acc, first)


def _flat_normals(P, F, N0, N_mid):
    """(S' - S, 3) the flat model: angle-weighted normals of the refined surface, turned to agree
    with ``N_mid`` (the mean of each new vertex's parent edge's endpoint normals)."""
    from icr_jax.mesh._normals import angle_weighted_normals

    S = len(N0)
    g = angle_weighted_normals(P, F)[S:]
    sign = np.where(np.einsum("ij,ij->i", g, N_mid) < 0, -1.0, 1.0)
    ok = np.linalg.norm(g, axis=1) > 0.5
    return np.where(ok[:, None], g * sign[:, None], N_mid)


def check_surface(surface) -> None:
    """InvalidOptionError unless ``surface`` is one of :data:`SURFACES`."""
    if surface not in SURFACES:
        raise InvalidOptionError(f"surface must be one of {SURFACES}, got {surface!r}")


def _check_refine_args(obj, max_edge, surface, crease_angle):
    if not isinstance(obj, GraspObject) or obj.dim != 3:
        raise InvalidMeshError("refine needs a 3-D GraspObject (icr.load_object)")
    if not (isinstance(max_edge, (int, float, np.floating, np.integer)) and not isinstance(max_edge, bool)
            and np.isfinite(max_edge) and max_edge > 0):
        raise InvalidOptionError(f"max_edge must be a positive length in the mesh's units, got {max_edge!r}")
    check_surface(surface)
    if not (isinstance(crease_angle, (int, float, np.floating, np.integer)) and not isinstance(crease_angle, bool)
            and 0 <= crease_angle <= 180):
        raise InvalidOptionError(f"crease_angle must be in degrees, 0..180, got {crease_angle!r}")


def refine(obj, max_edge: float, surface: str = "smooth", crease_angle: float = CREASE_ANGLE,
           max_iter: int = 40):
    """A copy of ``obj`` subdivided so that every mesh edge is at most ``max_edge`` long.

    Args:
      obj: a 3-D GraspObject.
      max_edge: the longest edge allowed, in the mesh's length unit (> 0); see
        :func:`resolve_resolution` for the relative form.
      surface: ``"smooth"`` (blended corner normals, creases kept) or ``"flat"`` (each face's
        own normal); see the module docstring.
      crease_angle: degrees (0..180) between two faces' inward normals above which their edge
        stays sharp (``"smooth"`` only).
      max_iter: passes at most (each halves the longest edges).
    Returns:
      a GraspObject with the same origin (kind and point) and normals policy record; existing
      ids, positions and normals unchanged.  ``info["refined"]`` records ``max_edge``,
      ``surface``, ``crease_angle``, ``original_vertices``, ``sites`` and ``added_vertices``;
      ``sites`` holds the grasp sites (module docstring).
    """
    _check_refine_args(obj, max_edge, surface, crease_angle)
    P0, N0, F0 = obj.file_points(), obj.normals, np.asarray(obj.faces, np.int64)
    S = len(P0)
    P, N, F, parent = P0, N0, F0, np.arange(len(F0), dtype=np.int64)
    for it in range(max_iter):
        P, N, F, parent, changed = _split_once(P, N, F, parent, float(max_edge), every=it == 0)
        if not changed:
            break
    else:
        raise InvalidOptionError(f"max_edge={max_edge!r} needs more than {max_iter} halvings of the longest edge")
    fn = _inward_face_normals(P0, F0, N0)
    edges = _edge_table(P0, F0, fn, float(crease_angle))
    new = (_smooth_normals(P, F, parent, P0, F0, N0, fn, edges) if surface == "smooth"
           else _flat_normals(P, F, N0, N[S:]))
    N = np.vstack([N0, new])
    sites = _sites(S, F0, edges, surface)
    info = dict(obj.info, changes=list(obj.info.get("changes", [])),
                refined={"max_edge": float(max_edge), "surface": surface, "crease_angle": float(crease_angle),
                         "original_vertices": S, "sites": int(len(sites)), "added_vertices": int(len(P) - S)})
    out = build(P, N, F, obj.origin.copy(), obj.name, file_map=obj.file_map,
                 file_ids=np.concatenate([obj.file_ids, np.full(len(P) - S, -1, np.int64)]), info=info)
    out.info["center"] = obj.origin_kind
    return dataclasses.replace(out, origin_kind=obj.origin_kind, sites=sites)


def auto_max_edge(obj) -> float:
    """The ``"auto"`` longest edge of ``obj`` (mesh units): sqrt(surface area / AUTO_CELLS)."""
    p = obj.points[np.asarray(obj.faces, np.int64)]
    area = float(0.5 * np.linalg.norm(np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]), axis=1).sum())
    if not area > 0:
        raise InvalidMeshError("resolution='auto' needs a surface of non-zero area")
    return math.sqrt(area / AUTO_CELLS)


def resolve_resolution(obj, resolution: Union[None, str, float]) -> Optional[float]:
    """The longest edge (mesh units) that ``resolution`` asks for on ``obj``, or None.

    ``None`` or ``"none"``: keep the mesh as given.  ``"auto"``: :func:`auto_max_edge`.  A
    positive number: that length, in the mesh's units.
    """
    if resolution is None or (isinstance(resolution, str) and resolution == "none"):
        return None
    if isinstance(resolution, str):
        if resolution != "auto":
            raise InvalidOptionError(f"resolution must be a length, 'auto' or 'none', got {resolution!r}")
        return auto_max_edge(obj)
    if isinstance(resolution, bool) or not isinstance(resolution, (int, float, np.floating, np.integer)) \
            or not math.isfinite(resolution) or resolution <= 0:
        raise InvalidOptionError(f"resolution must be a positive length in the mesh's units, 'auto' or "
                                 f"'none', got {resolution!r}")
    return float(resolution)
