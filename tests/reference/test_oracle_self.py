"""The independent reference (tests/reference/oracle.py) reproduces the icrcpp reference data.

This validates the oracle itself, so that test_vs_reference.py can trust it on grasps and
conditions the reference files do not cover.  Nothing here imports icr_jax.
"""
from __future__ import annotations

import math
import random

import numpy as np
import pytest

import oracle as ref
from conftest import (as_sets, icrcpp_contact, icrcpp_tws, model_path, ref_contact, ref_json, ref_obj,
                      ref_tws, region_diff)


# ----------------------------------------------------------------------------- building blocks

def test_reference_is_independent_of_icr_jax():
    import ast
    tree = ast.parse(open(ref.__file__).read())
    mods = {a.name for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names}
    mods |= {n.module for n in ast.walk(tree) if isinstance(n, ast.ImportFrom) and n.module}
    assert not any(m.split(".")[0] == "icr_jax" for m in mods), mods


def test_parser_and_graph_against_file_metadata(shared):
    for name in ("cup", "Fish_5k", "sphere"):
        d = ref_json(f"icrcpp_{name}.json")["conditions"]
        o = ref_obj(name)
        assert o.num_points == d["num_vertices"]
        assert len(o.faces) == d["num_faces"]
        assert np.allclose(np.linalg.norm(o.normals, axis=1), 1.0, atol=1e-6)
        if "lambda" in d:
            assert math.isclose(o.lam, d["lambda"], rel_tol=1e-12)
        # symmetric, sorted, self-free neighbour lists
        for s, nb in enumerate(o.neighbours):
            assert list(nb) == sorted(set(int(x) for x in nb)) and s not in set(nb.tolist())
        for s in range(0, o.num_points, 97):
            for t in o.neighbours[s]:
                assert s in set(o.neighbours[t].tolist())


def test_rotation_conventions():
    rng = np.random.default_rng(0)
    z = np.array([0.0, 0.0, 1.0])
    for n in list(rng.normal(size=(50, 3))) + [z, -z, np.array([1.0, 0, 0])]:
        n = n / np.linalg.norm(n)
        R = ref.rotation_to(n)
        assert np.allclose(R @ R.T, np.eye(3), atol=1e-12) and np.isclose(np.linalg.det(R), 1.0)
        assert np.allclose(R @ z, n, atol=1e-12)
        # minimal: the rotation axis is z x n, so z x n is a fixed point of R
        ax = np.cross(z, n)
        assert np.allclose(R @ ax, ax, atol=1e-12)
    assert np.array_equal(ref.rotation_to(-z), np.diag([1.0, -1.0, -1.0]))
    assert np.array_equal(ref.rotation_to(z), np.eye(3))


def test_cone_columns_convention():
    cols = ref.local_columns(ref.Contact("frictional", mu=0.5, edges=4))
    a = math.atan(0.5)
    assert np.allclose(cols[0], [0, 0, 1, 0])
    assert np.allclose(cols[1], [-math.sin(a), 0, math.cos(a), 0], atol=1e-15)   # theta_0 = -pi
    assert np.allclose(cols[2], [0, -math.sin(a), math.cos(a), 0], atol=1e-15)   # theta_1 = -pi/2
    assert np.allclose(np.linalg.norm(cols[:, :3], axis=1), 1.0)
    soft = ref.local_columns(ref.Contact("soft", mu=0.5, edges=4, mu_t=0.3, force=2.0))
    assert soft.shape == (7, 4) and np.allclose(soft[-2:], [[0, 0, 2, 0.6], [0, 0, 2, -0.6]])
    assert ref.local_columns(ref.Contact("frictionless", force=3.0)).tolist() == [[0, 0, 3, 0]]
    assert ref.local_columns(ref.Contact("frictional", mu=0.5, edges=4, centre=False)).shape == (4, 4)


def test_centre_of_mass_matches_trimesh(shared):
    import trimesh
    for name in ("cup", "sphere"):
        mesh = trimesh.load(str(model_path(name)), process=False, force="mesh")
        o = ref_obj(name, "mass")
        assert np.allclose(o.origin, mesh.center_mass, rtol=0, atol=1e-9 * max(1.0, o.lam))
    assert np.allclose(ref_obj("sphere", "mass").origin, [25, 25, 25], atol=1e-4)


def test_wrench_definition_spot_check(shared):
    o = ref_obj("Fish_5k")
    W = ref.wrenches(o, ref.Contact("soft", mu=0.8, edges=6, mu_t=0.5))
    s = 910
    n, p = o.normals[s], o.points[s]
    # column 0 is the normal force; the last two add +-mu_t n / lambda torsion
    assert np.allclose(W[s, 0, :3], n) and np.allclose(W[s, 0, 3:], np.cross(p, n) / o.lam)
    assert np.allclose(W[s, -2, 3:] - W[s, 0, 3:], 0.5 * n / o.lam)
    assert np.allclose(W[s, -1, 3:] - W[s, 0, 3:], -0.5 * n / o.lam)
    # every edge makes angle atan(mu) with the normal
    cosines = W[s, 1:7, :3] @ n
    assert np.allclose(cosines, math.cos(math.atan(0.8)))


