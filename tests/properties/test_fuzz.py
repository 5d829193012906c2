"""Fuzzing (hypothesis, derandomized): random meshes, grasps and parameters, degenerate ones included.

Every outcome is either a valid result (status OK, each region holds its seed, is connected in
the mesh graph, sizes and regions agree with the masks, the primitive regions lie inside the LP
ones, batch mode agrees with single calls) or an ICRError: no other exception, no hang.

Compiles: every new (vertex count, columns M, zone capacity, test) shape compiles the growth
kernel (seconds), so the meshes come from three fixed topologies (an icosphere, a box and a
capsule from trimesh.creation, subdivided; perturbing, scaling and moving them keeps the vertex
count), the contact models all have M = 5 columns (Frictional with 4 edges + centre, SoftFinger
with 3 edges and no centre; Frictionless never reaches the kernel with 4 fingers), and batch
mode runs with the single-grasp layout (batch_size=1, lanes=N) so it reuses the same kernels;
every call pads the zones to ROWS facets (min_zone_rows, which changes no region), so that a
topology and test compile one kernel rather than one per capacity bucket (the default buckets
are exercised by tests/test_zones.py and tests/test_properties.py).
"""
from __future__ import annotations

import numpy as np
import pytest
import trimesh
from hypothesis import HealthCheck, assume, event, given, settings
from hypothesis import strategies as st
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

import icr_jax as icr
from icr_jax.result import Status

SETTINGS = dict(derandomize=True, deadline=None, database=None, print_blob=True,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large,
                                       HealthCheck.filter_too_much])


def _subdivide(m, times=1):
    v, f = np.asarray(m.vertices), np.asarray(m.faces)
    for _ in range(times):
        v, f = trimesh.remesh.subdivide(v, f)
    return v, f


BASES = {
    "icosphere": _subdivide(trimesh.creation.icosphere(subdivisions=0), 2),     # 162 vertices
    "box": _subdivide(trimesh.creation.box(extents=(1.0, 0.6, 0.3)), 2),       # 98 vertices
    "capsule": _subdivide(trimesh.creation.capsule(height=1.0, radius=0.4, count=[8, 8])),  # 258
}


ROWS = 192   # the most zone rows these meshes' grasps need (a grasp that needs more gets its own bucket)


def _rotation(rng):
    q, r = np.linalg.qr(rng.normal(size=(3, 3)))
    q = q * np.sign(np.diag(r))
    return q if np.linalg.det(q) > 0 else -q


@st.composite
def meshes(draw):
    """(vertices, faces, center, description) of a randomly deformed base mesh."""
    family = draw(st.sampled_from(sorted(BASES)))
    rng = np.random.default_rng(draw(st.integers(0, 2 ** 32 - 1)))
    V, F = BASES[family]
    V = V - V.mean(axis=0)
    jitter = draw(st.sampled_from([0.0, 0.0, 0.005, 0.03]))
    V = V + jitter * rng.normal(size=V.shape)
    if draw(st.booleans()):
        V = V * rng.uniform(0.3, 3.0, size=3)
    V = V @ _rotation(rng).T
    scale = draw(st.sampled_from([1.0, 1.0, 1e-6, 1e3]))
    offset = draw(st.sampled_from([0.0, 0.0, 1.0, 1e6]))
    V = V * scale + offset * rng.normal(size=3) / np.sqrt(3)
    center = draw(st.sampled_from(["mass", "centroid", None]))
    return V, F, center, f"{family} jitter={jitter} scale={scale:g} offset={offset:g} center={center}"


def build(V, F, center):
    """The object, or None when the mesh is rejected with an ICRError (a valid outcome)."""
    try:
        return icr.from_trimesh(trimesh.Trimesh(V, F, process=False), center=center)
    except icr.ICRError:
        return None


@st.composite
def contacts(draw):
    kind = draw(st.sampled_from(["frictional"] * 3 + ["soft"] * 2 + ["frictionless"]))
    mu = draw(st.sampled_from([0.5, 1.0, 2.0, 0.2, 0.0, 1e-3]))
    if kind == "frictional":
        return icr.Frictional(mu=mu, edges=4)
    if kind == "soft":
        return icr.SoftFinger(mu=mu, edges=3, centre_wrench=False, mu_t=draw(st.sampled_from([0.0, 0.1, 0.5])))
    return icr.Frictionless(force=draw(st.sampled_from([1.0, 1e-3])))


