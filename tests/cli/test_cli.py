"""The icr-jax command line: outputs, agreement with compute_icr, exit codes and one-line errors."""
from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import icr_jax as icr
from icr_jax.cli import _main as cli
from icr_jax import data

REPO = Path(__file__).resolve().parents[2]


def run_main(argv, capsys, commands=None):
    """(exit status, stdout, stderr) of cli.main in this process (argparse's SystemExit caught)."""
    try:
        rc = cli.main([str(a) for a in argv], commands=commands)
    except SystemExit as exc:
        rc = exc.code
    out = capsys.readouterr()
    return rc, out.out, out.err


def one_line_error(err: str) -> str:
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1, f"expected one line on stderr, got:\n{err}"
    assert lines[0].startswith("icr-jax: error: "), lines[0]
    assert "Traceback" not in err
    return lines[0]


@pytest.fixture(scope="module")
def cup():
    return data.cup()


@pytest.fixture(scope="module")
def not_force_closure(cup):
    g = [0] + [int(x) for x in cup.neighbors(0)[:3]]  # four neighbouring vertices
    with pytest.raises(icr.NotForceClosureError):
        icr.compute_icr(cup, g)
    return g


def test_compute_cup_writes_json_and_png(tmp_path, capsys, cup):
    out_json = tmp_path / "deep" / "dir" / "cup.json"
    out_png = tmp_path / "pics" / "cup.png"
    rc, out, err = run_main(["compute", "cup", "--json", out_json, "--png", out_png], capsys)
    assert rc == 0, err
    payload = json.loads(out_json.read_text())
    want = icr.compute_icr(cup, data.CUP_GRASP)
    assert payload["regions"] == [r.tolist() for r in want.regions]
    assert payload["num_points"] == int(want.sizes.sum())
    assert payload["conditions"]["origin"] == "mass"
    assert payload["conditions"]["grasp"] == list(data.CUP_GRASP)
    assert {"hull", "kernel", "host", "total"} <= set(payload["timing_s"])
    assert out_png.stat().st_size > 20_000
    assert out_png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    for n, seed in enumerate(data.CUP_GRASP):
        assert f"finger {n + 1}" in out and str(seed) in out
    assert "wrote" in out


@pytest.mark.parametrize("extra, kwargs", [
    pytest.param(["--test", "lp", "--center", "file", "--tws", "sphere", "--radius", "0.002"],
                 dict(test="lp", center=None, tws=icr.SphereTWS(0.002)), marks=pytest.mark.slow),
    (["--contact", "soft", "--mu", "0.5", "--edges", "6", "--mu-t", "0.3", "--explore", "all"],
     dict(contact=icr.SoftFinger(mu=0.5, edges=6, mu_t=0.3), explore="all")),
    (["--mu", "0.8", "--edges", "6", "--no-centre-wrench", "--scale", "0.5"],
     dict(contact=icr.Frictional(mu=0.8, edges=6, centre_wrench=False), tws=icr.InsphereTWS(0.5))),
])
def test_compute_options_match_library(tmp_path, capsys, extra, kwargs):
    grasp = list(data.CUP_GRASP)
    out_json = tmp_path / "r.json"
    rc, out, err = run_main(["compute", "cup", "--grasp", *grasp, "-q", "--json", out_json, *extra], capsys)
    assert rc == 0, err
    assert out == ""  # --quiet
    center = kwargs.pop("center", "mass")
    want = icr.compute_icr(data.cup(center=center), grasp, **kwargs)
    payload = json.loads(out_json.read_text())
    assert payload["regions"] == [r.tolist() for r in want.regions]
    assert payload["conditions"]["contact"] == want.conditions["contact"]
    assert payload["conditions"]["tws"] == want.conditions["tws"]
    assert payload["conditions"]["origin"] == ("file" if center is None else "mass")


