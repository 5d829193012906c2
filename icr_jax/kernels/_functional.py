"""The functional core: pure functions on NamedTuple pytrees, for research code that jits and vmaps.

    prepared = kernels.prepare(obj, grasps, contact, tws, test="primitive")   # host: Qhull, eps, zones
    codes = jax.jit(jax.vmap(kernels.vertex_tests))(prepared)                 # (B, N, S) int8
    growth = jax.jit(jax.vmap(kernels.grow))(prepared)                        # Growth, (B, ...) leaves
    batch = kernels.finish(prepared, growth)                                  # host, float64: BatchResult

``vertex_tests`` and ``grow`` are written for one grasp, a slice of ``Prepared`` without its
batch axis; ``jax.vmap`` maps them over a batch, as usual in JAX.  Every leaf of ``Prepared``
carries the batch axis B, so the plain call form ``jax.vmap(f)(prepared)`` works (no in_axes).

Exactness: the device certifies a decision only outside a rounding band around the threshold
(inclusion.py), and ``grow`` grows optimistically through what it cannot certify, so its
masks contain every vertex whose decision can change a region.  ``finish`` decides those in
float64 on the host and takes each seed's connected component of what passes: the regions of
``compute_icr_batch``, in any device dtype.

Capacities are static shapes (jax-md style): ``prepare`` pads to a ``Capacity`` and raises
``CapacityError`` naming the needed sizes when a batch does not fit one given; ``grow`` sets
``overflow`` when a finger's queue ran out (only possible with ``queue`` below S), and
``finish`` then raises ``CapacityError`` (prepare again with a larger queue).  Grasps that are
not force closure, whose hull fails or whose TWS does not fit get a ``Status`` and empty
regions, never an exception.
"""
from __future__ import annotations

import math
import time
from typing import NamedTuple, Optional

import jax
import jax.numpy as jnp
import numpy as np

from icr_jax.device import _growth as _growth
from icr_jax.result import BatchResult
from icr_jax.grasp._contact import ContactModel
from icr_jax.errors import CapacityError, InvalidGraspError, InvalidOptionError, check_int
from icr_jax.grasp._gws import QHULL_ATTEMPTS
from icr_jax.grasp._prepare import check_grasp, check_options, default_contact, default_tws, prepare_grasp
from icr_jax.result import conditions
from icr_jax.kernels._tables import decision_band, device_tables, float_dtype
from icr_jax.finish._certify import resolve_on_host
from icr_jax.mesh._object import GraspObject
from icr_jax.grasp._prepare import check_grasps
from icr_jax.result import Status, seconds
from icr_jax.grasp._tws import TaskWrenchSpace
from icr_jax.grasp._wrenches import wrench_table
from icr_jax.device._zone_table import PAD
from icr_jax.grasp._zones import SearchZones

__all__ = ["Capacity", "Setup", "Prepared", "Growth", "prepare", "vertex_tests", "grow", "finish",
           "needed_capacity", "SUPPORTED_TESTS"]

SUPPORTED_TESTS = ("primitive", "lp")   # the tests the functional core runs (not "roa")
# the Qhull option labels a hull can have; Prepared.qhull holds an index into this ("" = no hull)
QHULL_LABELS = ("",) + tuple(label for label, _ in QHULL_ATTEMPTS)
# bytes of UTF-8 message kept per grasp (a message is a few hundred bytes; longer ones are cut)
MESSAGE_BYTES = 512
# vertices per finger tested per growth step (growth.grow_many's chunk)
CHUNK = 8


class Capacity(NamedTuple):
    """Static padded sizes of a ``Prepared`` batch; batches of one capacity share compiled kernels.

    zones: Z, search zones per finger.  rows: R, facets per zone.  facets: H, hull facets per
    grasp.  queue: Q, vertices a finger's growth queue holds (S never overflows).
    """

    zones: int
    rows: int
    facets: int
    queue: int


