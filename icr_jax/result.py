"""Results of an ICR computation and their status codes.

:class:`ICRResult` (one grasp) and :class:`BatchResult` (B grasps) are frozen dataclasses
registered as JAX pytrees: their arrays, counts and timings are the leaves; the status, the
strings and the parameters are static metadata compared by value (the hull and the object by
identity), so two results of the same computation have the same tree structure and a jitted
function taking them is traced once.  Region lists are derived from the masks once and cached.
"""
from __future__ import annotations

import dataclasses
import enum
import functools
import json
import math
from typing import Any, Optional

import jax
import jax.numpy as jnp
import numpy as np

from icr_jax.analysis import region_areas, region_radii, region_resolved
from icr_jax.errors import Status

__all__ = ["Status", "ICRResult", "BatchResult", "conditions", "describe_contact"]


def _regions_of(masks: np.ndarray) -> tuple:
    """N sorted int64 vertex-id arrays, one per row of ``masks`` (N, S)."""
    return tuple(np.flatnonzero(m).astype(np.int64) for m in np.asarray(masks))


class _Measured:
    """``resolved``, ``areas`` and ``radii`` of a result's regions, from its ``masks``, ``obj``
    and seeds (the ``_seeds`` property), computed on first access and cached (None where ``obj``
    is None).  Areas and radii are nan where a region is not resolved: at the mesh's spacing
    they measure the mesh, not the grasp (``icr_jax.analysis.region_resolved``)."""

    @functools.cached_property
    def resolved(self) -> Optional[np.ndarray]:
        return None if self.obj is None else region_resolved(self.obj, self.masks, self._seeds)

    @functools.cached_property
    def areas(self) -> Optional[np.ndarray]:
        if self.obj is None:
            return None
        return np.where(self.resolved, region_areas(self.obj, self.masks), np.nan)

    @functools.cached_property
    def radii(self) -> Optional[np.ndarray]:
        if self.obj is None:
            return None
        return np.where(self.resolved, region_radii(self.obj, self.masks, self._seeds), np.nan)


class _Static:
    """A static pytree field, hashable and compared by value: a JSON-ready dict (the parameters)
    by its canonical JSON, None, a string, a Python number, an enum or a tuple of strings and
    Python numbers as itself; anything else (a hull, an object, a dict that is not JSON) by
    identity, which is never stale: a hull's arrays cannot be compared for a tree's equality."""

    __slots__ = ("value", "key")

    def __init__(self, value):
        self.value = value
        self.key = ("id", id(value))
        if isinstance(value, dict) and _is_json(value):
            self.key = ("json", json.dumps(value, sort_keys=True))
        elif value is None or type(value) in (str, int, float) or isinstance(value, enum.Enum) or (
                isinstance(value, tuple) and all(type(v) in (str, int, float) for v in value)):
            self.key = ("value", value)

    def __eq__(self, other):
        return isinstance(other, _Static) and self.key == other.key and (
            self.key[0] != "id" or self.value is other.value)

    def __hash__(self):
        return hash(self.key)


def _is_json(v) -> bool:
    """Whether ``v`` is exactly what its JSON text gives back (str keys; dicts, lists, strings,
    bools, ints, finite floats and None), so that two values with one text are equal."""
    if isinstance(v, dict):
        return all(type(k) is str and _is_json(x) for k, x in v.items()) and type(v) is dict
    if type(v) is list:
        return all(_is_json(x) for x in v)
    return v is None or type(v) in (str, bool, int) or (type(v) is float and math.isfinite(v))


def seconds(timing: dict) -> dict:
    """A timing_s dict with float64 values (array leaves of the result pytrees)."""
    return {k: np.float64(v) for k, v in timing.items()}


def _pytree(cls, meta: tuple):
    """Register dataclass ``cls`` as a pytree: the fields in ``meta`` static (:class:`_Static`),
    every other field a child (``timing_s`` a dict of leaves, sorted by key as JAX's dicts are),
    with attribute key paths (``.masks``, ``.timing_s['total']``)."""
    data = tuple(f.name for f in dataclasses.fields(cls) if f.name not in meta)
    keys = tuple(jax.tree_util.GetAttrKey(n) for n in data)

    def children(r):
        return [getattr(r, n) for n in data]

    def flatten_with_keys(r):
        return list(zip(keys, children(r))), tuple(_Static(getattr(r, n)) for n in meta)

    def flatten(r):
        return children(r), tuple(_Static(getattr(r, n)) for n in meta)

    def unflatten(static, kids):
        return cls(**dict(zip(data, kids)), **{n: s.value for n, s in zip(meta, static)})

    jax.tree_util.register_pytree_with_keys(cls, flatten_with_keys, unflatten, flatten)
    return cls


