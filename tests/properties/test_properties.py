"""Properties of icr_jax's regions that hold whatever the grasp (hypothesis, reproducible).

* the LP test's regions contain the primitive test's; connected regions are inside the
  "all" regions; every seed is in its region;
* ICR's promise: any grasp that takes one vertex from each region contains the TWS (its
  hull recomputed with scipy, independently of icr_jax);
* decisions do not depend on the JAX dtype: float32 (a subprocess with JAX_ENABLE_X64=0)
  gives the same regions as float64.
Grasps are drawn by the reference's own sampler (tests/reference/oracle.py) from hypothesis seeds.
"""
from __future__ import annotations

import json
import os
import subprocess
import sys

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from scipy.spatial import ConvexHull, QhullError

import icr_jax as icr
import oracle as ref
from conftest import (MODELS, REPO, icr_contact, icr_obj, icr_tws, ref_contact, ref_obj, region_diff,
                      sampled_grasps, shared_path)

PROFILE = dict(deadline=None, derandomize=True, database=None,
               suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])

CONTACTS = {
    "F0.5L8c": (("frictional", 0.5, 8, True), 4),
    "F0.8L7nc": (("frictional", 0.8, 7, False), 4),
    "S0.5L6t0.3": (("soft", 0.5, 6, 0.3), 4),
    "FL7": (("frictionless",), 7),
}

cases = st.tuples(st.sampled_from(MODELS), st.sampled_from([None, "mass"]), st.sampled_from(sorted(CONTACTS)),
                  st.integers(0, 2 ** 20))


def _grasp(model, center, key, seed):
    desc, N = CONTACTS[key]
    return desc, list(sampled_grasps(model, center, desc, N, 1, seed)[0])


def _tws_desc(kind, model, center, desc, grasp, rng):
    o = ref_obj(model, center)
    hl = ref.hull(ref.wrenches(o, ref_contact(desc))[grasp].reshape(-1, 6))
    if kind == "sphere":
        return ("sphere", 0.5 * hl.insphere)
    if kind == "insphere":
        return ("insphere", float(rng.choice([0.3, 0.75, 0.95])))
    T = ref.random_discrete_tws(hl, 4, rng, fill=0.8)
    return ("discrete", tuple(tuple(float(x) for x in t) for t in T))


# zones padded to one capacity (which changes no region), so that examples with different hulls
# share kernel shapes with each other and with test_vs_reference.py
ROWS = 384


def _icr(model, center, desc, grasp, tws, test, explore, **kw):
    res = icr.compute_icr(icr_obj(model, center), grasp, contact=icr_contact(desc), tws=icr_tws(tws),
                          test=test, explore=explore, min_zone_rows=ROWS, **kw)
    assert res.status == icr.Status.OK
    return res


# ----------------------------------------------------------------------------- inclusions

@pytest.mark.slow
def test_region_inclusions(shared):
    @settings(max_examples=5, **PROFILE)
    @given(case=cases, kind=st.sampled_from(["sphere", "insphere", "discrete"]))
    def prop(case, kind):
        model, center, key, seed = case
        desc, g = _grasp(model, center, key, seed)
        tws = _tws_desc(kind, model, center, desc, g, np.random.default_rng(seed))
        pc = _icr(model, center, desc, g, tws, "primitive", "connected")
        pa = _icr(model, center, desc, g, tws, "primitive", "all")
        lc = _icr(model, center, desc, g, tws, "lp", "connected")
        tag = f"{model} center={center} {desc} tws={tws[0]} grasp={g}"
        for n, s in enumerate(g):
            for name, r in (("primitive/connected", pc), ("primitive/all", pa), ("lp/connected", lc)):
                assert s in set(r.regions[n].tolist()), f"{tag}: seed {s} not in its {name} region"
            P, A, L = (set(r.regions[n].tolist()) for r in (pc, pa, lc))
            assert P <= A, f"{tag}: connected not inside all (finger {n}): {sorted(P - A)}"
            assert P <= L, f"{tag}: primitive not inside LP (finger {n}): {sorted(P - L)}"
            # masks and sizes agree with the region lists
            for r in (pc, pa, lc):
                assert int(r.sizes[n]) == len(r.regions[n]) == int(r.masks[n].sum())
    prop()


# ----------------------------------------------------------------------------- the ICR promise

def _contains(pts, tws, tol=1e-10):
    """(contained, facets) for the hull of pts (scipy defaults) and a neutral TWS description."""
    h = ConvexHull(pts)
    A, b = -h.equations[:, :-1], -h.equations[:, -1]
    if tws[0] == "sphere":
        return bool(b.min() >= tws[1] - tol), len(b)
    T = np.array(tws[1], dtype=np.float64)
    return bool((A @ T.T + b[:, None]).min() >= -tol), len(b)


