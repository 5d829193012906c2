"""The object: a triangle mesh with inward unit vertex normals and its edge graph.

Conventions (docs/conventions.md): normals point *into* the object; torques are taken about
``origin`` and divided by ``lam = max_s ||p_s||``.  Vertex ids are 0-based positions in the
file's vertex list wherever the file is clean; where loading welds or drops vertices the
object numbers its vertices itself and keeps the maps (``file_ids``, ``file_map``).
"""
from __future__ import annotations

import dataclasses
import math
import warnings
from typing import Optional

import numpy as np

from icr_jax.errors import InvalidGraspError, InvalidMeshError
from icr_jax.mesh import _normals as nmod
from icr_jax.mesh._graph import edge_graph, neighbor_table

__all__ = ["GraspObject", "MeshWarning", "vertex_ids", "as_array", "validate", "build"]


class MeshWarning(UserWarning):
    """Loading changed the mesh (welded, dropped, renormalised, flipped or recomputed normals)."""


_UNIT_TOL = 1e-6


@dataclasses.dataclass(frozen=True, eq=False)
class GraspObject:
    """A graspable object (host data, numpy float64).

    Attributes:
      points: (S, D) vertex positions relative to ``origin`` (D = 3, or 2 for planar objects).
      normals: (S, D) inward unit normals.
      faces: (F, 3) int triangles (3-D) or (S, 2) ring edges (planar).
      indptr, indices: CSR neighbour lists (each list sorted ascending, deduplicated).
      lam: torque scale lambda = max_s ||points_s|| (same length unit as points).
      origin: (D,) the torque origin, in file coordinates.
      origin_kind: "file", "mass", "surface_centroid" (center="mass" on a mesh that is not
        closed), "centroid" or "custom".
      name: a label (the file name for loaded meshes).
      file_map: (V,) int64 object id of every file vertex (-1: dropped); identity if not welded.
      file_ids: (S,) int64 the smallest file vertex id behind every object vertex.
      body: (S,) int64 body (connected component of the graph) of every vertex.
      info: what loading did (JSON-ready): the normals policy and source, every change made,
        the welding counts, the number of bodies, ``internal_bodies`` (sorted labels of the
        bodies enclosed by another, see :func:`icr_jax.mesh._normals.internal_bodies`), the centre used.
      sites: (K,) int64 sorted vertex ids where grasp samplers place fingers, or None for every
        vertex (set by :func:`icr_jax.refine`: points of the original surface off its creases).
      nbr_table: (S, Dmax) int32 neighbour lists padded with the sentinel id S (Dmax >= 1), built
        from ``indptr``/``indices`` when the object is made (not an argument; ``replace`` rebuilds it).

    ``graspable`` ((S,) bool property): False on internal bodies' vertices, which ``random_grasps``
    never draws; derived from ``body`` and ``info["internal_bodies"]``, so refined objects keep it.
    """

    points: np.ndarray
    normals: np.ndarray
    faces: np.ndarray
    indptr: np.ndarray
    indices: np.ndarray
    lam: float
    origin: np.ndarray
    origin_kind: str
    name: str = ""
    file_map: Optional[np.ndarray] = None
    file_ids: Optional[np.ndarray] = None
    body: Optional[np.ndarray] = None
    info: dict = dataclasses.field(default_factory=dict)
    sites: Optional[np.ndarray] = None
    nbr_table: np.ndarray = dataclasses.field(init=False, repr=False)

    def __post_init__(self):
        S = int(self.points.shape[0])
        if self.file_ids is None:
            object.__setattr__(self, "file_ids", np.arange(S, dtype=np.int64))
        if self.file_map is None:
            object.__setattr__(self, "file_map", np.arange(S, dtype=np.int64))
        if self.body is None:
            object.__setattr__(self, "body", nmod.bodies(self.indptr, self.indices)[1])
        object.__setattr__(self, "nbr_table", neighbor_table(self.indptr, self.indices))

    @property
    def num_bodies(self) -> int:
        """Connected components of the vertex graph (a region never leaves its seed's body)."""
        return int(self.body.max()) + 1 if self.body.size else 0

    @property
    def graspable(self) -> np.ndarray:
        """(S,) bool: False on the vertices of the bodies in ``info["internal_bodies"]``."""
        inner = self.info.get("internal_bodies") or []
        return ~np.isin(self.body, np.asarray(inner, np.int64))

    @property
    def welded(self) -> bool:
        """Whether object ids differ from file ids (vertices were welded or dropped)."""
        return not (len(self.file_map) == self.num_points and np.array_equal(self.file_ids, np.arange(self.num_points)))

    def to_object_ids(self, ids) -> np.ndarray:
        """Object ids of file vertex ids (any shape); InvalidGraspError for ids out of range or dropped."""
        a = vertex_ids(ids, len(self.file_map), "file vertex id")
        out = self.file_map[a]
        if (out < 0).any():
            raise InvalidGraspError(f"file vertex id {int(a[out < 0].flat[0])} was dropped when loading "
                                    f"(no face uses it); it has no object id")
        return out

    def to_file_ids(self, ids) -> np.ndarray:
        """The smallest file id behind each object id (any shape); InvalidGraspError for ids out of range."""
        return self.file_ids[vertex_ids(ids, self.num_points, "object vertex id")]

    def file_ids_of(self, s: int) -> np.ndarray:
        """Every file vertex id welded into object vertex ``s`` (sorted)."""
        return np.flatnonzero(self.file_map == int(s))

    @property
    def num_points(self) -> int:
        return int(self.points.shape[0])

    @property
    def dim(self) -> int:
        """Spatial dimension D (3 for meshes, 2 for planar objects); wrenches have K = 3(D-1) entries."""
        return int(self.points.shape[1])

    @property
    def wrench_dim(self) -> int:
        return 6 if self.dim == 3 else 3

    def neighbors(self, s: int) -> np.ndarray:
        """Sorted neighbour ids of vertex ``s``."""
        return self.indices[self.indptr[s]:self.indptr[s + 1]]

    def neighbor_table(self) -> np.ndarray:
        """(S, Dmax) int32 neighbour table padded with the sentinel id S (the ``nbr_table`` field)."""
        return self.nbr_table

    def file_points(self) -> np.ndarray:
        """(S, D) positions in the file's own frame."""
        return self.points + self.origin


