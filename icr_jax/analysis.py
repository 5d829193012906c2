"""Measures on computed regions: areas, radii, centres, the uncertainty grasp index, snapping.

Every function takes the :class:`~icr_jax.mesh.GraspObject` the regions were computed on and
either an :class:`~icr_jax.result.ICRResult`, its ``to_json()`` dict, or anything with
``regions`` and ``grasp``.  Distances are Euclidean, in the mesh's own length unit (metres
for the bundled cup).
"""
from __future__ import annotations

from typing import Optional, Union

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components, shortest_path

from icr_jax.errors import InvalidOptionError

__all__ = ["vertex_areas", "region_areas", "region_radii", "region_resolved", "RESOLVED_RINGS", "region_measures", "display_units", "regions_as_masks",
           "file_regions", "region_centres", "region_medoid", "uncertainty_grasp_index", "snap_to_vertex"]


def _unpack(result):
    if isinstance(result, dict):
        regions = result["regions"]
        grasp = result.get("grasp", (result.get("conditions") or {}).get("grasp"))
    else:
        regions, grasp = result.regions, getattr(result, "grasp", None)
    regions = [np.asarray(r, dtype=np.int64).reshape(-1) for r in regions]
    if grasp is None:
        raise InvalidOptionError("the result carries no grasp (seed ids)")
    grasp = np.asarray(grasp, dtype=np.int64).reshape(-1)
    if len(grasp) != len(regions):
        raise InvalidOptionError(f"{len(regions)} regions but a grasp of {len(grasp)} ids")
    return regions, grasp


def _region_graph(obj, ids: np.ndarray):
    """Sparse (k, k) graph of the mesh edges between the vertices ``ids``, Euclidean weights."""
    S = obj.num_points
    local = np.full(S, -1, np.int64)
    local[ids] = np.arange(len(ids))
    deg = np.diff(obj.indptr)
    src = np.repeat(np.arange(S), deg)
    dst = np.asarray(obj.indices, dtype=np.int64)
    keep = (local[src] >= 0) & (local[dst] >= 0)
    a, b = src[keep], dst[keep]
    w = np.linalg.norm(obj.points[a] - obj.points[b], axis=1)
    # coincident vertices (zero-length edges) must stay connected: a stored 0 is "no edge"
    w = np.maximum(w, np.finfo(float).tiny)
    k = len(ids)
    return coo_matrix((w, (local[a], local[b])), shape=(k, k)).tocsr()


def vertex_areas(obj) -> np.ndarray:
    """(S,) each vertex's share of the surface: one third of the area of every face it is on.

    Units: the mesh's length unit squared.  The shares add up to the surface area.  For a planar
    object (ring edges) the share is half of each adjacent edge's length (length units).
    """
    f = np.asarray(obj.faces, dtype=np.int64)
    p = obj.points[f]
    if f.shape[1] == 3:
        a = 0.5 * np.linalg.norm(np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]), axis=1)
    else:
        a = np.linalg.norm(p[:, 1] - p[:, 0], axis=1)
    k = f.shape[1]
    return np.bincount(f.ravel(), weights=np.repeat(a / k, k), minlength=obj.num_points)


def region_areas(obj, masks, areas: Optional[np.ndarray] = None) -> np.ndarray:
    """(..., N) surface area of every region: the sum of its vertices' :func:`vertex_areas`.

    Args:
      masks: (..., N, S) bool region masks (e.g. ``ICRResult.masks`` (N, S) or
        ``BatchResult.masks`` (B, N, S)).
      areas: (S,) precomputed vertex areas (default: computed here).
    Units: the mesh's length unit squared.  An empty region has area 0.
    """
    m = np.asarray(masks, dtype=bool)
    a = vertex_areas(obj) if areas is None else np.asarray(areas, dtype=np.float64)
    return (m.reshape(-1, m.shape[-1]).astype(np.float64) @ a).reshape(m.shape[:-1])


#: a region is *resolved* when some vertex of it lies this many edge rings deep inside it
RESOLVED_RINGS = 2


