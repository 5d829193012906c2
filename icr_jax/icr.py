"""Stage 6: the entry point and the host steps around the kernels.

mesh -> wrenches -> GWS and zones (host) -> tests and growth (jit) -> result.  Here: option
and grasp checks, the host preparation of one grasp (PreparedGrasp), the device tables, the
decision band, and the host float64 certification of what the device left undecided.
``compute_icr`` runs one grasp through the engine's batch path (engine.Engine).
"""
from __future__ import annotations

import math
import time
from typing import NamedTuple, Optional

import jax
import jax.numpy as jnp
import numpy as np

from . import growth as _growth
from .contact import ContactModel, Frictional, Frictionless, SoftFinger
from .errors import (HullError, InvalidContactError, InvalidGraspError, InvalidMeshError, InvalidOptionError,
                     InvalidTaskError, error_for)
from .gws import GraspWrenchSpace, grasp_wrench_space
from .method import STRATEGIES
from .inclusion import TESTS, band_for, decide_host, primitive_host
from .mesh import GraspObject, vertex_ids
from .result import ICRResult, Status
from .tws import DiscreteTWS, InsphereTWS, SphereTWS, TaskWrenchSpace, epsilon, radius
from .wrenches import wrench_table
from .zones import SearchZones, search_zones

__all__ = ["compute_icr", "prepare_grasp", "PreparedGrasp", "EXPLORES", "check_grasp"]

EXPLORES = ("connected", "all")
# Growth first stops at undecided vertices (the fewest host decisions); if a second pass still finds new ones, it grows through them optimistically, which
# discovers every vertex that can matter, so one more pass is exact (growth.py).
PESSIMISTIC_RUNS = 2
MAX_RUNS = PESSIMISTIC_RUNS + 2


def default_contact() -> Frictional:
    return Frictional(mu=0.5, edges=8)


def default_tws() -> InsphereTWS:
    return InsphereTWS(scale=0.75)


# ----------------------------------------------------------------------------- validation

def check_grasp(obj: GraspObject, grasp) -> np.ndarray:
    """The grasp as an int64 array (N,), or InvalidGraspError naming the problem."""
    if not isinstance(obj, GraspObject):
        raise InvalidMeshError(f"obj must be a GraspObject (icr.load_object), got {type(obj).__name__}")
    if isinstance(grasp, (str, bytes)):
        raise InvalidGraspError(f"a grasp is a sequence of vertex ids, got {grasp!r}")
    try:
        g = np.asarray(grasp)
    except Exception:
        raise InvalidGraspError(f"a grasp is a sequence of vertex ids, got {grasp!r}") from None
    if g.ndim != 1 or g.size == 0:
        raise InvalidGraspError(f"a grasp must be a 1-D sequence of vertex ids, got shape {g.shape}")
    try:
        g = vertex_ids(g, obj.num_points, "grasp id")
    except InvalidGraspError as exc:
        raise InvalidGraspError(f"{exc} (grasp {g.tolist()!r:.200})") from None
    u, c = np.unique(g, return_counts=True)
    if (c > 1).any():
        raise InvalidGraspError(f"grasp id {int(u[c > 1][0])} is repeated (grasp {g.tolist()})")
    return g


def check_options(contact, tws, test, explore, strategy="auto", obj: Optional[GraspObject] = None):
    if obj is not None and not isinstance(obj, GraspObject):
        raise InvalidMeshError(f"obj must be a GraspObject (icr.load_object), got {type(obj).__name__}")
    if not isinstance(contact, (Frictionless, Frictional, SoftFinger)):
        raise InvalidContactError(f"contact must be Frictionless(), Frictional(...) or SoftFinger(...), got {contact!r}")
    if not isinstance(tws, (SphereTWS, InsphereTWS, DiscreteTWS)):
        raise InvalidTaskError(f"tws must be SphereTWS, InsphereTWS or DiscreteTWS, got {tws!r}")
    if test not in TESTS:
        raise InvalidOptionError(f"test must be one of {TESTS}, got {test!r}")
    if explore not in EXPLORES:
        raise InvalidOptionError(f"explore must be one of {EXPLORES}, got {explore!r}")
    if strategy not in STRATEGIES:
        raise InvalidOptionError(f"strategy must be one of {STRATEGIES}, got {strategy!r}")
    if obj is not None and isinstance(tws, DiscreteTWS) and tws.wrenches.shape[1] != obj.wrench_dim:
        raise InvalidTaskError(f"DiscreteTWS wrenches have {tws.wrenches.shape[1]} entries; this object's "
                               f"wrenches have {obj.wrench_dim}")


