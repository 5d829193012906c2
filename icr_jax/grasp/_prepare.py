"""The host steps around the kernels.

mesh -> wrenches -> GWS and zones (host) -> tests and growth (jit) -> result.  Here: option
and grasp checks, the host preparation of one grasp (PreparedGrasp), the device tables, the
decision band, and the host float64 certification of what the device left undecided.
"""
from __future__ import annotations

import math
import os
import time
from typing import NamedTuple, Optional

import numpy as np

from icr_jax.grasp._contact import Frictional, Frictionless, SoftFinger
from icr_jax.errors import (HullError, InvalidContactError, InvalidGraspError, InvalidMeshError, InvalidOptionError,
                     InvalidTaskError, check_int, error_for)
from icr_jax.grasp._gws import GraspWrenchSpace, grasp_wrench_space
from icr_jax.device._decision import TESTS
from icr_jax.mesh._object import GraspObject, vertex_ids
from icr_jax.result import Status
from icr_jax.grasp._tws import DiscreteTWS, InsphereTWS, SphereTWS, TaskWrenchSpace, epsilon, radius
from icr_jax.grasp._zones import SearchZones, search_zones

__all__ = ["check_grasps", "host_threads", "cpu_count", "check_contact", "check_options", "prepare_grasp", "PreparedGrasp", "EXPLORES", "check_grasp"]

EXPLORES = ("connected", "all")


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


def check_grasps(obj, grasps) -> np.ndarray:
    """A batch of grasps as an array (B, N), or InvalidGraspError for ragged or mis-shaped rows
    (each row's ids are checked later, one status per grasp)."""
    try:
        g = np.asarray(grasps)
    except Exception:  # ragged rows
        raise InvalidGraspError(f"grasps must be a (B, N) array of vertex ids (rows of equal length), "
                                f"got {grasps!r:.200}") from None
    if g.ndim != 2 or g.shape[1] == 0:   # B = 0 is an empty batch (e.g. random_grasps(count=0))
        raise InvalidGraspError(f"grasps must have shape (B, N), got {g.shape}")
    return g


def host_threads(threads) -> int:
    """The host thread count asked for (validated), or the CPUs available, at most 8 (Qhull and
    the preparation of grasps run in that many threads)."""
    return check_int("threads", threads, 1) if threads is not None else min(8, cpu_count())


def cpu_count() -> int:
    """The CPUs this process may use (its affinity mask where the OS has one)."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover
        return os.cpu_count() or 1


def check_contact(contact, obj: Optional[GraspObject] = None) -> None:
    """InvalidMeshError for an ``obj`` that is not a GraspObject, InvalidContactError for a
    ``contact`` that is not one of the three models."""
    if obj is not None and not isinstance(obj, GraspObject):
        raise InvalidMeshError(f"obj must be a GraspObject (icr.load_object), got {type(obj).__name__}")
    if not isinstance(contact, (Frictionless, Frictional, SoftFinger)):
        raise InvalidContactError(f"contact must be Frictionless(), Frictional(...) or SoftFinger(...), got {contact!r}")


def check_options(contact, tws, test, explore, obj: Optional[GraspObject] = None) -> None:
    """:func:`check_contact`, then the TWS (InvalidTaskError), the test and the exploration
    (InvalidOptionError), and a DiscreteTWS's width against the object's wrenches."""
    check_contact(contact, obj)
    if not isinstance(tws, (SphereTWS, InsphereTWS, DiscreteTWS)):
        raise InvalidTaskError(f"tws must be SphereTWS, InsphereTWS or DiscreteTWS, got {tws!r}")
    if test not in TESTS:
        raise InvalidOptionError(f"test must be one of {TESTS}, got {test!r}")
    if explore not in EXPLORES:
        raise InvalidOptionError(f"explore must be one of {EXPLORES}, got {explore!r}")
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


