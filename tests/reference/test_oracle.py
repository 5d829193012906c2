"""icr_jax against the independent reference (tests/reference/oracle.py), vertex for vertex.

Random force-closure grasps (fixed seeds, drawn with the reference's own wrenches and hull)
on every shared model; every contact model (frictional with and without the centre column,
soft finger, frictionless with 7 fingers); sphere, insphere and discrete TWS; file origin
and centre of mass; primitive and LP tests; connected and "all" exploration.  Every call pads
the zones to one capacity (METHOD's min_zone_rows, which changes no region) so that calls share
compiled kernels; the default capacity buckets are exercised by tests/test_zones.py and
tests/test_properties.py.
"""
from __future__ import annotations

import numpy as np
import pytest

import icr_jax as icr
import oracle as ref
from conftest import (MODELS, as_sets, icr_contact, icr_obj, icr_tws, ref_contact, ref_obj, ref_tws,
                      region_diff, sampled_grasps)

CONTACTS = {
    "F0.5L8c": (("frictional", 0.5, 8, True), 4),
    "F0.8L7nc": (("frictional", 0.8, 7, False), 4),
    "S0.5L6t0.3": (("soft", 0.5, 6, 0.3), 4),
    "FL7": (("frictionless",), 7),
}
CENTERS = {"file": None, "mass": "mass"}
TWS_KINDS = ("sphere", "insphere", "discrete")

CONFIGS = [(m, c, k) for m in MODELS for c in CENTERS for k in CONTACTS]
# the quick suite (-m "not slow") keeps one configuration per contact model, covering every
# model and both centres; the others run in the full suite.  The soft finger's is on the cup:
# its 9 columns are the frictional cone's with its centre, so the two share compiled kernels
QUICK = {("cup", "mass", "F0.5L8c"), ("Fish_5k", "mass", "F0.8L7nc"),
         ("cup", "file", "S0.5L6t0.3"), ("sphere", "mass", "FL7")}


def _params(cases, quick):
    return [pytest.param(*c, id="-".join(c), marks=() if c[:3] in quick else pytest.mark.slow)
            for c in cases]


def _seed(*parts) -> int:
    s = 0
    for p in parts:
        for ch in str(p):
            s = (s * 131 + ord(ch)) % (2 ** 31)
    return s


def _tws_for(kind: str, model, center, contact_desc, grasp, seed):
    """A neutral TWS description for ``grasp``, sized from the reference's own hull."""
    o = ref_obj(model, center)
    W = ref.wrenches(o, ref_contact(contact_desc))
    hl = ref.hull(W[list(grasp)].reshape(-1, 6))
    if kind == "sphere":  # an absolute radius, not a round fraction of the insphere
        return ("sphere", float(f"{0.61 * hl.insphere:.3g}"))
    if kind == "insphere":
        return ("insphere", 0.75)
    rng = np.random.default_rng(seed)
    T = ref.random_discrete_tws(hl, 5, rng, fill=0.6)
    return ("discrete", tuple(tuple(float(x) for x in t) for t in T))


# one zone capacity for every grasp here (compute_icr's single-grasp calls, rows padded to 384,
# the most these grasps need): the grasps of a model and contact share one compiled kernel per
# test instead of one per capacity bucket (a Method changes no region)
METHOD = icr.Method(batch_size=1, min_zone_rows=384)


def _compare(model, center, contact_desc, grasp, tws_desc, test, explore):
    o_ref, o_icr = ref_obj(model, center), icr_obj(model, center)
    want = ref.compute(o_ref, grasp, ref_contact(contact_desc), ref_tws(tws_desc), test=test, explore=explore)
    got = icr.compute_icr(o_icr, list(grasp), contact=icr_contact(contact_desc), tws=icr_tws(tws_desc),
                          test=test, explore=explore, throw=False, method=METHOD)
    tws_label = tws_desc[0] if tws_desc[0] != "discrete" else f"discrete({len(tws_desc[1])})"
    tag = (f"{model} center={center} contact={contact_desc} tws={tws_label} "
           f"{tws_desc[1] if tws_desc[0] != 'discrete' else ''} test={test} explore={explore} grasp={list(grasp)}")
    assert want.status == "ok", f"{tag}: the reference says {want.status}"
    assert got.status == icr.Status.OK, f"{tag}: icr_jax status {got.status.label}: {got.message}"
    diff = region_diff(got.regions, want.regions)
    assert not diff, f"{tag}: {diff}"
    for n, seed in enumerate(grasp):
        assert seed in set(got.regions[n].tolist())
    return want, got