# ----------------------------------------------------------------------------- host preparation

class PreparedGrasp(NamedTuple):
    """Host-side data of one grasp: its GWS, eps, padded zones and status."""

    grasp: np.ndarray
    status: Status
    message: str
    gws: Optional[GraspWrenchSpace]
    eps: Optional[np.ndarray]
    zones: Optional[SearchZones]
    tws_radius: float
    seconds: float


def hull_failed(grasp: np.ndarray, exc: HullError, seconds: float) -> PreparedGrasp:
    """The PreparedGrasp of a grasp whose hull Qhull could not build (status HULL_FAILED)."""
    return PreparedGrasp(grasp, Status.HULL_FAILED, str(exc), None, None, None, math.nan, seconds)


def worst_facet(eps: np.ndarray, b: np.ndarray) -> tuple:
    """(h, eps_h - b_h) of the facet the TWS crosses most, from eps and b (H,): the one rule for
    the not-contained message and the TWSNotContainedError attributes."""
    viol = eps - b
    h = int(np.argmax(viol))
    return h, float(viol[h])


def prepare_grasp(W64: np.ndarray, grasp: np.ndarray, tws: TaskWrenchSpace,
                  capacity: Optional[tuple] = None, gws: Optional[GraspWrenchSpace] = None) -> PreparedGrasp:
    """Qhull, eps and search zones of one grasp; never raises for a grasp-specific failure.

    ``gws``: the grasp's hull if it is already known (e.g. from ``random_grasps(...,
    return_hulls=True)``); Qhull is then skipped.
    """
    t0 = time.perf_counter()
    N = len(grasp)
    if gws is None:
        try:
            gws = grasp_wrench_space(W64[grasp])
        except HullError as exc:
            return hull_failed(grasp, exc, time.perf_counter() - t0)
    if not gws.force_closure:
        msg = (f"grasp {grasp.tolist()} is not force closure: GWS insphere radius "
               f"{gws.insphere_radius:.6g} <= 1e-10")
        return PreparedGrasp(grasp, Status.NOT_FORCE_CLOSURE, msg, gws, None, None, math.nan,
                             time.perf_counter() - t0)
    eps = epsilon(tws, gws.A, gws.b)
    r = radius(tws, gws.b)
    h, violation = worst_facet(eps, gws.b)
    if violation > 0:
        msg = (f"the task wrench space is not inside the grasp wrench space of {grasp.tolist()}: facet {h} "
               f"(b = {gws.b[h]:.6g}) is crossed by {violation:.6g} (TWS reaches {eps[h]:.6g}; GWS insphere "
               f"radius {gws.insphere_radius:.6g})")
        return PreparedGrasp(grasp, Status.TWS_NOT_CONTAINED, msg, gws, eps, None, r,
                             time.perf_counter() - t0)
    zones = search_zones(gws, eps, N, capacity)
    return PreparedGrasp(grasp, Status.OK, "", gws, eps, zones, r, time.perf_counter() - t0)


def raise_for(prep: PreparedGrasp):
    """Raise a non-OK prepared grasp's ICRError (errors.error_for, with what its hull tells)."""
    if prep.status == Status.OK:
        return
    kw = {}
    if prep.gws is not None:
        kw["insphere_radius"] = prep.gws.insphere_radius
        if prep.status == Status.TWS_NOT_CONTAINED:
            kw["worst_facet"], kw["violation"] = worst_facet(prep.eps, prep.gws.b)
    raise error_for(prep.status, prep.message, **kw)


# ----------------------------------------------------------------------------- device data

def float_dtype(dtype=None):
    """The device dtype: float32 unless ``dtype="float64"`` is asked for (that needs jax_enable_x64).

    Decisions do not depend on it: values within the rounding band of 0 are re-decided on the
    host in float64, so float32 (twice the SIMD width on a CPU) is the default.
    """
    try:
        jnp.dtype(dtype)
    except TypeError:
        raise InvalidOptionError(f"dtype must be float32 or float64, got {dtype!r}") from None
    if dtype is None or jnp.dtype(dtype) == jnp.float32:
        return jnp.dtype(jnp.float32)
    if jnp.dtype(dtype) == jnp.float64:
        if not jax.config.jax_enable_x64:
            raise InvalidOptionError('dtype="float64" needs jax.config.update("jax_enable_x64", True)')
        return jnp.dtype(jnp.float64)
    raise InvalidOptionError(f"dtype must be float32 or float64, got {dtype!r}")


