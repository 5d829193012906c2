"""Durable grid sweeps (icr_jax.sweep, ``icr-jax sweep``) and determinism.

* Conditions with the same contact model share their grasps; chunk k of a contact model draws
  from (sweep seed, contact model, k) alone, so its grasps do not depend on the rest of the grid.
* A sweep killed with SIGKILL midway and started again with the same arguments recomputes no
  finished chunk and ends with files byte-identical to an uninterrupted run's.
* Other arguments, or a folder of the older format, are refused (exit status 1), leaving the
  folder alone.
* random_grasps' certified screen changes no grasp.
* Determinism: the same inputs and seed give byte-identical result files; float32 and float64
  device decisions give the same regions on the shared models.
"""
from __future__ import annotations

import contextlib
import io
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

import icr_jax as icr
from icr_jax.cli import _main as cli
from icr_jax import data
from icr_jax.sweep import _driver as sweep
from icr_jax.errors import SweepError

# the module on one xdist worker (--dist loadgroup), so its module fixtures are built once
pytestmark = pytest.mark.xdist_group("test_sweep")

REPO = Path(__file__).resolve().parents[2]
ARGS = ["cup", "--mu", "0.5", "0.8", "--edges", "6", "--test", "primitive", "lp", "--count", "6",
        "--fingers", "4", "--seed", "3", "--chunk-size", "2", "--progress", "lines"]
CHUNKS = [f"chunk-{g:02d}-{k:06d}.json" for g in range(2) for k in range(3)]


def _argv(out, *extra):
    """icr-jax's arguments for the reference grid swept into ``out``."""
    return ["sweep", *ARGS, "--out", str(out), *extra]


def _cli(out, *extra):
    return [sys.executable, "-c", "import sys; from icr_jax.cli import main; sys.exit(main())", *_argv(out, *extra)]


def _env():
    env = dict(os.environ)
    env["PYTHONPATH"] = str(REPO) + os.pathsep + env.get("PYTHONPATH", "")
    env.setdefault("JAX_PLATFORMS", "cpu")
    return env


def _result_files(folder: Path) -> dict:
    """name -> bytes of every file that is part of the result (timing files are not)."""
    return {p.name: p.read_bytes() for p in sorted(folder.iterdir())
            if p.is_file() and not p.name.startswith("timing-")}


def _conditions():
    return sweep.grid([icr.Frictional(mu=0.5, edges=6), icr.Frictional(mu=0.8, edges=6)],
                      [icr.InsphereTWS(0.75)], ["primitive", "lp"])


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """An uninterrupted CLI sweep (2 contact models x 2 tests, 3 chunks each), run in this
    process (``cli.main``), so that the tests below reuse its compiled kernels; the CLI
    processes of test_killed_sweep_resumes_to_identical_files (one host device per CPU) and
    test_host_devices_change_speed_not_files (3) must write its files byte for byte."""
    out = tmp_path_factory.mktemp("sweep") / "ref"
    err = io.StringIO()
    with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(err):
        # one host device: asking for more here would change this whole test process
        rc = cli.main(_argv(out, "--host-devices", "1", "-q"))
    assert rc == 0, err.getvalue()
    return out


def test_grid_is_the_cartesian_product():
    c = [icr.Frictional(mu=m, edges=L) for L in (6, 8) for m in (0.2, 0.5)]
    g = sweep.grid(c, [icr.InsphereTWS(0.75), icr.SphereTWS(1e-3)], ["primitive", "lp"])
    assert len(g) == 4 * 2 * 2
    assert g[0] == sweep.Condition(c[0], icr.InsphereTWS(0.75), "primitive", "connected")
    assert g[1].test == "lp" and g[2].tws == icr.SphereTWS(1e-3) and g[4].contact == c[1]
    assert len({json.dumps(x.describe(), sort_keys=True) for x in g}) == 16


