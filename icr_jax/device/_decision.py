"""The inclusion decision rule and its band: the one definition every form of the test uses.

For a candidate vertex and one zone of its finger, G[r, m] = a_r . w_m + e_r (rows r: the
zone's facets, columns m: the vertex's primitive wrenches), and a column's value is its
maximum over the rows, colmax[m] = max_r G[r, m].

* Primitive test: the zone passes iff some column has colmax <= 0 (ties pass), and the vertex
  passes iff it passes every zone of its finger.
* LP test: the same with the threshold ``LP_THRESHOLD`` in place of 0, for the value of the
  zone's matrix game (inclusion.py).

The host decides in float64 with no margin (``thresholds(test, 0.0)``): that is the
decision.  The device computes G in its own precision and *certifies* only what holds with
the margin ``band`` (``band_for``) that bounds its rounding: a column <= threshold - band
proves a pass, a zone where every column is > threshold + band proves a fail; what is in
between is undecided and goes to the host.  So every form (the lane kernel, the native
kernel, the dense kernel, the host) decides alike wherever the device decides at all.

The functions work on numpy and JAX arrays alike (array methods and operators only).
"""
from __future__ import annotations

import numpy as np

__all__ = ["LP_THRESHOLD", "TESTS", "band_for", "thresholds", "column_passes", "column_fails", "column_may_pass",
           "zone_passes", "zone_fails", "vertex_passes", "vertex_decided"]

LP_THRESHOLD = 1e-9
TESTS = ("primitive", "lp", "roa")


def band_for(dtype, scale: float) -> float:
    """Decision margin for values of magnitude ``scale`` computed in ``dtype``.

    A value a.w + e sums 7 products of unit-scale terms (6 wrench coordinates and the offset):
    64 ulps of the scale bounds its rounding error with room to spare (float32: 7.6e-6 x scale,
    float64: 1.4e-14 x scale).
    """
    return float(64.0 * np.finfo(np.dtype(dtype)).eps * scale)


def thresholds(test: str, band):
    """(pass at or below, fail above) for ``test`` with margin ``band`` (a float or an array).

    ``band`` 0 gives the exact decision (the host's); the device's band covers its rounding.
    """
    thr = LP_THRESHOLD if test == "lp" else 0.0
    return thr - band, thr + band


def column_passes(colmax, tp):
    """A column whose maximum over the zone's rows is <= tp certifies that the zone passes."""
    return colmax <= tp


def column_fails(colmax, tf):
    """A column above tf on some row cannot satisfy the zone (with the margin: certainly)."""
    return colmax > tf


def column_may_pass(colmax, tf):
    """The complement of ``column_fails``: a column not (yet) above tf."""
    return colmax <= tf


def zone_passes(colmax, tp, axis=-1):
    """Zones with some certifying column; colmax (..., M) with the columns along ``axis``."""
    return column_passes(colmax, tp).any(axis=axis)


def zone_fails(colmax, tf, axis=-1):
    """Zones where every column fails (primitive test); a lower bound of colmax (the maxima over
    some of the rows) that fails also proves it."""
    return column_fails(colmax, tf).all(axis=axis)


def vertex_passes(zpass, axis=-1):
    """A vertex passes when it passes every zone of its finger (zones along ``axis``)."""
    return zpass.all(axis=axis)


def vertex_decided(passes, zfail, axis=-1):
    """Certified: a pass, or some zone certainly failed."""
    return passes | zfail.any(axis=axis)
