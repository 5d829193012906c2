"""Mesh stage, normals: bodies, orientation, geometric normals and the ``normals=`` policy.

Geometric normals are **angle-weighted**: the normal of vertex s is the sum of the unit
normals of its faces, each weighted by the face's corner angle at s, normalised (Thürmer and
Wüthrich's choice; trimesh's ``vertex_normals`` use the same weights).  They are computed on a
copy moved to the origin and scaled to unit size, so tiny or huge meshes get them too.

Orientation, per body (a connected component of the welded surface):

- a closed body (every edge shared by exactly two faces, wound consistently) is oriented by
  its signed volume: positive means its faces are wound outwards;
- an open body is oriented by the generalized winding number (the solid angle the mesh's
  faces subtend, over 4 pi; closed bodies already turned outwards) at the centroids of up to
  64 of the body's faces, each face's own contribution left out: about +1/2 where the winding
  faces outwards, -1/2 where it faces inwards, near 0 for a surface that encloses nothing.  The area-weighted mean decides when
  its magnitude exceeds ``OPEN_MIN`` (0.05); otherwise the body's orientation cannot be told
  and the winding is taken as outward (the convention of OBJ, STL, PLY and glTF writers) for
  geometric normals, while file normals are kept as the file gives them; either is reported.
"""
from __future__ import annotations

from typing import NamedTuple, Optional

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from .graph import edge_graph

__all__ = ["POLICIES", "angle_weighted_normals", "bodies", "orientation", "Orientation", "surface_centroid",
           "inward_geometry", "face_areas", "choose_normals", "Chosen",
           "all_closed", "centre_of_mass"]

POLICIES = ("auto", "file", "geometry")
OPEN_MIN = 0.05
_SAMPLES = 64


def face_areas(points: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """(F,) triangle areas (units^2)."""
    p = points[faces]
    return 0.5 * np.linalg.norm(np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]), axis=1)


def angle_weighted_normals(points: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """(S, 3) unit vertex normals following the face winding (right-hand rule), angle-weighted.

    A vertex whose weighted sum vanishes gets (0, 0, 0) (the caller reports it).
    """
    c = points.mean(axis=0)
    size = float(np.abs(points - c).max()) or 1.0
    p = ((points - c) / size)[faces]                    # (F, 3 corners, 3)
    fn = np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])
    ln = np.linalg.norm(fn, axis=1, keepdims=True)
    fn = np.divide(fn, ln, out=np.zeros_like(fn), where=ln > 0)
    acc = np.zeros((len(points), 3))
    for k in range(3):
        u = p[:, (k + 1) % 3] - p[:, k]
        v = p[:, (k + 2) % 3] - p[:, k]
        nu, nv = np.linalg.norm(u, axis=1), np.linalg.norm(v, axis=1)
        with np.errstate(invalid="ignore", divide="ignore"):
            cos = np.einsum("ij,ij->i", u, v) / (nu * nv)
        ang = np.arccos(np.clip(np.nan_to_num(cos, nan=1.0), -1.0, 1.0))
        for d in range(3):
            acc[:, d] += np.bincount(faces[:, k], weights=fn[:, d] * ang, minlength=len(points))
    ln = np.linalg.norm(acc, axis=1, keepdims=True)
    return np.divide(acc, ln, out=np.zeros_like(acc), where=ln > 0)


def bodies(indptr: np.ndarray, indices: np.ndarray) -> tuple[int, np.ndarray]:
    """Connected components of the vertex graph: (count, (S,) body label per vertex)."""
    S = len(indptr) - 1
    g = coo_matrix((np.ones(len(indices), np.int8),
                    (np.repeat(np.arange(S), np.diff(indptr)), np.asarray(indices))), shape=(S, S))
    n, lab = connected_components(g, directed=False)
    return int(n), lab.astype(np.int64)


def _closed(faces: np.ndarray) -> bool:
    """Every directed edge appears exactly once and its reverse exactly once."""
    e = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    n = int(faces.max()) + 1
    d = e[:, 0] * n + e[:, 1]
    r = e[:, 1] * n + e[:, 0]
    ds = np.sort(d)
    if (ds[1:] == ds[:-1]).any():
        return False
    return bool(np.array_equal(ds, np.sort(r)))


def _solid_angle_sum(q: np.ndarray, tri: np.ndarray) -> np.ndarray:
    """(K, F) solid angles of triangles tri (F, 3, 3) seen from points q (K, 3) (Van Oosterom-Strackee)."""
    ax, ay, az = (tri[None, :, 0, i] - q[:, i, None] for i in range(3))
    bx, by, bz = (tri[None, :, 1, i] - q[:, i, None] for i in range(3))
    cx, cy, cz = (tri[None, :, 2, i] - q[:, i, None] for i in range(3))
    la = np.sqrt(ax * ax + ay * ay + az * az)
    lb = np.sqrt(bx * bx + by * by + bz * bz)
    lc = np.sqrt(cx * cx + cy * cy + cz * cz)
    det = ax * (by * cz - bz * cy) + ay * (bz * cx - bx * cz) + az * (bx * cy - by * cx)
    den = (la * lb * lc + (ax * bx + ay * by + az * bz) * lc + (bx * cx + by * cy + bz * cz) * la
           + (cx * ax + cy * ay + cz * az) * lb)
    return 2.0 * np.arctan2(det, den)