def test_uninterrupted_sweep_files(reference):
    files = _result_files(reference)
    assert sorted(files) == CHUNKS + ["header.json", "summary.json"]
    assert not [p for p in reference.iterdir() if ".tmp-" in p.name]
    header = json.loads(files["header.json"])
    a = header["arguments"]
    assert header["format"] == sweep.FORMAT == "icr-jax-sweep/2"
    assert a["count"] == 6 and a["seed"] == 3 and "grasps" not in header and "grasps" not in a
    assert [c["contact"]["mu"] for c in a["conditions"]] == [0.5, 0.5, 0.8, 0.8]
    assert [c["test"] for c in a["conditions"]] == ["primitive", "lp"] * 2
    assert a["groups"] == [[0, 1], [2, 3]] and a["details"][0]["origin"] == "mass"
    for name, blob in files.items():   # nothing time-dependent inside the result files
        assert b"timing" not in blob and b"seconds" not in blob, name
    res = sweep.load_sweep(reference)
    assert res.complete and len(res) == 4
    for r in res.results:
        assert r.index.tolist() == list(range(6))
    # both tests of a contact model ran on the same grasps; the two contact models drew others
    assert np.array_equal(res[0].grasps, res[1].grasps) and np.array_equal(res[2].grasps, res[3].grasps)
    assert not np.array_equal(res[0].grasps, res[2].grasps)
    # the LP test's regions contain the primitive test's (Alg. 2 accepts all that Alg. 3 does)
    for pw, lp in zip(res[0].regions, res[1].regions):
        assert all(set(p.tolist()) <= set(q.tolist()) for p, q in zip(pw, lp))
    summary = json.loads(files["summary.json"])
    assert summary["num_grasps"] == 24 and summary["num_chunks"] == 6
    assert [c["icr_points"]["total"] for c in summary["conditions"]] == [int(r.sizes.sum()) for r in res.results]
    assert res.select(test="lp", mu=0.8)[0] is res[3]
    assert [id(r) for r in res.select(test="primitive", contact_kind="frictional")] == [id(res[0]), id(res[2])]
    assert res.select(mu=0.3) == []
    with pytest.raises(icr.InvalidOptionError, match="no condition of this sweep has muu"):
        res.select(muu=0.8)


def test_chunk_grasps_depend_only_on_seed_contact_and_chunk(reference, tmp_path):
    """A sweep of the mu 0.8 model alone draws the same grasps for it as the two-model grid,
    and each chunk's grasps are random_grasps' for the chunk's own seed."""
    cup = data.cup()
    c = icr.Frictional(mu=0.8, edges=6)
    sweep.run_sweep(cup, tmp_path / "alone", conditions=[sweep.Condition(c, icr.InsphereTWS(0.75), "lp")],
                    count=6, seed=3, chunk_size=2)
    alone = sweep.load_sweep(tmp_path / "alone")[0]
    grid = sweep.load_sweep(reference)[3]
    assert np.array_equal(alone.grasps, grid.grasps)
    def strip(records):   # the condition's number differs: 0 alone, 3 in the grid
        return [{k: v for k, v in r.items() if k != "condition"} for r in records]
    assert strip(alone.records) == strip(grid.records)
    for k in range(3):
        p = json.loads((reference / f"chunk-01-{k:06d}.json").read_text())
        want = icr.random_grasps(cup, c, 4, 2, seed=sweep.chunk_seed(3, c, k))
        assert p["grasps"] == want.tolist()
    chunks = [tuple(map(tuple, json.loads((reference / n).read_text())["grasps"])) for n in CHUNKS]
    assert len(set(chunks)) == len(chunks)   # no two chunks drew the same grasps
    assert sweep.chunk_seed(3, c, 0).entropy == 3
    assert sweep.chunk_seed(3, c, 1).generate_state(2).tolist() != sweep.chunk_seed(3, c, 0).generate_state(2).tolist()


