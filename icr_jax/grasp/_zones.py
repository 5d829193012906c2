"""Primitive search zones (host), padded to static capacities.

For every GWS vertex v owned by finger n = v // M, its zone is the set of facets
incident to v, shifted to touch the TWS: {w : a_h . w + eps_h <= 0, h in rho_v}
(paper Eq. 7-8).  Zones are stored gathered and padded so one compiled
kernel serves many grasps:

* ``facets``: (N, Z, R) the facet ids of each zone (-1 where padded); gathered on demand into
  ``A``: (N, Z, R, K) the zone's facet normals and ``e``: (N, Z, R) their eps.
* Padding rows have A = 0 and e = PAD (a large negative number): a_h . w + e_h = PAD <= 0,
  so padding never fails a zone, and a padded zone passes every vertex.
"""
from __future__ import annotations

from functools import lru_cache
from typing import NamedTuple, Optional

import numpy as np

from icr_jax.errors import CapacityError
from icr_jax.device._zone_table import PAD, bucket
from icr_jax.grasp._gws import GraspWrenchSpace

__all__ = ["SearchZones", "search_zones", "zone_lists", "rows_needed"]



class SearchZones(NamedTuple):
    """Padded primitive search zones of one grasp (host numpy, float64).

    Stored as facet ids; the padded arrays are gathered on demand (``A``, ``e``, ``finger``,
    ``gather``), so preparing a grasp does not fill (N, Z, R, K) arrays it may never need.

    Attributes:
      facets: (N, Z, R) int32 facet ids into the GWS (-1 where padded).
      count: (N,) number of real zones per finger.
      normals: (H, K) the GWS facets' inward unit normals.
      offsets: (H,) their eps (TWS offsets).
    """

    facets: np.ndarray
    count: np.ndarray
    normals: np.ndarray
    offsets: np.ndarray

    @property
    def capacity(self) -> tuple:
        """(Z, R): zone and facets-per-zone capacity."""
        return self.facets.shape[1], self.facets.shape[2]

    @property
    def rows(self) -> int:
        """Facet slots actually used by the largest zone (<= R; the rest is padding)."""
        used = np.flatnonzero((self.facets >= 0).any(axis=(0, 1)))
        return int(used[-1]) + 1 if used.size else 0

    def trimmed(self, R: int) -> "SearchZones":
        """The same zones with capacity R rows; R must hold every real row (``rows``)."""
        if R >= self.facets.shape[2]:      # nothing to trim (rows <= capacity): no scan needed
            return self
        if R < self.rows:
            raise CapacityError(f"zones need {self.rows} rows, cannot trim to {R}")
        return self._replace(facets=self.facets[:, :, :R])

    def _tables(self, dtype):
        """Normals and offsets with one padding row appended (A = 0, e = PAD): facet id -1 picks it."""
        H, K = self.normals.shape
        nA = np.zeros((H + 1, K), dtype)
        nA[:H] = self.normals
        ne = np.full(H + 1, PAD, dtype)
        ne[:H] = self.offsets
        return nA, ne

    def gather(self, dtype=np.float64, out_A=None, out_e=None):
        """(A (N, Z, R, K), e (N, Z, R)) in ``dtype``; padded rows have A = 0, e = PAD.

        ``out_A``/``out_e``: arrays of those shapes to fill instead of new ones.
        """
        nA, ne = self._tables(dtype)
        if out_A is None:
            return nA[self.facets], ne[self.facets]
        np.take(nA, self.facets, axis=0, out=out_A)
        np.take(ne, self.facets, out=out_e)
        return out_A, out_e

    @property
    def A(self) -> np.ndarray:
        """(N, Z, R, K) inward facet normals of each zone's facets (0 where padded)."""
        return self.gather()[0]

    @property
    def e(self) -> np.ndarray:
        """(N, Z, R) eps of those facets (PAD where padded)."""
        return self.gather()[1]

    def finger(self, n: int):
        """(A (Z, R, K), e (Z, R)) of finger n's zones, float64."""
        nA, ne = self._tables(np.float64)
        return nA[self.facets[n]], ne[self.facets[n]]

    def finger_real(self, n: int):
        """(A (C, r, K), e (C, r)): ``finger(n)`` cut to its C = count[n] real zones and the r
        rows the largest of them uses (what a host decision reads, without the padding zones
        and rows of ``finger``), padding as in ``finger``."""
        ids = self.facets[n, :int(self.count[n])]
        used = np.flatnonzero((ids >= 0).any(axis=0))
        ids = ids[:, :int(used[-1]) + 1 if used.size else 0]
        real = ids >= 0
        safe = np.where(real, ids, 0)
        A = np.take(self.normals, safe, axis=0)
        A[~real] = 0.0
        e = np.where(real, np.take(self.offsets, safe), PAD)
        return A, e

    def finger_ids(self, n: int):
        """(ids (L,), starts (C,)): the real facet ids of finger n's C = count[n] zones, zone after
        zone, and each zone's first position in ``ids`` (what inclusion.primitive_host reads)."""
        ids = self.facets[n, :int(self.count[n])]
        real = ids >= 0
        starts = np.zeros(ids.shape[0], np.intp)
        np.cumsum(real.sum(axis=1)[:-1], out=starts[1:])
        return ids[real], starts