def region_resolved(obj, masks, seeds) -> np.ndarray:
    """(..., N) bool: whether each region is resolved at the mesh's spacing: it holds its seed,
    and some vertex of it together with every vertex within :data:`RESOLVED_RINGS` (2) edges.

    A region thinner than that (the seed alone, a few vertices beside it, a line of vertices
    along a crease) is a fact about the mesh's spacing more than about the grasp: its area and
    radius are not physical figures, and refining (``icr.refine``, ``resolution=``) is what tells
    how large it really is.  The deep vertex need not be the seed: a seed near its region's
    edge is reported as such by a small radius, not by this flag.

    Args:
      masks: (..., N, S) bool region masks; seeds: (..., N) seed vertex ids.
    """
    m = np.asarray(masks, dtype=bool)
    shape, S = m.shape[:-1], m.shape[-1]
    m = m.reshape(-1, S)
    seeds = np.asarray(seeds, dtype=np.int64).reshape(-1)
    if seeds.shape != (m.shape[0],):
        raise InvalidOptionError(f"seeds must have shape {shape}, got {np.shape(seeds)}")
    T = obj.nbr_table
    inner = np.hstack([m, np.ones((m.shape[0], 1), bool)])               # the sentinel S counts as inside
    for _ in range(RESOLVED_RINGS):                                      # erode: keep vertices whose ring is in
        prob, vert = np.nonzero(inner[:, :S])
        keep = inner[prob[:, None], T[vert]].all(axis=1)
        nxt = np.zeros_like(inner)
        nxt[:, S] = True
        nxt[prob[keep], vert[keep]] = True
        inner = nxt
    has_seed = m[np.arange(len(seeds)), np.clip(seeds, 0, S - 1)] & (seeds >= 0) & (seeds < S)
    return (has_seed & inner[:, :S].any(axis=1)).reshape(shape)


def region_radii(obj, masks, seeds) -> np.ndarray:
    """(..., N) how far each finger may miss in every direction: the distance from the seed to
    the region's boundary, along the mesh edges (Euclidean edge lengths).

    The boundary is taken halfway along each edge from a region vertex to a vertex outside
    (where the area of :func:`region_areas` ends too): the radius is the minimum over such
    edges (u inside, v outside) of the shortest in-region path seed -> u plus |u v| / 2.  It
    does not grow with the edge length (a vertex-to-vertex figure would: it counts a whole
    edge beyond the last tested vertex).  All regions are solved by one multi-source Dijkstra
    on a block-diagonal graph: each region's own edges plus one sink per region joined to its
    boundary vertices.
    ``inf`` where the region covers the seed's whole body (no vertex outside is reachable),
    ``nan`` where the region is empty (status not OK) or does not hold its seed.

    Args:
      masks: (..., N, S) bool region masks; seeds: (..., N) seed vertex ids.
    Units: the mesh's length unit.
    """
    from scipy.sparse.csgraph import dijkstra

    m = np.asarray(masks, dtype=bool)
    shape = m.shape[:-1]
    S = m.shape[-1]
    m = m.reshape(-1, S)
    seeds = np.asarray(seeds, dtype=np.int64).reshape(-1)
    P = m.shape[0]
    if seeds.shape != (P,):
        raise InvalidOptionError(f"seeds must have shape {shape}, got {np.shape(seeds)}")
    prob, vert = np.nonzero(m)                 # region vertices, sorted by (problem, vertex)
    T = len(prob)
    key = prob * S + vert
    deg = np.diff(obj.indptr)[vert]
    src = np.repeat(np.arange(T), deg)
    starts = np.repeat(obj.indptr[vert], deg)
    nbr = np.asarray(obj.indices, dtype=np.int64)[starts + np.arange(len(src)) - np.repeat(np.cumsum(deg) - deg, deg)]
    w = np.maximum(np.linalg.norm(obj.points[vert[src]] - obj.points[nbr], axis=1), np.finfo(float).tiny)
    k2 = prob[src] * S + nbr
    pos = np.minimum(np.searchsorted(key, k2), max(T - 1, 0))
    inside = (key[pos] == k2) if T else np.zeros(0, bool)
    dst = np.where(inside, pos, T + prob[src])  # outside neighbours all lead to the region's sink
    w = np.where(inside, w, 0.5 * w)            # ... halfway: the boundary's place
    order = np.lexsort((w, dst, src))           # the shortest of parallel edges first
    src, dst, w = src[order], dst[order], w[order]
    first = np.ones(len(src), bool)
    first[1:] = (src[1:] != src[:-1]) | (dst[1:] != dst[:-1])
    G = coo_matrix((w[first], (src[first], dst[first])), shape=(T + P, T + P)).tocsr()
    spos = np.minimum(np.searchsorted(key, np.arange(P) * S + seeds), max(T - 1, 0))
    has = (key[spos] == np.arange(P) * S + seeds) if T else np.zeros(P, bool)
    out = np.full(P, np.nan)
    if has.any():
        d = dijkstra(G, directed=False, indices=spos[has], min_only=True)
        out[has] = d[T + np.flatnonzero(has)]
    return out.reshape(shape)