@jax.tree_util.register_static
class Setup:
    """What a batch was prepared with: a static pytree node (no leaves), so ``test`` and the
    queue capacity are Python values inside ``jit``.  Equal setups (the same object, the same
    contact, TWS, test, dtype and capacity) share compiled kernels."""

    __slots__ = ("obj", "contact", "tws", "test", "dtype", "capacity")

    def __init__(self, obj: GraspObject, contact: ContactModel, tws: TaskWrenchSpace, test: str,
                 dtype: str, capacity: Capacity):
        for name, v in zip(self.__slots__, (obj, contact, tws, test, dtype, capacity)):
            object.__setattr__(self, name, v)

    def __setattr__(self, name, value):
        raise AttributeError("Setup is immutable")

    def _key(self):
        return (id(self.obj), self.contact, self.tws, self.test, self.dtype, self.capacity)

    def __eq__(self, other):
        return isinstance(other, Setup) and self.obj is other.obj and self._key() == other._key()

    def __hash__(self):
        return hash(self._key())

    def __repr__(self):
        return (f"Setup({self.obj.name!r}, {self.contact!r}, {self.tws!r}, test={self.test!r}, "
                f"dtype={self.dtype!r}, {self.capacity!r})")


class Prepared(NamedTuple):
    """A batch of B grasps with N fingers on an object of S vertices, ready for the device.

    Every array leaf has the leading axis B (numpy, host).  Shapes without it:

      seeds: (N,) int32 the grasp's vertex ids.  status: () int8 ``Status``.
      facets: (N, Z, R) int32 each zone's facet ids into ``normals``, -1 where padded.
      count: (N,) int32 real zones per finger.
      normals: (H+1, K) float64 the hull's inward unit facet normals; offsets: (H+1,) float64
        their eps (TWS offsets).  Row H is the padding row (A = 0, e = PAD) that id -1 picks.
      band: () float64 the decision margin of the device dtype (inclusion.band_for).
      W: (S+1, M, K) primitive wrenches in the device dtype, plus a zero sentinel row.
      nbr: (S+1, D) int32 neighbour table padded with the sentinel S.
      insphere_radius, tws_radius, hull_s: () float64 (nan where no hull; seconds of Qhull,
        eps and zones).  qhull: () int8 index into ``QHULL_LABELS``.
      num_facets: () int32 facets of the GWS (0 where no hull).
      message: (MESSAGE_BYTES,) uint8 why the status is not OK (UTF-8, zero padded).
      setup: ``Setup``, static (no leaves).

    Memory: ``W`` and ``nbr`` are the object's tables, the same for every grasp.  On the host
    they are broadcast views (no copy); a jitted call copies them B times to the device:
    B (S+1) (M K itemsize + 4 D) bytes, 0.7 MB per grasp for the cup in float32 with 9
    columns (46 MB for B = 64), the largest part of a batch.  The float64 zone tables are read
    by ``finish`` and cast to the device dtype inside the kernels.
    """

    seeds: np.ndarray
    status: np.ndarray
    facets: np.ndarray
    count: np.ndarray
    normals: np.ndarray
    offsets: np.ndarray
    band: np.ndarray
    W: np.ndarray
    nbr: np.ndarray
    insphere_radius: np.ndarray
    tws_radius: np.ndarray
    hull_s: np.ndarray
    qhull: np.ndarray
    num_facets: np.ndarray
    message: np.ndarray
    setup: Setup


class Growth(NamedTuple):
    """``grow``'s output for one grasp (with a leading B under vmap).

    masks: (N, S) bool regions grown optimistically (undecided vertices count as passing).
    undecided: (N, S) bool members the device could not certify (``finish`` decides them).
    overflow: () bool a finger's queue ran out of capacity: the masks are incomplete.
    """

    masks: jax.Array
    undecided: jax.Array
    overflow: jax.Array


# ----------------------------------------------------------------------------- host: prepare

