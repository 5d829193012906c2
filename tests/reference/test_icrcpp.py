"""icr_jax against the reference C++ library's own results (shared/ref/*.json).

Every status-ok entry of the three icrcpp_*.json files is recomputed (compared as sets);
every tws_not_contained entry must come back with status TWS_NOT_CONTAINED (throw=False)
or raise TWSNotContainedError.  One test function per file loops over its entries, so the
JIT compiles once per distinct shape rather than once per test; the entries' zones are padded
to ROWS facets (min_zone_rows, which changes no region), so that the file's contact models with
the same column count share one compiled kernel rather than one per capacity bucket (the
default buckets are exercised by tests/test_zones.py and tests/test_properties.py).
"""
from __future__ import annotations

import math

import numpy as np
import pytest

import icr_jax as icr
from conftest import (as_sets, icr_contact, icr_obj, icr_tws, icrcpp_contact, icrcpp_tws, ref_json,
                      region_diff)

# the Fish example of icrcpp's examples/src/example.cpp
FISH_GRASP = [1929, 910, 642, 1554]
FISH_SIZES = {"primitive": [15, 20, 2, 7], "lp": [22, 54, 4, 17]}
ROWS = 512   # the most zone rows the icrcpp_*.json grasps need


@pytest.mark.parametrize("test", ["primitive", pytest.param("lp", marks=pytest.mark.slow)])
def test_fish_example(shared, test):
    d = ref_json("fish_example.json")
    assert d["conditions"]["grasp"] == FISH_GRASP
    obj = icr_obj("Fish_5k", None)
    res = icr.compute_icr(obj, FISH_GRASP, contact=icr.Frictional(mu=0.8, edges=6, force=1.0, centre_wrench=True),
                          tws=icr.SphereTWS(1e-3), test=test, explore="connected")
    assert res.status == icr.Status.OK
    assert [int(x) for x in res.sizes] == FISH_SIZES[test]
    assert as_sets(res.regions) == as_sets(d[test]), region_diff(res.regions, d[test])
    # regions are sorted arrays with the seed included; masks agree with them
    for n, r in enumerate(res.regions):
        assert list(r) == sorted(r) and FISH_GRASP[n] in set(r.tolist())
        assert set(np.flatnonzero(res.masks[n]).tolist()) == set(r.tolist())


@pytest.mark.slow
@pytest.mark.parametrize("model", ["cup", "Fish_5k", "sphere"])
def test_icrcpp_reference_file(shared, model):
    data = ref_json(f"icrcpp_{model}.json")
    assert "file origin" in data["conditions"]["torque_origin"]
    obj = icr_obj(model, None)       # icrcpp takes torques about the file origin
    bad, n_ok, n_tws = [], 0, 0
    raised_checked = False
    for e in data["grasps"]:
        contact, tws = icr_contact(icrcpp_contact(e)), icr_tws(icrcpp_tws(e))
        tag = (f"{model} set={e['set']} #{e['grasp_index']} {e['contact_type']} L={e['L']} mu={e['mu']} "
               f"mu_t={e['mu_t']} tws={e['tws']} grasp={e['centerpoints']}")
        if e["status"] == "ok":
            n_ok += 1
            try:
                res = icr.compute_icr(obj, e["centerpoints"], contact=contact, tws=tws,
                                      test="primitive", explore="connected", min_zone_rows=ROWS)
            except icr.ICRError as exc:
                bad.append(f"{tag}: raised {type(exc).__name__}: {exc}")
                continue
            if res.status != icr.Status.OK:
                bad.append(f"{tag}: status {res.status.label}, expected ok")
                continue
            diff = region_diff(res.regions, e["regions"])
            if diff:
                bad.append(f"{tag}: {diff}")
        elif e["status"] == "tws_not_contained":
            n_tws += 1
            res = icr.compute_icr(obj, e["centerpoints"], contact=contact, tws=tws, throw=False,
                                  min_zone_rows=ROWS)
            if res.status != icr.Status.TWS_NOT_CONTAINED:
                bad.append(f"{tag}: status {res.status.label}, expected tws_not_contained")
            elif any(len(r) for r in res.regions):
                bad.append(f"{tag}: TWS_NOT_CONTAINED result has non-empty regions")
            if not raised_checked:
                raised_checked = True
                with pytest.raises(icr.TWSNotContainedError):
                    icr.compute_icr(obj, e["centerpoints"], contact=contact, tws=tws, throw=True)
        else:  # the files hold no other status; a new one must be handled explicitly here
            bad.append(f"{tag}: unexpected reference status {e['status']}")
    assert n_ok > 600
    assert not bad, f"{len(bad)} of {n_ok + n_tws} entries disagree:\n" + "\n".join(bad[:40])


@pytest.mark.parametrize("model", [pytest.param("cup", marks=pytest.mark.slow),
                                   pytest.param("Fish_5k", marks=pytest.mark.slow), "sphere"])
def test_icrcpp_insphere_radius(shared, model):
    """The GWS insphere radius min_h b_h of every entry, against icrcpp's (Qhull 2011, "Q0 Qt").

    Independent numpy re-derivations (tests/reference/oracle.py) agree with the file to 1e-9
    relative or better; 1e-8 leaves room for a different Qhull version.  A deviation means
    the wrenches differ from the conventions of docs/conventions.md (e.g. w = (R f, (p x R f + R tau) / lambda)).
    """
    data = ref_json(f"icrcpp_{model}.json")
    obj = icr_obj(model, None)
    bad, seen = [], 0
    for e in data["grasps"]:
        if e.get("gws_insphere_radius") is None:
            continue
        seen += 1
        W = icr.primitive_wrenches(obj, icr_contact(icrcpp_contact(e)))
        gws = icr.grasp_wrench_space(W[np.asarray(e["centerpoints"])])
        want = e["gws_insphere_radius"]
        if not math.isclose(gws.insphere_radius, want, rel_tol=1e-8):
            bad.append(f"{model} set={e['set']} #{e['grasp_index']} {e['contact_type']} L={e['L']} mu={e['mu']} "
                       f"mu_t={e['mu_t']} grasp={e['centerpoints']}: {gws.insphere_radius!r} vs {want!r} "
                       f"(rel {abs(gws.insphere_radius - want) / want:.2e})")
    assert seen > 600
    assert not bad, f"{len(bad)} of {seen} insphere radii disagree:\n" + "\n".join(bad[:20])