def test_chunks_computed_at_once_give_the_same_bytes(reference):
    """run_all computing one chunk at a time and four at once (more than the two it uses by
    default, and more than a group's three chunks) writes the bytes of the reference CLI sweep."""
    cup = data.cup()
    args = sweep.sweep_arguments(cup, _conditions(), count=6, n_fingers=4, seed=3, chunk_size=2, dtype="float32")
    want = {n: (reference / n).read_bytes() for n in CHUNKS}
    for parallel in (1, 4):
        runner = sweep.ChunkRunner(cup, _conditions(), args, {}, zone_rows="chunk", parallel=parallel)
        assert runner.parallel == parallel
        try:
            got = {f"chunk-{g:02d}-{k:06d}.json": blob for g, k, blob, _ in runner.run_all(
                [(g, k) for g in range(2) for k in range(3)])}
        finally:
            runner.close()
        assert got == want, parallel
    with pytest.raises(icr.InvalidOptionError, match="parallel"):
        sweep.ChunkRunner(cup, _conditions(), args, {}, parallel=0)


def test_chunk_arrived_waits_for_a_late_file_then_gives_up(tmp_path):
    """The driver's check of a file a worker wrote: retried (the folder listed between tries)
    until it passes, False once the wait is over."""
    from icr_jax.sweep._files import chunk_arrived
    late = iter([False, False, True])
    assert chunk_arrived(lambda g, k: next(late), str(tmp_path), 0, 0, wait_s=5.0)
    tries = []
    assert not chunk_arrived(lambda g, k: tries.append((g, k)) or False, str(tmp_path), 1, 2, wait_s=0.3)
    assert len(tries) >= 2 and set(tries) == {(1, 2)}


@pytest.mark.parametrize("parallel", [1, 2])
def test_chunks_computed_before_a_failure_are_written(tmp_path, parallel):
    """Four frictionless fingers are never force closure in 3-D, so that group's first draw
    fails; the frictional group's chunks, computed before or beside it, are written first."""
    conds = [sweep.Condition(icr.Frictional(mu=0.5, edges=6), icr.InsphereTWS(0.75), "primitive", "connected"),
             sweep.Condition(icr.Frictionless(), icr.InsphereTWS(0.75), "primitive", "connected")]
    out = tmp_path / "partial"
    with pytest.raises(icr.ICRError, match="force-closure grasps"):
        sweep.run_sweep(data.cup(), out, conditions=conds, count=4, seed=1, chunk_size=2, parallel=parallel)
    assert sorted(p.name for p in out.glob("chunk-*.json")) == ["chunk-00-000000.json", "chunk-00-000001.json"]
    assert not [p for p in out.iterdir() if ".tmp-" in p.name]
    part = sweep.load_sweep(out, partial=True)
    assert not part.complete and part[0].index.tolist() == [0, 1, 2, 3] and len(part[1].index) == 0


