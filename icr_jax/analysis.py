"""Measures on computed regions: region centres, the uncertainty grasp index, vertex snapping.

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

from .errors import InvalidOptionError

__all__ = ["region_centres", "region_medoid", "uncertainty_grasp_index", "snap_to_vertex"]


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
    Units: the mesh's length unit (metres for the bundled cup).  Raises ValueError if a
    region is empty.
    """
    regions, grasp = _unpack(result)
    centres = region_centres(obj, result)
    if (centres < 0).any():
        raise InvalidOptionError("the uncertainty grasp index needs non-empty regions (is the result's status OK?)")
    d = np.linalg.norm(obj.points[grasp] - obj.points[centres], axis=1)
    return float(d.sum())


def _tree(obj):
    tree = obj.__dict__.get("_kdtree")
    if tree is None:
        from scipy.spatial import cKDTree

        tree = cKDTree(obj.points)
        object.__setattr__(obj, "_kdtree", tree)
    return tree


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
    _, idx = _tree(obj).query(x, k=1)
    idx = np.asarray(idx, dtype=np.int64)
    # exact ties: cKDTree may return any of the equidistant ids; make it the smallest
    d = np.linalg.norm(obj.points[idx] - x, axis=1)
    near = _tree(obj).query_ball_point(x, d * (1 + 1e-12) + 1e-300)
    idx = np.array([min(c) if len(c) else i for c, i in zip(near, idx)], dtype=np.int64)
    return int(idx[0]) if single else idx
