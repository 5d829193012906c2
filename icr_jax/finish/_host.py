"""Host part: the exact float64 inclusion decisions of single vertices.

What the device leaves undecided (inclusion.py) is decided here, with the rule of
decision.py and no margin: the primitive test directly, the LP test by exact certificates
first (a column or a segment that satisfies every row: pass; a row, or a mix of two rows,
that every column violates: fail) and HiGHS on Algorithm 2's LP for the zones they leave open.
"""
from __future__ import annotations

import itertools
from functools import lru_cache

import numpy as np

from icr_jax.device._decision import thresholds, vertex_passes, zone_passes
from icr_jax.device._zone_table import is_padding

__all__ = ["lp_value", "decide_host", "primitive_host"]


def lp_value(G: np.ndarray) -> float:
    """Optimal z of Algorithm 2 (with z >= 0) for one zone, G (R, M), by HiGHS."""
    from scipy.optimize import Bounds, LinearConstraint, milp

    R, M = G.shape
    c = np.zeros(M + 1)
    c[-1] = 1.0
    # rows: G alpha - z <= 0, then sum(alpha) = 1; every variable >= 0
    A = np.zeros((R + 1, M + 1))
    A[:R, :M] = G
    A[:R, M] = -1.0
    A[R, :M] = 1.0
    lo = np.full(R + 1, -np.inf)
    hi = np.zeros(R + 1)
    lo[R] = hi[R] = 1.0
    # scipy's milp with no integer variables is HiGHS's LP solver with less input handling
    # than linprog's; presolve is off because it costs more than it saves on these small
    # dense LPs (the decisions are the same)
    res = milp(c, constraints=LinearConstraint(A, lo, hi), bounds=Bounds(0.0, np.inf),
               options={"presolve": False})
    if res.status != 0 or res.x is None:
        raise RuntimeError(f"HiGHS failed on an inclusion LP: {res.message}")
    return float(res.x[-1])


def decide_host(test: str, A: np.ndarray, e: np.ndarray, W: np.ndarray, count: int) -> tuple[bool, int]:
    """Exact float64 decision of one vertex W (M, K) against one finger's zones A (Z, R, K), e (Z, R).

    The LP test uses exact certificates first (a column or a segment that satisfies every row:
    pass; a row, or a mix of two rows, that every column violates: fail) and HiGHS only for
    the zones they leave open, most promising failures first.
    Returns (passes, number of LP solves).  ``count`` is the number of real zones.
    """
    rows = ~is_padding(e[:count])
    # a batched matmul, not einsum: this runs once per host decision
    G = np.matmul(A[:count], W.T) + e[:count][..., None]                  # (Z, R, M)
    G = np.where(rows[..., None], G, -np.inf)
    if test == "roa":
        return bool(np.any(G.max(axis=(0, 1)) < 0.0)), 0
    colmax = G.max(axis=1)                                                 # (Z, M)
    thr, _ = thresholds(test, 0.0)
    if test == "primitive":
        return bool(vertex_passes(zone_passes(colmax, thr))), 0
    return _decide_lp(G, rows, colmax, thr)


def _decide_lp(G: np.ndarray, rows: np.ndarray, colmax: np.ndarray, thr: float) -> tuple[bool, int]:
    """``decide_host``'s LP test from G (Z, R, M) (padded rows -inf), rows (Z, R) real, colmax (Z, M)."""
    if np.any(G.min(axis=2) > thr):                                        # one row fails a zone
        return False, 0
    open_zones = []                                                        # (z, its real rows)
    for z in np.flatnonzero(~zone_passes(colmax, thr)):
        Gz = G[z][rows[z]]
        if not _segment_ok_host(Gz, thr):
            open_zones.append((int(z), Gz))
    for _, Gz in open_zones:
        if _row_pair_fail_host(Gz, thr):
            return False, 0
    # the zone whose best single row comes closest to failing it goes first
    open_zones.sort(key=lambda zg: -zg[1].min(axis=1).max())
    solves = 0
    for _, Gz in open_zones:
        solves += 1
        if lp_value(Gz) > thr:
            return False, solves
    return True, solves


def primitive_host(normals: np.ndarray, offsets: np.ndarray, ids: np.ndarray, starts: np.ndarray,
                   W: np.ndarray) -> bool:
    """``decide_host``'s primitive test of one vertex W (M, K), from facet ids.

    The finger's zones are given as ``ids`` (L,), the real facet ids of its zones one zone after
    the other (``SearchZones.finger_ids``), and ``starts`` (C,), each zone's first position;
    ``normals`` (H, K) and ``offsets`` (H,) are the grasp's facets.  Each value a . w + e is made
    of the same products and sums as decide_host's (so the two decide alike, bit for bit), computed
    once per facet and laid out with the facets last, so that the zone maxima reduce a
    contiguous axis and no padded (C, R, K) gather per finger is needed.
    """
    G = np.matmul(W, normals.T)                                  # (M, H)
    G += offsets
    colmax = np.maximum.reduceat(np.take(G, ids, axis=1), starts, axis=1) if ids.size else G[:, :0]
    thr, _ = thresholds("primitive", 0.0)
    return bool(vertex_passes(zone_passes(colmax, thr, axis=0)))   # (M, C): columns first


@lru_cache(maxsize=None)
def _pairs(M: int):
    p = list(itertools.combinations(range(M), 2))
    if not p:
        return np.zeros(0, np.int32), np.zeros(0, np.int32)
    i, j = zip(*p)
    return np.array(i, np.int32), np.array(j, np.int32)


def _row_pair_fail_host(G: np.ndarray, thr: float, tries: int = 4) -> bool:
    """Some mix t row_a + (1 - t) row_b of one of the ``tries`` best rows with any row exceeds thr on every column.

    G (R, M).  Such a mix y is a dual certificate: every convex combination of columns violates it.
    """
    best = np.argsort(-G.min(axis=1))[:tries]
    for a in best:
        ga = G[a]
        d = ga[None, :] - G                       # value t d + G[b], t in [0, 1]
        with np.errstate(divide="ignore", invalid="ignore"):
            ratio = (thr - G) / np.where(d != 0, d, 1.0)
        lo = np.maximum(0.0, np.where(d > 0, ratio, -np.inf).max(axis=1))
        hi = np.minimum(1.0, np.where(d < 0, ratio, np.inf).min(axis=1))
        t = np.clip(0.5 * (lo + hi), 0.0, 1.0)
        val = (t[:, None] * ga[None, :] + (1.0 - t[:, None]) * G).min(axis=1)
        if np.any(val > thr):                      # the certificate is this value itself
            return True
    return False


def _segment_ok_host(G: np.ndarray, thr: float) -> bool:
    """Some segment between two columns of one zone G (R, M) lies <= thr on every row (every pair
    is tried; the device's twin, inclusion_lp._segment_ok, tries those through the best column)."""
    pi, pj = _pairs(G.shape[1])
    if pi.size == 0:
        return False
    c = G[:, pj]
    d = G[:, pi] - c
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = (thr - c) / np.where(d != 0, d, 1.0)
    hi = np.minimum(1.0, np.where(d > 0, ratio, np.inf).min(axis=0))
    lo = np.maximum(0.0, np.where(d < 0, ratio, -np.inf).max(axis=0))
    t = np.clip(0.5 * (lo + hi), 0.0, 1.0)
    val = (c + t * d).max(axis=0)
    return bool(np.any((lo <= hi) & (val <= thr)))