def vertex_ids(ids, V: int, what: str = "vertex id") -> np.ndarray:
    """``ids`` (any shape) as int64, or InvalidGraspError naming the first bad one: the one rule
    for vertex ids.  Integers, or integer-valued finite floats; no bools or strings; each in
    0..V-1, checked before the cast (so a huge uint64 or float is named as given)."""
    if isinstance(ids, (str, bytes)):
        raise InvalidGraspError(f"{what}s must be integers, got {ids!r}")
    try:
        a = np.asarray(ids)
    except Exception:   # ragged nested lists
        raise InvalidGraspError(f"{what}s must be a rectangular array of integers, got {ids!r:.200}") from None
    if a.size == 0:
        return a.astype(np.int64)
    if a.dtype.kind not in "iuf":   # bools are kind "b"
        raise InvalidGraspError(f"{what}s must be integers, got dtype {a.dtype}: {a.tolist()!r:.200}")
    if a.dtype.kind == "f":
        whole = np.isfinite(a) & (a == np.round(a))
        if not whole.all():
            raise InvalidGraspError(f"{what}s must be integers, got {a[~whole].flat[0]!r}")
    out = (a < 0) | (a >= V)
    if out.any():
        raise InvalidGraspError(f"{what} {a[out].flat[0].item()!r} is out of range 0..{V - 1}")
    return a.astype(np.int64)


