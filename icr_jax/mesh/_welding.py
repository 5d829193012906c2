"""Mesh stage, welding: one surface vertex per position, clean faces, the file <-> object id maps.

A file's vertex list is not always its surface: seams (UV or sharp-edge splits in PLY, OFF,
GLB exports) repeat a position, an STL file repeats every corner, convex-decomposition files
carry vertices no face uses.  :func:`weld` turns such a list into the surface:

- file vertices whose coordinates are exactly equal always become one object vertex; so do
  vertices closer than the tolerance of :func:`weld_tolerance`: ``WELD_TOL`` times the
  diagonal of the mesh's bounding box, or ``FLOAT32_ULPS`` float32 spacings (ULPs) at the
  largest |coordinate|, whichever is larger (the groups are the connected components of the
  "closer than the tolerance" relation, so they may chain).  The float32 floor is there
  because STL, and most PLY and glTF files, store float32: a corner written twice through
  different roundings lands 1 ULP or so apart, which on a 10 cm object is 1.7e-8 of the
  diagonal (above ``WELD_TOL``), and on an object placed far from its file origin many times
  more; without the floor such a mesh loads as several bodies split along seams;
- faces that then repeat a vertex, faces of zero area (|cross product| at most
  ``AREA_TOL`` x diagonal^2) and repeated faces (the same three vertices in any order; the
  first is kept) are removed;
- vertices no remaining face uses are dropped.

Object ids follow the file's order: object vertex s is the group whose smallest file id is
the s-th smallest such id, and takes that file vertex's coordinates exactly.  A clean file
(no coincident positions, no unreferenced vertices, no degenerate or repeated faces) keeps
every id and every coordinate.  Time: one sort of the corners plus a k-d tree query of the
distinct positions, O(V log V).
"""
from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

__all__ = ["WELD_TOL", "FLOAT32_ULPS", "AREA_TOL", "Welded", "weld", "weld_tolerance", "report",
           "unwelded", "coincident"]

WELD_TOL = 1e-8    # relative to the bounding-box diagonal
# float32 spacings at the largest |coordinate| that always weld: a corner rounded differently
# by up to 2 ULPs in each of its 3 coordinates lies within 2 sqrt(3) = 3.5 ULPs; 4 ULPs is still
# 2.4e-7 to 4.8e-7 of the coordinate magnitude, below any edge that is more than float32 noise
FLOAT32_ULPS = 4
AREA_TOL = 1e-14   # |cross| relative to diagonal^2


class Welded(NamedTuple):
    """The welded surface.

    Attributes:
      points: (S, 3) float64 object vertex positions (file coordinates of each group's first vertex).
      faces: (F', 3) int64 object faces.
      face_index: (F',) int64 the file face behind each object face.
      file_map: (V,) int64 object id of each file vertex, -1 where dropped (unreferenced).
      file_ids: (S,) int64 the smallest file id behind each object vertex.
      merged: file vertices that joined another one (V - S - dropped).
      dropped_vertices, repeated_vertex_faces, zero_area_faces, duplicate_faces: counts.
      tol: the welding distance used (file units; :func:`weld_tolerance`), 0.0 for :func:`unwelded`.
      tol_rule: which bound gave ``tol``: "diagonal", "float32" or "" (:func:`unwelded`).
    """

    points: np.ndarray
    faces: np.ndarray
    face_index: np.ndarray
    file_map: np.ndarray
    file_ids: np.ndarray
    merged: int
    dropped_vertices: int
    repeated_vertex_faces: int
    zero_area_faces: int
    duplicate_faces: int
    tol: float = 0.0
    tol_rule: str = ""

    @property
    def changed(self) -> bool:
        return bool(self.merged or self.dropped_vertices or self.repeated_vertex_faces
                    or self.zero_area_faces or self.duplicate_faces)


