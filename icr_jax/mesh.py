"""Stage 1: the object.  A triangle mesh with inward unit vertex normals and its edge graph.

Conventions (DESIGN.md 1, 4, 8): normals point *into* the object and are used as
given; vertex ids are 0-based positions in the file's vertex list; torques are
taken about ``origin`` and divided by ``lam = max_s ||p_s||``.
"""
from __future__ import annotations

import dataclasses
import math
import os
from typing import Optional, Union

import numpy as np

from .errors import InvalidMeshError

__all__ = ["GraspObject", "load_object", "from_trimesh", "from_arrays", "edge_graph"]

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
      origin_kind: "file", "mass", "centroid" or "custom".
      name: a label (the file name for loaded meshes).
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
        """(S, Dmax) int32 neighbour table padded with the sentinel id S (cached)."""
        cached = self.__dict__.get("_nbr_table")
        if cached is None:
            S = self.num_points
            deg = np.diff(self.indptr)
            dmax = max(int(deg.max(initial=0)), 1)
            table = np.full((S, dmax), S, dtype=np.int32)
            rows = np.repeat(np.arange(S), deg)
            cols = np.arange(self.indices.size) - np.repeat(self.indptr[:-1], deg)
            table[rows, cols] = self.indices
            object.__setattr__(self, "_nbr_table", table)
            cached = table
        return cached

    def file_points(self) -> np.ndarray:
        """(S, D) positions in the file's own frame."""
        return self.points + self.origin


def edge_graph(faces: np.ndarray, num_points: int) -> tuple[np.ndarray, np.ndarray]:
    """CSR neighbour lists from faces: two vertices are neighbours if they share a face edge.

    Args:
      faces: (F, k) int vertex ids (k = 3 triangles, k = 2 edges).
    Returns:
      indptr (S+1,), indices (E,) with every list sorted ascending and deduplicated.
    """
    faces = np.asarray(faces, dtype=np.int64)
    k = faces.shape[1]
    pairs = [faces[:, [i, j]] for i in range(k) for j in range(k) if i != j]
    e = np.concatenate(pairs, axis=0)
    e = e[e[:, 0] != e[:, 1]]
    # sorted unique keys (what np.unique returns; sort + neighbour compare is several times
    # faster than np.unique's hash path on millions of edges)
    key = e[:, 0] * num_points + e[:, 1]
    key.sort()
    if key.size:
        key = key[np.concatenate([[True], key[1:] != key[:-1]])]
    src, dst = key // num_points, key % num_points
    indptr = np.zeros(num_points + 1, dtype=np.int64)
    indptr[1:] = np.cumsum(np.bincount(src, minlength=num_points))
    return indptr, dst.astype(np.int32)


def _as_array(x, label, kind, name=""):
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


def _validate(points, normals, faces, name):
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


def _outward_normals(points: np.ndarray, faces: np.ndarray, mesh=None) -> np.ndarray:
    """trimesh's outward vertex normals (of ``mesh``, or of the arrays).

    trimesh treats faces whose area is below its absolute tolerance as degenerate and gives
    their vertices zero normals, so a tiny (or huge) but valid object would have none.  Vertex
    normals do not depend on the scale: the vertices that come out without a unit normal get
    those of a copy moved to the origin and scaled to unit size (the others are left as trimesh
    computed them).
    """
    import trimesh

    with np.errstate(all="ignore"):
        m = mesh if mesh is not None else trimesh.Trimesh(points, faces, process=False)
        n = np.array(m.vertex_normals, dtype=np.float64)
        bad = ~np.isfinite(n).all(axis=1) | (np.abs(np.linalg.norm(n, axis=1) - 1.0) > _UNIT_TOL)
        if bad.any() and np.isfinite(points).all():
            c = points.mean(axis=0)
            size = float(np.abs(points - c).max())
            if 0 < size < math.inf:
                unit = trimesh.Trimesh((points - c) / size, faces, process=False)
                n[bad] = np.asarray(unit.vertex_normals, dtype=np.float64)[bad]
        # trimesh's normals follow the face winding; a closed mesh wound inwards (negative
        # signed volume, e.g. the icrcpp models) has them pointing in, so turn them out
        try:
            if m.is_watertight and float(m.volume) < 0:
                n = -n
        except Exception:  # pragma: no cover - volume of a broken mesh: keep trimesh's normals
            pass
    return n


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


def _origin(points_file, origin, mesh_for_mass):
    if origin is None or (isinstance(origin, str) and origin == "file"):
        return np.zeros(points_file.shape[1]), "file"
    if isinstance(origin, str):
        if origin == "centroid":
            return points_file.mean(axis=0), "centroid"
        if origin == "mass":
            if mesh_for_mass is None:
                raise InvalidMeshError("center='mass' needs a triangle mesh")
            com = np.asarray(mesh_for_mass.center_mass, dtype=np.float64)
            if not np.all(np.isfinite(com)):
                raise InvalidMeshError("the centre of mass is not finite (is the mesh closed?)")
            return com, "mass"
        raise InvalidMeshError(f"center must be 'mass', 'centroid', 'file', None or a point, got {origin!r}")
    o = np.asarray(origin, dtype=np.float64).reshape(-1)
    if o.shape != (points_file.shape[1],) or not np.all(np.isfinite(o)):
        raise InvalidMeshError(f"a custom center must be a finite point of shape ({points_file.shape[1]},), got {origin!r}")
    return o, "custom"


