"""Errors raised by icr_jax.

Every error a public function raises on bad input is an :class:`ICRError` (a
``ValueError``), so ``except icr.ICRError`` catches all of them.  Batch functions
never raise for a single grasp: they report a :class:`Status`
per grasp instead (diffrax style), and ``throw=True`` turns a bad status into
the matching error for eager use.
"""
from __future__ import annotations

import enum
import math
import numbers
from typing import Optional

import numpy as np


class Status(enum.IntEnum):
    """Outcome of one grasp (batch mode reports these instead of raising)."""

    OK = 0
    NOT_FORCE_CLOSURE = 1
    HULL_FAILED = 2
    TWS_NOT_CONTAINED = 3
    INVALID_GRASP = 4

    @property
    def label(self) -> str:
        return self.name.lower()


class ICRError(ValueError):
    """Base class of every error icr_jax raises on bad input or impossible tasks."""


class InvalidMeshError(ICRError):
    """The mesh cannot be used: missing/non-unit normals, NaN coordinates, bad faces, ..."""


class InvalidGraspError(ICRError):
    """The grasp ids are out of range, repeated, or of the wrong shape or dtype."""


class InvalidContactError(ICRError):
    """A contact model parameter is out of range (mu < 0, edges < 3, force <= 0, ...)."""


class InvalidTaskError(ICRError):
    """A task wrench space is malformed (negative radius, NaN wrenches, wrong shape)."""


class NotForceClosureError(ICRError):
    """The grasp wrench space does not contain the origin in its interior.

    ``insphere_radius`` holds min_h b_h (<= 1e-10 for a grasp that is not force closure).
    """

    def __init__(self, message: str, insphere_radius: float = float("nan")):
        super().__init__(message)
        self.insphere_radius = insphere_radius


class TWSNotContainedError(ICRError):
    """The task wrench space is not inside the grasp wrench space.

    ``worst_facet`` is the facet with the largest violation eps_h - b_h, ``violation`` that amount
    (-1 and nan from ``BatchResult.result(i, throw=True)``, which keeps no hulls; the message
    names both).
    """

    def __init__(self, message: str, worst_facet: int = -1, violation: float = float("nan")):
        super().__init__(message)
        self.worst_facet = worst_facet
        self.violation = violation


class HullError(ICRError):
    """Qhull failed on the grasp wrenches with every option set tried (or the hull is degenerate)."""


class CapacityError(ICRError):
    """A kernel capacity the caller fixed is too small for a grasp.

    Raised when a growth queue overflows at ``Method.max_queue_capacity`` (below that bound the
    engine re-allocates a larger queue and reruns, as an overflow flag asks it to), and when a
    grasp's zones do not fit a zone capacity given to ``kernels.prepare`` or ``zones``."""


class InvalidOptionError(ICRError):
    """An option has an unknown value (e.g. test="lps")."""


class SweepError(ICRError):
    """A sweep folder holds a sweep with other arguments, or files that cannot be read (icr_jax.sweep)."""


def _scalar(value, kinds: str) -> bool:
    """Whether ``value`` is one value of the numpy kinds ``kinds`` ("iu" integers, "iuf" reals,
    "b" bools): a Python number, a numpy or JAX scalar, or a 0-d array.  Python bools count as
    bools only; numpy scalars and arrays are judged by their dtype (a timedelta64 is no integer)."""
    if type(value) in (bool, int, float):
        return {bool: "b", int: "i", float: "f"}[type(value)] in kinds
    if not isinstance(value, (np.generic, np.ndarray)) and isinstance(value, numbers.Real) and "f" in kinds:
        return True   # e.g. fractions.Fraction
    try:
        a = np.asarray(value)
    except Exception:   # e.g. a tracer: parameters are host values
        return False
    return a.ndim == 0 and a.dtype.kind in kinds and not np.ma.is_masked(value)


def check_int(name: str, value, lo: int, hi: Optional[int] = None, error: type = None, hint: str = "") -> int:
    """``value`` as an int, or ``error`` (default InvalidOptionError) naming ``name`` unless it is
    an integer in lo..hi (``hi`` None: no upper bound); ``hint`` is added to the message.

    The one integer-argument rule: bools are refused (``True`` is an int to Python, never a
    count to a user); numpy and JAX integers and 0-d integer arrays are taken."""
    try:
        ok = _scalar(value, "iu") and lo <= int(value) and (hi is None or int(value) <= hi)
    except (TypeError, ValueError, OverflowError):
        ok = False
    if not ok:
        bound = f">= {lo}" if hi is None else f"in {lo}..{hi}"
        raise (error or InvalidOptionError)(f"{name} must be an integer {bound}{hint}, got {value!r}")
    return int(value)


def real_number(value, finite: bool = True) -> Optional[float]:
    """``value`` as a float if it is one real number (as :func:`check_int` takes integers: never
    a bool) and not nan (nor infinite, with ``finite``), else None: the one rule behind every
    real-valued parameter."""
    if not _scalar(value, "iuf"):
        return None
    try:
        v = float(value)
    except (TypeError, ValueError, OverflowError):   # e.g. an int beyond any float
        return None
    return v if (math.isfinite(v) if finite else not math.isnan(v)) else None


def check_bool(name: str, value, error: type = None) -> bool:
    """``value`` as a bool, or ``error`` (default InvalidOptionError) unless it is True or False
    (a numpy or JAX bool, or a 0-d bool array, included): "no" or 0 is not a flag."""
    if not _scalar(value, "b"):
        raise (error or InvalidOptionError)(f"{name} must be True or False, got {value!r}")
    return bool(value)


def error_for(status, message: str, insphere_radius: float = float("nan"), worst_facet: int = -1,
              violation: float = float("nan")) -> ICRError:
    """The ICRError subclass that reports a non-OK :class:`Status` (the one
    rule for every caller); the other arguments fill in its attributes where they are known."""

    status = Status(int(status))
    if status == Status.NOT_FORCE_CLOSURE:
        return NotForceClosureError(message, float(insphere_radius))
    if status == Status.TWS_NOT_CONTAINED:
        return TWSNotContainedError(message, int(worst_facet), float(violation))
    return {Status.HULL_FAILED: HullError, Status.INVALID_GRASP: InvalidGraspError}.get(status, ICRError)(message)
