"""Loading: a mesh file, a trimesh or arrays become a :class:`GraspObject`.

The loading pipeline is one module per step: :mod:`icr_jax.mesh._formats` (reading files),
:mod:`icr_jax.mesh._welding` (one vertex per position, clean faces), :mod:`icr_jax.mesh._normals` (bodies,
orientation, the ``normals=`` policy), :mod:`icr_jax.mesh._graph` (the vertex graph); this module
runs them in order and :mod:`icr_jax.mesh._object` assembles the object.
"""
from __future__ import annotations

import os
import warnings
from typing import Optional, Union

import numpy as np

from icr_jax.errors import InvalidMeshError
from icr_jax.mesh import _formats as formats
from icr_jax.mesh import _normals as nmod
from icr_jax.mesh import _welding as welding
from icr_jax.mesh._graph import edge_graph
from icr_jax.mesh._object import GraspObject, MeshWarning, as_array, build, validate
from icr_jax.mesh._refinement import CREASE_ANGLE, check_surface, refine, resolve_resolution

__all__ = ["load_object", "from_trimesh", "from_arrays"]


def _from_raw(raw: formats.RawMesh, center, inward_normals, policy: str, name: str) -> GraspObject:
    """Weld, choose normals (the policy), report every change once, build."""
    if policy not in nmod.POLICIES:
        raise InvalidMeshError(f"normals must be one of {nmod.POLICIES}, got {policy!r}")
    points = as_array(raw.points, "points", "f", name)
    faces = as_array(raw.faces, "faces", "i", name)
    if faces.ndim != 2 or faces.shape[1] != 3:
        raise InvalidMeshError(f"faces must have shape (F, 3), got {faces.shape}" + (f" in {name}" if name else ""))
    validate(points, None, faces, name, stop_at_normals=True)
    V = len(points)
    where = f" in {name}" if name else ""
    if policy == "file":   # strict: the vertex list as it is (icrcpp's ids), refused where unusable
        used = np.zeros(V, bool)
        used[faces.ravel()] = True
        if not used.all():
            raise InvalidMeshError(f"vertex {int(np.argmin(used))} is used by no face{where} "
                                   f"({int((~used).sum())} unreferenced vertices; normals='auto' drops them)")
        w = welding.unwelded(points, faces)
        dup = welding.coincident(points)
        changes = [f"{dup} vertices share their position with another; normals='file' keeps them apart "
                   f"(normals='auto' welds them)"] if dup else []
    else:
        w = welding.weld(points, faces)
        if not len(w.faces):
            raise InvalidMeshError(f"no face is left after removing degenerate and repeated faces{where}")
        changes = welding.report(w, V)
    indptr, indices = edge_graph(w.faces, len(w.points))
    nb, body = nmod.bodies(indptr, indices)
    inner = nmod.internal_bodies(w.points, w.faces, body, nb)
    # "file" orients nothing by itself, so the internal bodies only stop being graspable there
    keep = inner if policy != "file" and inward_normals is None else ()
    if inward_normals is not None:
        n = as_array(inward_normals, "normals", "f", name)
        if n.ndim == 2 and n.shape == (V, 3) and w.changed:
            n = n[w.file_ids]
        source = "given"
    else:
        ch = nmod.choose_normals(policy, w.points, w.faces, body, nb, raw.normals,
                                 None if raw.corner_normals is None else raw.corner_normals[w.face_index], keep)
        if ch.normals is None:   # "file" and the file's normals do not give one per vertex
            if ch.source == "some face corners carry no normal":
                raise InvalidMeshError(f"{name}: some faces carry no normal index (use 'f v//vn' throughout)")
            raise InvalidMeshError(f"{name}: vertex {int(w.file_ids[ch.changes[0]])} is given several different "
                                   f"normals (normals='file' needs one per vertex; 'auto' or 'geometry' computes them)")
        n, source = ch.normals, ch.source
        changes += ch.changes
        bad = np.linalg.norm(n, axis=1) == 0
        if bad.any():
            raise InvalidMeshError(f"vertex {int(w.file_ids[np.argmax(bad)])} has no geometric normal (the normals "
                                   f"of its faces cancel){where}")
    note = nmod.internal_note(body, inner, oriented=bool(len(keep)))
    if note:
        changes.append(note)
    info = {"normals": policy, "normals_source": source, "changes": changes, "num_file_vertices": V,
            "welded_vertices": w.merged, "dropped_vertices": w.dropped_vertices,
            "removed_faces": w.repeated_vertex_faces + w.zero_area_faces + w.duplicate_faces,
            "numbering": "object" if w.changed else "file", "internal_bodies": inner.tolist()}
    if changes:
        warnings.warn(f"{name or 'mesh'}: " + "; ".join(changes), MeshWarning, stacklevel=3)
    fmap = w.file_map if w.changed else None
    fids = w.file_ids if w.changed else None
    obj = build(w.points, n, w.faces, center, name, file_map=fmap, file_ids=fids, info=info,
                 graph=(indptr, indices, nb, body))
    return obj


