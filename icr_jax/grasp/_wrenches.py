"""Primitive wrenches of every vertex (host, float64).

w = (R f, (p x R f + R tau_local) / lambda) with R the minimal rotation taking z to the
inward normal (docs/conventions.md).  Planar objects: w = (f_x, f_y, (p x f)_z / lambda).
"""
from __future__ import annotations

import numpy as np

from icr_jax.grasp._contact import ContactModel
from icr_jax.mesh._object import GraspObject

__all__ = ["rotations", "primitive_wrenches", "wrench_table"]

_ANGLE_EPS = 1e-10


def rotations(normals: np.ndarray) -> np.ndarray:
    """(S, 3, 3) minimal rotations taking z = (0, 0, 1) to each unit normal (S, 3).

    Axis z x n, angle acos(z.n) (argument clipped to [-1, 1]); identity below 1e-10,
    diag(1, -1, -1) within 1e-10 of pi.
    """
    n = np.asarray(normals, dtype=np.float64)
    angle = np.arccos(np.clip(n[:, 2], -1.0, 1.0))
    axis = np.stack([-n[:, 1], n[:, 0], np.zeros(len(n))], axis=1)  # z x n
    norm = np.linalg.norm(axis, axis=1, keepdims=True)
    k = axis / np.where(norm > 0, norm, 1.0)
    c, s = np.cos(angle)[:, None, None], np.sin(angle)[:, None, None]
    K = np.zeros((len(n), 3, 3))
    K[:, 0, 1], K[:, 0, 2] = -k[:, 2], k[:, 1]
    K[:, 1, 0], K[:, 1, 2] = k[:, 2], -k[:, 0]
    K[:, 2, 0], K[:, 2, 1] = -k[:, 1], k[:, 0]
    R = c * np.eye(3) + (1 - c) * np.einsum("si,sj->sij", k, k) + s * K
    R[angle < _ANGLE_EPS] = np.eye(3)
    R[np.abs(angle - np.pi) < _ANGLE_EPS] = np.diag([1.0, -1.0, -1.0])
    return R


def primitive_wrenches(obj: GraspObject, contact: ContactModel) -> np.ndarray:
    """Every vertex's primitive wrenches.

    Returns:
      (S, M, K) float64: M columns per vertex in the contact model's order, K = 6
      (force, torque / lambda) for 3-D objects and K = 3 for planar ones.
    """
    cols = contact.local_columns(obj.dim)
    p, n, lam = obj.points, obj.normals, obj.lam
    if obj.dim == 2:
        t = np.stack([-n[:, 1], n[:, 0]], axis=1)  # tangent: n rotated by +90 degrees
        f = cols[None, :, 0:1] * t[:, None, :] + cols[None, :, 1:2] * n[:, None, :]  # (S, M, 2)
        tau = p[:, None, 0] * f[..., 1] - p[:, None, 1] * f[..., 0]
        return np.concatenate([f, tau[..., None] / lam], axis=-1)
    R = rotations(n)
    f = np.einsum("sij,mj->smi", R, cols[:, :3])               # (S, M, 3)
    # R (0, 0, t) = t R e_z: the rotated z, not the file normal (unit only to 1e-6)
    tau = np.cross(p[:, None, :], f) + cols[None, :, 3:4] * R[:, None, :, 2]
    return np.concatenate([f, tau / lam], axis=-1)


def wrench_table(obj: GraspObject, contact: ContactModel) -> np.ndarray:
    """``primitive_wrenches(obj, contact)`` as a read-only (S, M, K) float64 array.

    Pure: nothing is kept on the object.  Whoever needs the table more than once holds it
    (an Engine keeps its own; ``random_grasps`` and ``kernels.prepare`` take one from the caller).
    """
    W = primitive_wrenches(obj, contact)
    W.setflags(write=False)
    return W
