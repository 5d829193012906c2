"""Task wrench spaces and their facet offsets eps_h (paper Sec. III, Alg. 1 line 3).

A TWS is a set of disturbance wrenches, in the same scaled units as the grasp's wrenches
(force units for forces, torque / lambda for torques).  For a GWS facet with inward unit
normal a_h, eps_h is the offset of the parallel hyperplane tangent to the TWS:
the radius for a sphere, max_t(-a_h . t) for a finite set.
"""
from __future__ import annotations

import dataclasses
import hashlib
from typing import Union

import numpy as np

from icr_jax.errors import InvalidTaskError, real_number

__all__ = ["SphereTWS", "InsphereTWS", "DiscreteTWS", "TaskWrenchSpace", "epsilon"]


@dataclasses.dataclass(frozen=True)
class SphereTWS:
    """A ball of absolute ``radius`` about the origin of the scaled wrench space."""

    radius: float

    def __post_init__(self):
        r = real_number(self.radius)
        if r is None or r < 0:
            raise InvalidTaskError(f"SphereTWS radius must be a finite number >= 0, got {self.radius!r}")
        object.__setattr__(self, "radius", r)

    def describe(self) -> dict:
        return {"kind": "sphere", "radius": float(self.radius)}


@dataclasses.dataclass(frozen=True)
class InsphereTWS:
    """A ball of radius ``scale`` x the grasp's own GWS insphere radius (the paper's Table I uses 0.75)."""

    scale: float = 0.75

    def __post_init__(self):
        c = real_number(self.scale)
        if c is None or not 0 <= c <= 1:
            raise InvalidTaskError(f"InsphereTWS scale must be a number in [0, 1], got {self.scale!r}")
        object.__setattr__(self, "scale", c)

    def describe(self) -> dict:
        return {"kind": "insphere", "scale": float(self.scale)}


@dataclasses.dataclass(frozen=True, eq=False)
class DiscreteTWS:
    """A finite set of disturbance wrenches (T, K) in scaled units; its convex hull is the TWS."""

    wrenches: np.ndarray

    def __post_init__(self):
        if isinstance(self.wrenches, (str, bytes)) or self.wrenches is None:
            raise InvalidTaskError(f"DiscreteTWS wrenches must be a (T, 6) or (T, 3) array, got {self.wrenches!r}")
        try:
            raw = np.asarray(self.wrenches)
        except Exception as exc:  # ragged nested lists
            raise InvalidTaskError(f"DiscreteTWS wrenches must be a rectangular (T, 6) or (T, 3) array: {exc}") from None
        if raw.dtype.kind not in "iufO":
            raise InvalidTaskError(f"DiscreteTWS wrenches must be real numbers, got dtype {raw.dtype}")
        try:
            w = raw.astype(np.float64)
        except (TypeError, ValueError):
            raise InvalidTaskError(f"DiscreteTWS wrenches must be real numbers, got {raw.dtype} values") from None
        if w.ndim != 2 or w.shape[0] == 0 or w.shape[1] not in (3, 6):
            raise InvalidTaskError(f"DiscreteTWS wrenches must have shape (T, 6) or (T, 3), got {w.shape}")
        if not np.all(np.isfinite(w)):
            raise InvalidTaskError(f"DiscreteTWS wrenches contain non-finite values (row "
                                   f"{int(np.argwhere(~np.isfinite(w))[0, 0])})")
        w.setflags(write=False)
        object.__setattr__(self, "wrenches", w)

    def describe(self) -> dict:
        """Kind, size and a sha256 of the wrenches (float64, row-major): two sets of the same size
        are told apart wherever conditions are compared (a sweep's header, shared zones)."""
        w = np.ascontiguousarray(self.wrenches, dtype="<f8")
        return {"kind": "discrete", "num_wrenches": int(w.shape[0]), "wrench_dim": int(w.shape[1]),
                "sha256": hashlib.sha256(w.tobytes()).hexdigest()}


TaskWrenchSpace = Union[SphereTWS, InsphereTWS, DiscreteTWS]


def epsilon(tws: TaskWrenchSpace, A: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Facet offsets eps (H,) of the TWS for GWS facets with inward normals A (H, K), offsets b (H,)."""
    H = A.shape[0]
    if isinstance(tws, SphereTWS):
        return np.full(H, float(tws.radius))
    if isinstance(tws, InsphereTWS):
        return np.full(H, float(tws.scale) * float(b.min()))
    if isinstance(tws, DiscreteTWS):
        if tws.wrenches.shape[1] != A.shape[1]:
            raise InvalidTaskError(f"DiscreteTWS wrenches have {tws.wrenches.shape[1]} entries, the grasp's "
                                   f"wrenches {A.shape[1]}")
        return (-(A @ tws.wrenches.T)).max(axis=1)
    raise InvalidTaskError(f"not a task wrench space: {tws!r}")


def radius(tws: TaskWrenchSpace, b: np.ndarray) -> float:
    """The ball radius of a spherical TWS for a GWS with offsets b (nan for a discrete TWS)."""
    if isinstance(tws, SphereTWS):
        return float(tws.radius)
    if isinstance(tws, InsphereTWS):
        return float(tws.scale) * float(b.min())
    return float("nan")
