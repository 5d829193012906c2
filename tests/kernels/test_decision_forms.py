"""Every form of the primitive test decides alike (decision.py's one rule and band).

Random zones and wrenches (hypothesis seeds) built from small dyadic numbers, so that every
value a . w + e is exact in float64 and many are exactly 0 (ties, which pass) or a few ulps
from 0, inside the device's band (which the device must leave undecided).  Checked:

* the host forms (``decide_host``, ``primitive_host``) equal a plain loop over zones, columns
  and rows, vertex by vertex;
* the device forms (staged ``decide_lanes``, ``decide_lanes_dense``, ``decide_all``, the lane
  growth kernel ``grow_many`` on padded zones and on a ZoneTable, and the native kernel
  ``grow_native``) give the same (passes, decided) flags on every vertex;
* where the device decides, it decides as the host; it decides every vertex none of whose
  values lies within the band of 0.
The growth kernels see every vertex through a star graph (the seed's neighbours are all the
others); a path graph, where each vertex's test can reuse its parent's certificates (the
native kernel's skip), gives the native and lane kernels the same regions too.
"""
from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from icr_jax.device import _growth as growth
from icr_jax.device import _growth_native as growth_native
from icr_jax.device import _inclusion as inclusion
from icr_jax.finish import _host as fhost
from icr_jax.device._zone_table import PAD, zone_table
from icr_jax.grasp._zones import SearchZones

S, M, K, Z, R = 24, 4, 6, 3, 8           # vertices (vertex 0 is the seed), columns, dims, zones, rows
SCALE = 4.0
BAND = inclusion.band_for(np.float64, SCALE)
PROFILE = dict(deadline=None, derandomize=True, database=None, max_examples=30,
               suppress_health_check=[HealthCheck.too_slow])


def _case(seed: int, tie_share: float, near_share: float):
    """Zones of one finger (SearchZones) and wrenches W (S, M, K), every value a . w + e exact."""
    rng = np.random.default_rng(seed)
    W = rng.integers(-4, 5, (S, M, K)) / 8.0
    normals = rng.integers(-2, 3, (Z * R, K)) / 8.0          # |a| <= 0.62 (the native skip needs <= 1)
    # offsets: random multiples of 1/64, some set to make a chosen value exactly 0, some of
    # those moved a few ulps (inside the band, 2^-44 here)
    offsets = rng.integers(-24, 25, Z * R) / 64.0
    tie = rng.random(Z * R) < tie_share
    s, m = rng.integers(1, S, Z * R), rng.integers(0, M, Z * R)
    offsets = np.where(tie, -np.einsum("hk,hk->h", normals, W[s, m]), offsets)
    near = tie & (rng.random(Z * R) < near_share)
    offsets = offsets + near * rng.choice([-2.0 ** -48, -2.0 ** -50, 2.0 ** -50, 2.0 ** -48], Z * R)
    count = int(rng.integers(1, Z + 1))
    facets = np.full((1, Z, R), -1, np.int32)
    for z in range(count):
        r = int(rng.integers(1, R + 1))
        facets[0, z, :r] = z * R + rng.permutation(R)[:r]
    return SearchZones(facets, np.array([count]), normals, offsets), W


def _plain(zones: SearchZones, W) -> np.ndarray:
    """(S,) the rule as loops: every real zone has a column whose every real row is <= 0."""
    out = []
    for w in W:
        ok = True
        for z in range(int(zones.count[0])):
            ids = [int(h) for h in zones.facets[0, z] if h >= 0]
            ok &= any(max(float(zones.normals[h] @ w[m] + zones.offsets[h]) for h in ids) <= 0.0 for m in range(M))
        out.append(ok)
    return np.array(out)


@jax.jit
def _device_forms(W, A, e, table, band, star, path, seeds):
    """(passes, decided) (F, S) of every device form, stacked: (6, 2, S); and the path regions
    of the lane and native kernels, (2, 2, S)."""
    Wc = W[None, :S]
    forms = [inclusion.decide_lanes("primitive", A, e, Wc, band, open_capacity=4),
             inclusion.decide_lanes_dense("primitive", A, e, Wc, band)]
    ok, und = growth.decide_all(W, A, e, jnp.zeros((1, S + 1), jnp.int8), band, test="primitive")
    forms.append((ok[:, :S], ~und[:, :S]))
    none = jnp.zeros((1, S + 1), jnp.int8)
    runs = [growth.grow_many(W, star, seeds, A, e, none, band, test="primitive", lanes=1, queue_capacity=S,
                             optimistic=False),
            growth.grow_many(W, star, seeds, table, None, none, band, test="primitive", lanes=2, queue_capacity=S,
                             chunk=3, optimistic=False),
            growth_native.grow_native(W, star, seeds, table, none, band, False, queue_capacity=S)]
    forms += [(g.member, ~g.undecided) for g in runs]
    paths = [growth.grow_many(W, path, seeds, table, None, none, band, test="primitive", lanes=1, queue_capacity=S),
             growth_native.grow_native(W, path, seeds, table, none, band, True, queue_capacity=S)]
    return (jnp.stack([jnp.stack([p[0], d[0]]) for p, d in forms]),
            jnp.stack([jnp.stack([g.member[0], g.undecided[0]]) for g in paths]))


