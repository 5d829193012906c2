"""The 'tasks' stage: task wrench spaces built from the object itself (paper Sec. II-E).

* :func:`ows_tws` -- OWS_D, the wrenches of frictionless point disturbance forces of total
  magnitude F_D acting on the object's vertices (Pollard's Object Wrench Space, scaled),
  optionally enlarged for gravity as in Borst et al.
* :func:`minkowski_tws` -- the convex hull of the Minkowski sum of several discrete tasks
  (paper Eq. 6).
* :func:`hull_vertices` -- the reduction both use: the indices of a point set's convex-hull
  vertices, robust to flat (rank-deficient) sets.

Every result is a :class:`~icr_jax.grasp._tws.DiscreteTWS` in the grasp wrenches' scaled units
(forces in force units, torques divided by the object's ``lam``), so it plugs straight into
``compute_icr(..., tws=...)``.  Only the convex hull of a discrete TWS matters to the ICR
(eps_h = max_t -a_h . t is attained at a hull vertex), so reducing a set to its hull
vertices changes no region; it only makes eps cheaper.
"""
from __future__ import annotations

import math
import warnings
from typing import Optional, Union

import numpy as np
from scipy.spatial import ConvexHull, QhullError

from icr_jax.errors import InvalidTaskError, check_int
from icr_jax.mesh._object import GraspObject
from icr_jax.grasp._tws import DiscreteTWS

__all__ = ["ows_tws", "minkowski_tws", "hull_vertices", "best_containing_grasp", "AUTO_HULL_LIMIT",
           "DEFAULT_MAX_WRENCHES"]

# ``reduce="auto"`` runs Qhull on sets of at most this many points in 6-D (always in <= 4-D):
# a 6-D hull's cost grows steeply with the point count (seconds at a few thousand), while for
# large OWS-like sets nearly every point is a hull vertex, so the reduction gains little.
AUTO_HULL_LIMIT = 1000
DEFAULT_MAX_WRENCHES = 50_000
_RANK_TOL = 1e-12


def hull_vertices(points: np.ndarray) -> np.ndarray:
    """Sorted indices of the convex-hull vertices of ``points`` (T, K).

    Flat sets are handled: the points are projected onto their affine hull (rank by SVD,
    relative tolerance 1e-12) and the hull is taken there (a segment's two ends in 1-D; a
    single point if all coincide).  If Qhull fails even so, every index is returned (a
    superset of the vertices describes the same hull, so results stay exact).
    """
    P = np.asarray(points, dtype=np.float64)
    T = P.shape[0]
    if T <= 1:
        return np.arange(T)
    centred = P - P.mean(axis=0)
    _, sv, vt = np.linalg.svd(centred, full_matrices=False)
    scale = max(float(sv[0]), float(np.abs(P).max()), 1e-300)
    r = int((sv > _RANK_TOL * scale).sum())
    if r == 0:
        return np.zeros(1, dtype=np.int64)
    Q = centred @ vt[:r].T
    if r == 1:
        q = Q[:, 0]
        return np.unique(np.array([int(np.argmin(q)), int(np.argmax(q))], dtype=np.int64))
    try:
        hull = ConvexHull(Q if r < P.shape[1] else P)
    except (QhullError, ValueError):
        return np.arange(T)
    return np.sort(np.asarray(hull.vertices, dtype=np.int64))


def _reduce(w: np.ndarray, reduce) -> np.ndarray:
    if reduce not in ("auto", True, False):
        raise InvalidTaskError(f"reduce must be 'auto', True or False, got {reduce!r}")
    if reduce is False:
        return w
    if reduce == "auto" and w.shape[1] > 4 and w.shape[0] > AUTO_HULL_LIMIT:
        return w
    return w[hull_vertices(w)]


def _check_number(name, x, positive):
    ok = isinstance(x, (int, float, np.integer, np.floating)) and not isinstance(x, bool) and math.isfinite(x)
    ok = ok and (x > 0 if positive else x >= 0)
    if not ok:
        raise InvalidTaskError(f"{name} must be a finite number {'> 0' if positive else '>= 0'}, got {x!r}")
    return float(x)


