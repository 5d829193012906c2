"""The vertex graph of a mesh: CSR neighbour lists from its faces, and the padded neighbour
table the growth kernels read (a region grows along face edges)."""
from __future__ import annotations

import numpy as np

__all__ = ["edge_graph", "neighbor_table"]


def neighbor_table(indptr: np.ndarray, indices: np.ndarray) -> np.ndarray:
    """(S, Dmax) int32 rows of the CSR lists (``indptr`` (S+1,), ``indices`` (E,)), each padded
    with the sentinel id S; Dmax = the largest degree, at least 1.  Read-only."""
    S = len(indptr) - 1
    deg = np.diff(indptr)
    dmax = max(int(deg.max(initial=0)), 1)
    table = np.full((S, dmax), S, dtype=np.int32)
    rows = np.repeat(np.arange(S), deg)
    cols = np.arange(indices.size) - np.repeat(indptr[:-1], deg)
    table[rows, cols] = indices
    table.setflags(write=False)
    return table


def edge_graph(faces: np.ndarray, num_points: int) -> tuple[np.ndarray, np.ndarray]:
    """CSR neighbour lists from faces: two vertices are neighbours if they share a face edge.

    Args:
      faces: (F, k) int vertex ids (k = 3 triangles, k = 2 edges).
    Returns:
      indptr (S+1,), indices (E,) with every list sorted ascending and deduplicated.
    """
    faces = np.asarray(faces, dtype=np.int64)
    k = faces.shape[1]
    pairs = [faces[:, [i, j]] for i in range(k) for j in range(k) if i != j]
    e = np.concatenate(pairs, axis=0)
    e = e[e[:, 0] != e[:, 1]]
    # sorted unique keys (what np.unique returns; sort + neighbour compare is several times
    # faster than np.unique's hash path on millions of edges)
    key = e[:, 0] * num_points + e[:, 1]
    key.sort()
    if key.size:
        key = key[np.concatenate([[True], key[1:] != key[:-1]])]
    src, dst = key // num_points, key % num_points
    indptr = np.zeros(num_points + 1, dtype=np.int64)
    indptr[1:] = np.cumsum(np.bincount(src, minlength=num_points))
    return indptr, dst.astype(np.int32)
