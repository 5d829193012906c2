"""An independent, deliberately literal reference implementation of ICR (test oracle).

Written from the project's conventions (docs/conventions.md) and the paper (Krug et al.,
IROS 2010) only.  It must NOT import icr_jax: everything (``.obj`` parsing, contact cones,
rotations, wrenches, Qhull, search zones, epsilon, inclusion tests, BFS) is re-derived here in
plain numpy/scipy, in the simplest form that is obviously right.  Speed is secondary.

Conventions:
  1. normals are the file's ``vn`` (via ``f v//vn``), pointing into the object, as given;
  2. local cone columns (fx, fy, fz, tau_n), centre column first, edges at
     theta_k = -pi + 2 pi k / L, soft-finger torsion columns last;
  3. R = minimal rotation taking z to n (identity / diag(1,-1,-1) special cases);
  4. w = (R f, (p x R f + R tau) / lambda), lambda = max_s ||p_s|| about the chosen origin;
  5. Qhull "Q0" (scipy always adds "Qt"), falling back to scipy's default, then "QJ";
     force closure iff min b > 1e-10;
  6. one zone per hull vertex v, the facets whose simplex holds v, finger v // M;
  7. primitive test: ties pass (a.w + eps <= 0); LP test passes iff z <= 1e-9;
  8. 0-based vertex ids.
"""
from __future__ import annotations

import dataclasses
import math
import os
from collections import deque
from typing import Optional, Sequence

import numpy as np
from scipy.optimize import linprog
from scipy.spatial import ConvexHull, QhullError

FORCE_CLOSURE_EPS = 1e-10
LP_TOL = 1e-9
ANGLE_EPS = 1e-10
QHULL_CHAIN = ("Q0", None, "QJ")


# ============================================================================ mesh

@dataclasses.dataclass
class RefObject:
    name: str
    file_points: np.ndarray      # (S, 3) as in the file
    normals: np.ndarray          # (S, 3) inward, as given
    faces: list                  # list of tuples of 0-based vertex ids (one per f line)
    neighbours: list             # S sorted int arrays
    origin: np.ndarray           # (3,) torque origin in file coordinates
    points: np.ndarray           # (S, 3) file_points - origin
    lam: float                   # max_s ||points_s||

    @property
    def num_points(self) -> int:
        return len(self.file_points)


def parse_obj(path):
    """(points (S,3), normals (S,3) mapped through the f lines, faces list of id tuples)."""
    v, vn, faces, face_normals = [], [], [], []
    with open(path) as fh:
        for line in fh:
            tok = line.split()
            if not tok:
                continue
            if tok[0] == "v":
                v.append([float(x) for x in tok[1:4]])
            elif tok[0] == "vn":
                vn.append([float(x) for x in tok[1:4]])
            elif tok[0] == "f":
                ids, nids = [], []
                for t in tok[1:]:
                    parts = t.split("/")
                    ids.append(int(parts[0]) - 1)
                    nids.append(int(parts[2]) - 1 if len(parts) > 2 and parts[2] else None)
                faces.append(tuple(ids))
                face_normals.append(tuple(nids))
    points = np.array(v, dtype=np.float64)
    normals = np.full_like(points, np.nan)
    vn = np.array(vn, dtype=np.float64)
    for ids, nids in zip(faces, face_normals):
        for i, ni in zip(ids, nids):
            assert ni is not None, "reference parser expects f v//vn"
            if np.isnan(normals[i, 0]):
                normals[i] = vn[ni]
            else:
                assert np.array_equal(normals[i], vn[ni]), f"vertex {i} has two normals"
    assert not np.isnan(normals).any(), "a vertex without a normal"
    return points, normals, faces


def neighbour_lists(faces, S):
    """Two vertices are neighbours iff they appear together in an f line; sorted, unique."""
    nb = [set() for _ in range(S)]
    for f in faces:
        for i in f:
            for j in f:
                if i != j:
                    nb[i].add(j)
    return [np.array(sorted(s), dtype=np.int64) for s in nb]


def centre_of_mass(points, faces):
    """Centre of mass of the solid bounded by the (consistently oriented) triangle mesh.

    Sum over the tetrahedra (c, a, b, d) with c a fixed reference point: signed volume
    weights of their centroids (divergence theorem).  Orientation sign cancels out.
    """
    c = points.mean(axis=0)
    tot_v = 0.0
    acc = np.zeros(3)
    for f in faces:
        for k in range(1, len(f) - 1):  # fan
            a, b, d = points[f[0]] - c, points[f[k]] - c, points[f[k + 1]] - c
            vol = np.dot(a, np.cross(b, d)) / 6.0
            tot_v += vol
            acc += vol * (a + b + d) / 4.0
    return c + acc / tot_v