@st.composite
def tasks(draw):
    kind = draw(st.sampled_from(["sphere", "insphere", "discrete"]))
    if kind == "sphere":
        return icr.SphereTWS(draw(st.sampled_from([1e-4, 1e-3, 0.0, 0.3])))
    if kind == "insphere":
        return icr.InsphereTWS(draw(st.sampled_from([0.3, 0.75, 0.0, 1.0])))
    rng = np.random.default_rng(draw(st.integers(0, 1000)))
    return icr.DiscreteTWS(rng.normal(size=(draw(st.integers(1, 6)), 6)) * draw(st.sampled_from([0.0, 1e-3, 0.05])))


def pick_grasp(draw, obj, contact, kind):
    S = obj.num_points
    rng = np.random.default_rng(draw(st.integers(0, 2 ** 32 - 1)))
    if kind == "random":
        return rng.choice(S, 4, replace=False)
    if kind == "force_closure":
        try:
            return icr.random_grasps(obj, contact, n_fingers=4, count=1, seed=int(rng.integers(1000)),
                                     max_tries=150)[0]
        except icr.ICRError:
            return rng.choice(S, 4, replace=False)
    if kind == "neighbours":            # a vertex and three of its neighbours: nearly coplanar
        s = int(rng.integers(S))
        nb = obj.neighbors(s)
        return np.array([s] + list(nb[:3])) if len(nb) >= 3 else rng.choice(S, 4, replace=False)
    if kind == "face":                  # the three corners of a face and one more vertex
        f = obj.faces[int(rng.integers(len(obj.faces)))]
        rest = np.setdiff1d(np.arange(S), f)
        return np.concatenate([f, [int(rng.choice(rest))]])
    if kind == "repeated":
        a, b, c = rng.choice(S, 3, replace=False)
        return np.array([a, b, a, c])
    if kind == "few":
        return rng.choice(S, int(rng.integers(1, 3)), replace=False)
    raise AssertionError(kind)


def check_result(obj, grasp, res):
    """The invariants of a valid result."""
    assert res.status == Status.OK and res.ok
    N, S = len(grasp), obj.num_points
    assert res.masks.shape == (N, S) and res.masks.dtype == bool
    np.testing.assert_array_equal(res.sizes, res.masks.sum(axis=1))
    assert res.num_points == int(res.masks.sum())
    for n, r in enumerate(res.regions):
        np.testing.assert_array_equal(r, np.flatnonzero(res.masks[n]))
        assert grasp[n] in r, f"seed {grasp[n]} missing from region {n}"
        # connected growth: each region is connected through mesh edges
        if len(r) > 1:
            local = np.full(S, -1)
            local[r] = np.arange(len(r))
            src = np.repeat(np.arange(S), np.diff(obj.indptr))
            keep = (local[src] >= 0) & (local[obj.indices] >= 0)
            g = coo_matrix((np.ones(keep.sum()), (local[src[keep]], local[obj.indices[keep]])),
                           shape=(len(r), len(r)))
            assert connected_components(g, directed=False)[0] == 1, f"region {n} is not connected"
    assert np.isfinite(res.insphere_radius) and res.insphere_radius > 1e-10


# ----------------------------------------------------------------------------- meshes alone

@settings(max_examples=60, **SETTINGS)
@given(meshes(), st.sampled_from(["none", "nan", "inf", "zero_normal", "flip_face", "drop_faces"]),
       st.integers(0, 10 ** 6))
def test_fuzz_mesh_construction(mesh, damage, seed):
    """Random and damaged meshes build into a valid object or fail with InvalidMeshError."""
    V, F, center, _ = mesh
    rng = np.random.default_rng(seed)
    V, F = V.copy(), F.copy()
    N = -np.asarray(trimesh.Trimesh(V, F, process=False).vertex_normals)
    i = int(rng.integers(len(V)))
    if damage == "nan":
        V[i, int(rng.integers(3))] = np.nan
    elif damage == "inf":
        V[i, int(rng.integers(3))] = np.inf
    elif damage == "zero_normal":
        N[i] = 0.0
    elif damage == "flip_face":
        F[int(rng.integers(len(F))), 0] = len(V) + int(rng.integers(1, 5))
    elif damage == "drop_faces":
        F = F[: int(rng.integers(0, len(F)))]
    try:
        obj = icr.from_arrays(V, N, F, center=center)
    except icr.ICRError as exc:
        assert damage != "none" or "overflow" in str(exc) or "coincide" in str(exc) or "centre of mass" in str(exc), exc
        return
    # nan, inf, a zero normal and a face beyond the vertex list are always refused (above)
    assert damage in ("none", "drop_faces"), damage
    assert np.all(np.isfinite(obj.points)) and np.isfinite(obj.lam) and obj.lam > 0
    np.testing.assert_allclose(np.linalg.norm(obj.normals, axis=1), 1.0, atol=1e-6)
    assert obj.indptr[-1] == len(obj.indices) and obj.indices.max() < obj.num_points