def _graphs():
    star = np.full((S + 1, S - 1), S, np.int32)
    star[0] = np.arange(1, S)
    path = np.full((S + 1, 1), S, np.int32)
    path[:S - 1, 0] = np.arange(1, S)
    return jnp.asarray(star), jnp.asarray(path)


def _host(zones: SearchZones, W) -> np.ndarray:
    """(S,) decide_host's decisions, checked equal to primitive_host's and to the plain loops."""
    A, e = zones.gather(np.float64)                                   # (1, Z, R, K), (1, Z, R)
    host = np.array([fhost.decide_host("primitive", A[0], e[0], w, int(zones.count[0]))[0] for w in W])
    ids, starts = zones.finger_ids(0)
    host2 = np.array([fhost.primitive_host(zones.normals, zones.offsets, ids, starts, w) for w in W])
    np.testing.assert_array_equal(host, _plain(zones, W))
    np.testing.assert_array_equal(host2, host)
    return host


@settings(**PROFILE)
@given(seed=st.integers(0, 2 ** 32 - 1), tie_share=st.sampled_from([0.0, 0.2, 0.6]),
       near_share=st.sampled_from([0.0, 0.5, 1.0]))
def test_host_forms_agree(seed, tie_share, near_share):
    _host(*_case(seed, tie_share, near_share))


@pytest.mark.slow      # compiles six kernels
@settings(**PROFILE)
@given(seed=st.integers(0, 2 ** 32 - 1), tie_share=st.sampled_from([0.0, 0.2, 0.6]),
       near_share=st.sampled_from([0.0, 0.5, 1.0]))
def test_primitive_forms_agree(seed, tie_share, near_share):
    zones, W = _case(seed, tie_share, near_share)
    host = _host(zones, W)
    A, e = zones.gather(np.float64)

    Wd = jnp.asarray(np.concatenate([W, np.zeros((1, M, K))]))
    star, path = _graphs()
    # a table sized for K problems holds one grasp's Z R facets (zones.table_rows); the first is ours
    full = zone_table([zones], K, Z, R, np.float64)
    table = full._replace(facets=full.facets[:1], base=full.base[:1])
    forms, paths = _device_forms(Wd, jnp.asarray(A), jnp.asarray(e), table, jnp.full((1,), BAND), star, path,
                                 jnp.zeros((1,), jnp.int32))
    forms, paths = np.asarray(forms)[:, :, 1:], np.asarray(paths)   # vertex 0 is the growth seed
    for f in forms[1:]:
        np.testing.assert_array_equal(f, forms[0])
    np.testing.assert_array_equal(paths[1], paths[0])
    passes, decided = forms[0]
    np.testing.assert_array_equal(passes[decided], host[1:][decided])
    # a vertex none of whose values is within the band of 0 is decided on the device
    G = np.einsum("hk,smk->smh", zones.normals, W[1:]) + zones.offsets       # (S-1, M, H)
    used = np.unique(zones.facets[0, :int(zones.count[0])])
    clear = np.all(np.abs(G[:, :, used[used >= 0]]) > BAND, axis=(1, 2))
    assert decided[clear].all()


def test_cases_exercise_ties_and_the_band():
    """The generator makes exact ties and values inside the band, and both decide vertices."""
    zones, W = _case(5, 0.6, 0.5)
    G = np.einsum("hk,smk->smh", zones.normals, W) + zones.offsets
    assert (G == 0).any() and ((G != 0) & (np.abs(G) <= BAND)).any()


def test_band_covers_float64_rounding_and_padding_never_decides():
    """What the band and the padding are for: the device's float64 value a . w + e is within the
    band of the exact one at this scale (|a| <= 1, |w|, |e| <= SCALE, K = 6), and a padding row
    (offset PAD) is below 0 by far more than the band for any such wrench, so it never fails a
    column."""
    rng = np.random.default_rng(0)
    a = rng.uniform(-1, 1, (20000, K))
    a /= np.maximum(1.0, np.linalg.norm(a, axis=1, keepdims=True))
    w = rng.uniform(-SCALE, SCALE, (20000, K))
    e = rng.uniform(-SCALE, SCALE, 20000)
    f64 = np.einsum("hk,hk->h", a, w) + e
    exact = np.einsum("hk,hk->h", a.astype(np.longdouble), w.astype(np.longdouble)) + e.astype(np.longdouble)
    assert float(np.max(np.abs(f64 - exact))) < BAND
    pad = np.einsum("hk,hk->h", a, w) + PAD
    assert (pad < -1e6 * BAND).all()