def load(path, center=None) -> RefObject:
    """center: None/"file" (file origin), "mass" (solid's centre of mass), "centroid" (vertex mean)."""
    pts, nrm, faces = parse_obj(path)
    if center is None or center == "file":
        origin = np.zeros(3)
    elif center == "mass":
        origin = centre_of_mass(pts, faces)
    elif center == "centroid":
        origin = pts.mean(axis=0)
    else:
        origin = np.asarray(center, dtype=np.float64)
    rel = pts - origin
    lam = max(math.sqrt(float(x @ x)) for x in rel)
    return RefObject(name=os.path.basename(str(path)), file_points=pts, normals=nrm, faces=faces,
                     neighbours=neighbour_lists(faces, len(pts)), origin=origin, points=rel, lam=lam)


# ============================================================================ contact & wrenches

@dataclasses.dataclass(frozen=True)
class Contact:
    kind: str                 # "frictionless" | "frictional" | "soft"
    mu: float = 0.0
    edges: int = 0
    force: float = 1.0
    centre: bool = True
    mu_t: float = 0.0


def local_columns(c: Contact) -> np.ndarray:
    """(M, 4): (fx, fy, fz, tau_n) in the local frame, z = inward normal."""
    F = float(c.force)
    if c.kind == "frictionless":
        return np.array([[0.0, 0.0, F, 0.0]])
    cols = []
    if c.centre:
        cols.append([0.0, 0.0, F, 0.0])
    a = math.atan(c.mu)
    for k in range(c.edges):
        th = -math.pi + 2.0 * math.pi * k / c.edges
        cols.append([F * math.sin(a) * math.cos(th), F * math.sin(a) * math.sin(th), F * math.cos(a), 0.0])
    if c.kind == "soft":
        cols.append([0.0, 0.0, F, +c.mu_t * F])
        cols.append([0.0, 0.0, F, -c.mu_t * F])
    else:
        assert c.kind == "frictional", c.kind
    return np.array(cols)


def rotation_to(n) -> np.ndarray:
    """Minimal rotation taking z = (0,0,1) to the unit vector n (Rodrigues' formula)."""
    z = np.array([0.0, 0.0, 1.0])
    angle = math.acos(max(-1.0, min(1.0, float(np.dot(z, n)))))
    if angle < ANGLE_EPS:
        return np.eye(3)
    if abs(angle - math.pi) < ANGLE_EPS:
        return np.diag([1.0, -1.0, -1.0])
    axis = np.array([-n[1], n[0], 0.0])    # z x n
    axis = axis / np.linalg.norm(axis)
    Kx = np.array([[0.0, -axis[2], axis[1]],
                   [axis[2], 0.0, -axis[0]],
                   [-axis[1], axis[0], 0.0]])
    return np.eye(3) + math.sin(angle) * Kx + (1.0 - math.cos(angle)) * (Kx @ Kx)


def wrenches(obj: RefObject, contact: Contact) -> np.ndarray:
    """(S, M, 6) primitive wrenches, cached on the object per contact."""
    cache = obj.__dict__.setdefault("_ref_w", {})
    if contact in cache:
        return cache[contact]
    cols = local_columns(contact)
    S, M = obj.num_points, len(cols)
    W = np.empty((S, M, 6))
    tau = np.empty((S, M, 3))
    for s in range(S):
        R = rotation_to(obj.normals[s])
        W[s, :, :3] = cols[:, :3] @ R.T                         # (M, 3): rows R f_m
        tau[s] = np.outer(cols[:, 3], R @ np.array([0.0, 0.0, 1.0]))   # R (0, 0, tau_m)
    W[:, :, 3:] = (np.cross(obj.points[:, None, :], W[:, :, :3]) + tau) / obj.lam   # p x f + tau
    W.setflags(write=False)
    cache[contact] = W
    return W


# ============================================================================ GWS, TWS, zones

@dataclasses.dataclass
class Hull:
    points: np.ndarray      # (N*M, 6)
    A: np.ndarray           # (H, 6) inward unit normals
    b: np.ndarray           # (H,) offsets: a.w + b >= 0 inside
    simplices: np.ndarray   # (H, 6)
    vertices: np.ndarray    # sorted hull vertex point ids
    options: Optional[str]

    @property
    def insphere(self) -> float:
        return float(self.b.min())


class RefHullError(Exception):
    pass