def ows_tws(obj: GraspObject, force: float, gravity: float = 0.0, origin: Optional[np.ndarray] = None,
            *, contact=None, include_zero: bool = True, reduce: Union[str, bool] = "auto") -> DiscreteTWS:
    """OWS_D: the task of frictionless point disturbances of total magnitude F_D (paper Sec. II-E).

    Every vertex s contributes the wrench of a force F_D pushing along its inward normal,
    ``w_s = (c F_D n_s, p_s x F_D n_s / lam)`` with ``lam = obj.lam`` (the same scale as the grasp
    wrenches) and torques about ``obj``'s origin.  The task is the convex hull of these wrenches
    and of the zero wrench: disturbances whose magnitudes sum to *at most* F_D, the same bound
    the GWS puts on the grasp forces (paper Eq. 2, ``||alpha||_1 <= 1``).  For a closed surface
    the zero wrench is inside the hull of the w_s anyway (the inward normals, and their torques,
    balance), so including it only matters for open or partial vertex sets, where it keeps the
    "OWS contains the origin" property of Pollard's OWS.

    Gravity (Borst et al., as in the paper): with the torque origin at the centre of mass, the
    gravity wrench (F_grav g, 0) has no torque and OWS_D is tightly enclosed by a sphere of
    radius F_D in the force domain, so the task ``OWS_D + gravity`` is covered by scaling the force
    part by ``c = 1 + F_grav / F_D`` (torques unchanged).  This is only valid about the centre of
    mass: a ``UserWarning`` is emitted when ``gravity > 0`` and ``obj.origin_kind != "mass"`` or
    a custom ``origin`` is given.

    Units and the paper's requirement: the grasp cones' force magnitude F_G is the contact
    model's ``force=`` (e.g. ``Frictional(mu=0.8, edges=8, force=10)`` for the paper's
    Sec. IV-B); the paper requires F_D <= F_G.  Pass ``contact=`` to have that checked (a
    ``UserWarning`` if F_D > F_G); it is not needed otherwise.

    Args:
      obj: the object (3-D mesh, K = 6, or planar, K = 3).
      force: F_D > 0, the total disturbance force magnitude.
      gravity: F_grav >= 0 (0: no gravity).
      origin: optional torque origin, a point in the coordinates of ``obj.points`` (i.e. relative
        to ``obj.origin``); default the object's own origin.  ``lam`` stays ``obj.lam``.
      contact: optional contact model, only to check F_D <= F_G.
      include_zero: add the zero wrench (default True, see above).
      reduce: ``"auto"`` (default) keeps only the convex-hull vertices (Qhull; always for
        planar objects, in 6-D only up to ``AUTO_HULL_LIMIT`` points since Qhull's cost grows
        steeply and a dense mesh's OWS has nearly every point on its hull), ``True`` always
        reduces, ``False`` never.
    Returns:
      DiscreteTWS with (T, K) wrenches.
    """
    if not isinstance(obj, GraspObject):
        raise InvalidTaskError(f"ows_tws needs a GraspObject, got {type(obj).__name__}")
    F_D = _check_number("force", force, positive=True)
    F_g = _check_number("gravity", gravity, positive=False)
    p = _torque_points(obj, origin)
    _warn_assumptions(obj, origin, F_D, F_g, contact)
    w = _disturbance_wrenches(obj, p, F_D, F_g)
    if include_zero:
        w = np.concatenate([np.zeros((1, w.shape[1])), w], axis=0)
    return DiscreteTWS(_reduce(w, reduce))


def _torque_points(obj: GraspObject, origin) -> np.ndarray:
    """(S, D) vertex positions relative to the torque origin (``obj``'s own when ``origin`` is None)."""
    if origin is None:
        return obj.points
    D = obj.dim
    o = np.asarray(origin, dtype=np.float64).reshape(-1)
    if o.shape != (D,) or not np.all(np.isfinite(o)):
        raise InvalidTaskError(f"origin must be a finite point of shape ({D},), got {origin!r}")
    return obj.points - o


def _warn_assumptions(obj: GraspObject, origin, F_D: float, F_g: float, contact) -> None:
    """UserWarnings (pointing at ``ows_tws``'s caller) where gravity scaling is taken about a point
    other than the centre of mass, or where F_D exceeds the contact model's F_G."""
    if F_g > 0 and (origin is not None or obj.origin_kind != "mass"):
        where = "a custom origin" if origin is not None else f"origin_kind={obj.origin_kind!r}"
        warnings.warn(f"ows_tws: scaling the force domain for gravity assumes torques about the centre of "
                      f"mass, but the torques are taken about {where}", UserWarning, stacklevel=3)
    if contact is not None and F_D > float(contact.force):
        warnings.warn(f"ows_tws: the disturbance force F_D = {F_D:g} exceeds the grasp force F_G = "
                      f"{float(contact.force):g} (the paper requires F_D <= F_G)", UserWarning, stacklevel=3)


def _disturbance_wrenches(obj: GraspObject, p: np.ndarray, F_D: float, F_g: float) -> np.ndarray:
    """(S, K) wrenches ((1 + F_g / F_D) F_D n_s, p_s x F_D n_s / lam) of every vertex."""
    f = F_D * obj.normals                                   # (S, D)
    if obj.dim == 2:
        tau = (p[:, 0] * f[:, 1] - p[:, 1] * f[:, 0])[:, None]
    else:
        tau = np.cross(p, f)
    return np.concatenate([(1.0 + F_g / F_D) * f, tau / obj.lam], axis=1)