def load_object(path: Union[str, os.PathLike], center: Optional[Union[str, np.ndarray]] = "mass",
                inward_normals: Optional[np.ndarray] = None, normals: str = "auto", resolution=None,
                surface: str = "smooth", crease_angle: Optional[float] = None) -> GraspObject:
    """Load a mesh file: ``.obj``, ``.stl`` (binary or ASCII), ``.ply``, ``.off``, ``.glb``, ``.gltf``.

    The file becomes a surface (:mod:`icr_jax.mesh._welding`): corners at one position (exactly
    equal, or within 1e-8 of the bounding-box diagonal, or within 4 float32 ULPs of the largest
    |coordinate| where that is larger, so corners that float32 files round differently are
    welded at any scale) are one vertex, unreferenced vertices are dropped, degenerate and
    repeated faces removed.  A clean file keeps every vertex id.
    ``obj.file_ids`` / ``obj.file_map`` / ``obj.to_object_ids`` map between the numberings.

    Normals (:mod:`icr_jax.mesh._normals`), one inward unit normal per welded vertex:

    - ``"auto"`` (default): the file's normals where every welded vertex has one consistent
      normal (its corners agree to 1e-6) of length within 1e-3 of 1: lengths within 1e-6 are used
      exactly as written, the others renormalised; a body whose normals point outwards
      (their sum against the geometric inward normals is negative) is turned inwards.
      Otherwise (corners disagree, some missing, lengths off, none in the file): the
      angle-weighted normals of the welded surface, oriented inwards per body.
    - ``"file"``: the strict reference behaviour (icrcpp's ids and normals): nothing welded or
      dropped (unreferenced vertices are an error; coincident ones are kept apart, with a
      warning), one normal per vertex, unit to 1e-6, used as given, never flipped (a file
      without normals gets the geometric ones).
    - ``"geometry"``: always the angle-weighted inward normals.

    Internal bodies (enclosed by another body: debris or a cavity inside a scanned shell;
    :func:`icr_jax.mesh._normals.internal_bodies`) are listed in ``obj.info["internal_bodies"]``
    (body labels, always present); ``obj.graspable`` is False on them, so ``random_grasps``
    never puts a finger there.  ``"auto"`` and ``"geometry"`` do not orient them by their own
    volume: file normals are used as given, geometric ones follow the winding as written
    (taken as outward).  ``"file"`` reports them and changes nothing else.

    Every change (welded, dropped, renormalised, flipped, recomputed, centre fallback) is
    reported once with a :class:`MeshWarning` and listed in ``obj.info["changes"]``, as are
    internal bodies.

    Args:
      path: the mesh file.
      center: torque origin: ``"mass"`` (centre of mass of the closed mesh, as in the paper; on a
        mesh that is not closed, with a warning, the area-weighted surface centroid),
        ``"centroid"`` (mean of the vertices), ``None``/``"file"`` (the file origin, as icrcpp),
        or a point (3,) in file coordinates.
      inward_normals: optional normals that replace the file's, (V, 3) in file numbering or
        (S, 3) in object numbering (checked unit to 1e-6, used as given).
      normals: ``"auto"``, ``"file"`` or ``"geometry"``.
      resolution: refine the loaded surface (:func:`icr_jax.refine`) until every edge is at most
        this long: a length in the mesh's units, ``"auto"`` (sqrt(surface area / 20000),
        ``refinement.auto_max_edge``; the command line's default for a file), or None / ``"none"``
        (default: the mesh as given, as icrcpp).  The command line with the same value gives
        the same object.
      surface, crease_angle: the surface model of the refinement (``"smooth"`` or ``"flat"``;
        degrees, default ``refinement.CREASE_ANGLE``); see :mod:`icr_jax.mesh._refinement`.
    """
    check_surface(surface)   # before the file is read
    if not isinstance(path, (str, os.PathLike)):
        raise InvalidMeshError(f"a mesh path must be a string or path, got {type(path).__name__}: {path!r}")
    path = os.fspath(path)
    if isinstance(path, bytes):
        path = os.fsdecode(path)
    if not os.path.exists(path):
        raise InvalidMeshError(f"no such mesh file: {path}")
    if os.path.isdir(path):
        raise InvalidMeshError(f"{path} is a directory, not a mesh file")
    raw = formats.read_mesh(path)
    name = os.path.basename(path)
    try:
        obj = _from_raw(raw, center, inward_normals, normals, name)
    except InvalidMeshError as exc:
        msg = str(exc)
        raise InvalidMeshError(msg if (name in msg or path in msg) else f"{path}: {msg}") from None
    h = resolve_resolution(obj, resolution)
    if h is None:
        return obj
    return refine(obj, h, surface=surface, crease_angle=CREASE_ANGLE if crease_angle is None else crease_angle)


