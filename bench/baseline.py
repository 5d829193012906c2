"""A literal baseline: the paper's algorithms, one grasp at a time, in plain numpy / Python.

Krug, Dimitrov, Charusta, Iliev (IROS 2010), Sec. III-B:

* Algorithm 1 (ICR): Qhull of the grasp's primitive wrenches, the facets incident to every
  hull vertex (its primitive search zone, owned by finger = point id // M), eps per TWS,
  then a breadth-first search per finger from its seed: pop a vertex, test each neighbour
  not yet explored (ascending id order, once), keep and enqueue those that pass.  The seed
  is in its region without a test.
* Algorithm 3 (primitive test): for every zone of the finger, walk the vertex's primitive
  wrenches w_l; a column is rejected at its first facet with a_h . w_l + eps_h > 0 (the
  paper's early termination of step 4); the zone is satisfied by the first column that
  survives every facet; the vertex fails at its first unsatisfied zone.
* Algorithm 2 (LP test): for every zone, scipy.optimize.linprog(method="highs") on
  minimise z  s.t.  A_zone W_s alpha + eps - z <= 0,  sum(alpha) = 1,  alpha >= 0,  z >= 0;
  the zone passes iff z <= 1e-9 (docs/conventions.md); the vertex fails at its first
  failing zone.

Shared with icr_jax, by design: the mesh loader (points, inward normals, neighbour lists) and
the per-contact-model wrench table ``icr.primitive_wrenches`` (built once per contact model in
both).  Everything per grasp -- hull, incidence, eps, zones, tests, BFS -- is this file's own
code.  ``inner="loop"`` (default) is the literal Algorithm 3 with its early termination in plain
Python floats; ``inner="zone"`` is the Matlab-style vectorised variant (one numpy product
A_zone W_s^T per zone, no early termination), kept as a second, stronger CPU baseline.

Run standalone to compare with icr_jax on a few grasps:
    python bench/baseline.py --count 8 --test primitive
"""
from __future__ import annotations

import os
import sys
import time
from collections import deque
from typing import NamedTuple

import numpy as np
from scipy.optimize import linprog
from scipy.spatial import ConvexHull, QhullError

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))

import icr_jax as icr  # noqa: E402  (mesh loading and the wrench table; hull_alone(bare=True) only)
from icr_jax.grasp._gws import qhull_facets  # noqa: E402

__all__ = ["Baseline", "BaselineResult", "hull_alone", "QHULL_OPTIONS"]

QHULL_OPTIONS = ("Q0", None, "QJ")   # the reference's "Q0", then scipy's default merging, then joggle
FORCE_CLOSURE_EPS = 1e-10
LP_THRESHOLD = 1e-9


class BaselineResult(NamedTuple):
    regions: tuple          # N sorted int64 arrays (empty if status != "ok")
    status: str             # "ok", "hull_failed", "not_force_closure", "tws_not_contained"
    timing_s: dict          # "hull", "zones", "bfs" (tests + search), "total"
    tests: int              # inclusion tests run (vertex x finger)
    lp_solves: int          # linprog calls


def first_hull(run, points: np.ndarray):
    """``run(points, options)`` with "Q0", then default options, then "QJ"; None if all fail."""
    for opts in QHULL_OPTIONS:
        try:
            return run(points, opts)
        except (QhullError, ValueError):
            continue
    return None


def qhull(points: np.ndarray):
    """scipy ConvexHull with the reference's option fallback (``first_hull``)."""
    return first_hull(lambda p, o: ConvexHull(p, qhull_options=o), points)