def as_array(x, label, kind, name=""):
    """``x`` as a float64 (kind "f") or int64 (kind "i") array, or InvalidMeshError naming the problem.

    Booleans, strings, objects and complex numbers are refused (never silently converted);
    ids may be given as integer-valued floats.
    """
    where = f" in {name}" if name else ""
    if x is None:
        raise InvalidMeshError(f"{label} are missing (None){where}")
    if isinstance(x, (str, bytes)):
        raise InvalidMeshError(f"{label} must be a numeric array, got the string {x!r}{where}")
    try:
        a = np.asarray(x)
    except Exception as exc:  # ragged nested lists, objects numpy cannot hold
        raise InvalidMeshError(f"{label} must be a rectangular numeric array{where}: {exc}") from None
    if a.dtype == object:
        try:
            a = a.astype(np.float64)
        except (TypeError, ValueError):
            raise InvalidMeshError(f"{label} must be a rectangular numeric array, got dtype object"
                                   f"{where}") from None
    if a.dtype.kind not in "iuf":
        raise InvalidMeshError(f"{label} must be {'integers' if kind == 'i' else 'real numbers'}, "
                               f"got dtype {a.dtype}{where}")
    if kind == "f":
        return np.ascontiguousarray(a, dtype=np.float64)
    if a.dtype.kind == "f":
        ok = np.isfinite(a) & (a == np.round(a)) & (np.abs(a) < 2.0 ** 62)
        if not ok.all():
            bad = np.argwhere(~ok)[0]
            raise InvalidMeshError(f"{label} must be integer vertex ids, got {float(a[tuple(bad)])!r} at "
                                   f"{tuple(int(i) for i in bad)}{where}")
    elif a.dtype.kind == "u" and a.size and int(a.max()) >= 2 ** 63:
        raise InvalidMeshError(f"{label} hold vertex id {int(a.max())}, far out of range{where}")
    return np.ascontiguousarray(a, dtype=np.int64)


def validate(points, normals, faces, name, stop_at_normals=False):
    """InvalidMeshError naming the first problem; ``stop_at_normals``: points and faces only (welding follows)."""
    where = f" in {name}" if name else ""
    if points.ndim != 2 or points.shape[1] not in (2, 3):
        raise InvalidMeshError(f"points must have shape (S, 3) or (S, 2), got {points.shape}{where}")
    S, D = points.shape
    if S == 0:
        raise InvalidMeshError(f"the mesh has no vertices{where}")
    bad = np.argwhere(~np.isfinite(points))
    if bad.size:
        raise InvalidMeshError(f"non-finite coordinate at vertex {int(bad[0, 0])}: {points[bad[0, 0]].tolist()}{where}"
                               f" ({len(np.unique(bad[:, 0]))} vertices affected)")
    # faces before normals: a vertex no face uses has no (file or trimesh) normal either
    if faces.size == 0:
        raise InvalidMeshError(f"the mesh has no faces{where}")
    if faces.min() < 0 or faces.max() >= S:
        bad = int(np.argmax((faces < 0).any(1) | (faces >= S).any(1)))
        raise InvalidMeshError(f"face {bad} references vertex ids {faces[bad].tolist()} outside 0..{S - 1}{where}")
    if stop_at_normals:
        return
    used = np.zeros(S, bool)
    used[faces.ravel()] = True
    if not used.all():
        i = int(np.argmin(used))
        raise InvalidMeshError(f"vertex {i} is used by no face{where} ({int((~used).sum())} unreferenced vertices)")
    if normals is None:
        raise InvalidMeshError(f"the mesh has no normals{where}")
    if normals.shape != points.shape:
        raise InvalidMeshError(f"normals have shape {normals.shape}, points {points.shape}{where}")
    bad = np.argwhere(~np.isfinite(normals))
    if bad.size:
        raise InvalidMeshError(f"non-finite normal at vertex {int(bad[0, 0])}: {normals[bad[0, 0]].tolist()}{where}"
                               f" ({len(np.unique(bad[:, 0]))} vertices affected)")
    norms = np.linalg.norm(normals, axis=1)
    off = np.abs(norms - 1.0) > _UNIT_TOL
    if off.any():
        i = int(np.argmax(off))
        raise InvalidMeshError(f"normal of vertex {i} has length {norms[i]:.9g}, not 1 (+-{_UNIT_TOL})"
                               f"{where}; {int(off.sum())} non-unit normals")


def _is_mass(center) -> bool:
    return isinstance(center, str) and center == "mass"


def _max_norm(points: np.ndarray) -> float:
    """max_s ||p_s||, without overflow for huge coordinates (plain formula when it is finite)."""
    with np.errstate(over="ignore", invalid="ignore"):
        lam = float(np.linalg.norm(points, axis=1).max())
        if not math.isfinite(lam):
            m = float(np.abs(points).max())
            lam = m * float(np.linalg.norm(points / m, axis=1).max()) if 0 < m < math.inf else math.inf
    return lam