@functools.partial(_pytree, meta=("status", "qhull_options", "conditions", "message", "gws", "obj"))
@dataclasses.dataclass(frozen=True, eq=False)
class ICRResult(_Measured):
    """Independent contact regions of one grasp.

    Attributes:
      masks: (N, S) bool region masks.
      sizes: (N,) int region sizes.
      grasp: (N,) int the seed vertex ids.
      status: a :class:`Status`.
      insphere_radius: min_h b_h of the GWS (scaled wrench units; ``np.float64``, so that
        every leaf is an array: a float, whose comparisons give ``np.bool_``); nan if no hull.
      tws_radius: radius of a spherical TWS (float64; nan for a discrete TWS).
      qhull_options: Qhull options that succeeded ("Q0 Qt", "Qx Qt" or "QJ Qt"), "" if none.
      num_facets: H, facets of the GWS.  num_zones: (N,) primitive search zones per finger.
      host_decisions: vertices re-decided on the host in float64.  lp_solves: HiGHS solves among them.
      conditions: every parameter of the computation (JSON-ready).
      timing_s: seconds spent in "hull" (Qhull, eps, zones), "kernel" (jitted tests and growth,
        compile included on a first call), "host" (host re-decisions), "total".  From
        ``BatchResult.result(i)``: the whole batch's timing_s (its "compile" too), as a batch's
        kernel calls serve many grasps at once.
      message: why the status is not OK.
      gws: the grasp's GraspWrenchSpace, or None where no hull was built (and from
        ``BatchResult.result(i)``: a batch keeps no hulls).
      obj: the GraspObject the regions are on (None if not known: then no areas or radii).
    The properties ``resolved`` (N,) bool (the region holds its seed's 2-ring of vertices;
    analysis.region_resolved), ``areas`` (N,) (region surface areas, mesh units^2;
    analysis.region_areas) and ``radii`` (N,) (edge-path distance from each seed to its region's
    boundary, mesh units; analysis.region_radii; inf if the region covers its body) are computed
    from ``masks`` on first access, so results nobody measures cost nothing; areas and radii are
    nan where a region is not resolved (empty regions included).
    The property ``regions`` gives N sorted int64 arrays of vertex ids (the seed included;
    empty if not OK), computed from ``masks`` once.
    """

    masks: np.ndarray
    sizes: np.ndarray
    grasp: np.ndarray
    status: Status
    insphere_radius: np.float64
    tws_radius: np.float64
    qhull_options: str
    num_facets: int
    num_zones: np.ndarray
    host_decisions: int
    lp_solves: int
    conditions: dict
    timing_s: dict
    message: str = ""
    gws: Optional[Any] = None
    obj: Optional[Any] = None

    @property
    def _seeds(self) -> np.ndarray:
        return self.grasp

    @functools.cached_property
    def regions(self) -> tuple:
        """N sorted int64 arrays of vertex ids, one per finger (empty where status != OK)."""
        return _regions_of(self.masks)

    @property
    def ok(self) -> bool:
        return self.status == Status.OK

    @property
    def force_closure(self) -> bool:
        return bool(self.insphere_radius > 1e-10)

    @property
    def num_points(self) -> int:
        """Total number of ICR points, the sum of the region sizes."""
        return int(np.sum(self.sizes))

    def to_json(self) -> dict:
        """The command line's JSON layout: regions, num_points, conditions, timing_s (+ status)."""
        return {
            "regions": [[int(v) for v in r] for r in self.regions],
            "num_points": self.num_points,
            "sizes": [int(x) for x in self.sizes],
            "status": Status(self.status).label,
            "message": self.message,
            "insphere_radius": _num(self.insphere_radius),
            "tws_radius": _num(self.tws_radius),
            "qhull_options": self.qhull_options,
            "num_facets": int(self.num_facets),
            "num_zones": [int(z) for z in self.num_zones],
            "host_decisions": int(self.host_decisions),
            "lp_solves": int(self.lp_solves),
            "conditions": self.conditions,
            "timing_s": {k: float(v) for k, v in self.timing_s.items()},
            "areas": None if self.areas is None else [_num(x) for x in self.areas],
            "radii": None if self.radii is None else [_num(x) for x in self.radii],
            "resolved": None if self.resolved is None else [bool(x) for x in self.resolved],
            "points": self._points(),
        }

    def _points(self):
        """The seeds' positions, (N, 3) lists in file coordinates (None without obj or valid ids)."""
        g = np.asarray(self.grasp).reshape(-1)
        if self.obj is None or g.dtype.kind not in "iu" or not ((g >= 0) & (g < self.obj.num_points)).all():
            return None
        return [[float(c) for c in p] for p in self.obj.file_points()[g]]