# ----------------------------------------------------------------------------- the pipeline

@pytest.mark.slow
@settings(max_examples=80, **SETTINGS)
@given(meshes(), contacts(), tasks(), st.sampled_from(["primitive", "lp"]),
       st.sampled_from(["force_closure"] * 4 + ["random", "neighbours", "face", "repeated", "few"]),
       st.data())
def test_fuzz_compute(mesh, contact, tws, test, grasp_kind, data):
    V, F, center, desc = mesh
    obj = build(V, F, center)
    if obj is None:
        event("mesh rejected")
        return
    grasp = pick_grasp(data.draw, obj, contact, grasp_kind)
    try:
        res = icr.compute_icr(obj, grasp, contact=contact, tws=tws, test=test, min_zone_rows=ROWS)
    except icr.ICRError as exc:
        event(f"compute: {type(exc).__name__}")
        assert str(exc), "an ICRError must say what is wrong"
        if grasp_kind == "repeated":
            assert isinstance(exc, icr.InvalidGraspError)
        if isinstance(exc, icr.NotForceClosureError):
            assert "insphere radius" in str(exc) and exc.insphere_radius <= 1e-10
        if isinstance(exc, icr.TWSNotContainedError):
            assert f"facet {exc.worst_facet}" in str(exc) and exc.violation > 0
        res = icr.compute_icr(obj, grasp, contact=contact, tws=tws, test=test, throw=False,
                              min_zone_rows=ROWS) \
            if not isinstance(exc, (icr.InvalidGraspError, icr.InvalidTaskError)) else None
        if res is not None:
            assert res.status != Status.OK and res.num_points == 0 and res.message
        return
    assert grasp_kind != "repeated"
    event(f"compute: ok ({test})")
    check_result(obj, np.asarray(grasp), res)
    if test == "lp":   # a vertex that passes the primitive test passes the LP test
        prim = icr.compute_icr(obj, grasp, contact=contact, tws=tws, test="primitive", min_zone_rows=ROWS)
        assert (prim.masks <= res.masks).all(), desc
    # batch mode agrees, and a bad row beside a good one is only a status
    b = icr.compute_icr_batch(obj, [list(grasp), [obj.num_points] * len(grasp)], contact=contact, tws=tws,
                              test=test, batch_size=1, lanes=len(grasp), min_zone_rows=ROWS)
    assert b.status.tolist() == [Status.OK, Status.INVALID_GRASP]
    np.testing.assert_array_equal(b.masks[0], res.masks)


@pytest.mark.slow
@settings(max_examples=20, **SETTINGS)
@given(meshes(), contacts(), st.integers(1, 5), st.integers(0, 10 ** 6))
def test_fuzz_batch_of_random_rows(mesh, contact, n_rows, seed):
    """Batches of random (mostly not force-closure) rows: a status per row, never an exception.
    A mesh the loader refuses is not a batch case: hypothesis draws another (``assume``)."""
    V, F, center, _ = mesh
    obj = build(V, F, center)
    assume(obj is not None)
    rng = np.random.default_rng(seed)
    rows = [rng.choice(obj.num_points, 4, replace=False) for _ in range(n_rows)]
    rows.append([0, 1, 2, obj.num_points])          # out of range
    b = icr.compute_icr_batch(obj, rows, contact=contact, tws=icr.SphereTWS(1e-3), batch_size=1, lanes=4,
                              min_zone_rows=ROWS)
    assert len(b.status) == n_rows + 1 and b.status[-1] == Status.INVALID_GRASP
    for i, st_ in enumerate(b.status):
        if st_ == Status.OK:
            assert all(rows[i][n] in r for n, r in enumerate(b.result(i).regions))
            np.testing.assert_array_equal(b.sizes[i], b.masks[i].sum(axis=1))
        else:
            assert b.messages[i] and not b.masks[i].any()