def from_trimesh(mesh, center: Optional[Union[str, np.ndarray]] = "mass",
                 inward_normals: Optional[np.ndarray] = None, name: str = "", normals: str = "auto") -> GraspObject:
    """Build an object from a ``trimesh.Trimesh``, welded and with normals as :func:`load_object`.

    trimesh's vertex normals, when it holds some from the file, play the file's normals
    (trimesh's convention is outward: ``"auto"`` turns them in); otherwise the normals are the
    angle-weighted geometric ones.  Vertex order is kept as in ``mesh.vertices`` where clean.
    """
    if not (hasattr(mesh, "vertices") and hasattr(mesh, "faces")) or not hasattr(type(mesh), "vertex_normals"):
        hint = " (a trimesh.Scene: use scene.to_geometry())" if hasattr(mesh, "geometry") else ""
        hint = hint.replace("to_geometry()", "dump(concatenate=True) or scene.to_geometry()")
        raise InvalidMeshError(f"from_trimesh needs a trimesh.Trimesh, got {type(mesh).__name__}{hint}")
    points = as_array(mesh.vertices, "points", "f", name)
    faces = as_array(mesh.faces, "faces", "i", name)
    vn = corner = None
    if formats.has_file_normals(mesh) and points.ndim == 2 and faces.ndim == 2 and faces.size:
        vn = np.asarray(mesh.vertex_normals, dtype=np.float64)
        corner = faces if vn.shape == points.shape else None
        vn = vn if corner is not None else None
    if inward_normals is None and points.ndim == 2 and points.shape[0] == 0:
        raise InvalidMeshError(f"the mesh has no vertices{' in ' + name if name else ''}")
    return _from_raw(formats.RawMesh(points, faces, vn, corner), center, inward_normals, normals, name)


def from_arrays(points: np.ndarray, inward_normals: np.ndarray, faces: np.ndarray,
                center: Optional[Union[str, np.ndarray]] = None, name: str = "") -> GraspObject:
    """Build an object from arrays: points (S, 3), inward unit normals (S, 3), faces (F, 3).

    The strict path: nothing is welded, dropped or renormalised; ids are kept as given.
    ``center`` defaults to ``None`` (the arrays' own origin).  Internal bodies are reported
    (a MeshWarning, ``info["internal_bodies"]``, ``graspable``) as by :func:`load_object`.
    """
    return build(points, inward_normals, faces, center, name)
