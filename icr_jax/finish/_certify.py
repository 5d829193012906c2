"""The host's float64 certification of what the device left undecided, and the growth runs'
policy around it.

A kernel run decides every (finger, vertex) test whose value lies outside the decision band;
the rest are decided here exactly (the primitive rule from the zones' facet ids, or an LP),
and a finger problem's growth is finished on the host from them when that takes few tests,
else handed back to the device with the decisions as overrides.
"""
from __future__ import annotations

from typing import Optional

import numpy as np

from icr_jax.finish._host import decide_host, primitive_host
from icr_jax.grasp._zones import SearchZones
from icr_jax.device import _growth

__all__ = ["PESSIMISTIC_RUNS", "MAX_RUNS", "HOST_GROWTH_LIMIT", "host_decider", "resolve_on_host", "finish_on_host",
           "finish_problems"]

# Growth first stops at undecided vertices (the fewest host decisions); if a second pass still finds new ones, it grows through them optimistically, which
# discovers every vertex that can matter, so one more pass is exact (growth.py).
PESSIMISTIC_RUNS = 2
MAX_RUNS = PESSIMISTIC_RUNS + 2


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
