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
  geometric normals, while file normals are kept as the file gives them; either is reported;
- an *internal* body, one enclosed by another body (:func:`internal_bodies`: its sample
  vertices lie where the other body's winding number has magnitude above 1/2: debris or a
  cavity inside a scanned shell), is not oriented at all: its winding as written is taken as
  outward for geometric normals and its file normals are used as given, never flipped.  No
  finger can reach it; the loader reports it and ``GraspObject.graspable`` is False on it.
"""
from __future__ import annotations

from typing import NamedTuple, Optional

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from icr_jax.mesh._graph import edge_graph

__all__ = ["POLICIES", "angle_weighted_normals", "bodies", "orientation", "Orientation", "surface_centroid",
           "inward_geometry", "internal_bodies", "internal_note", "face_areas", "choose_normals", "Chosen",
           "all_closed", "centre_of_mass"]

POLICIES = ("auto", "file", "geometry")
OPEN_MIN = 0.05
_SAMPLES = 64
INSIDE_MIN = 0.5          # |winding number| of a body above which a point is enclosed by it
_BODY_SAMPLES = 8         # vertices of a body tested for being enclosed
_INSIDE_BUDGET = 5e7      # winding terms the enclosure test spends before it takes fewer samples
_CHUNK = 1 << 18          # points x triangles per solid-angle block (about 40 MB of temporaries)
_CLUSTER = 64             # triangles per far-field cluster of the fast winding number
_FAR = 4.0                # a cluster farther than this many of its radii counts as its dipole
_EXACT_MAX = 2048         # up to this many triangles every solid angle is evaluated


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


def _omega(a, b, c) -> np.ndarray:
    """Solid angles of triangles (a, b, c) (Van Oosterom-Strackee): each corner a tuple of its 3
    coordinate arrays relative to the viewpoint, any common broadcast shape."""
    (ax, ay, az), (bx, by, bz), (cx, cy, cz) = a, b, c
    la = np.sqrt(ax * ax + ay * ay + az * az)
    lb = np.sqrt(bx * bx + by * by + bz * bz)
    lc = np.sqrt(cx * cx + cy * cy + cz * cz)
    det = ax * (by * cz - bz * cy) + ay * (bz * cx - bx * cz) + az * (bx * cy - by * cx)
    den = (la * lb * lc + (ax * bx + ay * by + az * bz) * lc + (bx * cx + by * cy + bz * cz) * la
           + (cx * ax + cy * ay + cz * az) * lb)
    return 2.0 * np.arctan2(det, den)


def _solid_angle_sum(q: np.ndarray, tri: np.ndarray) -> np.ndarray:
    """(K, F) solid angles of triangles tri (F, 3, 3) seen from points q (K, 3)."""
    return _omega(*[[tri[None, :, k, i] - q[:, i, None] for i in range(3)] for k in range(3)])


def _clusters(tri: np.ndarray):
    """The triangles tri (F, 3, 3) in clusters of ``_CLUSTER``, consecutive along a Morton curve
    of their centroids: (corners (C, _CLUSTER, 3, 3), the last padded with one point, which has
    no area and subtends no solid angle; area vectors (C, 3); area-weighted centres (C, 3);
    radii (C,): the largest distance of a corner from the centre)."""
    cen = tri.mean(axis=1)
    g = ((cen - cen.min(0)) / (float(np.ptp(cen, axis=0).max()) or 1.0) * 1023).astype(np.uint64)
    code = np.zeros(len(tri), np.uint64)
    for bit in range(10):
        for ax in range(3):
            code |= ((g[:, ax] >> np.uint64(bit)) & np.uint64(1)) << np.uint64(3 * bit + ax)
    order = np.argsort(code, kind="stable")
    C = -(-len(tri) // _CLUSTER)
    T = np.empty((C * _CLUSTER, 3, 3))
    T[:len(tri)] = tri[order]
    T[len(tri):] = tri[order[-1], 0]
    T = T.reshape(C, _CLUSTER, 3, 3)
    av = 0.5 * np.cross(T[:, :, 1] - T[:, :, 0], T[:, :, 2] - T[:, :, 0])
    a = np.linalg.norm(av, axis=2)
    tot = a.sum(axis=1, keepdims=True)
    ctr = np.where(tot > 0, (T.mean(axis=2) * a[..., None]).sum(axis=1) / np.where(tot > 0, tot, 1.0),
                   T.mean(axis=(1, 2)))
    rad = np.linalg.norm(T - ctr[:, None, None], axis=3).max(axis=(1, 2))
    return T, av.sum(axis=1), ctr, rad


def _winding_at(q: np.ndarray, tri: np.ndarray) -> np.ndarray:
    """(K,) generalized winding number of the triangles tri (F, 3, 3) at points q (K, 3).

    A cluster of triangles (:func:`_clusters`) farther from a point than ``_FAR`` times its
    radius counts as its dipole term A . (centre - q) / |centre - q|^3 (Barill et al.'s fast
    winding numbers, one level), the others triangle by triangle; so a point costs about
    F / _CLUSTER terms, not F (up to ``_EXACT_MAX`` triangles, all are exact).  The error is
    below 1e-2 (at most 3.2e-3 measured at points near and far from a sphere and the cup's
    thin walls), well inside the 1/2 margin the enclosure test leaves.  Blocks of at most
    ``_CHUNK`` terms bound the memory.
    """
    w = np.zeros(len(q))
    if len(tri) <= _EXACT_MAX:
        step = max(1, _CHUNK // len(tri))
        for i in range(0, len(q), step):
            w[i:i + step] = _solid_angle_sum(q[i:i + step], tri).sum(axis=1)
        return w / (4 * np.pi)
    T, A, ctr, rad = _clusters(tri)
    step = max(1, _CHUNK // len(T))
    for i in range(0, len(q), step):
        d = ctr[None] - q[i:i + step, None]                       # (k, C, 3)
        r = np.linalg.norm(d, axis=2)
        far = r > _FAR * rad
        inv3 = np.where(far, 1.0 / np.where(far, r, 1.0) ** 3, 0.0)
        w[i:i + step] = (np.einsum("kcj,cj->kc", d, A) * inv3).sum(axis=1)
        qi, ci = np.nonzero(~far)
        qi += i
        for j in range(0, len(qi), max(1, _CHUNK // _CLUSTER)):
            a, c = qi[j:j + _CHUNK // _CLUSTER], T[ci[j:j + _CHUNK // _CLUSTER]]
            om = _omega(*[[c[:, :, k, x] - q[a, x, None] for x in range(3)] for k in range(3)]).sum(axis=1)
            np.add.at(w, a, om)
    return w / (4 * np.pi)


def _enclosure_pairs(lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Pairs (b, c), b != c, whose bounding boxes nest: b's (lo, hi (B, 3)) inside c's.  A body
    enclosed by another lies in its box; blocks of rows keep the B x B test's memory bounded."""
    B = len(lo)
    bs, cs = [], []
    step = max(1, _CHUNK // max(B, 1))
    for i in range(0, B, step):
        inside = ((lo[i:i + step, None] >= lo[None]) & (hi[i:i + step, None] <= hi[None])).all(axis=2)
        inside[np.arange(inside.shape[0]), np.arange(i, i + inside.shape[0])] = False
        b, c = np.nonzero(inside)
        bs.append(b + i)
        cs.append(c)
    return np.concatenate(bs), np.concatenate(cs)


def internal_bodies(points: np.ndarray, faces: np.ndarray, body: np.ndarray, nbodies: int) -> np.ndarray:
    """Sorted labels (B,) int64 of the bodies enclosed by another body (empty for one body).

    Body b is internal when all of its sample vertices (up to ``_BODY_SAMPLES``, spread over
    its vertex list) lie where one other body c's generalized winding number has magnitude
    above ``INSIDE_MIN`` (c wound either way, closed or open), and b does not enclose c in
    turn (a shell written twice lies on itself: neither copy is internal).  Requiring every
    sample keeps a body that pokes out through another (interpenetrating CAD parts) graspable.

    Cost: only pairs whose bounding boxes nest are evaluated, each sample point against c's
    F_c faces by :func:`_winding_at` (about 4 F_c / ``_CLUSTER`` terms for big bodies), and
    fewer samples are taken (at least one per body) while the total exceeds
    ``_INSIDE_BUDGET`` terms: 2000 small bodies inside a 1.5M-face shell take seconds.

    Args:
      points: (S, 3) vertices; faces: (F, 3) triangles (planar rings, (S, 2) edges, have none);
      body: (S,) body labels 0..nbodies-1.
    """
    if nbodies < 2 or faces.shape[1] != 3:
        return np.zeros(0, np.int64)
    c0 = points.mean(axis=0)
    p = (points - c0) / (float(np.abs(points - c0).max()) or 1.0)
    vorder = np.argsort(body, kind="stable")
    vcuts = np.searchsorted(body[vorder], np.arange(nbodies + 1))
    lo = np.minimum.reduceat(p[vorder], vcuts[:-1])
    hi = np.maximum.reduceat(p[vorder], vcuts[:-1])
    fb = body[faces[:, 0]]
    forder = np.argsort(fb, kind="stable")
    fcuts = np.searchsorted(fb[forder], np.arange(nbodies + 1))
    bs, cs = _enclosure_pairs(lo, hi)
    if not len(bs):
        return np.zeros(0, np.int64)
    nv, nf = np.diff(vcuts), np.diff(fcuts)
    per = np.where(nf > _EXACT_MAX, 4.0 * nf / _CLUSTER, nf)          # terms per point (_winding_at)
    k = _BODY_SAMPLES
    while k > 1 and float(np.minimum(nv[bs], k) @ per[cs]) > _INSIDE_BUDGET:
        k //= 2
    found = set()                             # (b, c): b inside c
    order = np.argsort(cs, kind="stable")
    starts = np.flatnonzero(np.r_[True, np.diff(cs[order]) != 0])
    for cand, c in zip(np.split(bs[order], starts[1:]), cs[order][starts]):
        picks = [vorder[vcuts[b] + np.unique(np.linspace(0, nv[b] - 1, min(k, nv[b])).round().astype(np.int64))]
                 for b in cand]
        w = _winding_at(p[np.concatenate(picks)], p[faces[forder[fcuts[c]:fcuts[c + 1]]]])
        ok = np.logical_and.reduceat(np.abs(w) > INSIDE_MIN, np.cumsum([0] + [len(x) for x in picks[:-1]]))
        found.update((int(b), int(c)) for b in cand[ok])
    return np.array(sorted({b for b, c in found if (c, b) not in found}), np.int64)


def internal_note(body: np.ndarray, inner: np.ndarray, oriented: bool = False) -> str:
    """The report of the internal bodies ``inner`` (labels; "" if none); ``oriented``: say that
    their orientation was left as the file has it."""
    if not len(inner):
        return ""
    inner = np.asarray(inner, np.int64)
    one = len(inner) == 1
    labels = ", ".join(map(str, inner[:8].tolist())) + (", ..." if len(inner) > 8 else "")
    return (f"{'1 internal body' if one else f'{len(inner)} internal bodies'} ({'body' if one else 'bodies'} "
            f"{labels}: {int(np.isin(body, inner).sum())} vertices), enclosed by another body: not graspable "
            f"(obj.graspable is False there)" + (f"; {'its' if one else 'their'} orientation left as the file "
                                                  f"has it" if oriented else ""))


class Orientation(NamedTuple):
    """How one body's faces are wound: outward (+1), inward (-1); how that was decided.

    An internal body (:func:`internal_bodies`) is not oriented: sign +1 (the winding as
    written), ``decided`` False, ``measure`` nan, ``internal`` True.
    """

    sign: int
    closed: bool
    decided: bool
    measure: float   # signed volume (closed) or mean winding number (open)
    internal: bool = False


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


def inward_geometry(points: np.ndarray, faces: np.ndarray, body: np.ndarray, nbodies: int, internal=()):
    """Inward angle-weighted normals (S, 3) and the Orientation of every body.

    Closed bodies are oriented first (signed volume); open ones then by the winding number of
    the whole mesh, closed bodies turned outwards in it (at least 4 samples, at most 5e6 face
    evaluations beyond that, so a 2M-face open mesh takes seconds).  The bodies listed in
    ``internal`` are not oriented: their winding as written is taken as outward.
    """
    n = angle_weighted_normals(points, faces)
    fb = body[faces[:, 0]]
    order = np.argsort(fb, kind="stable")
    cuts = np.searchsorted(fb[order], np.arange(nbodies + 1))
    per = [order[cuts[b]:cuts[b + 1]] for b in range(nbodies)]
    orients = [None] * nbodies
    for b in internal:
        orients[b] = Orientation(1, _closed(faces[per[b]]), False, float("nan"), True)
    for b in range(nbodies):
        if orients[b] is not None:
            continue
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


def choose_normals(policy: str, points, faces, body, nbodies, file_normals=None, corner=None, internal=()):
    """The ``normals=`` policy on a welded surface (see load_object).

    Args:
      points: (S, 3) welded positions; faces: (F, 3) welded faces; body: (S,) body labels.
      file_normals: (K, 3) the file's normal vectors or None; corner: (F, 3) index into them per
        face corner (-1: none).
      internal: labels of the bodies left as the file has them (:func:`internal_bodies`): file
        normals never flipped, geometric ones follow the winding as written.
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
    geo, orients = inward_geometry(points, faces, body, nbodies, internal)
    undecided = [f"body {b}: orientation undetermined (open, encloses nothing: mean winding number "
                 f"{o.measure:+.3f}); " for b, o in enumerate(orients) if not (o.decided or o.internal)]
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
    flip = (dots < 0) & decided       # undetermined or internal bodies: the file's direction stands
    if flip.any():
        n[flip[body]] *= -1.0
        changes.append(f"file normals pointed outwards on {int(flip.sum())} of {nbodies} bodies "
                       f"({int(flip[body].sum())} vertices): turned inwards")
    return Chosen(n, "file", changes, orients)