def regions_as_masks(obj, regions) -> np.ndarray:
    """(N, S) bool masks of N regions given as vertex id lists."""
    m = np.zeros((len(regions), obj.num_points), bool)
    for n, r in enumerate(regions):
        m[n, np.asarray(r, dtype=np.int64).reshape(-1)] = True
    return m


def region_measures(obj, result) -> tuple[np.ndarray, np.ndarray]:
    """((N,) areas, (N,) radii) of a result: its own ``areas`` / ``radii`` when it has them
    (ICRResult, or its to_json dict), else computed from its regions and grasp; nan where a
    region is not resolved (:func:`region_resolved`)."""
    get = result.get if isinstance(result, dict) else (lambda k: getattr(result, k, None))
    areas, radii = get("areas"), get("radii")
    if areas is not None and radii is not None:
        f = lambda xs: np.array([np.nan if x is None else float(x) for x in xs])  # noqa: E731
        return f(areas), f(radii)
    regions, grasp = _unpack(result)
    m = regions_as_masks(obj, regions)
    ok = region_resolved(obj, m, grasp)
    return np.where(ok, region_areas(obj, m), np.nan), np.where(ok, region_radii(obj, m, grasp), np.nan)


def display_units(obj) -> tuple[str, float]:
    """(unit label, factor) to show lengths in: ``("mm", 1000.0)`` when the mesh looks like it is
    in metres (bounding-box diagonal at most 3: a graspable object), else ``("", 1.0)`` (the
    mesh's own unit, whatever it is)."""
    P = obj.points
    diag = float(np.linalg.norm(P.max(axis=0) - P.min(axis=0))) if len(P) else 0.0
    return ("mm", 1000.0) if 0 < diag <= 3.0 else ("", 1.0)


def file_regions(obj, regions) -> list:
    """Regions in the file's numbering: every file vertex welded into a region vertex, sorted."""
    out = []
    for r in regions:
        r = np.asarray(r, dtype=np.int64).reshape(-1)
        if obj.welded:
            sel = np.zeros(obj.num_points, bool)
            sel[r] = True
            fm = obj.file_map
            out.append(np.flatnonzero((fm >= 0) & sel[np.maximum(fm, 0)]))
        else:
            out.append(np.sort(r))
    return out


def region_medoid(obj, region, seed: Optional[int] = None) -> int:
    """The geodesic medoid of one region: the vertex with the smallest sum of shortest-path
    distances to the region's other vertices.

    Paths run only along mesh edges between vertices of the region, with Euclidean edge
    lengths (all-pairs Dijkstra, ``scipy.sparse.csgraph.shortest_path``).  If the region is
    not connected (``explore="all"``), only the component that contains ``seed`` is used (the
    largest component if ``seed`` is None or not in the region).  Ties go to the smallest id.
    Returns -1 for an empty region.
    """
    ids = np.unique(np.asarray(region, dtype=np.int64).reshape(-1))
    if ids.size == 0:
        return -1
    if ids[0] < 0 or ids[-1] >= obj.num_points:
        raise InvalidOptionError(f"region holds vertex ids outside 0..{obj.num_points - 1}")
    if ids.size == 1:
        return int(ids[0])
    G = _region_graph(obj, ids)
    ncomp, lab = connected_components(G, directed=False)
    if ncomp > 1:
        pos = np.searchsorted(ids, seed) if seed is not None else -1
        if seed is not None and pos < ids.size and ids[pos] == seed:
            c = lab[pos]
        else:
            c = int(np.argmax(np.bincount(lab)))
        sel = np.flatnonzero(lab == c)
        ids = ids[sel]
        G = G[sel][:, sel]
    D = shortest_path(G, method="D", directed=False)
    total = D.sum(axis=1)
    return int(ids[int(np.argmin(total))])  # argmin takes the first, ids are ascending