def _origin(points_file, origin, faces):
    """(origin (D,), kind, note): the torque origin; ``note`` says when "mass" fell back."""
    if origin is None or (isinstance(origin, str) and origin == "file"):
        return np.zeros(points_file.shape[1]), "file", ""
    if isinstance(origin, str):
        if origin == "centroid":
            return points_file.mean(axis=0), "centroid", ""
        if origin == "mass":
            if points_file.shape[1] != 3 or faces.shape[1] != 3:
                raise InvalidMeshError("center='mass' needs a triangle mesh")
            if not nmod.all_closed(faces):
                c = nmod.surface_centroid(points_file, faces)
                if not np.all(np.isfinite(c)):
                    raise InvalidMeshError("the surface centroid is not finite (all faces of zero area?)")
                return c, "surface_centroid", ("center='mass' on a mesh that is not closed: the area-weighted "
                                               "surface centroid is used instead")
            com = nmod.centre_of_mass(points_file, faces)
            if not np.all(np.isfinite(com)):
                raise InvalidMeshError("the centre of mass is not finite (is the mesh closed?)")
            return com, "mass", ""
        raise InvalidMeshError(f"center must be 'mass', 'centroid', 'file', None or a point, got {origin!r}")
    o = as_array(origin, "a custom center", "f").reshape(-1)   # bools, strings and dicts refused
    if o.shape != (points_file.shape[1],) or not np.all(np.isfinite(o)):
        raise InvalidMeshError(f"a custom center must be a finite point of shape ({points_file.shape[1]},), got {origin!r}")
    return o, "custom", ""


def build(points_file, normals, faces, center, name, file_map=None, file_ids=None, info=None,
           graph=None) -> GraspObject:
    """The object from validated-here arrays, ids kept as given (the strict path of from_arrays)."""
    points_file = as_array(points_file, "points", "f", name)
    normals = None if normals is None else as_array(normals, "normals", "f", name)
    faces = as_array(faces, "faces", "i", name)
    if faces.ndim != 2 or faces.shape[1] not in (2, 3):
        raise InvalidMeshError(f"faces must have shape (F, 3) (or (E, 2) for planar rings), got {faces.shape}")
    if points_file.ndim == 2 and points_file.shape[1] in (2, 3) and faces.shape[1] != points_file.shape[1]:
        # triangles on a 3-D surface, edges on a planar ring: either other pairing has no meaning
        raise InvalidMeshError(f"{points_file.shape[1]}-D points need faces of {points_file.shape[1]} vertex ids "
                               f"({'triangles' if points_file.shape[1] == 3 else 'edges of a ring'}), got "
                               f"faces of shape {faces.shape}")
    validate(points_file, normals, faces, name)
    info = dict(info or {})
    with np.errstate(over="ignore", invalid="ignore"):
        origin, kind, note = _origin(points_file, center, faces)
        points = points_file - origin
    if note:
        info.setdefault("changes", []).append(note)
        info["center_fallback"] = note
    lam = _max_norm(points)
    if not lam > 0:
        raise InvalidMeshError(f"all vertices coincide with the origin (lambda = {lam}){' in ' + name if name else ''}")
    if not (math.isfinite(lam) and np.all(np.isfinite(points))):
        raise InvalidMeshError(f"coordinates too large: max |p - origin| = {lam!r} overflows float64"
                               f"{' in ' + name if name else ''}")
    indptr, indices, nb, body = graph if graph is not None else (*edge_graph(faces, points.shape[0]), None, None)
    if body is None:
        nb, body = nmod.bodies(indptr, indices)
    info["num_bodies"] = nb
    info["center"] = kind
    if "internal_bodies" not in info:     # from_arrays; the loaders and refine hand it on
        inner = nmod.internal_bodies(points, faces, body, nb)
        info["internal_bodies"] = inner.tolist()
        if len(inner):
            info.setdefault("changes", []).append(nmod.internal_note(body, inner))
            note = "; ".join([note, info["changes"][-1]] if note else info["changes"][-1:])
    obj = GraspObject(points=points, normals=normals, faces=faces, indptr=indptr, indices=indices,
                      lam=lam, origin=origin, origin_kind=kind, name=name, file_map=file_map,
                      file_ids=file_ids, body=body, info=info)
    if note:
        warnings.warn(f"{name or 'mesh'}: {note}", MeshWarning, stacklevel=3)
    return obj
