"""PNG rendering: written, sized as asked, every region's colour present in the views."""
from __future__ import annotations

import types

import numpy as np
import pytest

import icr_jax as icr
from icr_jax import data
from icr_jax.plot import _render as plot

matplotlib = pytest.importorskip("matplotlib")
from matplotlib.image import imread  # noqa: E402

COLOURS = ["#ff0000", "#00c000", "#0000ff", "#ff00ff"]


@pytest.fixture(scope="module")
def cup():
    return data.cup()


@pytest.fixture(scope="module")
def cup_result(cup):
    return icr.compute_icr(cup, data.CUP_GRASP)


def colour_pixels(img, hexcolour, tol=0.06):
    rgb = np.array([int(hexcolour[i:i + 2], 16) / 255 for i in (1, 3, 5)])
    return int((np.abs(img[..., :3] - rgb).max(axis=-1) < tol).sum())


def test_render_png_cup(tmp_path, cup, cup_result):
    path = tmp_path / "sub" / "cup.png"
    dpi = 80
    out = plot.render_png(cup, cup_result, path, views=("front", "back", "top"), dpi=dpi, colours=COLOURS,
                          title="test")
    assert out == str(path)
    assert path.stat().st_size > 30_000
    img = imread(path)
    fig = plot.render_figure(cup, cup_result, views=("front", "back", "top"), colours=COLOURS, title="test")
    w, h = fig.get_size_inches()
    assert img.shape[1] == 3 * 4 * dpi == round(w * dpi)
    assert img.shape[0] == round(h * dpi)
    # above the legend, each region's colour (its seed marker is unshaded) appears in the views
    legend_px = int(0.9 * dpi)
    views = img[: img.shape[0] - legend_px]
    for c in COLOURS:
        assert colour_pixels(views, c) > 20, c
    # the mesh is shaded: many grey levels
    grey = views[..., :3][np.ptp(views[..., :3], axis=-1) < 0.02].mean(axis=-1)
    assert len(np.unique(np.round(grey, 2))) > 20


def test_region_faces_coloured(cup, cup_result):
    """A face carries a region's colour exactly when its three vertices lie in that region (and
    in no earlier one): both directions of the relation."""
    lab = plot._face_labels(cup.faces, cup_result.regions, cup.num_points)
    taken = np.zeros(len(cup.faces), bool)
    for n, r in enumerate(cup_result.regions):
        m = np.zeros(cup.num_points, bool)
        m[r] = True
        inside = m[cup.faces].all(axis=1)
        np.testing.assert_array_equal(lab == n, inside & ~taken)
        taken |= inside
    assert (lab >= 0).sum() > 0 and (lab < 0).sum() > 0


def test_render_from_json_dict_and_default_views(tmp_path, cup, cup_result):
    """Default views: one per finger, facing its region; every region shows in its own panel."""
    path = tmp_path / "j.png"
    plot.render_png(cup, cup_result.to_json(), path, dpi=50, colours=COLOURS)
    img = imread(path)
    assert img.shape[1] == 4 * 4 * 50
    fig = plot.render_figure(cup, cup_result, colours=COLOURS)
    legend_px = int(round((0.15 + 0.25 * 2) / fig.get_size_inches()[1] * img.shape[0]))
    panels = np.array_split(img[: img.shape[0] - legend_px], 4, axis=1)
    for c, panel in zip(COLOURS, panels):
        assert colour_pixels(panel, c) > 5, c


def test_default_views_face_the_regions(cup, cup_result):
    views = plot.region_views(cup, cup_result.regions)
    assert len(views) == 4
    for (label, (elev, azim)), r in zip(views, cup_result.regions):
        d = plot.view_dir(elev, azim)
        assert (cup.normals[r] @ d < 0).mean() > 0.9, label     # the camera is on the side the region faces