def test_compute_on_a_file_draws_a_reproducible_grasp(tmp_path, capsys, cup):
    """Without --grasp a file gets a random force-closure grasp: the same for the same seed, the
    best of K by its smallest region radius, on the grasp candidates, reported in the JSON."""
    path = data.path("cup.obj")
    got = []
    for k, seed in ((1, 3), (1, 3), (1, 4), (3, 3)):
        j = tmp_path / f"d{k}{seed}.json"
        rc, out, err = run_main(["compute", path, "--resolution", "none", "--seed", seed, "--best", k,
                                 "--fingers", 3, "--json", j], capsys)
        assert rc == 0, err
        p = json.loads(j.read_text())
        assert p["status"] == "ok" and len(p["conditions"]["grasp"]) == 3
        assert p["conditions"]["resolution"] is None and p["conditions"]["surface"] is None
        np.testing.assert_allclose(p["points"], cup.file_points()[p["conditions"]["grasp"]])
        assert f"vertex ids {' '.join(map(str, p['conditions']['grasp']))}" in out
        got.append(p["conditions"]["grasp"])
    assert got[0] == got[1] and got[0] != got[2]
    b = icr.best_grasp(cup, n_fingers=3, count=3, seed=3)
    assert got[3] == b.grasp.tolist() and b.scores[b.index] == b.scores.max()
    rc, out, err = run_main(["compute", path, "--grasp", *data.CUP_GRASP, "--points", "0,0,0"], capsys)
    assert rc == 1 and "one way" in one_line_error(err)
    rc, out, err = run_main(["compute", path, "--resolution", "none", "--grasp", *data.CUP_GRASP,
                             "--json", tmp_path / "x.json"], capsys)
    assert rc == 0, err
    assert json.loads((tmp_path / "x.json").read_text())["conditions"]["model"] == "cup.obj"


def test_sweep_worker_writes_and_parallel_need_the_right_mode(tmp_path, capsys):
    rc, out, err = run_main(["sweep", "cup", "--count", "2", "--worker-writes", "--out", tmp_path / "s"], capsys)
    assert rc == 1
    assert "--worker-writes needs --workers or --scheduler" in one_line_error(err)
    assert not (tmp_path / "s").exists()   # refused before the folder is made
    rc, out, err = run_main(["sweep", "cup", "--count", "2", "--parallel", "2", "--workers", "2", "--out",
                             tmp_path / "s"], capsys)
    assert rc == 1
    assert "--parallel is for a sweep in this process" in one_line_error(err)
    assert not (tmp_path / "s").exists()


def test_render_from_json(tmp_path, capsys):
    res_json = tmp_path / "r.json"
    rc, _, err = run_main(["compute", "cup", "-q", "--json", res_json], capsys)
    assert rc == 0, err
    png = tmp_path / "out" / "r.png"
    rc, out, err = run_main(["render", res_json, "--model", "cup", "--png", png, "--views", "iso,top",
                             "--dpi", "60"], capsys)
    assert rc == 0, err
    from matplotlib.image import imread
    img = imread(png)
    assert img.shape[1] == 2 * 4 * 60  # two views of 4 inches at 60 dpi
    assert f"wrote {png}" in out


def test_render_errors(tmp_path, capsys):
    rc, _, err = run_main(["render", tmp_path / "missing.json", "--model", "cup", "--png", tmp_path / "a.png"],
                          capsys)
    assert rc == 1 and "missing.json" in one_line_error(err)
    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    rc, _, err = run_main(["render", bad, "--model", "cup", "--png", tmp_path / "a.png"], capsys)
    assert rc == 1 and "not a JSON result" in one_line_error(err)
    other = tmp_path / "other.json"
    other.write_text(json.dumps({"regions": [[0, 1], [5000]], "conditions": {"grasp": [0, 5000]}}))
    rc, _, err = run_main(["render", other, "--model", "cup", "--png", tmp_path / "a.png"], capsys)
    assert rc == 1 and "outside" in one_line_error(err)


def test_missing_model_file(tmp_path, capsys):
    rc, out, err = run_main(["compute", tmp_path / "nothere.obj", "--grasp", 1, 2, 3, 4,
                             "--json", tmp_path / "x.json"], capsys)
    assert rc == 1
    assert "nothere.obj" in one_line_error(err)
    assert not (tmp_path / "x.json").exists()


@pytest.mark.parametrize("grasp, words", [
    ([1, 2, 3, 99999], "out of range"),
    ([5, 5, 6, 7], "repeated"),
    ([-1, 2, 3, 4], "out of range"),
])
def test_bad_grasp(tmp_path, capsys, grasp, words):
    rc, out, err = run_main(["compute", "cup", "--grasp", *grasp, "--json", tmp_path / "x.json"], capsys)
    assert rc == 1
    assert words in one_line_error(err)


def test_not_force_closure(tmp_path, capsys, not_force_closure):
    rc, out, err = run_main(["compute", "cup", "--grasp", *not_force_closure, "--json", tmp_path / "x.json"],
                            capsys)
    assert rc == 1
    assert "not force closure" in one_line_error(err)


def test_tws_not_contained(tmp_path, capsys):
    rc, out, err = run_main(["compute", "cup", "--tws", "sphere", "--radius", "5", "--json", tmp_path / "x.json"],
                            capsys)
    assert rc == 1
    assert "task wrench space" in one_line_error(err)