@functools.partial(_pytree, meta=("qhull_options", "messages", "conditions", "obj"))
@dataclasses.dataclass(frozen=True, eq=False)
class BatchResult(_Measured):
    """Results of a batch of B grasps with N fingers on an object with S vertices.

    Attributes:
      grasps: (B, N) int64 seeds.
      status: (B,) int8 :class:`Status` codes.
      masks: (B, N, S) bool region masks (all False where status != OK).
      sizes: (B, N) int64 region sizes.
      insphere_radius: (B,) GWS insphere radii (nan where no hull).
      tws_radius: (B,) spherical TWS radii (nan for discrete TWS or no hull).
      num_facets: (B,) GWS facets (0 where no hull).  num_zones: (B, N) search zones per finger.
      host_decisions: (B,) vertices re-decided on the host; lp_solves: (B,) HiGHS solves.
      qhull_options: tuple of B option strings.
      messages: tuple of B strings, why a status is not OK ("" if OK).
      conditions: the parameters (JSON-ready).
      timing_s: seconds in "hull" (wall time of the host preparation: Qhull, eps and zones,
        all threads), "kernel", "host", "total", and "compile" (kernel time of the calls that
        compiled a new kernel shape, included in "kernel").  The kernels run while the host
        prepares the next grasps, so "hull" + "kernel" + "host" can exceed "total".
      obj: the GraspObject the regions are on (None if not known: then no areas or radii).
    The properties ``resolved`` (B, N), ``areas`` (B, N) (region surface areas, mesh units^2) and
    ``radii`` (B, N) (edge-path distance from each seed to its region's boundary, mesh units)
    are computed from ``masks`` on first access, as for :class:`ICRResult` (areas and radii nan
    where a region is not resolved).
    """

    grasps: np.ndarray
    status: np.ndarray
    masks: np.ndarray
    sizes: np.ndarray
    insphere_radius: np.ndarray
    tws_radius: np.ndarray
    num_facets: np.ndarray
    num_zones: np.ndarray
    host_decisions: np.ndarray
    lp_solves: np.ndarray
    qhull_options: tuple
    messages: tuple
    conditions: dict
    timing_s: dict
    obj: Optional[Any] = None

    @property
    def _seeds(self) -> np.ndarray:
        return self.grasps

    @functools.cached_property
    def regions(self) -> tuple:
        """B tuples of N sorted int64 arrays (empty arrays where status != OK), built once."""
        return tuple(_regions_of(g) for g in self.masks)

    @property
    def num_points(self) -> np.ndarray:
        """(B,) total ICR points per grasp."""
        return self.sizes.sum(axis=1)

    def __len__(self) -> int:
        return len(self.status)

    def result(self, i: int, throw: bool = False) -> ICRResult:
        """Grasp ``i`` as an :class:`ICRResult`; with ``throw``, its status's ICRError subclass
        (NotForceClosureError, HullError, ...) is raised where the status is not OK."""
        from icr_jax.errors import check_bool, check_int, error_for

        i = check_int("i", i, -len(self), len(self) - 1)
        throw = check_bool("throw", throw)
        status = Status(int(self.status[i]))
        if throw and status != Status.OK:
            raise error_for(status, self.messages[i], self.insphere_radius[i])
        conds = dict(self.conditions, grasp=[int(x) for x in self.grasps[i]], qhull_options=self.qhull_options[i])
        conds.pop("num_grasps", None)
        return ICRResult(
            masks=self.masks[i], sizes=self.sizes[i], grasp=self.grasps[i], status=status,
            insphere_radius=np.float64(self.insphere_radius[i]), tws_radius=np.float64(self.tws_radius[i]),
            qhull_options=self.qhull_options[i], num_facets=np.int64(self.num_facets[i]),
            num_zones=self.num_zones[i], host_decisions=np.int64(self.host_decisions[i]),
            lp_solves=np.int64(self.lp_solves[i]), conditions=conds, timing_s=dict(self.timing_s),
            message=self.messages[i], obj=self.obj)


def _num(x):
    x = float(x)
    return None if not np.isfinite(x) else x


def describe_contact(obj, contact) -> dict:
    """contact.describe(), with the cone a planar object actually gets (always 2 edges)."""
    d = contact.describe()
    if obj.wrench_dim == 3 and "edges" in d:
        d["edges_requested"] = d["edges"]
        d["edges"] = 2
    return d


def conditions(obj, contact, tws, test, explore, dtype, grasp=None) -> dict:
    """Every parameter of a computation, JSON-ready: the object, contact model, TWS, test,
    exploration, device dtype, normals policy, numbering and surface model (``conditions`` of
    ICRResult and BatchResult)."""
    d = {
        "model": obj.name,
        "num_vertices": obj.num_points,
        "origin": obj.origin_kind,
        "origin_point": [float(x) for x in obj.origin],
        "lambda": float(obj.lam),
        "contact": describe_contact(obj, contact),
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