@pytest.mark.slow   # three sweep processes
def test_killed_sweep_resumes_to_identical_files(reference, tmp_path):
    out = tmp_path / "killed"
    proc = subprocess.Popen(_cli(out, "-q"), cwd=REPO, env=_env(), stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE)
    first = out / CHUNKS[0]
    t0 = time.monotonic()
    try:
        while not first.exists():
            if proc.poll() is not None:
                pytest.fail(f"the sweep ended before its first chunk: {proc.stderr.read().decode()}")
            if time.monotonic() - t0 > 300:
                pytest.fail("no chunk file after 300 s")
            time.sleep(0.002)
        proc.send_signal(signal.SIGKILL)
    finally:
        proc.wait(timeout=60)
        proc.stderr.close()
    assert proc.returncode == -signal.SIGKILL
    done = sorted(p.name for p in out.glob("chunk-*.json"))
    assert 1 <= len(done) < len(CHUNKS), f"the kill came too late to test resuming: {done}"
    before = {name: ((out / name).stat().st_ino, (out / name).stat().st_mtime_ns) for name in done}
    # a half-written temporary file, as a kill during a write leaves behind
    (out / f".{CHUNKS[-1]}.tmp-99999").write_bytes(b'{"chunk": 2, "res')

    r = subprocess.run(_cli(out), cwd=REPO, env=_env(), capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    assert "resuming" in r.stdout and f"{len(done)} already done" in r.stdout
    after = {name: ((out / name).stat().st_ino, (out / name).stat().st_mtime_ns) for name in done}
    assert after == before, "finished chunks were rewritten"
    assert _result_files(out) == _result_files(reference)   # byte for byte
    assert not [p for p in out.iterdir() if ".tmp-" in p.name]

    # a third run computes nothing
    r = subprocess.run(_cli(out), cwd=REPO, env=_env(), capture_output=True, text=True, timeout=600)
    assert r.returncode == 0 and f"0 computed now, {len(CHUNKS)} already done" in r.stdout
    assert _result_files(out) == _result_files(reference)


@pytest.mark.slow   # a sweep process
def test_other_arguments_are_refused(reference):
    """The CLI refuses a folder of other arguments (exit status 1, naming the difference); the
    refusal itself, for the other arguments, is run_sweep's (next test)."""
    before = {p.name: p.read_bytes() for p in reference.iterdir()}
    # a repeated option: argparse keeps the last value
    r = subprocess.run(_cli(reference, "--seed", "4"), cwd=REPO, env=_env(), capture_output=True, text=True,
                       timeout=600)
    assert r.returncode == 1
    assert "other arguments" in r.stderr and "seed: 3 there, 4 now" in r.stderr, r.stderr
    assert {p.name: p.read_bytes() for p in reference.iterdir()} == before


@pytest.mark.parametrize("change, fields", [(dict(mu=(0.5, 0.6)), ["conditions", "details"]),
                                            (dict(chunk_size=3), ["chunk_size"]),
                                            (dict(test=["lp"]), ["conditions", "details", "groups"])])
def test_other_arguments_are_refused_by_run_sweep(reference, change, fields):
    """The CLI sweep's folder, resumed in process with one argument changed (the run_sweep call
    the CLI makes for ARGS, else): refused, naming that argument's differences alone, the folder
    left alone (the CLI's own refusal is checked above)."""
    change = dict(change)
    mus, tests = change.pop("mu", (0.5, 0.8)), change.pop("test", ["primitive", "lp"])
    conditions = sweep.grid([icr.Frictional(mu=m, edges=6) for m in mus], [icr.InsphereTWS(0.75)], tests)
    kw = dict(dict(conditions=conditions, count=6, seed=3, chunk_size=2), **change)
    before = {p.name: p.read_bytes() for p in reference.iterdir()}
    with pytest.raises(SweepError, match="other arguments") as exc:
        sweep.run_sweep(data.cup(), reference, **kw)
    named = [d.split(":")[0] for d in str(exc.value).split("Differences: ")[1].split("; ")]
    assert named == fields, str(exc.value)[:2000]
    assert {p.name: p.read_bytes() for p in reference.iterdir()} == before


def test_old_format_folder_is_refused(tmp_path):
    out = tmp_path / "old"
    out.mkdir()
    header = {"format": "icr-jax-sweep/1", "arguments": {"count": 2}, "grasps": [[1, 2, 3, 4], [5, 6, 7, 8]]}
    (out / "header.json").write_text(json.dumps(header))
    (out / ".chunk-00-000000.json.tmp-1-abc").write_text("")   # as if its run were still going
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    with pytest.raises(SweepError, match="older format icr-jax-sweep/1.*new folder"):
        sweep.run_sweep(data.cup(), out, count=2, chunk_size=2)
    with pytest.raises(SweepError, match="older format icr-jax-sweep/1.*cannot read"):
        sweep.load_sweep(out)
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before


def _tree(folder: Path) -> dict:
    return {p.name: p.read_bytes() for p in folder.iterdir()} if folder.exists() else None


@pytest.mark.parametrize("kw, cls, needle", [
    (dict(n_fingers=10 ** 6), icr.InvalidOptionError, "n_fingers"),
    (dict(lane=4), icr.InvalidOptionError, "lane"),                  # a misspelt Method field
    (dict(batch_size=0), icr.InvalidOptionError, "batch_size"),
    (dict(threads=0), icr.InvalidOptionError, "threads"),
    (dict(zone_rows="big"), icr.InvalidOptionError, "zone_rows"),
    (dict(parallel=0), icr.InvalidOptionError, "parallel"),
    (dict(conditions=5), icr.InvalidOptionError, "conditions"),
])
def test_refused_arguments_leave_no_folder(tmp_path, kw, cls, needle):
    """Every argument is checked before the folder and its header are made, so that a corrected
    call is not refused as 'other arguments' by the header of the failed one."""
    out = tmp_path / "s"
    with pytest.raises(cls, match=needle):
        sweep.run_sweep(data.cup(), out, **dict(dict(count=2, chunk_size=2), **kw))
    assert not out.exists()


def test_folders_that_are_not_this_sweeps_are_refused_untouched(tmp_path):
    cup = data.cup()
    stray = tmp_path / "stray"          # chunk files without a header: another sweep's, or damaged
    stray.mkdir()
    (stray / "chunk-00-000000.json").write_text("{}")
    (stray / ".chunk-00-000001.json.tmp-1-abc").write_text("")
    before = _tree(stray)
    with pytest.raises(SweepError, match="chunk files .* but no header.json"):
        sweep.run_sweep(cup, stray, count=2, chunk_size=2)
    assert _tree(stray) == before
    for arguments, needle in ((5, "lack count"), ({"count": 2}, "lack chunk_size"),
                              (dict(count=2, chunk_size=2, fingers=4, num_vertices=9, conditions=[], groups=5),
                               "groups do not name"),
                              (dict(count=2, chunk_size=2, fingers=4, num_vertices=9, conditions=[{}, {}],
                                    groups=[[0]]), "groups do not name"),    # condition 1 in no group
                              (dict(count=2.0, chunk_size=2, fingers=4, num_vertices=9, conditions=[], groups=[]),
                               "counts are not integers")):
        bad = tmp_path / f"bad{len(str(arguments))}"
        bad.mkdir()
        (bad / "header.json").write_text(json.dumps({"format": sweep.FORMAT, "arguments": arguments}))
        before = _tree(bad)
        for call in (lambda: sweep.run_sweep(cup, bad, count=2, chunk_size=2), lambda: sweep.load_sweep(bad)):
            with pytest.raises(SweepError, match=f"damaged.*{needle}"):
                call()
        assert _tree(bad) == before
    with pytest.raises(icr.InvalidOptionError, match="path"):
        sweep.run_sweep(cup, None, count=2)
    with pytest.raises(icr.InvalidOptionError, match="path"):
        sweep.load_sweep(None)


@pytest.mark.parametrize("damage, needle", [
    (lambda p: p["results"][0].pop("sizes"), "lacks sizes"),
    (lambda p: p["results"][1].update(status="bogus"), "unknown status 'bogus'"),
    (lambda p: p["results"][0].update(sizes=[s + 1 for s in p["results"][0]["sizes"]]), "do not agree"),
    (lambda p: p["grasps"][0].pop(), "not 4 vertex ids"),
    (lambda p: p["grasps"][1].__setitem__(0, 10 ** 6), "not 4 vertex ids"),
    (lambda p: p["results"][0].pop("insphere_radius"), "lacks insphere_radius"),
    (lambda p: p["results"][2].pop("qhull_options"), "lacks qhull_options"),
    (lambda p: p["results"][0].update(status=["ok"]), r"unknown status \['ok'\]"),
    (lambda p: p["results"][0]["regions"][0].append(True), "do not agree"),
])
def test_damaged_chunks_are_named_by_load_sweep_and_recomputed(reference, tmp_path, damage, needle):
    out = tmp_path / "damaged"
    out.mkdir()
    files = _result_files(reference)
    for name, blob in files.items():
        (out / name).write_bytes(blob)
    p = json.loads(files[CHUNKS[1]])
    damage(p)
    (out / CHUNKS[1]).write_text(json.dumps(p))
    with pytest.raises(SweepError, match=f"{CHUNKS[1]} does not belong.*{needle}"):
        sweep.load_sweep(out)
    s = sweep.run_sweep(data.cup(), out, conditions=_conditions(), count=6, seed=3, chunk_size=2)
    assert s["computed_chunks"] == 1 and _result_files(out) == files


def test_load_sweep_matches_compute_icr_batch(reference):
    """Every condition's regions are compute_icr_batch's on its grasps (computed alone, with
    their own hulls and zones)."""
    res = sweep.load_sweep(reference)
    cup = data.cup()
    for c, r in zip(_conditions(), res.results):
        b = icr.compute_icr_batch(cup, r.grasps, contact=c.contact, tws=c.tws, test=c.test)
        assert r.status.tolist() == b.status.tolist()
        np.testing.assert_array_equal(r.sizes, b.sizes)
        np.testing.assert_array_equal(r.masks(), b.masks)
        np.testing.assert_array_equal(r.insphere_radius, b.insphere_radius)


@pytest.mark.slow
def test_load_sweep_partial_and_foreign_files(tmp_path, reference):
    out = tmp_path / "partial"
    out.mkdir()
    for name, blob in _result_files(reference).items():
        if name != CHUNKS[1]:
            (out / name).write_bytes(blob)
    with pytest.raises(SweepError, match="incomplete"):
        sweep.load_sweep(out)
    part = sweep.load_sweep(out, partial=True)
    assert part.missing_chunks == [(0, 1)]
    assert part[0].index.tolist() == [0, 1, 4, 5] and part[2].index.tolist() == list(range(6))
    # a chunk file of another chunk is refused by load_sweep, and recomputed by a resumed run
    foreign = json.loads((reference / CHUNKS[0]).read_text())
    (out / CHUNKS[1]).write_text(json.dumps(foreign))
    with pytest.raises(SweepError, match="does not belong"):
        sweep.load_sweep(out)
    with pytest.raises(SweepError, match="no sweep"):
        sweep.load_sweep(tmp_path)
    (tmp_path / "junk").mkdir()
    (tmp_path / "junk" / "header.json").write_text("{not json")
    with pytest.raises(SweepError, match="cannot read"):
        sweep.load_sweep(tmp_path / "junk")


def test_run_sweep_api_resumes_and_checks(tmp_path):
    """In-process API: resume after a lost chunk, refuse other arguments, bad arguments."""
    cup = data.cup()
    out = tmp_path / "api"
    s1 = sweep.run_sweep(cup, out, count=4, seed=5, chunk_size=2)
    assert s1["computed_chunks"] == 2 and s1["num_grasps"] == 4
    files = _result_files(out)
    (out / "chunk-00-000001.json").unlink()
    (out / "chunk-00-000000.json").write_bytes(b"garbage")        # unreadable: recomputed, not trusted
    s2 = sweep.run_sweep(cup, out, count=4, seed=5, chunk_size=2)
    assert s2["computed_chunks"] == 2 and _result_files(out) == files
    with pytest.raises(SweepError, match="count: 4 there, 5 now"):
        sweep.run_sweep(cup, out, count=5, seed=5, chunk_size=2)
    with pytest.raises(SweepError, match="tws"):
        sweep.run_sweep(cup, out, count=4, seed=5, chunk_size=2, tws=icr.SphereTWS(1e-3))
    other = icr.load_object(data.path(), center=None)          # another torque origin: another object
    with pytest.raises(SweepError, match="object_sha256"):
        sweep.run_sweep(other, out, count=4, seed=5, chunk_size=2)
    assert _result_files(out) == files
    with pytest.raises(icr.InvalidOptionError, match="chunk_size"):
        sweep.run_sweep(cup, tmp_path / "x", count=4, chunk_size=0)
    with pytest.raises(icr.InvalidOptionError):
        sweep.run_sweep(cup, tmp_path / "y", count=4, test="fast")
    with pytest.raises(icr.InvalidOptionError, match="not both"):
        sweep.run_sweep(cup, tmp_path / "z", conditions=_conditions(), count=4, test="lp")
    with pytest.raises(icr.InvalidOptionError, match="sweep.Condition"):
        sweep.run_sweep(cup, tmp_path / "z", conditions=[("frictional", "lp")], count=4)
    with pytest.raises(icr.InvalidOptionError, match="hulls"):
        sweep.run_sweep(cup, tmp_path / "z", count=2, hulls=[None, None])
    (tmp_path / "file").write_text("")
    with pytest.raises(SweepError, match="not a folder"):
        sweep.run_sweep(cup, tmp_path / "file", count=4)


@pytest.mark.slow   # two sweep processes
def test_host_devices_change_speed_not_files(reference, tmp_path):
    # three XLA CPU devices (whatever the machine's CPUs: XLA makes them anyway) against the
    # reference run on one: the same result files byte for byte
    out = tmp_path / "three"
    r = subprocess.run(_cli(out, "--host-devices", "3", "-q"), cwd=REPO, env=_env(), capture_output=True,
                       text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    assert _result_files(out) == _result_files(reference)
    r = subprocess.run(_cli(tmp_path / "bad", "--host-devices", "0"), cwd=REPO, env=_env(), capture_output=True,
                       text=True, timeout=600)
    assert r.returncode == 2 and "--host-devices" in r.stderr


@pytest.mark.parametrize("mu", [0.2, 0.5])
def test_screen_changes_no_grasp(mu):
    """random_grasps with and without the certified separation screen: the same grasps and
    hulls for the same random stream (Qhull alone decides every candidate without it)."""
    cup = data.cup()
    c = icr.Frictional(mu=mu, edges=6)
    seed = np.random.SeedSequence(9, spawn_key=(1, 2))
    g1, h1 = icr.random_grasps(cup, c, 4, 8, seed=seed, return_hulls=True)
    g2, h2 = icr.random_grasps(cup, c, 4, 8, seed=seed, return_hulls=True, screen=False, threads=1)
    assert np.array_equal(g1, g2)
    assert [h.insphere_radius for h in h1] == [h.insphere_radius for h in h2]
    # and the screen is not idle: most candidates it sees are not force closure, it proves many
    from icr_jax.grasp._gws import separated_from_origin
    from icr_jax.grasp._wrenches import wrench_table
    W = wrench_table(cup, c)
    cands = np.stack([np.random.default_rng(0).choice(cup.num_points, 4, replace=False) for _ in range(200)])
    assert separated_from_origin(W[cands].reshape(200, -1, W.shape[2])).sum() > 50


# ----------------------------------------------------------------------------- determinism

@pytest.mark.slow
def test_same_inputs_same_bytes(tmp_path):
    cup = data.cup()
    a = sweep.run_sweep(cup, tmp_path / "a", count=3, seed=11, chunk_size=3, test="lp")
    b = sweep.run_sweep(data.cup(), tmp_path / "b", count=3, seed=11, chunk_size=3, test="lp")
    assert a == b
    assert _result_files(tmp_path / "a") == _result_files(tmp_path / "b")
    g1 = icr.random_grasps(cup, count=5, seed=11)
    assert np.array_equal(g1, icr.random_grasps(cup, count=5, seed=11))
    assert not np.array_equal(g1, icr.random_grasps(cup, count=5, seed=12))
    r1, r2 = (icr.compute_icr(cup, g1[0]).to_json() for _ in range(2))
    r1.pop("timing_s"), r2.pop("timing_s")
    assert json.dumps(r1, sort_keys=True) == json.dumps(r2, sort_keys=True)


# every (model, test, dtype) is a kernel compile of seconds: the cup gets both tests, the sphere
# the primitive one; tests/test_properties.py compares the dtypes more widely, the Fish's LP
# test among them (test_device_float64_matches_float32: the same model, test and 7 columns)
@pytest.mark.slow
@pytest.mark.parametrize("model, test", [("cup", "primitive"), ("cup", "lp"), ("sphere", "primitive")])
def test_float32_and_float64_give_the_same_regions(model, test, shared):
    """dtype=None decides in float32 (near-zero values re-decided in float64 on the host);
    dtype="float64" runs the device in float64: the regions must be identical."""
    obj = icr.load_object(shared / "models" / f"{model}.obj", center=None)
    contact = icr.Frictional(mu=0.5, edges=6)
    grasps = icr.random_grasps(obj, contact, n_fingers=4, count=3, seed=7)
    r32 = icr.compute_icr_batch(obj, grasps, contact=contact, test=test)
    r64 = icr.compute_icr_batch(obj, grasps, contact=contact, test=test, dtype="float64")
    assert r32.conditions["dtype"] == "float32" and r64.conditions["dtype"] == "float64"
    assert r32.status.tolist() == r64.status.tolist() == [0, 0, 0]
    np.testing.assert_array_equal(r32.masks, r64.masks, err_msg=f"{model} {test}")
    assert r32.sizes.min() >= 1


@pytest.mark.slow   # three kernel shapes to compile
def test_kernel_shapes_change_no_byte(tmp_path):
    """The zone capacity of the kernels (``zone_rows``: buckets, the chunk ladder, a fixed value)
    changes how the float32 values near zero fall, so which vertices the host re-decides, but
    no byte of the result files: those counters go to the timing files."""
    cup = data.cup()
    kw = dict(conditions=sweep.grid([icr.Frictional(mu=0.5, edges=6)], [icr.InsphereTWS(0.75)], ["lp"]),
              count=4, seed=2, chunk_size=2)
    for name, rows in (("buckets", None), ("ladder", "chunk"), ("wide", 512)):
        sweep.run_sweep(cup, tmp_path / name, zone_rows=rows, **kw)
    ref = _result_files(tmp_path / "buckets")
    assert _result_files(tmp_path / "ladder") == ref and _result_files(tmp_path / "wide") == ref
    t = json.loads((tmp_path / "wide" / "timing-00-000000.json").read_text())
    assert {"host_decisions", "lp_solves"} <= set(t["regions"][0])


def test_discrete_tws_of_the_same_size_are_told_apart():
    E = np.vstack([np.eye(6), -np.eye(6)])
    small, large = icr.DiscreteTWS(1e-4 * E), icr.DiscreteTWS(5e-2 * E)
    assert small.describe() != large.describe() and small.describe() == icr.DiscreteTWS(1e-4 * E).describe()
    cup, c = data.cup(), icr.Frictional(mu=0.5, edges=6)
    a = sweep.sweep_arguments(cup, [sweep.Condition(c, small, "primitive", "connected")], 2, 4, 0, 2, "float32")
    b = sweep.sweep_arguments(cup, [sweep.Condition(c, large, "primitive", "connected")], 2, 4, 0, 2, "float32")
    assert sweep.sweep_id(a) != sweep.sweep_id(b)   # so a folder of one refuses the other


@pytest.mark.slow   # a sweep
def test_grid_of_discrete_tws_of_the_same_size(tmp_path):
    """Two discrete TWS with as many wrenches, on the same grasps: each condition gets its own
    zones and compute_icr_batch's regions."""
    E = np.vstack([np.eye(6), -np.eye(6)])
    cup, c = data.cup(), icr.Frictional(mu=0.5, edges=6)
    tws = [icr.DiscreteTWS(1e-4 * E), icr.DiscreteTWS(3e-3 * E)]
    sweep.run_sweep(cup, tmp_path / "d", conditions=sweep.grid([c], tws, ["primitive"]), count=4, seed=1,
                    chunk_size=4)
    res = sweep.load_sweep(tmp_path / "d")
    for t, r in zip(tws, res.results):
        b = icr.compute_icr_batch(cup, r.grasps, contact=c, tws=t)
        assert r.status.tolist() == b.status.tolist()
        np.testing.assert_array_equal(r.masks(), b.masks)
    assert not np.array_equal(res[0].sizes, res[1].sizes)   # the two TWS do give other regions


def test_select_on_conditions_with_different_fields():
    # a field that only some contact models have matches those only; kind= is ambiguous
    import types
    conds = sweep.grid([icr.Frictionless(), icr.Frictional(0.5, 6), icr.SoftFinger(mu=0.5, edges=6, mu_t=0.2)],
                       [icr.InsphereTWS(0.75)], ["primitive"])
    res = sweep.SweepResults({}, [types.SimpleNamespace(condition=c.describe()) for c in conds], [])
    assert [r.condition["contact"]["kind"] for r in res.select(mu=0.5)] == ["frictional", "soft_finger"]
    assert [r.condition["contact"]["kind"] for r in res.select(mu_t=0.2)] == ["soft_finger"]
    assert [r.condition["contact"]["kind"] for r in res.select(contact_kind="frictionless", scale=0.75)] == \
        ["frictionless"]
    with pytest.raises(icr.InvalidOptionError, match="contact_kind= or tws_kind="):
        res.select(kind="frictional")
