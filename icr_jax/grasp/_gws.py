"""The grasp wrench space (host).  Qhull of a grasp's primitive wrenches.

Qhull runs through scipy with the reference library's options (``"Q0"``: no pre-merging;
``"Qt"``, simplicial facets, is always added).  ``Q0`` raises precision errors on some real
grasps; then the hull is retried with scipy's default merging, then joggled (``"QJ"``), and
the options used are recorded.

``qhull_facets`` is the Qhull run of ``scipy.spatial.ConvexHull`` without the volume and area
that ConvexHull always adds (a facet-area pass that holds the GIL).  It calls the wrapper class
ConvexHull itself uses (scipy private, read-only: nothing of scipy's is replaced or patched)
and uses ``ConvexHull`` where that class is missing or has another signature, or where the
caller asks for it (``bare=False``).
"""
from __future__ import annotations

from typing import NamedTuple, Optional, Sequence

import numpy as np
from scipy.spatial import ConvexHull, QhullError

from icr_jax.errors import HullError


def _bare_qhull_class():
    """scipy's Qhull wrapper class (what ConvexHull runs Qhull with), or None in a scipy without it."""
    try:
        from scipy.spatial._qhull import _Qhull
    except ImportError:  # pragma: no cover - a scipy without it
        return None
    return _Qhull

__all__ = ["GraspWrenchSpace", "grasp_wrench_space", "qhull_facets", "separated_from_origin",
           "FORCE_CLOSURE_EPS", "QHULL_ATTEMPTS"]

FORCE_CLOSURE_EPS = 1e-10
# (label, options passed to scipy); scipy adds "Qt" to each.  "Qx Qt" is scipy's default set
# (None), which holds "Qx" for K >= 5 only: for planar objects (K = 3) it runs without it.
QHULL_ATTEMPTS: tuple = (("Q0 Qt", "Q0"), ("Qx Qt", None), ("QJ Qt", "QJ"))


class GraspWrenchSpace(NamedTuple):
    """The H-representation of a grasp's GWS.

    Attributes:
      wrenches: (N*M, K) the grasp's primitive wrenches, finger by finger, column by column.
      A: (H, K) inward unit facet normals.
      b: (H,) offsets, a_h . w + b_h >= 0 inside.
      simplices: (H, K) point ids (into ``wrenches``) of each simplicial facet.
      vertices: (V,) sorted point ids that are hull vertices.
      insphere_radius: min_h b_h.
      qhull_options: the Qhull options that succeeded (e.g. "Q0 Qt").
      num_columns: M, wrenches per finger.
    """

    wrenches: np.ndarray
    A: np.ndarray
    b: np.ndarray
    simplices: np.ndarray
    vertices: np.ndarray
    insphere_radius: float
    qhull_options: str
    num_columns: int

    @property
    def force_closure(self) -> bool:
        return bool(self.insphere_radius > FORCE_CLOSURE_EPS)

    @property
    def num_facets(self) -> int:
        return int(self.A.shape[0])


def qhull_facets(points: np.ndarray, options: Optional[str], bare: bool = True) -> tuple:
    """Triangulated hull facets of ``points`` (P, K) float64 by Qhull.

    The same Qhull run, options and outputs as ``scipy.spatial.ConvexHull(points,
    qhull_options=options)`` (``None``: scipy's default, "Qx" for K >= 5; "Qt" always added),
    without its volume and area.  ``bare=False`` runs ``ConvexHull`` itself (the fallback).
    Returns:
      simplices: (H, K) point ids of each facet; equations: (H, K+1) outward unit normal and
      offset (n . w + d <= 0 inside), as ConvexHull's.
    Raises:
      QhullError or ValueError, as ConvexHull.
    """
    pts = np.ascontiguousarray(points, dtype=np.float64)
    qhull_class = _bare_qhull_class() if bare else None
    if qhull_class is not None:
        opts = (b"Qx" if pts.shape[1] >= 5 else b"") if options is None else options.encode()
        try:
            q = qhull_class(b"i", pts, opts, required_options=b"Qt")
        except TypeError:  # pragma: no cover - another signature: ConvexHull below
            pass
        else:
            try:
                q.triangulate()
                out = q.get_simplex_facet_array()   # simplices, neighbours, equations, ...
            finally:
                q.close()
            return out[0], out[2]
    hull = ConvexHull(pts, qhull_options=options)
    return hull.simplices, hull.equations