def _build(points_file, normals, faces, center, name, mesh_for_mass=None) -> GraspObject:
    points_file = _as_array(points_file, "points", "f", name)
    normals = None if normals is None else _as_array(normals, "normals", "f", name)
    faces = _as_array(faces, "faces", "i", name)
    if faces.ndim != 2 or faces.shape[1] not in (2, 3):
        raise InvalidMeshError(f"faces must have shape (F, 3) (or (E, 2) for planar rings), got {faces.shape}")
    _validate(points_file, normals, faces, name)
    if _is_mass(center) and mesh_for_mass is None and points_file.shape[1] == 3:
        import trimesh
        mesh_for_mass = trimesh.Trimesh(points_file, faces, process=False)
    with np.errstate(over="ignore", invalid="ignore"):
        origin, kind = _origin(points_file, center, mesh_for_mass)
        points = points_file - origin
    lam = _max_norm(points)
    if not lam > 0:
        raise InvalidMeshError(f"all vertices coincide with the origin (lambda = {lam}){' in ' + name if name else ''}")
    if not (math.isfinite(lam) and np.all(np.isfinite(points))):
        raise InvalidMeshError(f"coordinates too large: max |p - origin| = {lam!r} overflows float64"
                               f"{' in ' + name if name else ''}")
    indptr, indices = edge_graph(faces, points.shape[0])
    return GraspObject(points=points, normals=normals, faces=faces, indptr=indptr, indices=indices,
                       lam=lam, origin=origin, origin_kind=kind, name=name)


def _parse_obj(path):
    """Read v, vn and f lines of a Wavefront .obj (faces fan-triangulated).

    Returns points (S,3), per-vertex normals (S,3) or None, faces (F,3) 0-based.
    """
    vs, vns, faces, fnorm = [], [], [], []
    try:
        fh = open(path, "r", encoding="utf-8", errors="replace")
    except OSError as exc:
        raise InvalidMeshError(f"cannot read mesh file {path}: {exc.strerror or exc}") from None
    with fh:
        try:
            lines = list(fh)
        except OSError as exc:
            raise InvalidMeshError(f"cannot read mesh file {path}: {exc.strerror or exc}") from None
    vline, vnline = [], []
    for lineno, line in enumerate(lines, 1):
        if line.startswith("v "):
            vs.append(line.split()[1:4])
            vline.append(lineno)
        elif line.startswith("vn "):
            vns.append(line.split()[1:4])
            vnline.append(lineno)
        elif line.startswith("f "):
            toks = line.split()[1:]
            vid, nid = [], []
            for t in toks:
                parts = t.split("/")
                try:
                    vid.append(int(parts[0]))
                    nid.append(int(parts[2]) if len(parts) >= 3 and parts[2] else 0)
                except ValueError:
                    raise InvalidMeshError(f"{path}:{lineno}: cannot read face token {t!r}") from None
                if vid[-1] == 0:
                    raise InvalidMeshError(f"{path}:{lineno}: face token {t!r} uses vertex index 0; "
                                           f".obj indices start at 1")
            if len(vid) < 3:
                raise InvalidMeshError(f"{path}:{lineno}: a face needs 3 vertices, got {len(vid)}")
            for k in range(1, len(vid) - 1):
                faces.append((vid[0], vid[k], vid[k + 1]))
                fnorm.append((nid[0], nid[k], nid[k + 1]))
    points = _read_triples(path, vs, vline, "v")
    nv = len(points)
    f = np.array(faces, dtype=np.int64).reshape(-1, 3)
    # .obj indices are 1-based; negative ones count from the end
    f = np.where(f < 0, f + nv, f - 1)
    if f.size and (f.min() < 0 or f.max() >= nv):
        bad = int(np.argmax((f < 0).any(1) | (f >= nv).any(1)))
        raise InvalidMeshError(f"{path}: face {bad} references vertex ids {(f[bad] + 1).tolist()} outside 1..{nv}")
    normals = None
    if vns:
        vn = _read_triples(path, vns, vnline, "vn")
        fn = np.array(fnorm, dtype=np.int64).reshape(-1, 3)
        if (fn == 0).any():
            raise InvalidMeshError(f"{path}: some faces carry no normal index (use 'f v//vn' throughout)")
        fn = np.where(fn < 0, fn + len(vn), fn - 1)
        if fn.min() < 0 or fn.max() >= len(vn):
            raise InvalidMeshError(f"{path}: a face references a normal outside 1..{len(vn)}")
        normals = np.full((nv, 3), np.nan)
        vid, nid = f.ravel(), fn.ravel()
        normals[vid] = vn[nid]
        # each vertex must map to exactly one normal
        conflict = np.any(np.abs(vn[nid] - normals[vid]) > 0, axis=1)
        if conflict.any():
            v = int(vid[np.argmax(conflict)])
            raise InvalidMeshError(f"{path}: vertex {v} is given several different normals")
    return points, normals, f


