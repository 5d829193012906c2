"""Stage 3b: primitive search zones (host), padded to static capacities.

For every GWS vertex v owned by finger n = v // M, its zone is the set of facets
incident to v, shifted to touch the TWS: {w : a_h . w + eps_h <= 0, h in rho_v}
(paper Eq. 7-8, DESIGN.md 6).  Zones are stored gathered and padded so one compiled
kernel serves many grasps:

* ``A``: (N, Z, R, K) the zone's facet normals, ``e``: (N, Z, R) their eps.
* Padding rows have A = 0 and e = PAD (a large negative number): a_h . w + e_h = PAD <= 0,
  so padding never fails a zone, and a padded zone passes every vertex.
"""
from __future__ import annotations

from typing import NamedTuple, Optional

import numpy as np

from .gws import GraspWrenchSpace

__all__ = ["SearchZones", "search_zones", "bucket", "PAD"]

PAD = -1e30


class SearchZones(NamedTuple):
    """Padded primitive search zones of one grasp (host numpy, float64).

    Attributes:
      A: (N, Z, R, K) inward facet normals of each zone's facets.
      e: (N, Z, R) eps of those facets (PAD where padded).
      count: (N,) number of real zones per finger.
      facets: (N, Z, R) facet ids into the GWS (-1 where padded).
    """

    A: np.ndarray
    e: np.ndarray
    count: np.ndarray
    facets: np.ndarray

    @property
    def capacity(self) -> tuple:
        """(Z, R): zone and facets-per-zone capacity."""
        return self.e.shape[1], self.e.shape[2]


def bucket(n: int, base: int = 32) -> int:
    """Round a size up to the next of base, 1.5 base, 2 base, 3 base, 4 base, 6 base, ...

    Every distinct capacity compiles the kernels anew (seconds each), so capacities come in
    few sizes; the price is at most 50% padding.
    """
    n = max(int(n), 1)
    q = base
    while q < n:
        q = q * 3 // 2 if (q & (q - 1)) == 0 else q * 4 // 3
    return q


def zone_lists(gws: GraspWrenchSpace, n_fingers: int) -> list:
    """Per finger, a list of (vertex point id, sorted facet ids) for each GWS vertex of that finger."""
    M = gws.num_columns
    H, K = gws.simplices.shape
    pid = gws.simplices.ravel()
    fid = np.repeat(np.arange(H), K)
    order = np.lexsort((fid, pid))
    pid, fid = pid[order], fid[order]
    starts = np.searchsorted(pid, gws.vertices, side="left")
    ends = np.searchsorted(pid, gws.vertices, side="right")
    out = [[] for _ in range(n_fingers)]
    for v, s0, s1 in zip(gws.vertices, starts, ends):
        out[int(v) // M].append((int(v), fid[s0:s1]))
    return out


def search_zones(gws: GraspWrenchSpace, eps: np.ndarray, n_fingers: int,
                 capacity: Optional[tuple] = None) -> SearchZones:
    """Gather and pad the search zones of a grasp.

    Args:
      gws: the grasp wrench space.
      eps: (H,) TWS offsets of its facets.
      n_fingers: N.
      capacity: (Z, R) to pad to; default (M, bucket(largest zone)).  Must fit.
    """
    lists = zone_lists(gws, n_fingers)
    K = gws.A.shape[1]
    zmax = max((len(l) for l in lists), default=1)
    rmax = max((len(f) for l in lists for _, f in l), default=1)
    if capacity is None:
        Z, R = max(gws.num_columns, 1), bucket(rmax)
    else:
        Z, R = capacity
        if zmax > Z or rmax > R:
            raise ValueError(f"zones need capacity ({zmax}, {rmax}), got ({Z}, {R})")
    facets = np.full((n_fingers, Z, R), -1, dtype=np.int64)
    for n, l in enumerate(lists):
        for z, (_, f) in enumerate(l):
            facets[n, z, :len(f)] = f
    valid = facets >= 0
    A = np.where(valid[..., None], gws.A[np.maximum(facets, 0)], 0.0)
    e = np.where(valid, eps[np.maximum(facets, 0)], PAD)
    count = np.array([len(l) for l in lists], dtype=np.int64)
    return SearchZones(A=A, e=e, count=count, facets=facets)