def hull(points: np.ndarray) -> Hull:
    K = points.shape[1]
    errs = []
    for opt in QHULL_CHAIN:
        try:
            h = ConvexHull(points, qhull_options=opt)
        except QhullError as exc:
            errs.append(f"{opt}: {str(exc).splitlines()[0] if str(exc) else exc!r}")
            continue
        eq = h.equations
        return Hull(points=points, A=-eq[:, :K], b=-eq[:, K], simplices=np.asarray(h.simplices),
                    vertices=np.sort(np.asarray(h.vertices)), options=opt)
    raise RefHullError("; ".join(errs))


@dataclasses.dataclass(frozen=True)
class TWS:
    kind: str                       # "sphere" | "insphere" | "discrete"
    value: float = 0.0              # radius or scale
    wrenches: Optional[tuple] = None  # discrete: tuple of 6-tuples


def epsilon(tws: TWS, A, b) -> np.ndarray:
    H = len(b)
    if tws.kind == "sphere":
        return np.full(H, float(tws.value))
    if tws.kind == "insphere":
        return np.full(H, float(tws.value) * float(b.min()))
    if tws.kind == "discrete":
        T = np.array(tws.wrenches, dtype=np.float64)
        return np.max(-(A @ T.T), axis=1)
    raise ValueError(tws.kind)