def grasp_wrench_space(grasp_wrenches: np.ndarray, attempts: Optional[Sequence] = None) -> GraspWrenchSpace:
    """Convex hull of a grasp's wrenches.

    Args:
      grasp_wrenches: (N, M, K) primitive wrenches of the grasp's N vertices.
      attempts: (label, scipy options) pairs tried in order; default ``QHULL_ATTEMPTS``.
    Raises:
      HullError: the wrenches span fewer than K dimensions, or every attempt failed.
    """
    try:
        raw = np.asarray(grasp_wrenches)
        if raw.dtype.kind not in "iuf":
            raise TypeError(f"dtype {raw.dtype}")
        gw = raw.astype(np.float64)
    except (TypeError, ValueError) as exc:
        raise HullError(f"the grasp's wrenches must be a real (N, M, K) array: {exc}") from None
    if gw.ndim != 3:
        raise HullError(f"the grasp's wrenches must have shape (N, M, K), got {gw.shape}")
    N, M, K = gw.shape
    pts = gw.reshape(N * M, K)
    if not np.all(np.isfinite(pts)):
        raise HullError("the grasp's wrenches contain non-finite values")
    if len(pts) <= K:   # K points or fewer span at most K - 1 dimensions: no hull
        _check_rank(pts, [])
    errors = []
    for label, opts in attempts or QHULL_ATTEMPTS:
        try:
            simplices, eq = qhull_facets(pts, opts)
        except (QhullError, ValueError) as exc:
            errors.append(f"{label}: {str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__}")
            continue
        A = -eq[:, :K]
        b = -eq[:, K]
        simplices = np.asarray(simplices, dtype=np.int64)
        # the hull vertices, sorted: the points some facet holds (a count: np.unique, what
        # ConvexHull uses, sorts every facet's ids, most of this step's cost)
        vertices = np.flatnonzero(np.bincount(simplices.ravel(), minlength=len(pts)))
        if not b.min() > FORCE_CLOSURE_EPS:
            # a flat point set has no interior, and its hull (joggled, or within Qhull's
            # tolerance) has no facet clear of the origin: only then can the rank matter
            _check_rank(pts, errors)
        return GraspWrenchSpace(wrenches=pts, A=np.ascontiguousarray(A), b=np.ascontiguousarray(b),
                                simplices=simplices, vertices=vertices,
                                insphere_radius=float(b.min()), qhull_options=label, num_columns=M)
    _check_rank(pts, errors)
    raise HullError("Qhull failed on the grasp wrenches with every option set: " + "; ".join(errors))


def _check_rank(pts: np.ndarray, errors: list) -> None:
    """HullError if the points (P, K) span fewer than K dimensions (their hull has no interior).

    Checked only where the hull failed or is not force closure (an SVD, small next to a hull):
    a flat set makes Qhull fail ("initial simplex is flat") or, joggled, return a sliver.
    """
    K = pts.shape[1]
    centred = pts - pts.mean(axis=0) if len(pts) else pts
    try:
        sv = np.linalg.svd(centred, compute_uv=False) if len(pts) > 1 else np.zeros(1)
    except np.linalg.LinAlgError as exc:  # pragma: no cover - LAPACK on extreme values
        raise HullError(f"cannot measure the span of the grasp's wrenches: {exc}") from None
    rank = int((sv > 1e-12 * max(float(sv[0]), 1e-300)).sum()) if sv.size else 0
    if len(pts) <= K or rank < K:
        raise HullError(f"degenerate grasp wrench space: {len(pts)} wrenches spanning {rank} of {K} "
                        f"dimensions (the contacts are too few, coplanar or repeated)"
                        + (f"; Qhull: {'; '.join(errors)}" if errors else ""))