@pytest.mark.slow
def test_sampled_grasps_contain_the_tws(shared):
    stats = {"hulls": 0, "qhull_errors": 0, "examples": 0}

    @settings(max_examples=8, **PROFILE)
    @given(case=cases, kind=st.sampled_from(["sphere", "insphere", "discrete"]),
           test=st.sampled_from(["primitive", "primitive", "lp"]))
    def prop(case, kind, test):
        model, center, key, seed = case
        rng = np.random.default_rng(seed + 1)
        desc, g = _grasp(model, center, key, seed)
        tws = _tws_desc(kind, model, center, desc, g, rng)
        res = _icr(model, center, desc, g, tws, test, "connected")
        o = ref_obj(model, center)
        W = ref.wrenches(o, ref_contact(desc))
        if tws[0] == "insphere":  # as an absolute ball: scale x the seed grasp's insphere radius
            tws = ("sphere", tws[1] * ref.hull(W[g].reshape(-1, 6)).insphere)
        stats["examples"] += 1
        regions = [r for r in res.regions]
        draws = [g] + [[int(rng.choice(r)) for r in regions] for _ in range(12)]
        # and the extreme choice: the region vertex farthest (in the mesh) from the seed
        draws.append([int(r[np.argmax(np.linalg.norm(o.points[r] - o.points[s], axis=1))])
                      for r, s in zip(regions, g)])
        for d in draws:
            if len(set(d)) < len(d):
                continue  # two fingers on one vertex: not a grasp
            stats["hulls"] += 1
            try:
                ok, _ = _contains(W[d].reshape(-1, 6), tws)
            except QhullError:
                stats["qhull_errors"] += 1
                continue
            assert ok, (f"{model} center={center} {desc} tws={tws[0]} test={test} seed grasp {g}: "
                        f"the grasp {d} drawn from the regions does not contain the TWS")
    prop()
    assert stats["examples"] >= 8 and stats["hulls"] >= 80
    assert stats["qhull_errors"] <= 0.05 * stats["hulls"], stats


# ----------------------------------------------------------------------------- float32 == float64

_CHILD = r"""
import json, sys
import numpy as np
import jax, jax.numpy as jnp
import icr_jax as icr
assert not jax.config.jax_enable_x64
assert jnp.zeros(()).dtype == jnp.float32 and jnp.asarray(1.0).dtype == jnp.float32


def contact(d):
    if d[0] == "frictional":
        return icr.Frictional(mu=d[1], edges=d[2], centre_wrench=d[3])
    if d[0] == "soft":
        return icr.SoftFinger(mu=d[1], edges=d[2], mu_t=d[3])
    return icr.Frictionless()


def tws(d):
    if d[0] == "sphere":
        return icr.SphereTWS(radius=d[1])
    if d[0] == "insphere":
        return icr.InsphereTWS(scale=d[1])
    return icr.DiscreteTWS(np.array(d[1], dtype=np.float64))


out = []
for c in json.load(sys.stdin):
    obj = icr.load_object(c["path"], center=c["center"])
    r = icr.compute_icr(obj, c["grasp"], contact=contact(c["contact"]), tws=tws(c["tws"]),
                        test=c["test"], explore=c["explore"], min_zone_rows=c["rows"])
    out.append({"regions": [[int(x) for x in a] for a in r.regions], "dtype": r.conditions["dtype"],
                "host_decisions": int(r.host_decisions)})
print("RESULT" + json.dumps(out))
"""


def _f32_cases():
    cs = [dict(model="Fish_5k", center=None, contact=("frictional", 0.8, 6, True),
               grasp=[1929, 910, 642, 1554], tws=("sphere", 1e-3), test=t, explore="connected")
          for t in ("primitive", "lp")]
    rng = np.random.default_rng(7)
    plan = [("cup", "mass", "S0.5L6t0.3", "discrete", "primitive", "all"),
            ("sphere", None, "FL7", "insphere", "primitive", "connected")]
    for i, (m, c, k, kind, t, e) in enumerate(plan):
        desc, g = _grasp(m, c, k, 100 + i)
        cs.append(dict(model=m, center=c, contact=desc, grasp=g, tws=_tws_desc(kind, m, c, desc, g, rng),
                       test=t, explore=e))
    return cs


def _args(c):
    return (c["model"], c["center"], tuple(c["contact"]), c["grasp"], tuple(c["tws"]), c["test"], c["explore"])


def _tag(c):
    return f"{c['model']} center={c['center']} {c['contact']} {c['grasp']} tws={c['tws'][0]} {c['test']}/{c['explore']}"


@pytest.mark.slow
def test_device_float64_matches_float32(shared):
    """compute_icr(dtype="float64") (x64 is on in the test process) gives the default float32 regions."""
    for c in _f32_cases():
        r32 = _icr(*_args(c))
        r64 = _icr(*_args(c), dtype="float64")
        assert r32.conditions["dtype"] == "float32" and r64.conditions["dtype"] == "float64"
        diff = region_diff(r32.regions, r64.regions)
        assert not diff, f"float32 vs float64 device on {_tag(c)}: {diff}"


@pytest.mark.slow
def test_x64_disabled_matches_enabled(shared):
    """A user without jax_enable_x64 (a subprocess with JAX_ENABLE_X64=0, checked to compute in
    float32) gets the same regions as this float64-enabled session."""
    cs = _f32_cases()[:3]
    payload = [dict(c, path=str(shared / "models" / f"{c['model']}.obj"), rows=ROWS) for c in cs]
    env = dict(os.environ, JAX_ENABLE_X64="0", JAX_PLATFORMS="cpu", ICR_SHARED=str(shared_path()),
               PYTHONPATH=os.pathsep.join([str(REPO), os.environ.get("PYTHONPATH", "")]))
    p = subprocess.run([sys.executable, "-c", _CHILD], input=json.dumps(payload), capture_output=True, text=True,
                       env=env, timeout=600, cwd=str(REPO))
    assert p.returncode == 0, p.stderr[-4000:]
    line = [l for l in p.stdout.splitlines() if l.startswith("RESULT")][-1]
    got32 = json.loads(line[len("RESULT"):])
    assert len(got32) == len(cs)
    for c, r32 in zip(cs, got32):
        assert r32["dtype"] == "float32", r32
        r = _icr(*_args(c))
        diff = region_diff(r32["regions"], r.regions)
        assert not diff, f"JAX_ENABLE_X64=0 vs 1 on {_tag(c)}: {diff}"
    # the Fish example in float32 still gives the published sizes
    assert [len(r) for r in got32[0]["regions"]] == [15, 20, 2, 7]
    assert [len(r) for r in got32[1]["regions"]] == [22, 54, 4, 17]