def device_tables(obj: GraspObject, contact: ContactModel, dtype, wrenches: Optional[np.ndarray] = None):
    """(W (S+1, M, K), nbr (S+1, D) int32, wrench scale) on the device: the wrench and neighbour
    tables with a sentinel row S (zero wrenches; neighbours all S).  ``wrenches``: the caller's
    float64 ``wrench_table(obj, contact)`` (S, M, K), computed here when None.  Not cached
    here: an :class:`~icr_jax.engine.Engine` keeps its own."""
    W64 = wrench_table(obj, contact) if wrenches is None else wrenches
    S, M, K = W64.shape
    Wp = np.concatenate([W64, np.zeros((1, M, K))], axis=0)
    nb = obj.neighbor_table()
    nbp = np.concatenate([nb, np.full((1, nb.shape[1]), S, np.int32)], axis=0)
    scale = float(np.linalg.norm(W64, axis=-1).max())
    return jnp.asarray(Wp, dtype=dtype), jnp.asarray(nbp, dtype=jnp.int32), scale


def decision_band(dtype, wscale: float, eps: np.ndarray) -> float:
    return band_for(dtype, wscale + float(np.abs(eps).max()) + 1e-9)


def host_decider(test: str, zones: SearchZones, n: int):
    """``decide(w)`` -> (passes, LP solves): the exact float64 decision of a vertex with wrenches
    w (M, K) against finger n's zones (inclusion.decide_host; for the primitive test the same
    decisions from the zones' facet ids, inclusion.primitive_host)."""
    if test == "primitive":
        ids, starts = zones.finger_ids(n)
        normals, offsets = zones.normals, zones.offsets
        return lambda w: (primitive_host(normals, offsets, ids, starts, w), 0)
    A, e = zones.finger_real(n)
    count = int(zones.count[n])
    return lambda w: decide_host(test, A, e, w, count)


def resolve_on_host(test: str, W64: np.ndarray, zones: SearchZones, pairs) -> tuple[list, int]:
    """Exact float64 decisions for (finger, vertex) pairs.  Returns ([(n, s, passes)], lp solves)."""
    out, solves = [], 0
    deciders: dict = {}
    for n, s in pairs:
        if n not in deciders:
            deciders[n] = host_decider(test, zones, n)
        ok, k = deciders[n](W64[s])
        out.append((int(n), int(s), ok))
        solves += k
    return out, solves


# host tests one finish_on_host may spend on one finger problem before it hands the problem
# back to the device (a rerun with the host's decisions as overrides)
HOST_GROWTH_LIMIT = 64


def finish_on_host(test: str, W64: np.ndarray, zones: SearchZones, n: int, member: np.ndarray,
                   undecided: np.ndarray, indptr: np.ndarray, indices: np.ndarray,
                   limit: Optional[int] = None):
    """Decide a finger problem's undecided vertices in float64 and finish its growth on the host.

    ``member``/``undecided`` (S,) come from a *pessimistic* frontier run (undecided vertices
    neither joined nor grown through) without overflow.  Every neighbour of a member was
    tested by that run, so a vertex outside member | N(member) is untested, and inside it
    everything but the undecided vertices is a certain fail.  The undecided ones are decided
    here; the growth goes on from those that pass, testing (on the host, exactly) only the
    untested neighbours.  The connected region does not depend on the order of the search,
    so the result is the one a device rerun with these decisions would give, without the
    rerun (which repeats the whole problem's growth for one vertex).

    Returns (member (S,) or None if more than ``limit`` (default HOST_GROWTH_LIMIT) host tests
    would be needed, the decisions [(vertex, passes)] made, LP solves).
    """
    limit = HOST_GROWTH_LIMIT if limit is None else limit
    decide = host_decider(test, zones, n)
    m = member.copy()
    members = np.flatnonzero(m)
    tested = m.copy()
    # the neighbours of every member: CSR ranges concatenated without a Python loop
    lo, hi = indptr[members], indptr[members + 1]
    lens = hi - lo
    tested[indices[np.repeat(lo - np.cumsum(lens) + lens, lens) + np.arange(int(lens.sum()))]] = True
    todo = [int(v) for v in np.flatnonzero(undecided)]
    decisions, solves = [], 0
    while todo:
        if len(decisions) >= limit:
            return None, decisions, solves
        v = todo.pop(0)
        passes, k = decide(W64[v])
        decisions.append((v, passes))
        solves += k
        if passes:
            m[v] = True
            for w in indices[indptr[v]:indptr[v + 1]]:
                if not tested[w]:
                    tested[w] = True
                    todo.append(int(w))
    return m, decisions, solves