def hull_alone(W: np.ndarray, grasps: np.ndarray, threads: int | None = None, bare: bool = False) -> float:
    """Wall seconds for Qhull of every grasp (the same option fallback) in a thread pool.

    ``bare``: icr_jax's own call (``icr_jax.grasp._gws.qhull_facets``: the same Qhull run without the
    volume and area ConvexHull adds) instead of ConvexHull, for comparison.
    """
    from concurrent.futures import ThreadPoolExecutor
    threads = threads or len(os.sched_getaffinity(0))
    M, K = W.shape[1], W.shape[2]

    def hull(points):
        return first_hull(qhull_facets, points) if bare else qhull(points)

    def one(g):
        return hull(W[g].reshape(len(g) * M, K))

    t0 = time.perf_counter()
    with ThreadPoolExecutor(threads) as pool:
        list(pool.map(one, grasps, chunksize=max(1, len(grasps) // (4 * threads))))
    return time.perf_counter() - t0


class Baseline:
    """Sequential, literal ICR of one grasp at a time (see the module docstring).

    Args:
      obj: an icr_jax GraspObject (its points, normals and neighbour lists are used).
      contact: an icr_jax contact model; its wrench table is built here once.
      tws: SphereTWS, InsphereTWS or DiscreteTWS.
      test: "primitive" (Alg. 3) or "lp" (Alg. 2).
      inner: "loop" (literal, early termination) or "zone" (one numpy product per zone).
    """

    def __init__(self, obj, contact, tws, test="primitive", inner="loop"):
        if test not in ("primitive", "lp"):
            raise ValueError(f"test must be 'primitive' or 'lp', got {test!r}")
        if inner not in ("loop", "zone"):
            raise ValueError(f"inner must be 'loop' or 'zone', got {inner!r}")
        self.obj, self.tws, self.test, self.inner = obj, tws, test, inner
        self.W = np.asarray(icr.primitive_wrenches(obj, contact), dtype=np.float64)   # (S, M, K), once
        self.S, self.M, self.K = self.W.shape
        self.indptr, self.indices = obj.indptr, obj.indices

    # ------------------------------------------------------------------ Algorithm 1, lines 1-3
    def _eps(self, A, b):
        t = self.tws
        if isinstance(t, icr.SphereTWS):
            return np.full(len(b), float(t.radius))
        if isinstance(t, icr.InsphereTWS):
            return np.full(len(b), float(t.scale) * float(b.min()))
        if isinstance(t, icr.DiscreteTWS):
            return np.max(-(A @ t.wrenches.T), axis=1)
        raise TypeError(f"unsupported TWS {t!r}")

    def _zones(self, hull, n_fingers):
        """Per finger, a list of zones; a zone is the list of facet ids incident to one hull vertex."""
        incident = {}
        for h, simplex in enumerate(hull.simplices.tolist()):
            for v in simplex:
                incident.setdefault(v, []).append(h)
        zones = [[] for _ in range(n_fingers)]
        for v in sorted(incident):
            zones[v // self.M].append(incident[v])
        return zones

    # ------------------------------------------------------------------ Algorithm 3 (primitive)
    @staticmethod
    def _primitive_loop(zone_rows, w):
        """zone_rows: per zone, a list of (a_0..a_5, eps) tuples; w: M lists of 6 floats."""
        for rows in zone_rows:
            satisfied = False
            for w0, w1, w2, w3, w4, w5 in w:
                for a0, a1, a2, a3, a4, a5, e in rows:
                    if a0 * w0 + a1 * w1 + a2 * w2 + a3 * w3 + a4 * w4 + a5 * w5 + e > 0.0:
                        break          # early termination: this column violates facet h
                else:
                    satisfied = True   # column w_l lies in the zone (ties pass)
                    break
            if not satisfied:
                return False
        return True

    @staticmethod
    def _primitive_loop_k(zone_rows, w):
        """Any wrench dimension K (rows are (a_0..a_{K-1}, eps))."""
        for rows in zone_rows:
            satisfied = False
            for wl in w:
                for r in rows:
                    if sum(a * x for a, x in zip(r, wl)) + r[-1] > 0.0:
                        break
                else:
                    satisfied = True
                    break
            if not satisfied:
                return False
        return True

    @staticmethod
    def _primitive_zone(zone_mats, Ws):
        """zone_mats: per zone (A_z (R, K), eps_z (R,)); Ws (M, K)."""
        for Az, ez in zone_mats:
            r = Az @ Ws.T + ez[:, None]            # (R, M)
            if not (r.max(axis=0) <= 0.0).any():
                return False
        return True

    # ------------------------------------------------------------------ Algorithm 2 (LP)
    def _lp_test(self, zone_mats, Ws):
        M = self.M
        c = np.zeros(M + 1)
        c[-1] = 1.0
        A_eq = np.ones((1, M + 1))
        A_eq[0, -1] = 0.0
        bounds = [(0.0, None)] * (M + 1)
        solves = 0
        for Az, ez in zone_mats:
            G = Az @ Ws.T                          # A_zone W_s  (R, M)
            A_ub = np.hstack([G, -np.ones((G.shape[0], 1))])
            res = linprog(c, A_ub=A_ub, b_ub=-ez, A_eq=A_eq, b_eq=[1.0], bounds=bounds, method="highs")
            solves += 1
            if res.status != 0:
                raise RuntimeError(f"HiGHS failed: {res.message}")
            if res.x[-1] > LP_THRESHOLD:
                return False, solves
        return True, solves

    # ------------------------------------------------------------------ one grasp
    def run(self, grasp) -> BaselineResult:
        t0 = time.perf_counter()
        g = [int(x) for x in grasp]
        N, M, K = len(g), self.M, self.K
        empty = tuple(np.zeros(0, np.int64) for _ in range(N))
        hull = qhull(self.W[g].reshape(N * M, K))
        t_hull = time.perf_counter() - t0
        if hull is None:
            return BaselineResult(empty, "hull_failed", {"hull": t_hull, "zones": 0.0, "bfs": 0.0,
                                                        "total": t_hull}, 0, 0)
        A = -hull.equations[:, :K]
        b = -hull.equations[:, K]
        if not b.min() > FORCE_CLOSURE_EPS:
            return BaselineResult(empty, "not_force_closure", {"hull": t_hull, "zones": 0.0, "bfs": 0.0,
                                                              "total": t_hull}, 0, 0)
        eps = self._eps(A, b)
        if np.any(eps > b):
            return BaselineResult(empty, "tws_not_contained", {"hull": t_hull, "zones": 0.0, "bfs": 0.0,
                                                              "total": t_hull}, 0, 0)
        t1 = time.perf_counter()
        zones = self._zones(hull, N)
        if self.test == "primitive" and self.inner == "loop":
            rows_all = [a + [e] for a, e in zip(A.tolist(), eps.tolist())]
            per_finger = [[[rows_all[h] for h in z] for z in zones[n]] for n in range(N)]
            loop = self._primitive_loop if K == 6 else self._primitive_loop_k
        else:
            per_finger = [[(A[z], eps[z]) for z in zones[n]] for n in range(N)]
            loop = None
        t2 = time.perf_counter()

        tests = solves = 0
        regions = []
        for n in range(N):
            region, k_tests, k_solves = self._grow(g[n], per_finger[n], loop)
            tests += k_tests
            solves += k_solves
            regions.append(region)
        t3 = time.perf_counter()
        timing = {"hull": t1 - t0, "zones": t2 - t1, "bfs": t3 - t2, "total": t3 - t0}
        return BaselineResult(tuple(regions), "ok", timing, tests, solves)

    def _grow(self, seed, zn, loop):
        """Breadth-first growth from ``seed`` with finger zones ``zn``: (sorted region, tests, LP solves)."""
        tests = solves = 0
        W, indptr, indices = self.W, self.indptr, self.indices
        explored = bytearray(self.S)
        explored[seed] = 1
        region = [seed]
        queue = deque([seed])
        while queue:
            s = queue.popleft()
            for t in indices[indptr[s]:indptr[s + 1]].tolist():
                if explored[t]:
                    continue
                explored[t] = 1
                tests += 1
                if self.test == "primitive":
                    if self.inner == "loop":
                        ok = loop(zn, W[t].tolist())
                    else:
                        ok = self._primitive_zone(zn, W[t])
                else:
                    ok, k = self._lp_test(zn, W[t])
                    solves += k
                if ok:
                    region.append(t)
                    queue.append(t)
        return np.array(sorted(region), dtype=np.int64), tests, solves

    def run_many(self, grasps):
        """(results, wall seconds) for the grasps one after another."""
        t0 = time.perf_counter()
        out = [self.run(g) for g in grasps]
        return out, time.perf_counter() - t0


def compare_regions(base_results, batch) -> list:
    """Indices of grasps whose regions differ between baseline results and an icr_jax BatchResult."""
    bad = []
    regs = batch.regions
    for i, r in enumerate(base_results):
        ours = regs[i]
        ok_b = r.status == "ok"
        ok_o = int(batch.status[i]) == 0
        if ok_b != ok_o or any(not np.array_equal(a, c) for a, c in zip(r.regions, ours)):
            bad.append(i)
    return bad


def main(argv=None):
    import argparse
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--model", default=icr.data.path("cup.obj"))
    p.add_argument("--count", type=int, default=8)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--mu", type=float, default=0.5)
    p.add_argument("--edges", type=int, default=8)
    p.add_argument("--no-centre", action="store_true")
    p.add_argument("--test", choices=("primitive", "lp"), default="primitive")
    p.add_argument("--inner", choices=("loop", "zone"), default="loop")
    a = p.parse_args(argv)
    icr.use_native_loops()
    obj = icr.load_object(a.model, center=None)
    contact = icr.Frictional(mu=a.mu, edges=a.edges, centre_wrench=not a.no_centre)
    tws = icr.InsphereTWS(0.75)
    grasps = icr.random_grasps(obj, contact, n_fingers=4, count=a.count, seed=a.seed)
    base = Baseline(obj, contact, tws, test=a.test, inner=a.inner)
    res, wall = base.run_many(grasps)
    batch = icr.compute_icr_batch(obj, grasps, contact=contact, tws=tws, test=a.test)
    bad = compare_regions(res, batch)
    print(f"baseline ({a.test}, inner={a.inner}): {wall / len(grasps) * 1e3:.1f} ms/grasp, "
          f"{np.mean([r.tests for r in res]):.0f} tests/grasp, {sum(r.lp_solves for r in res)} LP solves")
    print(f"icr_jax: {batch.timing_s['total'] / len(grasps) * 1e3:.1f} ms/grasp (compile included: "
          f"{batch.timing_s['compile']:.1f} s)")
    print(f"mean ICR points: baseline {np.mean([sum(len(x) for x in r.regions) for r in res]):.2f}, "
          f"icr_jax {batch.sizes.sum(1).mean():.2f}; mismatching grasps: {bad}")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