@lru_cache(maxsize=32)
def _scrambled_pow2(n: int) -> np.ndarray:
    """The scrambled order of ids 0..n-1 (multiplicative hashing, a bijection on 32 bits)."""
    return np.argsort((np.arange(n, dtype=np.uint64) * 2654435761) & 0xFFFFFFFF, kind="stable")


@lru_cache(maxsize=4096)
def _scrambled(H: int) -> np.ndarray:
    """A fixed scrambled order of H facet ids: ids sorted by their 32-bit multiplicative hash.

    Nearly every hull has its own facet count, so the order is cached once per power of two
    and filtered to the ids below H: filtering keeps the sorted order (no two ids share a
    hash), so it is the order of H's own sort, at a fraction of its cost.  The result is
    cached too (a few kB per facet count; hulls of one object have a few hundred counts).
    """
    big = _scrambled_pow2(1 << max(int(H) - 1, 0).bit_length())
    out = big[big < H].astype(np.int32)
    out.flags.writeable = False
    return out


@lru_cache(maxsize=4096)
def _scrambled_pairs(H: int, K: int) -> tuple:
    """(the scrambled facet order (H,), the facet of each of its H K (facet, point) pairs),
    cached per hull size: search_zones' per-pair array that does not depend on the hull."""
    perm = _scrambled(H)
    fid = np.repeat(perm, K)
    fid.flags.writeable = False
    return perm, fid