@pytest.mark.parametrize("argv", [
    ["compute", "cup", "--jsn", "x.json"],                 # mistyped option
    ["compute", "cup", "--test", "lps"],                   # bad choice
    ["compute", "cup", "--mu", "-0.5"],                    # out of range
    ["compute", "cup", "--mu", "abc"],                     # not a number
    ["compute", "cup", "--edges", "2"],
    ["compute", "cup", "--scale", "1.5"],
    ["compute", "cup", "--grasp", "1", "x"],               # not an id
    ["compute", "cup", "--views", "front,sideways"],
    ["comput", "cup"],                                     # mistyped command
    [],                                                    # no command
    ["render", "r.json", "--png", "x.png"],                # --model missing
])
def test_usage_errors_exit_2(capsys, argv):
    rc, out, err = run_main(argv, capsys)
    assert rc == 2
    assert "usage:" in err and "error:" in err
    assert "Traceback" not in err


def test_help_texts(capsys):
    for argv in (["--help"], ["compute", "--help"], ["render", "--help"]):
        rc, out, err = run_main(argv, capsys)
        assert rc == 0
        assert "usage:" in out
    rc, out, _ = run_main(["compute", "--help"], capsys)
    for opt in ("--grasp", "--center", "--contact", "--mu", "--edges", "--mu-t", "--force", "--no-centre-wrench",
                "--tws", "--radius", "--scale", "--test", "--explore", "--x64", "--json", "--png", "--quiet"):
        assert opt in out, opt
    # every option has a help text (argparse prints nothing after an option without one)
    parser = cli.build_parser()
    sub = next(a for a in parser._actions if a.__class__.__name__ == "_SubParsersAction")
    for name, sp in sub.choices.items():
        for action in sp._actions:
            assert action.help, f"{name} {action.option_strings or action.dest} has no help text"


def test_a_program_adds_its_own_command(capsys):
    calls = []

    def configure(p):
        p.add_argument("--n", type=int, default=3, help="how many")

    def run(args):
        calls.append(args.n)
        print("hello", args.n)
        return 0

    mine = cli.default_commands() + (cli.Command("hello_test", "a test command", configure, run),)
    rc, out, err = run_main(["hello_test", "--n", "5"], capsys, commands=mine)
    assert rc == 0 and calls == [5] and "hello 5" in out
    rc, out, err = run_main(["--help"], capsys, commands=mine)
    assert rc == 0 and "hello_test" in out
    # the default set is icr-jax's own, unchanged by the call above
    assert [c.name for c in cli.default_commands()] == ["compute", "render", "sweep"]
    rc, out, err = run_main(["hello_test"], capsys)
    assert rc == 2 and "invalid choice" in err


@pytest.mark.slow
def test_console_process_exit_codes(tmp_path):
    """The real process: exit 1 with one stderr line and no traceback; exit 2 on usage errors."""
    env = dict(os.environ)
    env["PYTHONPATH"] = str(REPO) + os.pathsep + env.get("PYTHONPATH", "")
    cmd = [sys.executable, "-m", "icr_jax.cli"]
    p = subprocess.run(cmd + ["compute", str(tmp_path / "none.obj"), "--grasp", "1", "2", "3", "4"],
                       capture_output=True, text=True, env=env, timeout=300)
    assert p.returncode == 1, p.stderr
    assert p.stderr.strip().count("\n") == 0 and p.stderr.startswith("icr-jax: error: no such mesh file")
    p = subprocess.run(cmd + ["compute", "cup", "--bogus"], capture_output=True, text=True, env=env, timeout=300)
    assert p.returncode == 2 and "unrecognized arguments: --bogus" in p.stderr


# ----------------------------------------------------------------------------- meshes as users have them

@pytest.fixture(scope="module")
def unreferenced_obj(tmp_path_factory, cup):
    """The cup with two unreferenced vertices in front: file id = object id + 2."""
    P, N, F = cup.file_points(), cup.normals, cup.faces
    lines = ["v 9 9 9", "v 8 8 8"] + ["v %.17g %.17g %.17g" % tuple(p) for p in P]
    lines += ["vn %.17g %.17g %.17g" % tuple(n) for n in N]
    lines += ["f " + " ".join(f"{i + 3}//{i + 1}" for i in f) for f in F]
    p = tmp_path_factory.mktemp("mesh") / "cup_unref.obj"
    p.write_text("\n".join(lines) + "\n")
    return p


