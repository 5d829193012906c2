"""Mesh stage, reading formats: a mesh file as its raw vertex list, faces and per-corner normals.

``.obj`` is parsed here (so that its vertex list, and with it the vertex ids, is exactly the
file's, and ``f v/vt/vn`` corner normals are kept per corner); ``.stl`` (binary and ASCII),
``.ply``, ``.off``, ``.glb`` and ``.gltf`` are read with trimesh (``process=False``: nothing
merged or reordered), a scene being concatenated into one mesh with its node transforms
applied.  Anything that cannot be read is an :class:`~icr_jax.errors.InvalidMeshError` naming
the file and the reason.
"""
from __future__ import annotations

import os
from typing import NamedTuple, Optional

import numpy as np

from icr_jax.errors import InvalidMeshError

__all__ = ["RawMesh", "read_mesh", "FORMATS"]

FORMATS = (".obj", ".stl", ".ply", ".off", ".glb", ".gltf")


class RawMesh(NamedTuple):
    """A file as written.

    Attributes:
      points: (V, 3) float64 the file's vertex list.
      faces: (F, 3) int64 triangles (polygons fan-triangulated), ids in 0..V-1.
      normals: (K, 3) float64 normal vectors of the file, or None if it has none.
      corner_normals: (F, 3) int64 index into ``normals`` of every face corner, -1 where a
        corner has none; None if the file has no normals.
      source: how the normals were given ("obj vn", "trimesh vertex normals", "").
    """

    points: np.ndarray
    faces: np.ndarray
    normals: Optional[np.ndarray]
    corner_normals: Optional[np.ndarray]
    source: str = ""


def _parse_obj(path) -> RawMesh:
    """Read the v, vn and f lines of a Wavefront .obj (faces fan-triangulated; others ignored)."""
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
    if not vns:
        return RawMesh(points, f, None, None)
    vn = _read_triples(path, vns, vnline, "vn")
    fn = np.array(fnorm, dtype=np.int64).reshape(-1, 3)
    fn = np.where(fn < 0, fn + len(vn), fn - 1)       # 1-based, negative from the end; 0 -> -1: none
    given = np.array(fnorm, dtype=np.int64).reshape(-1, 3) != 0
    if (given & ((fn < 0) | (fn >= len(vn)))).any():
        raise InvalidMeshError(f"{path}: a face references a normal outside 1..{len(vn)}")
    return RawMesh(points, f, vn, np.where(given, fn, -1), "obj vn")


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




def has_file_normals(mesh) -> bool:
    """Whether trimesh took vertex normals from the file (they sit in its cache, not computed)."""
    try:
        return "vertex_normals" in mesh._cache.cache
    except AttributeError:  # pragma: no cover - another trimesh layout: treat as none
        return False


def _read_trimesh(path: str) -> RawMesh:
    import trimesh

    try:
        loaded = trimesh.load(path, process=False)
    except Exception as exc:  # trimesh raises many kinds
        raise InvalidMeshError(f"cannot read {path}: {type(exc).__name__}: {exc}") from None
    if isinstance(loaded, trimesh.Scene):
        if not loaded.geometry:
            raise InvalidMeshError(f"cannot read {path}: the scene holds no geometry")
        try:
            loaded = loaded.to_geometry()
        except Exception as exc:
            raise InvalidMeshError(f"cannot read {path}: the scene cannot be concatenated: {exc}") from None
    if not isinstance(loaded, trimesh.Trimesh):
        raise InvalidMeshError(f"cannot read {path}: it holds a {type(loaded).__name__}, not a triangle mesh")
    points = np.asarray(loaded.vertices, dtype=np.float64)
    faces = np.asarray(loaded.faces, dtype=np.int64).reshape(-1, 3)
    if has_file_normals(loaded) and len(points):
        vn = np.asarray(loaded.vertex_normals, dtype=np.float64)
        if vn.shape == points.shape:
            return RawMesh(points, faces, vn, faces.copy(), "file vertex normals")
    return RawMesh(points, faces, None, None)


def read_mesh(path: str) -> RawMesh:
    """The raw mesh of ``path`` (an existing file): .obj parsed here, other formats by trimesh."""
    ext = os.path.splitext(path)[1].lower()
    if ext == ".obj":
        return _parse_obj(path)
    if os.path.getsize(path) == 0:
        raise InvalidMeshError(f"cannot read {path}: the file is empty")
    if ext not in FORMATS:
        raise InvalidMeshError(f"cannot read {path}: unknown mesh format {ext or '(no extension)'!r}; "
                               f"known: {', '.join(FORMATS)}")
    return _read_trimesh(path)