def _incidence(gws: GraspWrenchSpace, n_fingers: int):
    """Vectorised facet-vertex incidence.

    Returns (finger, zone, slot, facet) index arrays, one entry per (hull vertex, incident
    facet) pair: the vertex's finger, its rank among that finger's hull vertices (zones are
    ordered by point id), the facet's position in the zone's list, and the facet id; and the
    per-finger zone counts.

    Within a zone the facets come in a scrambled (but fixed) order: the kernel's first pass
    tests the first KEY_ROWS rows of every zone against every column, and a spread sample
    rejects far more failing candidates than Qhull's order, where neighbouring facets come
    together.
    """
    M = gws.num_columns
    H, K = gws.simplices.shape
    perm = _scrambled(H)
    pid = np.take(gws.simplices, perm, axis=0).ravel()   # take: faster than fancy indexing for this gather
    fid = np.repeat(perm, K)
    # a stable sort by point id keeps the scrambled facet order inside each zone (radix sort for
    # small ints, one pass for point ids < 256: this is most of the zone building time)
    top = int(pid.max()) if pid.size else 0
    key = pid.astype(np.uint8) if top < 256 else pid.astype(np.uint16) if top < 65536 else pid
    order = np.argsort(key, kind="stable")
    pid, fid = pid[order], fid[order]
    first = np.empty(pid.size, bool)
    first[:1] = True
    np.not_equal(pid[1:], pid[:-1], out=first[1:])
    start = np.flatnonzero(first)
    runs = np.diff(np.append(start, pid.size))           # pairs per hull vertex
    slot = np.arange(pid.size) - np.repeat(start, runs)
    verts = pid[start]                                   # sorted hull vertex ids
    finger_of_vert = verts // M
    count = np.bincount(finger_of_vert, minlength=n_fingers)
    offset = np.zeros(n_fingers + 1, np.int64)
    np.cumsum(count, out=offset[1:])
    zone_of_vert = np.arange(verts.size) - offset[finger_of_vert]
    vi = np.repeat(np.arange(verts.size), runs)          # vertex index of every pair
    return finger_of_vert[vi], zone_of_vert[vi], slot, fid, count, verts


def zone_lists(gws: GraspWrenchSpace, n_fingers: int) -> list:
    """Per finger, a list of (vertex point id, sorted facet ids) for each GWS vertex of that finger."""
    fn, zn, _, fid, count, verts = _incidence(gws, n_fingers)
    out = [[] for _ in range(n_fingers)]
    M = gws.num_columns
    for v in verts:
        n = int(v) // M
        out[n].append((int(v), None))
    for n in range(n_fingers):
        for z in range(len(out[n])):
            out[n][z] = (out[n][z][0], np.sort(fid[(fn == n) & (zn == z)]))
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
    # The zones of _incidence, placed straight into the padded array.  After one stable sort of
    # the (facet, point) pairs by point id (the facets stay in the scrambled order within each
    # point), the pairs come in exactly the order of the filled slots of ``facets`` read row-major
    # (finger, zone = the finger's hull vertices in point order, slot): so they are written
    # through a boolean mask of those slots, built from the per-point facet counts (cheaper than
    # a scatter to computed positions).
    M = gws.num_columns
    H, K = gws.simplices.shape
    P = n_fingers * M
    perm, fid = _scrambled_pairs(H, K)
    pid = np.take(gws.simplices, perm, axis=0).ravel()
    key = pid.astype(np.uint8) if P <= 256 else pid.astype(np.uint16) if P <= 65536 else pid
    order = np.argsort(key, kind="stable")          # radix sort of small ints, as in _incidence
    runs = np.bincount(pid, minlength=P).reshape(n_fingers, M)   # facets per point
    is_vert = runs > 0
    count = is_vert.sum(axis=1)
    zmax = int(count.max(initial=1))
    rmax = int(runs.max(initial=1))
    if capacity is None:
        Z, R = max(M, 1), bucket(rmax)
    else:
        Z, R = capacity
        if zmax > Z or rmax > R:
            raise CapacityError(f"zones need capacity ({zmax}, {rmax}), got ({Z}, {R})")
    # each finger's zones: its hull vertices' facet counts, left-packed into Z slots
    zrun = np.zeros((n_fingers, Z), np.int64)
    zrun[np.arange(Z) < count[:, None]] = runs[is_vert]
    facets = np.full((n_fingers, Z, R), -1, dtype=np.int32)
    facets[np.arange(R) < zrun[:, :, None]] = np.take(fid, order)
    return SearchZones(facets=facets, count=count.astype(np.int64), normals=gws.A, offsets=np.asarray(eps, np.float64))


def rows_needed(gws: GraspWrenchSpace) -> int:
    """The most facets incident to one hull vertex: the zone rows this grasp needs (before bucketing)."""
    if gws.simplices.size == 0:
        return 1
    return int(np.bincount(gws.simplices.ravel()).max())