def _read_triples(path, rows, linenos, tag) -> np.ndarray:
    """(n, 3) float64 from the split 'v' / 'vn' lines, or InvalidMeshError naming the first bad line."""
    try:
        return np.array(rows, dtype=np.float64).reshape(-1, 3)
    except ValueError:
        for row, lineno in zip(rows, linenos):
            try:
                if len(row) != 3:
                    raise ValueError
                [float(x) for x in row]
            except ValueError:
                raise InvalidMeshError(f"{path}:{lineno}: malformed {tag!r} line: needs 3 numbers, got "
                                       f"{' '.join(row)!r}") from None
        raise InvalidMeshError(f"{path}: malformed {tag!r} line") from None  # pragma: no cover


def load_object(path: Union[str, os.PathLike], center: Optional[Union[str, np.ndarray]] = "mass",
                inward_normals: Optional[np.ndarray] = None) -> GraspObject:
    """Load a Wavefront .obj mesh.

    Per-vertex normals in the file (``f v//vn``) are used as given: they must point
    into the object and have unit length (checked to 1e-6, never flipped).  A file
    without normals gets trimesh's outward vertex normals, negated.

    Args:
      path: the .obj file.
      center: torque origin: ``"mass"`` (centre of mass of the closed mesh, as in the paper),
        ``"centroid"`` (mean of the vertices), ``None``/``"file"`` (the file origin, as icrcpp),
        or a point (3,) in file coordinates.
      inward_normals: optional (S, 3) normals that replace the file's.
    """
    if not isinstance(path, (str, os.PathLike)):
        raise InvalidMeshError(f"a mesh path must be a string or path, got {type(path).__name__}: {path!r}")
    path = os.fspath(path)
    if isinstance(path, bytes):
        path = os.fsdecode(path)
    if not os.path.exists(path):
        raise InvalidMeshError(f"no such mesh file: {path}")
    if os.path.isdir(path):
        raise InvalidMeshError(f"{path} is a directory, not a mesh file")
    if not path.lower().endswith(".obj"):
        import trimesh
        try:
            mesh = trimesh.load(path, process=False, force="mesh")
        except Exception as exc:  # trimesh raises many kinds
            raise InvalidMeshError(f"trimesh cannot read {path}: {exc}") from None
        return from_trimesh(mesh, center=center, inward_normals=inward_normals, name=os.path.basename(path))
    points, normals, faces = _parse_obj(path)
    name = os.path.basename(path)
    if inward_normals is not None:
        normals = inward_normals
    elif normals is None and len(faces) and len(points):
        normals = -_outward_normals(points, faces)
    return _build(points, normals, faces, center, name)


def from_trimesh(mesh, center: Optional[Union[str, np.ndarray]] = "mass",
                 inward_normals: Optional[np.ndarray] = None, name: str = "") -> GraspObject:
    """Build an object from a ``trimesh.Trimesh``.

    trimesh's vertex normals point outward; they are negated unless ``inward_normals``
    (S, 3) is given.  Vertex order is kept as in ``mesh.vertices``.
    """
    if not (hasattr(mesh, "vertices") and hasattr(mesh, "faces")) or not hasattr(type(mesh), "vertex_normals"):
        hint = " (a trimesh.Scene: use scene.dump(concatenate=True))" if hasattr(mesh, "geometry") else ""
        raise InvalidMeshError(f"from_trimesh needs a trimesh.Trimesh, got {type(mesh).__name__}{hint}")
    points = _as_array(mesh.vertices, "points", "f", name)
    faces = _as_array(mesh.faces, "faces", "i", name)
    if inward_normals is None:
        if points.ndim != 2 or faces.ndim != 2 or not len(points) or not faces.size:
            normals = np.zeros_like(points)  # _validate names the real problem
        else:
            if faces.min() < 0 or faces.max() >= len(points):
                _validate(points, points, faces, name)  # names the bad face
            normals = -_outward_normals(points, faces, mesh)
    else:
        normals = inward_normals
    return _build(points, normals, faces, center, name, mesh_for_mass=mesh if _is_mass(center) else None)


def from_arrays(points: np.ndarray, inward_normals: np.ndarray, faces: np.ndarray,
                center: Optional[Union[str, np.ndarray]] = None, name: str = "") -> GraspObject:
    """Build an object from arrays: points (S, 3), inward unit normals (S, 3), faces (F, 3).

    ``center`` defaults to ``None`` (the arrays' own origin).
    """
    return _build(points, inward_normals, faces, center, name)