def _grasps(model, center, key, count):
    desc, N = CONTACTS[key]
    return sampled_grasps(model, CENTERS[center], desc, N, count, _seed(model, center, key))


# ----------------------------------------------------------------------------- wrenches

@pytest.mark.parametrize("model", MODELS)
def test_wrench_tables_match_reference(shared, model):
    for center in CENTERS.values():
        o_ref, o_icr = ref_obj(model, center), icr_obj(model, center)
        assert np.allclose(o_icr.origin, o_ref.origin, rtol=0, atol=1e-12 * max(1.0, o_ref.lam))
        assert abs(o_icr.lam - o_ref.lam) <= 1e-12 * o_ref.lam
        for key, (desc, _) in CONTACTS.items():
            Wi = np.asarray(icr.primitive_wrenches(o_icr, icr_contact(desc)))
            Wr = ref.wrenches(o_ref, ref_contact(desc))
            assert Wi.shape == Wr.shape, (key, Wi.shape, Wr.shape)
            err = np.abs(Wi - Wr).max()
            assert err <= 1e-12, f"{model} center={center} {key}: wrenches differ by {err:.3g}"


# ----------------------------------------------------------------------------- primitive test

@pytest.mark.parametrize("model,center,key", _params(CONFIGS, QUICK))
def test_primitive_matches_reference(shared, model, center, key):
    desc, N = CONTACTS[key]
    grasps = _grasps(model, center, key, len(TWS_KINDS))
    for i, (g, kind) in enumerate(zip(grasps, TWS_KINDS)):
        tws = _tws_for(kind, model, CENTERS[center], desc, g, _seed(model, center, key, i))
        _compare(model, CENTERS[center], desc, g, tws, "primitive", "connected")
    # "all" exploration on one of them (the TWS kind rotates with the configuration)
    j = CONFIGS.index((model, center, key)) % len(TWS_KINDS)
    tws = _tws_for(TWS_KINDS[j], model, CENTERS[center], desc, grasps[j], _seed(model, center, key, j))
    want, got = _compare(model, CENTERS[center], desc, grasps[j], tws, "primitive", "all")


# ----------------------------------------------------------------------------- LP test

LP_CASES = [
    # (model, center, contact key, tws kind, explore)
    ("cup", "file", "F0.5L8c", "insphere", "connected"),
    ("cup", "mass", "S0.5L6t0.3", "discrete", "connected"),
    ("Fish_5k", "file", "F0.8L7nc", "sphere", "connected"),
    ("Fish_5k", "mass", "FL7", "insphere", "connected"),
    ("sphere", "mass", "F0.5L8c", "sphere", "connected"),
    ("sphere", "file", "F0.8L7nc", "insphere", "all"),
]


@pytest.mark.parametrize("model,center,key,kind,explore",
                         _params(LP_CASES, {("cup", "mass", "S0.5L6t0.3")}))
def test_lp_matches_reference(shared, model, center, key, kind, explore):
    desc, N = CONTACTS[key]
    g = _grasps(model, center, key, 1)[0]
    tws = _tws_for(kind, model, CENTERS[center], desc, g, _seed(model, center, key, "lp"))
    want, got = _compare(model, CENTERS[center], desc, g, tws, "lp", explore)
    # and the LP regions contain the primitive ones (reference side)
    prim = ref.compute(ref_obj(model, CENTERS[center]), g, ref_contact(desc), ref_tws(tws), "primitive", explore)
    for a, b in zip(as_sets(prim.regions), as_sets(want.regions)):
        assert a <= b