def separated_from_origin(points: np.ndarray, iterations: int = 20, rounds: int = 10,
                          exact: bool = True) -> np.ndarray:
    """Cheap proof that grasps are not force closure, for many grasps at once (host, numpy).

    A grasp is force closure iff the origin is inside the hull of its wrenches; a direction
    x with x . w > 0 for every wrench w proves that it is not (every facet then has b <= 0).
    Two ways of finding such an x, each checked by that same test, so neither can reject a
    force-closure grasp:

    * Gilbert's minimum-norm-point iteration (``_gilbert``), all grasps at once: finds x
      quickly when the origin is clearly outside (most random grasps); ``iterations`` in
      blocks of ``rounds``, the grasps found after each block leaving the iteration.
    * ``exact``: for the grasps it leaves, the minimum-norm point itself (``_min_norm_nnls``).
      Frank-Wolfe converges slowly near the hull, and those grasps are also the ones Qhull is
      slowest on (most fail Qhull's unmerged first attempt).

    What neither proves (force closure, or the origin on the hull's boundary) is left to Qhull.

    Args:
      points: (G, V, K) the wrenches of G grasps.
    Returns:
      (G,) bool, True where a separating direction was found (certainly not force closure).
    """
    P = np.asarray(points, dtype=np.float64)
    G = P.shape[0]
    out = np.zeros(G, bool)
    if G == 0 or P.shape[1] == 0:
        return out
    scale = np.abs(P).max(axis=(1, 2))
    # margin: the dot products are sums of K products of magnitude |x| max|w|
    tol = 1e-9 * scale
    live = _gilbert(P, tol, iterations, rounds, out)
    if exact and live.size:
        _min_norm_nnls(P, scale, tol, live, out)
    return out


def _gilbert(P: np.ndarray, tol: np.ndarray, iterations: int, rounds: int, out: np.ndarray) -> np.ndarray:
    """Gilbert's iteration (Frank-Wolfe on |x|^2 over each hull) for the grasps P (G, V, K).

    Sets ``out`` (G,) where an iterate x separated the wrenches from the origin (by more than
    ``tol`` (G,) times |x|); returns the ids of the grasps left, sorted.
    """
    live = np.arange(P.shape[0])
    x = P.mean(axis=1)
    done_iters = 0
    while done_iters < iterations and live.size:
        Pl, xl, tl = P[live], x[live], tol[live]
        rows = np.arange(live.size)
        found = np.zeros(live.size, bool)
        for _ in range(rounds):
            dots = np.einsum("gvk,gk->gv", Pl, xl)
            i = dots.argmin(axis=1)
            found |= dots[rows, i] > tl * np.linalg.norm(xl, axis=1)
            d = Pl[rows, i] - xl
            dd = np.einsum("gk,gk->g", d, d)
            t = np.clip(-np.einsum("gk,gk->g", xl, d) / np.where(dd > 0, dd, 1.0), 0.0, 1.0)
            xl = xl + t[:, None] * d
        done_iters += rounds
        out[live[found]] = True
        x[live] = xl
        live = live[~found]
    return live


def _min_norm_nnls(P: np.ndarray, scale: np.ndarray, tol: np.ndarray, live: np.ndarray, out: np.ndarray) -> None:
    """The minimum-norm point of each grasp ``live`` of P (G, V, K) by one small NNLS problem;
    sets ``out`` (G,) where it separates that grasp's wrenches from the origin.

    min |sum_i lam_i w_i|^2 over lam >= 0 with sum lam = 1, the constraint as a heavily weighted
    extra row (its weight does not matter: the result is only a candidate x, checked after).
    """
    from scipy.optimize import nnls
    V, K = P.shape[1], P.shape[2]
    rhs = np.zeros(K + 1)
    rhs[K] = 10.0
    A = np.empty((K + 1, V))
    A[K] = 10.0
    for g in live:
        Pg = P[g]
        if not scale[g] > 0:
            continue
        A[:K] = Pg.T / scale[g]
        try:
            lam = nnls(A, rhs)[0]
        except (RuntimeError, ValueError):   # no convergence: leave it to Qhull
            continue
        xg = Pg.T @ lam
        out[g] = (Pg @ xg).min() > tol[g] * np.linalg.norm(xg)