class Orientation(NamedTuple):
    """How one body's faces are wound: outward (+1), inward (-1); how that was decided."""

    sign: int
    closed: bool
    decided: bool
    measure: float   # signed volume (closed) or mean winding number (open)


def _winding(p: np.ndarray, faces: np.ndarray, sample: np.ndarray, others: np.ndarray, own: np.ndarray) -> float:
    """Area-weighted mean generalized winding number of the faces ``others`` (F', 3) at the
    centroids of ``faces[sample]``; ``own`` (len(sample),): each sample's row in ``others``,
    whose (principal value) contribution is left out."""
    tri = p[faces[sample]]
    area = face_areas(p, faces[sample])
    w = np.zeros(len(sample))
    tri_o = p[others]
    step = max(1, int(1e6 // max(len(others), 1)))
    for i in range(0, len(sample), step):
        om = _solid_angle_sum(tri[i:i + step].mean(axis=1), tri_o)
        om[np.arange(om.shape[0]), own[i:i + step]] = 0.0
        w[i:i + step] = om.sum(axis=1) / (4 * np.pi)
    return float(np.average(w, weights=area)) if area.sum() > 0 else 0.0


def orientation(points: np.ndarray, faces: np.ndarray, context: Optional[np.ndarray] = None,
                rows: Optional[np.ndarray] = None) -> Orientation:
    """Orientation of one body's faces (see the module docstring).

    Args:
      points: (S, 3) all vertices; faces: (F_b, 3) the body's faces.
      context: (F, 3) every face of the mesh, wound as it is best known (closed bodies outward);
        an open body's winding number is taken against all of them (an open inner wall is told
        by the outer wall around it).  Default: the body's own faces.
      rows: (F_b,) the row of each of ``faces`` in ``context`` (required with ``context``).
    """
    c = points.mean(axis=0)
    size = float(np.abs(points - c).max()) or 1.0
    p = (points - c) / size
    if _closed(faces):
        t = p[faces]
        vol = float(np.einsum("fi,fi->f", t[:, 0], np.cross(t[:, 1], t[:, 2])).sum()) / 6.0
        if vol != 0.0:
            return Orientation(1 if vol > 0 else -1, True, True, vol * size ** 3)
    ctx = faces if context is None else context
    rows = np.arange(len(faces)) if context is None else rows
    k = min(_SAMPLES, len(faces), max(4, int(5e6 // len(ctx))))   # bounded work on big meshes
    pick = np.unique(np.linspace(0, len(faces) - 1, k).round().astype(np.int64))
    m = _winding(p, faces, pick, ctx, rows[pick])
    if abs(m) > OPEN_MIN:
        return Orientation(1 if m > 0 else -1, False, True, m)
    return Orientation(1, False, False, m)


def inward_geometry(points: np.ndarray, faces: np.ndarray, body: np.ndarray, nbodies: int):
    """Inward angle-weighted normals (S, 3) and the Orientation of every body.

    Closed bodies are oriented first (signed volume); open ones then by the winding number of
    the whole mesh, closed bodies turned outwards in it (at least 4 samples, at most 5e6 face
    evaluations beyond that, so a 2M-face open mesh takes seconds).
    """
    n = angle_weighted_normals(points, faces)
    fb = body[faces[:, 0]]
    order = np.argsort(fb, kind="stable")
    cuts = np.searchsorted(fb[order], np.arange(nbodies + 1))
    per = [order[cuts[b]:cuts[b + 1]] for b in range(nbodies)]
    orients = [None] * nbodies
    for b in range(nbodies):
        if _closed(faces[per[b]]):
            orients[b] = orientation(points, faces[per[b]])
    if any(o is None for o in orients):
        ctx = faces.copy()
        for b, o in enumerate(orients):
            if o is not None and o.sign < 0:
                ctx[per[b]] = ctx[per[b]][:, ::-1]
        for b in range(nbodies):
            if orients[b] is None:
                orients[b] = orientation(points, faces[per[b]], ctx, per[b])
    for b, o in enumerate(orients):
        verts = np.unique(faces[per[b]])
        n[verts] *= -o.sign            # outward winding -> negate to point in
    return n, orients


def all_closed(faces: np.ndarray) -> bool:
    """Whether every body of the triangle mesh is closed and consistently wound."""
    return bool(len(faces)) and _closed(np.asarray(faces, np.int64))


def centre_of_mass(points: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """(3,) centre of mass of a closed mesh of uniform density (trimesh's mass properties).

    Bodies wound inwards are turned outwards first when the bodies disagree, so that every
    body adds its own volume.
    """
    import trimesh

    f = np.asarray(faces, np.int64)
    indptr, indices = edge_graph(f, len(points))
    nb, body = bodies(indptr, indices)
    if nb > 1:
        fb = body[f[:, 0]]
        signs = np.array([orientation(points, f[fb == b]).sign for b in range(nb)])
        if (signs != signs[0]).any():
            f = np.where((signs[fb] < 0)[:, None], f[:, ::-1], f)
    return np.asarray(trimesh.Trimesh(points, f, process=False).center_mass, dtype=np.float64)


def surface_centroid(points: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """(3,) area-weighted centroid of the surface (the triangles' centroids weighted by area)."""
    a = face_areas(points, faces)
    return (points[faces].mean(axis=1) * a[:, None]).sum(axis=0) / a.sum()


FILE_TOL = 1e-6    # file normals this close to unit length are used exactly as given
AUTO_TOL = 1e-3    # "auto" renormalises lengths up to this far from 1


class Chosen(NamedTuple):
    """The normals an object gets: (S, 3), where they came from, and what was changed (sentences)."""

    normals: Optional[np.ndarray]
    source: str
    changes: list
    orientations: list


def _vertex_file_normals(vn, corner, vid, S, exact):
    """One file normal per object vertex from its corners: (normals (S,3), reason it fails or "", first vertex)."""
    nid = corner.ravel()
    if (nid < 0).any():
        return None, "some face corners carry no normal", int(vid[np.argmax(nid < 0)])
    _, first = np.unique(vid, return_index=True)
    ref = np.full((S, 3), np.nan)
    ref[vid[first]] = vn[nid[first]]
    diff = np.abs(vn[nid] - ref[vid])
    bad = (diff > 0).any(axis=1) if exact else (diff > FILE_TOL).any(axis=1) | ~np.isfinite(diff).all(axis=1)
    if bad.any():
        return ref, "several different normals at one vertex", int(vid[np.argmax(bad)])
    return ref, "", -1


def choose_normals(policy: str, points, faces, body, nbodies, file_normals=None, corner=None):
    """The ``normals=`` policy on a welded surface (see load_object).

    Args:
      points: (S, 3) welded positions; faces: (F, 3) welded faces; body: (S,) body labels.
      file_normals: (K, 3) the file's normal vectors or None; corner: (F, 3) index into them per
        face corner (-1: none).
    Returns:
      Chosen.  For ``policy="file"`` a conflict raises nothing here: ``normals`` is then None
      and ``source`` names the problem for the caller's InvalidMeshError.
    """
    S = len(points)
    vid = faces.ravel()
    has = file_normals is not None and corner is not None
    if policy == "file" and has:
        ref, why, v = _vertex_file_normals(file_normals, corner, vid, S, exact=True)
        return Chosen(None if why else ref, why or "file", [] if not why else [v], [])
    geo, orients = inward_geometry(points, faces, body, nbodies)
    undecided = [f"body {b}: orientation undetermined (open, encloses nothing: mean winding number "
                 f"{o.measure:+.3f}); " for b, o in enumerate(orients) if not o.decided]
    changes = [c + "its faces' winding taken as outward" for c in undecided]
    if policy == "geometry" or not has:
        if policy != "geometry":
            changes.insert(0, "no vertex normals given: angle-weighted normals of the surface")
        return Chosen(geo, "geometry", changes, orients)
    ref, why, v = _vertex_file_normals(file_normals, corner, vid, S, exact=False)
    if not why:
        ln = np.linalg.norm(ref, axis=1)
        off = np.abs(ln - 1.0)
        if not np.isfinite(ln).all():
            why, v = "non-finite normals", int(np.argmax(~np.isfinite(ln)))
        elif (off > AUTO_TOL).any():
            v = int(np.argmax(off))
            why = f"normal lengths off 1 by more than {AUTO_TOL:g} (length {ln[v]:.6g})"
    if why:
        changes.insert(0, f"file normals not used ({why}, e.g. object vertex {v}): angle-weighted normals "
                          f"of the surface instead")
        return Chosen(geo, "geometry", changes, orients)
    changes = [c + "the file's normals kept as given" for c in undecided]
    n = ref.copy()
    fix = off > FILE_TOL
    if fix.any():
        n[fix] /= ln[fix, None]
        changes.append(f"{int(fix.sum())} file normals renormalised (lengths within {AUTO_TOL:g} of 1)")
    dots = np.bincount(body, weights=np.einsum("ij,ij->i", n, geo), minlength=nbodies)
    decided = np.array([o.decided for o in orients], bool)
    flip = (dots < 0) & decided       # where the geometry cannot tell, the file's direction stands
    if flip.any():
        n[flip[body]] *= -1.0
        changes.append(f"file normals pointed outwards on {int(flip.sum())} of {nbodies} bodies "
                       f"({int(flip[body].sum())} vertices): turned inwards")
    return Chosen(n, "file", changes, orients)