def zones(hl: Hull, N: int, M: int) -> list:
    """Per finger: list of facet-id arrays, one per hull vertex owned by that finger."""
    out = [[] for _ in range(N)]
    for v in hl.vertices:
        facets = np.flatnonzero(np.any(hl.simplices == v, axis=1))
        out[int(v) // M].append(facets)
    return out


# ============================================================================ inclusion tests

def primitive_pass(zone_list, A, eps, Ws) -> np.ndarray:
    """Algorithm 3 for candidates Ws (C, M, 6): (C,) bool.

    Candidate passes iff for every zone some single column w has a_h.w + eps_h <= 0 on all
    the zone's facets h.
    """
    C, M, K = Ws.shape
    ok = np.ones(C, dtype=bool)
    for facets in zone_list:
        alive = np.flatnonzero(ok)          # a candidate that failed a zone has failed (AND)
        if alive.size == 0:
            break
        G = Ws[alive].reshape(-1, K) @ A[facets].T + eps[facets][None, :]     # (alive*M, R)
        col_in_zone = np.all(G <= 0.0, axis=1).reshape(len(alive), M)
        ok[alive] = np.any(col_in_zone, axis=1)
    return ok


def lp_value(G: np.ndarray) -> float:
    """Algorithm 2: min z s.t. G alpha - z <= 0, sum alpha = 1, alpha >= 0, z >= 0 (HiGHS)."""
    R, M = G.shape
    c = np.zeros(M + 1)
    c[M] = 1.0
    A_ub = np.concatenate([G, -np.ones((R, 1))], axis=1)
    A_eq = np.concatenate([np.ones((1, M)), np.zeros((1, 1))], axis=1)
    res = linprog(c, A_ub=A_ub, b_ub=np.zeros(R), A_eq=A_eq, b_eq=np.ones(1),
                  bounds=[(0, None)] * (M + 1), method="highs")
    assert res.status == 0, res.message
    return float(res.x[M])


LP_STATS = {"solves": 0}


def lp_pass(zone_list, A, eps, W, shortcut: bool = True) -> bool:
    """Algorithm 2 for one candidate W (M, 6): passes iff every zone's LP value is <= 1e-9.

    ``shortcut`` decides a zone without a solve when a one-line certificate exists; both are
    exact for the LP's value z* = min_alpha max(0, max_h (G alpha)_h):
      * one column is <= 0 on every facet: alpha = that unit vector gives z = 0, so z* = 0;
      * one facet is > 1e-9 on every column: (G alpha)_h >= min_m G_hm > 1e-9 for every
        alpha in the simplex, so z* > 1e-9.
    With ``shortcut=False`` every zone is an LP.
    """
    for facets in zone_list:
        G = A[facets] @ W.T + eps[facets][:, None]      # (R, M)
        if shortcut:
            if np.any(np.all(G <= 0.0, axis=0)):
                continue
            if np.any(np.all(G > LP_TOL, axis=1)):
                return False
        LP_STATS["solves"] += 1
        if not lp_value(G) <= LP_TOL:
            return False
    return True


# ============================================================================ exploration

def bfs(seed: int, neighbours, tester) -> list:
    """Breadth-first growth as icrcpp: FIFO queue from the seed (included untested);
    each not-yet-seen neighbour, in ascending id order, is tested once; passing ones are
    appended to the region and the queue.  ``tester(ids array) -> bool array``.
    Returns the region in discovery order."""
    region = [int(seed)]
    seen = {int(seed)}
    queue = deque([int(seed)])
    while queue:
        u = queue.popleft()
        new = [int(x) for x in neighbours[u] if int(x) not in seen]  # already ascending
        seen.update(new)
        if not new:
            continue
        ok = tester(np.array(new, dtype=np.int64))
        for x, passed in zip(new, ok):
            if passed:
                region.append(x)
                queue.append(x)
    return region


@dataclasses.dataclass
class RefResult:
    status: str                      # "ok" | "hull_failed" | "not_force_closure" | "tws_not_contained"
    regions: list                    # N lists of ids (BFS discovery order, or ascending for "all")
    hull: Optional[Hull] = None
    eps: Optional[np.ndarray] = None
    zones: Optional[list] = None

    @property
    def sets(self):
        return [set(r) for r in self.regions]

    @property
    def sizes(self):
        return [len(r) for r in self.regions]


def prepare(obj, grasp, contact, tws):
    """(status, hull, eps, zones) of a grasp."""
    W = wrenches(obj, contact)
    g = [int(x) for x in grasp]
    N, M = len(g), W.shape[1]
    pts = W[g].reshape(N * M, 6)
    try:
        hl = hull(pts)
    except RefHullError:
        return "hull_failed", None, None, None
    if not hl.insphere > FORCE_CLOSURE_EPS:
        return "not_force_closure", hl, None, None
    eps = epsilon(tws, hl.A, hl.b)
    if np.any(eps > hl.b):
        return "tws_not_contained", hl, eps, None
    return "ok", hl, eps, zones(hl, N, M)


def compute(obj: RefObject, grasp: Sequence[int], contact: Contact, tws: TWS, test: str = "primitive",
            explore: str = "connected", lp_shortcut: bool = True) -> RefResult:
    W = wrenches(obj, contact)
    g = [int(x) for x in grasp]
    status, hl, eps, zl = prepare(obj, g, contact, tws)
    if status != "ok":
        return RefResult(status, [[] for _ in g], hl, eps, None)
    A = hl.A

    def tester_for(n):
        if test == "primitive":
            return lambda ids: primitive_pass(zl[n], A, eps, W[ids])
        if test == "lp":
            return lambda ids: np.array([lp_pass(zl[n], A, eps, W[i], lp_shortcut) for i in ids], dtype=bool)
        raise ValueError(test)

    regions = []
    for n, seed in enumerate(g):
        t = tester_for(n)
        if explore == "connected":
            regions.append(bfs(seed, obj.neighbours, t))
        elif explore == "all":
            ids = np.arange(obj.num_points)
            if test == "primitive":
                ok = np.concatenate([t(ids[i:i + 256]) for i in range(0, len(ids), 256)])
            else:
                ok = t(ids)
            ok[seed] = True
            regions.append([int(x) for x in np.flatnonzero(ok)])
        else:
            raise ValueError(explore)
    return RefResult("ok", regions, hl, eps, zl)


# ============================================================================ grasp sampling

def sample_grasps(obj: RefObject, contact: Contact, n_fingers: int, count: int, seed: int,
                  min_insphere: float = 0.0, max_tries: int = 20000) -> list:
    """``count`` distinct-id grasps that are force closure (reference hull) with insphere
    radius > max(min_insphere, 1e-10); numpy Generator(seed), ids uniform without replacement."""
    rng = np.random.default_rng(seed)
    W = wrenches(obj, contact)
    M = W.shape[1]
    out = []
    for _ in range(max_tries):
        g = rng.choice(obj.num_points, size=n_fingers, replace=False)
        try:
            hl = hull(W[g].reshape(n_fingers * M, 6))
        except RefHullError:
            continue
        if hl.insphere > max(FORCE_CLOSURE_EPS, min_insphere):
            out.append([int(x) for x in g])
            if len(out) == count:
                return out
    raise RuntimeError(f"only {len(out)} of {count} force-closure grasps in {max_tries} tries")


def random_discrete_tws(hl: Hull, T: int, rng, fill: float = 0.6) -> np.ndarray:
    """T random wrenches strictly inside the hull: random directions u scaled to a random
    fraction (<= fill) of the distance to the hull boundary along u."""
    out = []
    for _ in range(T):
        u = rng.normal(size=hl.A.shape[1])
        u /= np.linalg.norm(u)
        au = hl.A @ u                           # a.(t u) + b >= 0  <=>  t <= b / (-a.u) where a.u < 0
        tmax = np.min(hl.b[au < 0] / -au[au < 0])
        out.append(u * tmax * fill * rng.uniform(0.2, 1.0))
    return np.array(out)