def _as_wrenches(task, i) -> np.ndarray:
    w = task.wrenches if isinstance(task, DiscreteTWS) else task
    try:
        w = np.asarray(w, dtype=np.float64)
    except (TypeError, ValueError):
        raise InvalidTaskError(f"task {i} is not a DiscreteTWS or a (T, K) array: {type(task).__name__}") from None
    if w.ndim != 2 or w.shape[0] == 0 or w.shape[1] not in (3, 6) or not np.all(np.isfinite(w)):
        raise InvalidTaskError(f"task {i} must be a non-empty finite (T, 6) or (T, 3) wrench set, got shape {w.shape}")
    return w


def minkowski_tws(*tasks, max_wrenches: int = DEFAULT_MAX_WRENCHES, reduce: Union[str, bool] = True) -> DiscreteTWS:
    """The convex hull of the Minkowski sum of discrete tasks (paper Eq. 6).

    The sum is formed pairwise, left to right; each input and each partial sum is reduced to
    its convex-hull vertices first (the hull of a Minkowski sum of point sets is the Minkowski
    sum of their hulls, and its vertices are sums of vertices), so the sizes stay as small as
    the polytopes allow.

    Args:
      *tasks: DiscreteTWS (or (T, K) arrays), all with the same K.
      max_wrenches: the largest pairwise product (points before reduction) allowed; a larger
        one raises :class:`~icr_jax.errors.InvalidTaskError` naming the size.
      reduce: True (default) reduces with Qhull after each sum; "auto" as in ``ows_tws``;
        False keeps every sum (then the guard applies to the growing products).
    """
    if not tasks:
        raise InvalidTaskError("minkowski_tws needs at least one task")
    max_wrenches = check_int("max_wrenches", max_wrenches, 1, error=InvalidTaskError)
    ws = [_as_wrenches(t, i) for i, t in enumerate(tasks)]
    K = ws[0].shape[1]
    for i, w in enumerate(ws):
        if w.shape[1] != K:
            raise InvalidTaskError(f"task {i} has wrenches of {w.shape[1]} entries, task 0 of {K}")
    acc = _reduce(ws[0], reduce)
    for i, w in enumerate(ws[1:], start=1):
        w = _reduce(w, reduce)
        size = acc.shape[0] * w.shape[0]
        if size > max_wrenches:
            raise InvalidTaskError(f"minkowski_tws: the sum with task {i} has {acc.shape[0]} x {w.shape[0]} = "
                                   f"{size} wrenches, more than max_wrenches = {max_wrenches}")
        acc = _reduce((acc[:, None, :] + w[None, :, :]).reshape(-1, K), reduce)
    return DiscreteTWS(acc)


def best_containing_grasp(obj: GraspObject, contact, tws, n_fingers: int = 4, candidates: int = 1000,
                          seed: int = 0):
    """The selection rule used for the paper's Sec. IV-B example (whose grasp is not published).

    Draws ``candidates`` grasps with ``np.random.default_rng(seed)``: each is
    ``rng.choice(S, n_fingers, replace=False)``, sorted.  Among those that are force closure and
    contain ``tws`` it returns the one with the largest containment margin
    ``min_h (b_h - eps_h)`` (the distance of the TWS from the GWS boundary: the grasp that
    holds the task with the most room to spare, which favours well-spread contacts).

    Returns:
      (grasp (N,) int64 or None, margin, number of candidates that contain the TWS, index of the
      winner among the candidates).
    """
    from icr_jax.grasp._gws import grasp_wrench_space
    from icr_jax.errors import HullError
    from icr_jax.grasp._tws import epsilon
    from icr_jax.grasp._wrenches import wrench_table

    W = wrench_table(obj, contact)
    rng = np.random.default_rng(seed)
    pre = None
    if isinstance(tws, DiscreteTWS) and tws.wrenches.shape[0] > 256:
        # eps over a subset of the task is a lower bound: a cheap exact pre-check for containment
        d = np.random.default_rng(12345).normal(size=(tws.wrenches.shape[1], 256))
        pre = DiscreteTWS(tws.wrenches[np.unique(np.argmax(tws.wrenches @ d, axis=0))])
    best, best_m, best_i, n_ok = None, -np.inf, -1, 0
    for i in range(int(candidates)):
        g = np.sort(rng.choice(obj.num_points, int(n_fingers), replace=False))
        try:
            gws = grasp_wrench_space(W[g])
        except HullError:
            continue
        if not gws.force_closure:
            continue
        if pre is not None and np.min(gws.b - epsilon(pre, gws.A, gws.b)) < 0:
            continue
        m = float(np.min(gws.b - epsilon(tws, gws.A, gws.b)))
        if m < 0:
            continue
        n_ok += 1
        if m > best_m:
            best, best_m, best_i = g, m, i
    return best, best_m, n_ok, best_i
