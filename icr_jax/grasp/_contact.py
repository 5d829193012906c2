"""Contact models.  Hashable, static descriptions of the local wrench cone.

Local frame (docs/conventions.md): z along the inward normal.  ``local_columns`` returns the
cone's columns in the order the reference library uses:

* ``Frictionless``: (0, 0, F).
* ``Frictional``: the centre column (0, 0, F) (if ``centre_wrench``), then L edges
  F (sin a cos t_k, sin a sin t_k, cos a), a = atan(mu), t_k = -pi + 2 pi k / L.
* ``SoftFinger``: the frictional columns, then (0, 0, F) with torsion +mu_t F and -mu_t F
  about the normal.

Every column has norm F (the edges are not (1, mu) vectors).  A planar (dim 2) frictional cone
has exactly two edges, n -/+ mu t, whatever ``edges`` says; ``edges=2`` is accepted for it and
refused (InvalidContactError) only when a 3-D cone is built from it.
"""
from __future__ import annotations

import dataclasses
import math
from typing import Union

import numpy as np

from icr_jax.errors import InvalidContactError, check_bool, check_int, real_number

__all__ = ["Frictionless", "Frictional", "SoftFinger", "ContactModel"]


#: Largest number of cone edges accepted (a hull of N (L + 1) wrenches in 6-D is already
#: far beyond any practical size there; the check keeps a typo from allocating S x L wrenches).
MAX_EDGES = 1024


def _real(name, x, ok, want):
    """``x`` as a float if it is a real number (not a bool) satisfying ``ok``, else InvalidContactError."""
    v = real_number(x)
    if v is None or not ok(v):
        raise InvalidContactError(f"{name} must be {want}, got {x!r}")
    return v


def _check_force(force):
    return _real("force", force, lambda v: v > 0, "a finite number > 0")


def _check_mu(name, mu):
    return _real(name, mu, lambda v: v >= 0, "a finite number >= 0")


def _set(obj, field, value):
    object.__setattr__(obj, field, value)  # normalise numpy scalars to plain Python numbers (JSON, repr)


@dataclasses.dataclass(frozen=True)
class Frictionless:
    """Frictionless point contact: one column, the normal force of magnitude ``force``."""

    force: float = 1.0

    def __post_init__(self):
        _set(self, "force", _check_force(self.force))

    @property
    def kind(self) -> str:
        return "frictionless"

    def num_columns(self, dim: int = 3) -> int:
        return 1

    def local_columns(self, dim: int = 3) -> np.ndarray:
        """(M, 4) local columns (fx, fy, fz, tau_n) for dim 3; (M, 2) (f_t, f_n) for dim 2."""
        if dim == 2:
            return np.array([[0.0, self.force]])
        return np.array([[0.0, 0.0, self.force, 0.0]])

    def describe(self) -> dict:
        return {"kind": self.kind, "force": self.force}


@dataclasses.dataclass(frozen=True)
class Frictional:
    """Point contact with Coulomb friction, the cone linearised with ``edges`` edges.

    Args:
      mu: friction coefficient (>= 0; mu = 0 gives L copies of the normal force).
      edges: L, number of cone edges, 2..MAX_EDGES.  A 3-D cone needs L >= 3 (checked when its
        columns are built); planar cones always have 2, so ``edges`` is ignored there.
      force: F, the magnitude of every column.
      centre_wrench: prepend the centre column (0, 0, F), as the reference library does.
    """

    mu: float
    edges: int = 8
    force: float = 1.0
    centre_wrench: bool = True

    def __post_init__(self):
        _set(self, "mu", _check_mu("mu", self.mu))
        _set(self, "force", _check_force(self.force))
        _set(self, "edges", check_int("edges", self.edges, 2, MAX_EDGES, InvalidContactError,
                                      " (>= 3 for a 3-D object)"))
        _set(self, "centre_wrench", check_bool("centre_wrench", self.centre_wrench, InvalidContactError))

    @property
    def kind(self) -> str:
        return "frictional"

    def num_columns(self, dim: int = 3) -> int:
        return (2 if dim == 2 else self._edges_3d()) + int(self.centre_wrench)

    def _edges_3d(self) -> int:
        if self.edges < 3:
            raise InvalidContactError(f"edges={self.edges} describes a planar cone; a 3-D friction "
                                      f"cone needs edges >= 3")
        return int(self.edges)

    def _force_columns(self, dim):
        F, a = float(self.force), math.atan(self.mu)
        cols = [[0.0, F]] if dim == 2 else [[0.0, 0.0, F]]
        cols = cols if self.centre_wrench else []
        if dim == 2:
            # n -/+ mu t, normalised to F; ordered as the 3-D edges at t = -pi, 0
            cols += [[-F * math.sin(a), F * math.cos(a)], [F * math.sin(a), F * math.cos(a)]]
            return np.array(cols)
        L = self._edges_3d()
        th = -np.pi + 2.0 * np.pi * np.arange(L) / L
        edges = np.stack([F * np.sin(a) * np.cos(th), F * np.sin(a) * np.sin(th),
                          np.full(L, F * np.cos(a))], axis=1)
        return np.concatenate([np.array(cols).reshape(-1, 3), edges], axis=0)

    def local_columns(self, dim: int = 3) -> np.ndarray:
        """(M, 4) local columns (fx, fy, fz, tau_n) for dim 3; (M, 2) (f_t, f_n) for dim 2."""
        f = self._force_columns(dim)
        if dim == 2:
            return f
        return np.concatenate([f, np.zeros((f.shape[0], 1))], axis=1)

    def describe(self) -> dict:
        return {"kind": self.kind, "mu": self.mu, "edges": int(self.edges), "force": self.force,
                "centre_wrench": self.centre_wrench}


@dataclasses.dataclass(frozen=True)
class SoftFinger(Frictional):
    """Soft-finger contact: the frictional cone plus two torsion columns.

    The torsion columns are (0, 0, F) with a torque of +mu_t F and -mu_t F about the normal
    (divided by lambda like every torque).  ``mu_t`` (>= 0, a keyword) has no default, as
    ``mu`` has none: with mu_t = 0 the torsion columns would be copies of the centre column.
    """

    mu_t: float = dataclasses.field(kw_only=True)

    def __post_init__(self):
        super().__post_init__()
        _set(self, "mu_t", _check_mu("mu_t", self.mu_t))

    @property
    def kind(self) -> str:
        return "soft_finger"

    def num_columns(self, dim: int = 3) -> int:
        if dim == 2:
            raise InvalidContactError("soft-finger contacts exist only for 3-D objects")
        return super().num_columns(dim) + 2

    def local_columns(self, dim: int = 3) -> np.ndarray:
        if dim == 2:
            raise InvalidContactError("soft-finger contacts exist only for 3-D objects")
        base = super().local_columns(dim)
        F, t = float(self.force), float(self.mu_t) * float(self.force)
        tors = np.array([[0.0, 0.0, F, t], [0.0, 0.0, F, -t]])
        return np.concatenate([base, tors], axis=0)

    def describe(self) -> dict:
        d = super().describe()
        d["mu_t"] = self.mu_t
        return d


ContactModel = Union[Frictionless, Frictional, SoftFinger]
