"""Device data of search zones: the padding value and the ZoneTable the growth kernels gather
a finger problem's zones from, packed into host buffers aligned for XLA's CPU client.

Padding rows have A = 0 and e = PAD (a large negative number): a_h . w + e_h = PAD <= 0, so
padding never fails a zone, and a padded zone passes every vertex.
"""
from __future__ import annotations

from typing import NamedTuple, Optional

import numpy as np

from icr_jax.errors import CapacityError, InvalidOptionError

__all__ = ["PAD", "ZoneTable", "table_rows", "zone_table", "host_buffer", "bucket", "HOST_ALIGN", "is_padding"]

PAD = -1e30


def is_padding(offsets) -> "np.ndarray":
    """Where zone offsets are padding rows (``PAD``; any real eps is far above -1e29)."""
    return offsets < -1e29


class ZoneTable(NamedTuple):
    """Zones of F finger problems as facet ids into one shared table (what the growth kernel
    gathers a lane's zones from when the lane takes a problem).

    Sending ids and the facets once is 3x less data than the padded (F, Z, R, K) zones.  The
    ids are each grasp's own (as in its SearchZones), offset by ``base`` on the device when a
    lane takes the problem, so packing them is a copy, not a remap.

    Attributes:
      facets: (F, Z, R) int32 facet ids into the problem's own grasp's facets, -1 where padded.
      base: (F,) int32 row of that grasp's first facet in ``normals``/``offsets``.
      normals: (H, K) facet normals, offsets: (H,) their eps; H = table_rows(F, Z, R, K); the
        last row is the padding row (A = 0, e = PAD).
    """

    facets: np.ndarray
    base: np.ndarray
    normals: np.ndarray
    offsets: np.ndarray


def table_rows(F: int, Z: int, R: int, K: int) -> int:
    """Rows of a ZoneTable that always suffice for F problems of capacity (Z, R).

    Every facet of a grasp's hull is a simplex of K points, each a GWS vertex whose zone holds
    it: a grasp's H facets fill H K zone rows, so the grasps of F problems (whole grasps) have
    at most F Z R / K facets.  One more row is the padding row.
    """
    return F * Z * R // K + 1


def zone_table(zone_list, F: int, Z: int, R: int, dtype, out: Optional[ZoneTable] = None) -> ZoneTable:
    """Pack the zones of whole grasps (``zone_list``: SearchZones of N fingers each, capacity at
    most (Z, R)) into a ZoneTable of F problems; problems beyond the grasps are padding.

    ``out``: a table of these shapes (from an earlier call) to pack into instead of new arrays
    (no computation may still be reading it).  Only what the kernels read is written: rows
    beyond the grasps' facets, other than the padding row, are never referenced (the padding
    ids pick the padding row), so they keep what they held.
    """
    K = zone_list[0].normals.shape[1] if zone_list else out.normals.shape[1] if out is not None else 1
    H = table_rows(F, Z, R, K)
    pad = H - 1
    if out is None:
        out = ZoneTable(host_buffer((F, Z, R), np.int32, -1), host_buffer(F, np.int32, 0),
                        host_buffer((H, K), dtype, 0), host_buffer(H, dtype, PAD))
    elif out.facets.shape != (F, Z, R) or out.normals.shape != (H, K) or out.normals.dtype != np.dtype(dtype):
        raise InvalidOptionError("zone_table: out has other shapes or dtype")
    facets, base, normals, offsets = out
    normals[pad] = 0
    offsets[pad] = PAD
    f0 = h0 = 0
    for z in zone_list:
        n, zc, rc = z.facets.shape
        h = z.normals.shape[0]
        if h0 + h > pad or f0 + n > F or zc > Z or rc > R:
            # cannot happen for whole grasps of capacity (Z, R) (table_rows); checked so that a
            # misuse fails loudly instead of mixing zones
            raise CapacityError(f"zone_table: zones do not fit {F} problems of capacity ({Z}, {R})")
        normals[h0:h0 + h] = z.normals
        offsets[h0:h0 + h] = z.offsets
        if zc < Z or rc < R:
            facets[f0:f0 + n] = -1
        facets[f0:f0 + n, :zc, :rc] = z.facets
        base[f0:f0 + n] = h0
        f0 += n
        h0 += h
    facets[f0:] = -1
    base[f0:] = 0
    return out


# XLA's CPU client uses a host array in place when it is this aligned, and copies it otherwise
# (numpy aligns to 16 bytes)
HOST_ALIGN = 64


def host_buffer(shape, dtype, fill) -> np.ndarray:
    """A new array of ``shape`` filled with ``fill``, aligned so that passing it to a jitted
    function on the CPU needs no copy.  Not to be written while a computation may read it."""
    dtype = np.dtype(dtype)
    shape = (shape,) if isinstance(shape, (int, np.integer)) else tuple(shape)
    n = int(np.prod(shape, dtype=np.int64)) * dtype.itemsize
    raw = np.empty(n + HOST_ALIGN, np.uint8)
    off = (-raw.ctypes.data) % HOST_ALIGN
    out = raw[off:off + n].view(dtype).reshape(shape)
    out.fill(fill)
    return out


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
