"""Invariance of the regions: units (millimetres), translation, and a quarter turn about z with L = 8.

- Scale: wrenches are (f, p x f / lambda) with lambda = max ||p||, so scaling every length by k
  leaves every wrench unchanged (up to rounding).
- Translation: with the origin at the centre of mass, positions relative to it do not move.
- Rotation: the cone of vertex s is built in the minimal-rotation frame of n_s.  For Q a
  rotation about z, the minimal rotation to Q n is Q R(n) Q^T, so the cone of the turned
  object is Q times the original cone turned by Q^T about its own axis; with L edges spaced
  2 pi / L that is the same set of edges whenever the angle of Q is a multiple of 2 pi / L (a
  quarter turn for L = 8, for any normal).  The regions are then the same.  A general rotation
  turns each vertex's edge pattern about its normal by an angle that depends on n and Q, so the
  linearised cone is another polygon inscribed in the same circular cone and regions may
  differ by a few vertices at their borders.
"""
from __future__ import annotations

import warnings

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

import icr_jax as icr
from icr_jax import data

CONTACT = icr.Frictional(mu=0.5, edges=8)
QUARTER = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])


@pytest.fixture(scope="module")
def cup():
    o = icr.load_object(data.path(), center=None)
    return o.file_points(), o.normals, o.faces


@pytest.fixture(scope="module")
def grasps(cup):
    P, N, F = cup
    obj = icr.from_arrays(P, N, F, center="mass")
    return np.vstack([data.CUP_GRASP, icr.random_grasps(obj, CONTACT, n_fingers=4, count=5, seed=3)])


def regions(obj, grasps, tws=None, test="primitive"):
    b = icr.compute_icr_batch(obj, grasps, contact=CONTACT, tws=tws or icr.InsphereTWS(0.75), test=test)
    assert (b.status == 0).sum() >= 3
    return b


def same(a, b):
    assert a.status.tolist() == b.status.tolist()
    assert a.sizes.tolist() == b.sizes.tolist()
    np.testing.assert_array_equal(a.masks, b.masks)


def test_millimetres_give_the_same_regions(cup, grasps, tmp_path):
    P, N, F = cup
    base = regions(icr.from_arrays(P, N, F, center="mass"), grasps)
    mm = regions(icr.from_arrays(P * 1000.0, N, F, center="mass"), grasps)
    same(base, mm)
    np.testing.assert_allclose(mm.areas, base.areas * 1e6, rtol=1e-9)
    np.testing.assert_allclose(mm.radii, base.radii * 1e3, rtol=1e-9, equal_nan=True)
    # through a file, so that welding and the normals policy see the millimetre copy
    p = tmp_path / "cup_mm.obj"
    lines = ["v %.17g %.17g %.17g" % tuple(x) for x in P * 1000.0]
    lines += ["vn %.17g %.17g %.17g" % tuple(n) for n in N]
    lines += ["f " + " ".join(f"{i + 1}//{i + 1}" for i in f) for f in F]
    p.write_text("\n".join(lines) + "\n")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        same(base, regions(icr.load_object(p), grasps))


def test_translation_gives_the_same_regions(cup, grasps):
    P, N, F = cup
    base = regions(icr.from_arrays(P, N, F, center="mass"), grasps)
    moved = regions(icr.from_arrays(P + [0.25, -0.5, 1.0], N, F, center="mass"), grasps)
    same(base, moved)


@pytest.mark.parametrize("tws", [icr.InsphereTWS(0.75),
                                 icr.DiscreteTWS(np.array([[0, 0, -0.05, 0, 0, 0], [0.02, 0, -0.1, 0.01, 0, 0]]))])
def test_quarter_turn_about_z_with_eight_edges(cup, grasps, tws):
    P, N, F = cup
    base = regions(icr.from_arrays(P, N, F, center="mass"), grasps, tws)
    if isinstance(tws, icr.DiscreteTWS):     # the task turns with the object
        W = np.asarray(tws.wrenches)
        tws = icr.DiscreteTWS(np.hstack([W[:, :3] @ QUARTER.T, W[:, 3:] @ QUARTER.T]))
    turned = regions(icr.from_arrays(P @ QUARTER.T, N @ QUARTER.T, F, center="mass"), grasps, tws)
    same(base, turned)


@pytest.mark.parametrize("test", ["primitive", pytest.param("lp", marks=pytest.mark.slow)])
@settings(max_examples=4, deadline=None)
@given(scale=st.sampled_from([1e-3, 0.1, 25.4, 1000.0]), shift=st.floats(-2.0, 2.0), turns=st.integers(0, 3))
def test_scale_and_turn_property(test, scale, shift, turns):
    """Any of the symmetries above, combined, on the default grasp (the cup), with the primitive
    test and (slow) the LP test."""
    o = icr.load_object(data.path(), center=None)
    P, N, F = o.file_points(), o.normals, o.faces
    Q = np.linalg.matrix_power(QUARTER, turns)
    a = icr.compute_icr(icr.from_arrays(P, N, F, center="mass"), data.CUP_GRASP, contact=CONTACT, test=test)
    b = icr.compute_icr(icr.from_arrays((P @ Q.T) * scale + shift, N @ Q.T, F, center="mass"), data.CUP_GRASP,
                        contact=CONTACT, test=test)
    assert a.conditions["test"] == b.conditions["test"] == test
    assert [list(r) for r in a.regions] == [list(r) for r in b.regions]