def region_centres(obj, result) -> np.ndarray:
    """(N,) vertex ids: the geodesic medoid of every region (see :func:`region_medoid`).

    For each finger n the medoid is taken over region n's own mesh edges, Euclidean edge
    lengths, by all-pairs Dijkstra inside the region.  A region that is not connected (as
    ``explore="all"`` can give) contributes only its component containing the seed
    ``grasp[n]``.  An empty region (a result whose status is not OK) gives -1.
    """
    regions, grasp = _unpack(result)
    return np.array([region_medoid(obj, r, int(g)) for r, g in zip(regions, grasp)], dtype=np.int64)


def uncertainty_grasp_index(obj, result) -> float:
    """Kim et al.'s uncertainty grasp index of a grasp with its regions.

    The sum over fingers of the Euclidean distance between the finger's grasp point (its
    seed) and its region's centre (:func:`region_centres`).  Small values mean every grasp
    point sits in the middle of its region, so it can move the furthest before it leaves.
    Units: the mesh's length unit (metres for the bundled cup).  Raises InvalidOptionError if
    a region is empty.
    """
    regions, grasp = _unpack(result)
    centres = region_centres(obj, result)
    if (centres < 0).any():
        raise InvalidOptionError("the uncertainty grasp index needs non-empty regions (is the result's status OK?)")
    d = np.linalg.norm(obj.points[grasp] - obj.points[centres], axis=1)
    return float(d.sum())


def snap_to_vertex(obj, xyz, frame: str = "object") -> Union[int, np.ndarray]:
    """Nearest vertex id(s) of point(s) ``xyz``.

    Args:
      obj: the object.
      xyz: one point (D,) or points (K, D), D = ``obj.dim``.
      frame: ``"object"`` (default): coordinates in the frame of ``obj.points``, i.e. relative
        to ``obj.origin`` (the centre of mass for ``load_object(..., center="mass")``);
        ``"file"``: coordinates in the mesh file's own frame (``obj.file_points()``).
    Returns:
      an int for one point, an int64 array (K,) for several.  Ties go to the smallest id.
    """
    if frame not in ("object", "file"):
        raise InvalidOptionError(f"frame must be 'object' or 'file', got {frame!r}")
    x = np.asarray(xyz, dtype=np.float64)
    single = x.ndim == 1
    x = np.atleast_2d(x)
    if x.ndim != 2 or x.shape[1] != obj.dim:
        raise InvalidOptionError(f"points must have shape ({obj.dim},) or (K, {obj.dim}), got {np.shape(xyz)}")
    if not np.all(np.isfinite(x)):
        raise InvalidOptionError("points must be finite")
    if frame == "file":
        x = x - obj.origin
    from scipy.spatial import cKDTree

    tree = cKDTree(obj.points)   # built per call: nothing is cached on the (frozen) object
    _, idx = tree.query(x, k=1)
    idx = np.asarray(idx, dtype=np.int64)
    # exact ties: cKDTree may return any of the equidistant ids; make it the smallest
    d = np.linalg.norm(obj.points[idx] - x, axis=1)
    near = tree.query_ball_point(x, d * (1 + 1e-12) + 1e-300)
    idx = np.array([min(c) if len(c) else i for c, i in zip(near, idx)], dtype=np.int64)
    return int(idx[0]) if single else idx