def _exact_groups(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Groups of exactly equal coordinates (-0.0 == 0.0): (V,) labels numbered by each group's
    smallest member, and (G,) that member.

    One sort of a 64-bit hash of the coordinates' bits, then neighbouring rows are compared in
    full; should two different positions share a hash (never seen), a lexicographic sort of the
    coordinates decides instead.
    """
    p = np.ascontiguousarray(points + 0.0)   # + 0.0 turns -0.0 into 0.0
    u = p.view(np.uint64)
    h = u[:, 0] * np.uint64(0x9E3779B97F4A7C15)
    for k, c in enumerate((0xC2B2AE3D27D4EB4F, 0x165667B19E3779F9)[: p.shape[1] - 1]):
        h = (h ^ (h >> np.uint64(29))) + u[:, k + 1] * np.uint64(c)
    order = np.argsort(h, kind="stable")
    hs, q = h[order], p[order]
    same_h = hs[1:] == hs[:-1]
    same_p = (q[1:] == q[:-1]).all(axis=1)
    if (same_h & ~same_p).any():     # a hash collision: sort by the coordinates themselves
        order = np.lexsort(p.T[::-1])
        q = p[order]
        same_p = (q[1:] == q[:-1]).all(axis=1)
    new = np.ones(len(q), bool)
    new[1:] = ~same_p
    lab_sorted = np.cumsum(new) - 1
    first = order[new]                # stable sorts: the first of a run is its smallest id
    rank = np.empty(len(first), np.int64)
    rank[np.argsort(first, kind="stable")] = np.arange(len(first))
    lab = np.empty(len(q), np.int64)
    lab[order] = rank[lab_sorted]
    return lab, np.sort(first)


def _near_groups(points: np.ndarray, tol: float) -> np.ndarray:
    """(V,) component label of the relation "closer than tol" (labels 0..G-1)."""
    from scipy.spatial import cKDTree

    n = len(points)
    if tol <= 0 or n < 2:
        return np.arange(n)
    pairs = cKDTree(points).query_pairs(tol, output_type="ndarray")
    if not len(pairs):
        return np.arange(n)
    g = coo_matrix((np.ones(len(pairs), np.int8), (pairs[:, 0], pairs[:, 1])), shape=(n, n))
    return connected_components(g, directed=False)[1]


def _first_order(labels: np.ndarray, count: int) -> tuple[np.ndarray, np.ndarray]:
    """Relabel groups by their smallest member: (new label of every member, smallest member of every group)."""
    first = np.full(count, np.iinfo(np.int64).max, np.int64)
    np.minimum.at(first, labels, np.arange(len(labels)))
    order = np.argsort(first, kind="stable")
    rank = np.empty(count, np.int64)
    rank[order] = np.arange(count)
    return rank[labels], first[order]


def weld_tolerance(points: np.ndarray, tol: float = WELD_TOL) -> tuple[float, str, float]:
    """The welding distance of a vertex list (V, 3): (distance, rule, diagonal), file units.

    distance = max(tol x bounding-box diagonal, FLOAT32_ULPS x the float32 spacing at the
    largest |coordinate|); rule names the larger ("diagonal" or "float32").  The spacing is
    2^(e - 24) for a magnitude m = f 2^e, 0.5 <= f < 1 (np.spacing(np.float32(m)) for normal
    float32 magnitudes, and defined beyond float32's range).
    """
    if not len(points):
        return 0.0, "diagonal", 0.0
    diag = float(np.linalg.norm(points.max(axis=0) - points.min(axis=0)))
    m = float(np.abs(points).max())
    ulp = math.ldexp(1.0, math.frexp(m)[1] - 24) if m > 0 else 0.0
    rel, floor = tol * diag, FLOAT32_ULPS * ulp
    return (floor, "float32", diag) if floor > rel else (rel, "diagonal", diag)


def weld(points: np.ndarray, faces: np.ndarray, tol: float = WELD_TOL) -> Welded:
    """Weld a vertex list (V, 3) with faces (F, 3) (ids already checked in 0..V-1) into a surface.

    ``tol`` is relative to the bounding-box diagonal; the distance used is
    :func:`weld_tolerance`'s (never below the float32 floor) and is returned as ``Welded.tol``.
    """
    V = len(points)
    faces = np.asarray(faces, np.int64)
    dist, rule, diag = weld_tolerance(points, tol)
    used = np.zeros(V, bool)
    used[faces.ravel()] = True
    # exact groups first (cheap, and they hold seams and soups); the tolerance then joins
    # the distinct positions that are merely close
    used_ids = np.flatnonzero(used)
    ex, rep = _exact_groups(points[used_ids])           # labels follow the groups' first members
    near = _near_groups(points[used_ids[rep]], dist)
    if (near == np.arange(len(near))).all():           # nothing merely close: the exact groups stand
        obj_of_used, first_used, n_groups = ex, rep, len(rep)
    else:
        n_groups = int(near.max()) + 1
        obj_of_used, first_used = _first_order(near[ex], n_groups)
    vmap = np.full(V, -1, np.int64)
    vmap[used_ids] = obj_of_used
    f = vmap[faces]
    keep = (f[:, 0] != f[:, 1]) & (f[:, 1] != f[:, 2]) & (f[:, 0] != f[:, 2])
    n_rep = int((~keep).sum())
    file_ids0 = used_ids[first_used]
    P = points[file_ids0]
    a, b, c = P[f[:, 0]], P[f[:, 1]], P[f[:, 2]]
    cross = np.linalg.norm(np.cross(b - a, c - a), axis=1)
    zero = keep & ~(cross > AREA_TOL * diag * diag)   # (a NaN never occurs: coordinates are finite)
    keep &= ~zero
    idx = np.flatnonzero(keep)
    s = np.ascontiguousarray(np.sort(f[idx], axis=1))
    order = np.lexsort(s.T[::-1])
    q = s[order]
    uniq = np.ones(len(idx), bool)
    # among equal rows the stable sort keeps file order: the first of each run is kept
    uniq[order[1:]] = (q[1:] != q[:-1]).any(axis=1)
    n_dup = int(len(idx) - uniq.sum())
    idx = idx[uniq]
    f = f[idx]
    # vertices left without a face (their faces were all removed) are dropped too
    alive = np.zeros(n_groups, bool)
    alive[f.ravel()] = True
    renum = np.cumsum(alive) - 1
    f = renum[f]
    file_map = np.where(vmap >= 0, np.where(alive[np.maximum(vmap, 0)], renum[np.maximum(vmap, 0)], -1), -1)
    return Welded(points=P[alive], faces=f, face_index=idx, file_map=file_map, file_ids=file_ids0[alive],
                  merged=int(used.sum()) - n_groups, dropped_vertices=int((file_map < 0).sum()),
                  repeated_vertex_faces=n_rep, zero_area_faces=int(zero.sum()), duplicate_faces=n_dup,
                  tol=dist, tol_rule=rule)


def report(w: Welded, V: int) -> list:
    """What :func:`weld` changed in a list of V file vertices: sentences (empty if nothing)."""
    out = []
    if w.merged:
        why = (f"{WELD_TOL:g} x bounding-box diagonal" if w.tol_rule == "diagonal" else
               f"{FLOAT32_ULPS} float32 ULPs at the largest |coordinate|, above "
               f"{WELD_TOL:g} x bounding-box diagonal")
        out.append(f"{w.merged} of {V} file vertices welded into others at the same position "
                   f"(tolerance {w.tol:.3g} file units: {why})")
    n_unref = int(w.dropped_vertices)
    if n_unref:
        out.append(f"{n_unref} file vertices dropped (no face uses them)")
    for count, what in ((w.repeated_vertex_faces, "that repeat a vertex after welding"),
                        (w.zero_area_faces, "of zero area"), (w.duplicate_faces, "repeated")):
        if count:
            out.append(f"{count} faces {what} removed")
    return out


def unwelded(points: np.ndarray, faces: np.ndarray) -> Welded:
    """The vertex list as it is (the strict ``normals="file"`` path): identity maps, nothing removed."""
    V = len(points)
    ids = np.arange(V, dtype=np.int64)
    faces = np.asarray(faces, np.int64)
    return Welded(points, faces, np.arange(len(faces), dtype=np.int64), ids, ids, 0, 0, 0, 0, 0)


def coincident(points: np.ndarray) -> int:
    """How many vertices share their exact position with an earlier one."""
    if not len(points):
        return 0
    return int(len(points) - len(_exact_groups(points)[1]))