def finish_problems(test: str, W64: np.ndarray, zones_of, ok: np.ndarray, und: np.ndarray,
                    overrides: np.ndarray, indptr: np.ndarray, indices: np.ndarray):
    """``finish_on_host`` for every problem (row of ``ok``/``und``) with undecided vertices.

    ``zones_of(f)`` gives problem f's (SearchZones, finger).  ``ok`` (F, S) gets the finished
    regions and ``overrides`` (F, S+1) every host decision, in place.  Returns (handed back
    (F,) bool: the problems that must run again on the device, host decisions (F,), LP solves (F,)).
    """
    F = ok.shape[0]
    again = np.zeros(F, bool)
    host = np.zeros(F, np.int64)
    lp = np.zeros(F, np.int64)
    for f in np.flatnonzero(und.any(axis=1)):
        zones, n = zones_of(int(f))
        m, decided, k = finish_on_host(test, W64, zones, n, ok[f], und[f], indptr, indices)
        for s, passes in decided:
            overrides[f, s] = _growth.PASS if passes else _growth.FAIL
        host[f], lp[f] = len(decided), k
        if m is None:
            again[f] = True
        else:
            ok[f] = m
    return again, host, lp


def _describe_contact(obj, contact) -> dict:
    """contact.describe(), with the cone a planar object actually gets (always 2 edges)."""
    d = contact.describe()
    if obj.wrench_dim == 3 and "edges" in d:
        d["edges_requested"] = d["edges"]
        d["edges"] = 2
    return d


def conditions(obj, contact, tws, test, explore, dtype, grasp=None) -> dict:
    d = {
        "model": obj.name,
        "num_vertices": obj.num_points,
        "origin": obj.origin_kind,
        "origin_point": [float(x) for x in obj.origin],
        "lambda": float(obj.lam),
        "contact": _describe_contact(obj, contact),
        "tws": tws.describe(),
        "test": test,
        "explore": explore,
        "dtype": jnp.dtype(dtype).name,
        "normals": obj.info.get("normals", "given"),
        "numbering": "object",
        "resolution": (obj.info.get("refined") or {}).get("max_edge"),
        "surface": (obj.info.get("refined") or {}).get("surface"),
        "crease_angle": (obj.info.get("refined") or {}).get("crease_angle"),
    }
    if obj.info.get("center_fallback"):
        d["center_fallback"] = obj.info["center_fallback"]
    if grasp is not None:
        d["grasp"] = [int(x) for x in grasp]
    return d


def compute_icr(obj: GraspObject, grasp, contact: Optional[ContactModel] = None,
                tws: Optional[TaskWrenchSpace] = None, test: str = "primitive", explore: str = "connected",
                throw: bool = True, dtype=None, *, method=None, engines=None, **knobs) -> ICRResult:
    """Independent contact regions of one grasp.

    Args:
      obj: the object (``load_object``).
      grasp: (N,) distinct vertex ids, the seeds.
      contact: contact model (default ``Frictional(mu=0.5, edges=8)``), the same for every finger.
      tws: task wrench space (default ``InsphereTWS(0.75)``, the paper's benchmark TWS).
      test: "primitive" (paper Alg. 3), "lp" (Alg. 2, exact: decisions equal HiGHS's) or "roa"
        (Roa-Suarez, paper Sec. III-A: a primitive wrench strictly inside the intersection of
        the finger's zones; see icr_jax.inclusion).
      explore: "connected" (each region is the component of qualifying vertices holding its
        seed, as the paper's BFS) or "all" (every qualifying vertex, plus the seed).
      throw: raise an ICRError when the grasp is not force closure, its hull fails or the TWS
        is not contained; with ``throw=False`` a result with that ``status`` and empty regions.
      dtype: device dtype, float32 (default) or float64; the regions are the same either way.
      method, engines, knobs: as :func:`icr_jax.compute_icr_batch` (one grasp per kernel call
        unless ``batch_size`` says otherwise).  The grasp runs through the batch path: the same
        kernels and certification as ``compute_icr_batch``, and the same engine (its tables and
        compiled kernels) for the same object, contact model and Method.
    Returns:
      ICRResult.
    """
    from .engine import engine_for
    from .method import Method

    if not isinstance(obj, GraspObject):
        raise InvalidMeshError(f"obj must be a GraspObject (icr.load_object), got {type(obj).__name__}")
    method = Method.of(method, **knobs)
    engine = engine_for(engines, obj, contact, method)
    return engine.icr(grasp, tws, test, explore, throw, dtype)
