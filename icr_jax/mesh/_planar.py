"""Planar objects (K = 3 wrenches): closed polygons whose vertices are the contact candidates.

A planar object is a :class:`~icr_jax.mesh.GraspObject` with (S, 2) points and inward unit
normals and ring "faces" (S, 2): edges (i, (i+1) % S), so every vertex has its two polygon
neighbours.  Wrenches are w = (f_x, f_y, tau_z / lam) (``wrenches.primitive_wrenches``); a
frictional planar cone has two edges, F (n -/+ mu t)/sqrt(1 + mu^2), plus the centre column
(0, F) if ``centre_wrench`` (the paper's planar example has two-edge cones: use
``Frictional(mu, centre_wrench=False)``; ``edges`` is ignored for planar objects).
Everything else (GWS, zones, the primitive / LP / Roa-Suarez tests, both explorations,
``compute_icr``) is dimension-generic.
"""
from __future__ import annotations

import dataclasses
from typing import Optional, Union

import numpy as np

from icr_jax.errors import InvalidMeshError, check_int, real_number
from icr_jax.mesh._object import GraspObject, build

__all__ = ["planar_object", "ellipse", "polygon_centroid"]


def polygon_centroid(points: np.ndarray) -> np.ndarray:
    """Area centroid (centre of mass of the uniform lamina) of a simple closed polygon (S, 2)."""
    p = np.asarray(points, dtype=np.float64)
    q = np.roll(p, -1, axis=0)
    cross = p[:, 0] * q[:, 1] - q[:, 0] * p[:, 1]
    area2 = cross.sum()
    if not abs(area2) > 1e-300:
        raise InvalidMeshError("the polygon has zero area: no centre of mass")
    return ((p + q) * cross[:, None]).sum(axis=0) / (3.0 * area2)


def planar_object(points: np.ndarray, inward_normals: np.ndarray,
                  center: Optional[Union[str, np.ndarray]] = None, name: str = "") -> GraspObject:
    """A closed polygon as a planar object.

    Args:
      points: (S, 2) vertices in order around the polygon (either orientation), S >= 3.
      inward_normals: (S, 2) unit normals pointing into the polygon (used as given, never flipped).
      center: torque origin: ``None``/``"file"`` (the arrays' origin, the default), ``"mass"`` (the
        polygon's area centroid; ``origin_kind`` is then ``"mass"``), ``"centroid"`` (mean of the
        vertices) or a point (2,).
      name: a label.
    Returns:
      GraspObject with ``dim == 2``, ``faces`` the (S, 2) ring edges (i, (i+1) % S).
    """
    p = np.asarray(points, dtype=np.float64)
    n = np.asarray(inward_normals, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 2:
        raise InvalidMeshError(f"planar points must have shape (S, 2), got {p.shape}")
    if p.shape[0] < 3:
        raise InvalidMeshError(f"a polygon needs at least 3 vertices, got {p.shape[0]}")
    S = p.shape[0]
    faces = np.stack([np.arange(S), (np.arange(S) + 1) % S], axis=1)
    mass = isinstance(center, str) and center == "mass"
    if mass:
        if not np.all(np.isfinite(p)):
            raise InvalidMeshError("non-finite polygon coordinates")
        center = polygon_centroid(p)
    if center is not None and not isinstance(center, str):
        # a tuple, not an array: mesh.build compares ``center == "mass"`` (ambiguous for arrays)
        center = tuple(float(x) for x in np.asarray(center, dtype=np.float64).reshape(-1))
    obj = build(p, n, faces, center, name)
    if mass:
        obj = dataclasses.replace(obj, origin_kind="mass")
    return obj


def ellipse(a: float = 2.0, b: float = 1.0, n: int = 60) -> GraspObject:
    """The ellipse x^2/a^2 + y^2/b^2 = 1 sampled at n equally spaced parameter angles.

    Vertex k is (a cos t_k, b sin t_k), t_k = 2 pi k / n (vertex 0 at (a, 0), counter-clockwise),
    with the inward unit normal -(b cos t_k, a sin t_k) / ||.||.  The origin is the ellipse's
    centre, which is its centre of mass (``origin_kind == "mass"``).
    """
    ra, rb = real_number(a), real_number(b)
    if ra is None or rb is None or not (ra > 0 and rb > 0):
        raise InvalidMeshError(f"ellipse semi-axes must be finite and > 0, got a={a!r}, b={b!r}")
    a, b = ra, rb
    n = check_int("n", n, 3, error=InvalidMeshError)
    t = 2.0 * np.pi * np.arange(n) / n
    pts = np.stack([a * np.cos(t), b * np.sin(t)], axis=1)
    nrm = -np.stack([b * np.cos(t), a * np.sin(t)], axis=1)
    nrm /= np.linalg.norm(nrm, axis=1, keepdims=True)
    obj = planar_object(pts, nrm, center=None, name=f"ellipse(a={a:g}, b={b:g}, n={int(n)})")
    return dataclasses.replace(obj, origin_kind="mass")