def _check_grasps(obj: GraspObject, grasps) -> np.ndarray:
    """grasps as a (B, N) int64 array, or InvalidGraspError naming the first bad row."""
    g = check_grasps(obj, grasps)
    if len(g) == 0:   # compute_icr_batch takes an empty batch; here a capacity needs a grasp
        raise InvalidGraspError("kernels.prepare needs at least one grasp, got grasps of shape "
                                f"{g.shape} (compute_icr_batch returns an empty BatchResult for it)")
    rows = []
    for i, row in enumerate(g):
        try:
            rows.append(check_grasp(obj, row))
        except InvalidGraspError as exc:
            raise InvalidGraspError(f"grasps[{i}]: {exc}") from None
    return np.stack(rows)


def needed_capacity(obj: GraspObject, preps) -> Capacity:
    """The smallest Capacity that holds these PreparedGrasps (queue: S, which never overflows)."""
    zones = rows = facets = 1
    for p in preps:
        if p.zones is not None:
            zones = max(zones, int(p.zones.count.max(initial=1)))
            rows = max(rows, p.zones.rows)
            facets = max(facets, p.zones.normals.shape[0])
    return Capacity(zones, rows, facets, obj.num_points)


def _capacity(obj: GraspObject, preps, capacity) -> Capacity:
    """The batch's Capacity: ``capacity`` checked against the need, or the need rounded up."""
    need = needed_capacity(obj, preps)
    if capacity is None:
        M = _columns(preps)
        # rows to a multiple of 32, as compute_icr_batch's min_zone_rows: a vmapped batch runs every
        # grasp at its largest need, so the padding is kept small (kernel time is linear in R)
        return Capacity(max(need.zones, M), -(-need.rows // 32) * 32, -(-need.facets // 64) * 64, need.queue)
    if not isinstance(capacity, Capacity):
        raise InvalidOptionError(f"capacity must be a kernels.Capacity, got {capacity!r}")
    for name, v in zip(Capacity._fields, capacity):
        # a queue holds distinct vertex ids: more than S slots is a larger kernel shape for nothing
        check_int(f"capacity.{name}", v, 1, obj.num_points if name == "queue" else None,
                  hint=" (the object's vertex count S always suffices)" if name == "queue" else "")
    short = [f"{n} {need_v} > {v}" for n, need_v, v in zip(Capacity._fields[:3], need, capacity) if need_v > v]
    if short:
        raise CapacityError(f"these grasps need {need._replace(queue=capacity.queue)}, more than {capacity} "
                            f"({', '.join(short)}); prepare them with a larger capacity")
    return Capacity(*(int(v) for v in capacity))


def _columns(preps) -> int:
    """M, wrench columns per finger (the most zones a finger can have), from any hull; 1 if none."""
    for p in preps:
        if p.gws is not None:
            return int(p.gws.num_columns)
    return 1


def _text(s: str) -> np.ndarray:
    b = s.encode("utf-8")[:MESSAGE_BYTES]
    out = np.zeros(MESSAGE_BYTES, np.uint8)
    out[:len(b)] = np.frombuffer(b, np.uint8)
    return out


def _pack(preps, cap: Capacity, K: int, dtype, wscale: float) -> dict:
    """The per-grasp arrays of Prepared (everything but the tables and the setup)."""
    B, N = len(preps), len(preps[0].grasp)
    Z, R, H = cap.zones, cap.rows, cap.facets
    out = dict(seeds=np.stack([p.grasp for p in preps]).astype(np.int32),
               status=np.array([int(p.status) for p in preps], np.int8),
               facets=np.full((B, N, Z, R), -1, np.int32), count=np.zeros((B, N), np.int32),
               normals=np.zeros((B, H + 1, K)), offsets=np.full((B, H + 1), PAD), band=np.zeros(B),
               insphere_radius=np.array([p.gws.insphere_radius if p.gws is not None else math.nan
                                         for p in preps]),
               tws_radius=np.array([p.tws_radius for p in preps], np.float64),
               hull_s=np.array([p.seconds for p in preps], np.float64),
               qhull=np.array([QHULL_LABELS.index(p.gws.qhull_options) if p.gws is not None else 0
                               for p in preps], np.int8),
               num_facets=np.array([p.gws.num_facets if p.gws is not None else 0 for p in preps], np.int32),
               message=np.stack([_text(p.message) for p in preps]))
    for b, p in enumerate(preps):
        z = p.zones
        if z is None:
            continue
        # zones are left-packed and their rows too: what lies beyond the capacity is padding
        zc, rc = min(Z, z.facets.shape[1]), min(R, z.facets.shape[2])
        out["facets"][b, :, :zc, :rc] = z.facets[:, :zc, :rc]
        out["count"][b] = z.count
        h = z.normals.shape[0]
        out["normals"][b, :h] = z.normals
        out["offsets"][b, :h] = z.offsets
        out["band"][b] = decision_band(dtype, wscale, p.eps)
    return out


def prepare(obj: GraspObject, grasps, contact: Optional[ContactModel] = None,
            tws: Optional[TaskWrenchSpace] = None, test: str = "primitive",
            capacity: Optional[Capacity] = None, dtype=None) -> Prepared:
    """Host preparation of B grasps (Qhull, eps, search zones) as fixed-shape arrays.

    Args:
      obj: the object.  grasps: (B, N) distinct vertex ids per row.
      contact, tws, test: as ``compute_icr_batch`` (test "primitive" or "lp").
      capacity: the padded sizes (``Capacity``); default: this batch's need (``needed_capacity``)
        rounded up (Z to at least M, R to a multiple of 32, H to a multiple of 64) and Q = S.
        Give one to let several batches share compiled kernels.
      dtype: the device dtype, float32 (default) or float64.
    Returns:
      ``Prepared`` with leading axis B; a grasp that is not force closure (or whose TWS is not
      contained, or whose hull fails) has that ``status`` and grows nothing, as in
      ``compute_icr_batch``.
    Raises:
      InvalidGraspError for a row with ids out of range or repeated, naming it: unlike
      ``compute_icr_batch`` (status INVALID_GRASP for that row), a Prepared has no slot for a
      row it cannot index.  CapacityError when the grasps do not fit ``capacity``.
    """
    contact = default_contact() if contact is None else contact
    tws = default_tws() if tws is None else tws
    check_options(contact, tws, test, "connected", obj)
    if test not in SUPPORTED_TESTS:
        raise InvalidOptionError(f"the functional core supports test in {SUPPORTED_TESTS}, got {test!r}")
    dtype = float_dtype(dtype)
    g = _check_grasps(obj, grasps)
    W64 = wrench_table(obj, contact)
    preps = [prepare_grasp(W64, row, tws) for row in g]
    cap = _capacity(obj, preps, capacity)
    Wd, nbd, wscale = device_tables(obj, contact, dtype, W64)
    B = len(g)
    Wh, nbh = np.asarray(Wd), np.asarray(nbd)
    arrays = _pack(preps, cap, W64.shape[-1], dtype, wscale)
    return Prepared(W=np.broadcast_to(Wh, (B,) + Wh.shape), nbr=np.broadcast_to(nbh, (B,) + nbh.shape),
                    setup=Setup(obj, contact, tws, test, dtype.name, cap), **arrays)


# ----------------------------------------------------------------------------- device: one grasp

def _one_grasp(p: Prepared, name: str):
    if not isinstance(p, Prepared):
        raise InvalidOptionError(f"{name} takes a kernels.Prepared (one grasp's slice), got {type(p).__name__}")
    if p.seeds.ndim != 1:
        raise InvalidOptionError(f"{name} takes one grasp (seeds (N,)), got seeds {p.seeds.shape}: map it over "
                                 f"the batch with jax.vmap(kernels.{name})(prepared)")


def _zones(p: Prepared):
    """(A (N, Z, R, K), e (N, Z, R)) in the device dtype; padded rows A = 0, e = PAD."""
    dt = p.W.dtype
    ids = jnp.where(p.facets >= 0, p.facets, p.normals.shape[0] - 1)
    return jnp.asarray(p.normals, dt)[ids], jnp.asarray(p.offsets, dt)[ids]


def vertex_tests(p: Prepared) -> jax.Array:
    """Certified decisions of every (finger, vertex) of one grasp: (N, S) int8.

    1: passes every zone of its finger, 0: fails, -1: undecided (too near the threshold to
    certify in the device dtype).  Every (finger, zone, vertex, primitive) value a . w + e is
    computed (the candidates in chunks; growth.decide_all with inclusion.decide_lanes'
    certificates).  A grasp whose status is not OK gets 0 everywhere.
    """
    _one_grasp(p, "vertex_tests")
    A, e = _zones(p)
    N, S = p.seeds.shape[0], p.W.shape[0] - 1
    passes, und = _growth.decide_all(p.W[:S], A, e, jnp.zeros((N, S), jnp.int8), jnp.asarray(p.band, p.W.dtype),
                                     test=p.setup.test)
    codes = jnp.where(und, -1, passes.astype(jnp.int8)).astype(jnp.int8)
    return jnp.where(p.status == Status.OK, codes, jnp.int8(0))


def grow(p: Prepared) -> Growth:
    """Connected growth of one grasp's regions from its seeds (growth.grow_connected).

    Grows through undecided vertices as if they passed, so ``masks`` holds every vertex whose
    exact decision can change a region and ``undecided`` marks the ones among them to decide.
    A grasp whose status is not OK grows nothing (its seeds are replaced by the sentinel).
    """
    _one_grasp(p, "grow")
    A, e = _zones(p)
    N, S = p.seeds.shape[0], p.W.shape[0] - 1
    seeds = jnp.where(p.status == Status.OK, p.seeds, S).astype(jnp.int32)
    g = _growth.grow_connected(p.W, p.nbr, seeds, A, e, jnp.zeros((N, S + 1), jnp.int8),
                               jnp.asarray(p.band, p.W.dtype), test=p.setup.test,
                               queue_capacity=p.setup.capacity.queue, chunk=CHUNK, optimistic=True)
    return Growth(g.member, g.undecided, jnp.any(g.overflow))


# ----------------------------------------------------------------------------- host: finish

def _check_finish(prepared: Prepared, growth: Growth):
    if not isinstance(prepared, Prepared) or not isinstance(growth, Growth):
        raise InvalidOptionError(f"finish takes (kernels.Prepared, kernels.Growth), got "
                                 f"({type(prepared).__name__}, {type(growth).__name__})")
    B, N = np.shape(prepared.seeds)
    S = prepared.setup.obj.num_points
    for name in ("masks", "undecided"):
        if np.shape(getattr(growth, name)) != (B, N, S):
            raise InvalidOptionError(f"growth.{name} must have shape {(B, N, S)} (jax.vmap(kernels.grow) of "
                                     f"this Prepared), got {np.shape(getattr(growth, name))}")
    if np.shape(growth.overflow) != (B,):
        raise InvalidOptionError(f"growth.overflow must have shape {(B,)}, got {np.shape(growth.overflow)}")
    if np.asarray(prepared.normals).dtype != np.float64:
        raise InvalidOptionError("finish decides in float64: pass the Prepared that kernels.prepare returned "
                                 f"(its zone tables are {np.asarray(prepared.normals).dtype} here)")


def _host_zones(prepared: Prepared, b: int) -> SearchZones:
    """Grasp b's float64 SearchZones from the Prepared arrays (padding rows included)."""
    return SearchZones(np.asarray(prepared.facets[b]), np.asarray(prepared.count[b], np.int64),
                       np.asarray(prepared.normals[b]), np.asarray(prepared.offsets[b]))


def _component(allowed: np.ndarray, seed: int, indptr: np.ndarray, indices: np.ndarray) -> np.ndarray:
    """(S,) bool: the vertices of ``allowed`` connected to ``seed`` through ``allowed`` (seed included)."""
    member = np.zeros(allowed.shape[0], bool)
    member[seed] = True
    frontier = np.array([seed])
    while frontier.size:
        lo, hi = indptr[frontier], indptr[frontier + 1]
        lens = hi - lo
        nb = indices[np.repeat(lo - np.cumsum(lens) + lens, lens) + np.arange(int(lens.sum()))]
        nb = np.unique(nb[allowed[nb] & ~member[nb]])
        member[nb] = True
        frontier = nb
    return member


def finish(prepared: Prepared, growth: Growth) -> BatchResult:
    """Exact regions of a batch from its vmapped growth (host, float64).

    Decides every undecided member exactly (inclusion.primitive_host / decide_host, HiGHS for
    LP zones no certificate settles), then takes each seed's connected component of the
    members that pass.  Raises CapacityError if a grasp's growth overflowed its queue.
    Returns:
      the ``BatchResult`` of ``compute_icr_batch(obj, grasps, contact, tws, test)``: the same
      regions, status and messages (``host_decisions`` and ``timing_s`` describe this path;
      the kernels are the caller's, so ``timing_s["kernel"]`` is 0).
    """
    t0 = time.perf_counter()
    _check_finish(prepared, growth)
    setup = prepared.setup
    obj = setup.obj
    status = np.asarray(prepared.status)
    seeds = np.asarray(prepared.seeds)
    ok = status == Status.OK
    overflow = np.asarray(growth.overflow) & ok
    if overflow.any():
        b = np.flatnonzero(overflow)
        raise CapacityError(f"the growth of grasps {b.tolist()} overflowed a queue of capacity "
                            f"{setup.capacity.queue}; prepare again with capacity.queue up to {obj.num_points}")
    W64 = wrench_table(obj, setup.contact)
    member, und = np.asarray(growth.masks), np.asarray(growth.undecided)
    B, N = seeds.shape
    masks = np.zeros((B, N, obj.num_points), bool)
    n_host, n_lp = np.zeros(B, np.int64), np.zeros(B, np.int64)
    for b in np.flatnonzero(ok):
        passes = member[b] & ~und[b]
        decided, n_lp[b] = resolve_on_host(setup.test, W64, _host_zones(prepared, b), np.argwhere(und[b]))
        for n, s, p in decided:
            passes[n, s] = p
        n_host[b] = len(decided)
        for n in range(N):
            masks[b, n] = _component(passes[n], int(seeds[b, n]), obj.indptr, obj.indices)
    return batch_result(prepared, masks, n_host, n_lp, time.perf_counter() - t0)


def batch_result(prepared: Prepared, masks: np.ndarray, n_host: np.ndarray, n_lp: np.ndarray,
                 host_s: float) -> BatchResult:
    """The BatchResult of a finished batch (the one place that builds it from Prepared)."""
    s = prepared.setup
    conds = conditions(s.obj, s.contact, s.tws, s.test, "connected", s.dtype)
    conds["num_grasps"] = len(masks)
    hull = float(np.sum(prepared.hull_s))
    timing = seconds({"hull": hull, "kernel": 0.0, "host": host_s, "compile": 0.0, "total": hull + host_s})
    return BatchResult(
        grasps=np.asarray(prepared.seeds, np.int64), status=np.asarray(prepared.status, np.int8), masks=masks,
        sizes=masks.sum(axis=2).astype(np.int64), insphere_radius=np.asarray(prepared.insphere_radius),
        tws_radius=np.asarray(prepared.tws_radius), num_facets=np.asarray(prepared.num_facets, np.int64),
        num_zones=np.asarray(prepared.count, np.int64),
        qhull_options=tuple(QHULL_LABELS[int(q)] for q in prepared.qhull),
        messages=tuple(bytes(np.asarray(m)).rstrip(b"\0").decode("utf-8", "ignore") for m in prepared.message),
        obj=s.obj,
        host_decisions=n_host, lp_solves=n_lp, conditions=conds, timing_s=timing)