def test_lp_shortcuts_agree_with_linprog():
    """The reference's one-line LP certificates decide exactly as HiGHS does."""
    rng = np.random.default_rng(3)
    decided = {"pass": 0, "fail": 0, "solve": 0}
    for _ in range(300):
        R, M = rng.integers(1, 9), rng.integers(1, 7)
        G = rng.normal(size=(R, M)) + rng.uniform(-1.5, 1.5)
        lp = ref.lp_value(G) <= ref.LP_TOL
        col = np.any(np.all(G <= 0.0, axis=0))
        row = np.any(np.all(G > ref.LP_TOL, axis=1))
        assert not (col and row)
        if col:
            decided["pass"] += 1
            assert lp
        elif row:
            decided["fail"] += 1
            assert not lp
        else:
            decided["solve"] += 1
        # the same through lp_pass on a zone made of those rows (A = rows of G, W = identity)
        A = np.zeros((R, 6))
        A[:, :M] = G
        W = np.eye(6)[:M]
        for sc in (True, False):
            assert ref.lp_pass([np.arange(R)], A, np.zeros(R), W, shortcut=sc) == lp
    assert min(decided.values()) > 20, decided


# ----------------------------------------------------------------------------- the Fish example

def _fish():
    d = ref_json("fish_example.json")
    c = d["conditions"]
    assert c["origin"] == "file" and c["explore"] == "connected"
    k = c["contact"]
    desc = ("frictional", k["mu"], k["edges"], k["centre_wrench"])
    assert k["force"] == 1.0 and c["tws"]["kind"] == "sphere"
    return d, ref_obj("Fish_5k"), ref_contact(desc), ref_tws(("sphere", c["tws"]["radius"])), c["grasp"]


def test_fish_example_primitive_exact_order(shared):
    d, o, c, t, g = _fish()
    r = ref.compute(o, g, c, t, test="primitive")
    assert r.status == "ok"
    assert r.sizes == [15, 20, 2, 7]
    assert r.regions == d["primitive"], "BFS discovery order differs from icrcpp's example listing"


@pytest.mark.parametrize("shortcut", [True, pytest.param(False, marks=pytest.mark.slow)], ids=["shortcut", "every-zone-an-LP"])
def test_fish_example_lp_sets(shared, shortcut):
    d, o, c, t, g = _fish()
    r = ref.compute(o, g, c, t, test="lp", lp_shortcut=shortcut)
    assert r.status == "ok"
    assert r.sizes == [22, 54, 4, 17]
    assert as_sets(r.regions) == as_sets(d["lp"]), region_diff(r.regions, d["lp"])


def test_fish_example_all_mode_contains_connected(shared):
    d, o, c, t, g = _fish()
    r = ref.compute(o, g, c, t, test="primitive", explore="all")
    for got, conn, seed in zip(as_sets(r.regions), as_sets(d["primitive"]), g):
        assert conn <= got and seed in got


# ----------------------------------------------------------------------------- icrcpp_*.json sample

def _sample(entries, per_group: int, seed: int):
    """A deterministic stratified sample: per condition, ``per_group`` random entries; every
    7-finger frictionless entry (those with abs_1e-3 were not checked independently before)."""
    groups = {}
    for e in entries:
        key = (e["set"], e["contact_type"], e["L"], e["mu"], e["mu_t"], e["tws"])
        groups.setdefault(key, []).append(e)
    rnd = random.Random(seed)
    out = []
    for key, es in sorted(groups.items(), key=lambda kv: str(kv[0])):
        if key[1] == "Frictionless":
            out.extend(es)
        else:
            out.extend(rnd.sample(es, min(per_group, len(es))))
            # always include the non-ok entries of a group
            out.extend(e for e in es if e["status"] != "ok" and e not in out)
    return out


@pytest.mark.parametrize("model", [pytest.param("cup", marks=pytest.mark.slow), "Fish_5k",
                                   pytest.param("sphere", marks=pytest.mark.slow)])
def test_reference_reproduces_icrcpp_sample(shared, model):
    data = ref_json(f"icrcpp_{model}.json")
    cond = data["conditions"]
    assert cond["torque_origin"].startswith("the file origin")
    o = ref_obj(model)
    bad = []
    checked = 0
    for e in _sample(data["grasps"], per_group=3, seed=2010):
        r = ref.compute(o, e["centerpoints"], ref_contact(icrcpp_contact(e)), ref_tws(icrcpp_tws(e)),
                        test="primitive", explore="connected")
        tag = (f"{model} set={e['set']} #{e['grasp_index']} {e['contact_type']} L={e['L']} mu={e['mu']} "
               f"tws={e['tws']} grasp={e['centerpoints']}")
        checked += 1
        if r.status != e["status"]:
            bad.append(f"{tag}: status {r.status} != {e['status']}")
            continue
        if r.hull is not None and e.get("gws_insphere_radius") is not None:
            if not math.isclose(r.hull.insphere, e["gws_insphere_radius"], rel_tol=1e-8):
                bad.append(f"{tag}: insphere {r.hull.insphere} != {e['gws_insphere_radius']}")
        if e["status"] != "ok":
            continue
        if r.regions != e["regions"]:
            bad.append(f"{tag}: regions differ (order or content): {region_diff(r.regions, e['regions'])}"
                       f" got {r.regions} want {e['regions']}")
        # Zone counts are compared except for soft fingers: there the two torsion wrenches lie
        # almost on the GWS boundary, and Qhull 2011 (icrcpp) and scipy's Qhull sometimes
        # disagree on whether one is a hull vertex (the regions agree all the same).
        nz = [len(z) for z in r.zones]
        if e["contact_type"] != "Soft_Finger" and nz != e["num_primitive_search_zones"]:
            bad.append(f"{tag}: zones per finger {nz} != {e['num_primitive_search_zones']}")
    assert checked > 20
    assert not bad, "\n".join(bad)