def test_legend_shows_area_and_radius_in_mm(cup, cup_result):
    """Resolved regions show area and radius; unresolved ones (the cup's own at 0.75 x the
    insphere) say so and show no figure."""
    res = icr.compute_icr(cup, data.CUP_GRASP, tws=icr.SphereTWS(1e-4))
    assert res.resolved.any() and not cup_result.resolved.any()
    texts = [t.get_text() for t in plot.render_figure(cup, res).legends[0].get_texts()]
    for n in range(4):
        if res.resolved[n]:
            a, r = res.areas[n] * 1e6, res.radii[n] * 1e3
            assert f"{a:.3g} mm²" in texts[n] and f"radius {r:.3g} mm" in texts[n], texts[n]
        else:
            assert "not resolved" in texts[n] and "mm" not in texts[n]
    texts = [t.get_text() for t in plot.render_figure(cup, cup_result).legends[0].get_texts()]
    assert all("not resolved" in t and "mm" not in t for t in texts[:4]), texts


def test_visibility():
    """A point behind a square (seen along +z) is hidden; one in front is visible."""
    P = np.array([[-1, -1, 0], [1, -1, 0], [1, 1, 0], [-1, 1, 0]], float)
    F = np.array([[0, 1, 2], [0, 2, 3]])
    vis = plot._visible(P, F, np.array([[0, 0, -1.0], [0, 0, 1.0], [3, 3, -1.0]]), np.array([0, 0, 1.0]), 1e-9)
    assert vis.tolist() == [False, True, True]


def test_planar_object(tmp_path):
    obj = icr.ellipse(2.0, 1.0, 60)
    res = types.SimpleNamespace(regions=[np.arange(0, 6), np.arange(20, 24), np.array([40])],
                                grasp=np.array([2, 21, 40]), conditions={})
    path = tmp_path / "planar.png"
    plot.render_png(obj, res, path, dpi=60, colours=COLOURS[:3])
    img = imread(path)
    assert img.shape[1] == int(1.5 * 4 * 60)
    views = img[: img.shape[0] - int(0.9 * 60)]
    for c in COLOURS[:3]:
        assert colour_pixels(views, c) > 20


def test_bad_inputs(tmp_path, cup):
    with pytest.raises(ValueError, match="unknown view"):
        plot.render_png(cup, {"regions": [[1]], "grasp": [1]}, tmp_path / "x.png", views=("sideways",))
    with pytest.raises(ValueError, match="outside"):
        plot.render_png(cup, {"regions": [[5000]], "grasp": [1]}, tmp_path / "x.png")
    with pytest.raises(ValueError, match="regions"):
        plot.render_png(cup, {"regions": [[1], [2]], "grasp": [1]}, tmp_path / "x.png")


def test_show_needs_plotly_or_makes_figure(cup, cup_result, monkeypatch):
    try:
        import plotly  # noqa: F401
    except ImportError:
        with pytest.raises(ImportError, match="pip install"):
            plot.show(cup, cup_result)
        return
    fig = plot.plotly_figure(cup, cup_result)
    assert len(fig.data) == 1 + 4 + 1
    import sys
    monkeypatch.setitem(sys.modules, "plotly", None)
    monkeypatch.setitem(sys.modules, "plotly.graph_objects", None)
    with pytest.raises(ImportError, match="pip install"):
        plot.show(cup, cup_result)


@pytest.mark.slow
def test_pyplot_untouched(tmp_path):
    """render_png neither imports pyplot nor switches the user's backend (here: svg)."""
    import os
    import subprocess
    import sys
    from pathlib import Path
    code = ("import sys, matplotlib; "
            "from icr_jax import data, plot; o = data.cup(); "
            "plot.render_png(o, {'regions': [[573], [916], [1152], [1551]], 'grasp': list(data.CUP_GRASP)}, "
            f"{str(tmp_path / 'p.png')!r}, views=('iso',), dpi=30); "
            "assert 'matplotlib.pyplot' not in sys.modules, 'pyplot imported'; "
            "assert matplotlib.get_backend() == 'svg', matplotlib.get_backend()")
    env = {**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[2]), "MPLBACKEND": "svg"}
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=300)
    assert p.returncode == 0, p.stderr
    assert (tmp_path / "p.png").read_bytes()[:4] == b"\x89PNG"