@pytest.mark.filterwarnings("ignore::icr_jax.mesh.MeshWarning")
@pytest.mark.parametrize("ids", ["file", "object"])
def test_compute_in_either_numbering(tmp_path, capsys, cup, unreferenced_obj, ids):
    shift = 2 if ids == "file" else 0
    grasp = [g + shift for g in data.CUP_GRASP]
    out_json = tmp_path / "r.json"
    rc, out, err = run_main(["compute", unreferenced_obj, "--resolution", "none", "--grasp", *grasp, "--ids", ids,
                             "--tws", "sphere", "--radius", "1e-4", "--json", out_json], capsys)
    assert rc == 0, err
    payload = json.loads(out_json.read_text())
    want = icr.compute_icr(cup, data.CUP_GRASP, tws=icr.SphereTWS(1e-4))
    assert want.resolved.any()
    # typed ids are read in --ids; everything printed and saved is in object ids, the file's beside them
    assert payload["conditions"]["numbering"] == "object"
    assert payload["regions"] == [r.tolist() for r in want.regions]
    assert payload["conditions"]["grasp"] == list(data.CUP_GRASP)
    assert payload["file_ids"] == {"grasp": [g + 2 for g in data.CUP_GRASP],
                                   "regions": [(r + 2).tolist() for r in want.regions]}
    assert payload["sizes"] == [len(r) for r in payload["regions"]]
    assert payload["resolved"] == want.resolved.tolist()
    n = int(np.argmax(want.resolved))
    np.testing.assert_allclose(payload["areas"][n], want.areas[n])
    np.testing.assert_allclose(payload["radii"][n], want.radii[n])
    for k, r in enumerate(want.regions):   # stdout counts the same vertices as the JSON
        assert f"finger {k + 1}  seed {data.CUP_GRASP[k]:>6}  {len(r):5d} vertices" in out
    # printed in mm (the cup is in metres)
    assert f"area {want.areas[n] * 1e6:.4g} mm^2, radius {want.radii[n] * 1e3:.4g} mm" in out
    if ids == "file":
        assert f"file ids {' '.join(map(str, grasp))}" in out
    # render reads the numbering back
    png = tmp_path / "r.png"
    rc, out, err = run_main(["render", out_json, "--model", unreferenced_obj, "--png", png, "--dpi", 30], capsys)
    assert rc == 0, err and png.exists()


@pytest.mark.filterwarnings("ignore::icr_jax.mesh.MeshWarning")
def test_dropped_file_id_is_a_clear_error(capsys, unreferenced_obj):
    rc, out, err = run_main(["compute", unreferenced_obj, "--ids", "file", "--grasp", 0, 575, 918, 1154], capsys)
    assert rc == 1 and "file vertex id 0 was dropped" in one_line_error(err)   # quoted as typed


def _write_with_file_normals(p, cup):
    """The cup as an OBJ with its (outward) file normals on every corner."""
    P, N, F = cup.file_points(), cup.normals, cup.faces
    lines = ["v %.17g %.17g %.17g" % tuple(x) for x in P] + ["vn %.17g %.17g %.17g" % tuple(-n) for n in N]
    lines += ["f " + " ".join(f"{i + 1}//{i + 1}" for i in f) for f in F]
    p.write_text("\n".join(lines) + "\n")


def test_normals_option(tmp_path, capsys, cup):
    p = tmp_path / "out.obj"
    _write_with_file_normals(p, cup)
    want = icr.compute_icr(cup, data.CUP_GRASP)
    for pol in ("auto", "geometry"):
        j = tmp_path / f"{pol}.json"
        rc, out, err = run_main(["compute", p, "--resolution", "none", "--grasp", *data.CUP_GRASP, "--normals", pol,
                                 "--json", j], capsys)
        assert rc == 0, err
        warned = [ln for ln in err.splitlines() if ln.strip()]
        # a warning is one line, "warning: ...", with no source line
        assert (len(warned) == 1 and warned[0].startswith("warning: out.obj: ")) if pol == "auto" else not warned
        payload = json.loads(j.read_text())
        assert payload["conditions"]["normals"] == pol
        if pol == "auto":
            assert payload["regions"] == [r.tolist() for r in want.regions]


def _nothing():
    import contextlib
    return contextlib.nullcontext()


def test_sweep_loads_with_the_normals_option(tmp_path, capsys, cup):
    # the sweep reads the model as compute does: --normals reaches the loader (and the header)
    p = tmp_path / "cup_vn.obj"
    _write_with_file_normals(p, cup)
    out = tmp_path / "s"
    rc, _, err = run_main(["sweep", p, "--normals", "geometry", "--count", "1", "--quiet", "--out", out], capsys)
    assert rc == 0, err
    header = json.loads((out / "header.json").read_text())
    assert {d["normals"] for d in header["arguments"]["details"]} == {"geometry"}


def test_bundled_cup_takes_the_normals_option(tmp_path, capsys):
    j = tmp_path / "g.json"
    rc, _, err = run_main(["compute", "cup", "--normals", "geometry", "--json", j, "--quiet"], capsys)
    assert rc == 0, err
    assert json.loads(j.read_text())["conditions"]["normals"] == "geometry"
