"""Durable sweeps (icr_jax.sweep, ``icr-jax sweep``) and determinism.

* A sweep killed with SIGKILL midway and started again with the same arguments recomputes no
  finished chunk and ends with files byte-identical to an uninterrupted run's.
* Other arguments into the same folder are refused (exit status 1), leaving the folder alone.
* Determinism: the same inputs and seed give byte-identical result files; float32 and float64
  device decisions give the same regions on the shared models.
"""
from __future__ import annotations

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
from icr_jax import data, sweep
from icr_jax.errors import SweepError

REPO = Path(__file__).resolve().parent.parent
ARGS = ["cup", "--count", "12", "--fingers", "4", "--seed", "3", "--chunk-size", "2"]
N_CHUNKS = 6


def _cli(out, *extra):
    return [sys.executable, "-c", "import sys; from icr_jax.cli import main; sys.exit(main())",
            "sweep", *ARGS, "--out", str(out), *extra]


def _env():
    env = dict(os.environ)
    env["PYTHONPATH"] = str(REPO) + os.pathsep + env.get("PYTHONPATH", "")
    env.setdefault("JAX_PLATFORMS", "cpu")
    return env


def _result_files(folder: Path) -> dict:
    """name -> bytes of every file that is part of the result (timing files are not)."""
    return {p.name: p.read_bytes() for p in sorted(folder.iterdir())
            if p.is_file() and not p.name.startswith("timing-")}


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """An uninterrupted CLI sweep (also fills the compilation cache for the runs below)."""
    out = tmp_path_factory.mktemp("sweep") / "ref"
    r = subprocess.run(_cli(out, "-q"), cwd=REPO, env=_env(), capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    return out


def test_uninterrupted_sweep_files(reference):
    files = _result_files(reference)
    assert sorted(files) == ["chunk-%06d.json" % k for k in range(N_CHUNKS)] + ["header.json", "summary.json"]
    assert not [p for p in reference.iterdir() if ".tmp-" in p.name]
    header = json.loads(files["header.json"])
    assert header["arguments"]["count"] == 12 and header["arguments"]["seed"] == 3
    assert header["arguments"]["contact"] == {"kind": "frictional", "mu": 0.5, "edges": 8, "force": 1.0,
                                              "centre_wrench": True}
    assert header["conditions"]["origin"] == "mass"
    # the drawn grasps are random_grasps' for the seed
    cup = data.cup()
    want = icr.random_grasps(cup, icr.Frictional(mu=0.5, edges=8), n_fingers=4, count=12, seed=3)
    assert header["grasps"] == want.tolist()
    # nothing time-dependent inside the result files
    for name, blob in files.items():
        assert b"timing" not in blob and b"seconds" not in blob, name
    summary = json.loads(files["summary.json"])
    res = sweep.load_sweep(reference)
    assert res.complete and res.index.tolist() == list(range(12))
    assert summary["num_grasps"] == 12 and summary["icr_points"]["total"] == int(res.sizes.sum())


@pytest.mark.slow
def test_killed_sweep_resumes_to_identical_files(reference, tmp_path):
    out = tmp_path / "killed"
    proc = subprocess.Popen(_cli(out, "-q"), cwd=REPO, env=_env(), stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE)
    first = out / "chunk-000000.json"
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
    assert 1 <= len(done) < N_CHUNKS, f"the kill came too late to test resuming: {done}"
    before = {name: ((out / name).stat().st_ino, (out / name).stat().st_mtime_ns) for name in done}
    # a half-written temporary file, as a kill during a write leaves behind
    (out / ".chunk-000005.json.tmp-99999").write_bytes(b'{"chunk": 5, "res')

    r = subprocess.run(_cli(out), cwd=REPO, env=_env(), capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    assert "resuming" in r.stdout and f"{len(done)} already done" in r.stdout
    after = {name: ((out / name).stat().st_ino, (out / name).stat().st_mtime_ns) for name in done}
    assert after == before, "finished chunks were rewritten"
    assert _result_files(out) == _result_files(reference)   # byte for byte
    assert not [p for p in out.iterdir() if ".tmp-" in p.name]

    # a third run computes nothing
    r = subprocess.run(_cli(out), cwd=REPO, env=_env(), capture_output=True, text=True, timeout=600)
    assert r.returncode == 0 and f"0 computed now, {N_CHUNKS} already done" in r.stdout
    assert _result_files(out) == _result_files(reference)


@pytest.mark.slow
@pytest.mark.parametrize("extra, field", [(["--seed", "4"], "seed"), (["--mu", "0.6"], "mu"),
                                          (["--chunk-size", "3"], "chunk_size"), (["--test", "lp"], "test")])
def test_other_arguments_are_refused(reference, extra, field):
    before = {p.name: p.read_bytes() for p in reference.iterdir()}
    args = _cli(reference, *extra)
    # a repeated option: argparse keeps the last value
    r = subprocess.run(args, cwd=REPO, env=_env(), capture_output=True, text=True, timeout=600)
    assert r.returncode == 1
    assert "other arguments" in r.stderr and field in r.stderr, r.stderr
    assert {p.name: p.read_bytes() for p in reference.iterdir()} == before


def test_load_sweep_matches_compute_icr_batch(reference):
    res = sweep.load_sweep(reference)
    cup = data.cup()
    b = icr.compute_icr_batch(cup, res.grasps)
    assert res.status.tolist() == b.status.tolist()
    np.testing.assert_array_equal(res.sizes, b.sizes)
    for got, want in zip(res.regions, b.regions):
        assert all(np.array_equal(g, w) for g, w in zip(got, want))
    np.testing.assert_array_equal(res.masks(), b.masks)


def test_load_sweep_partial_and_foreign_files(tmp_path, reference):
    out = tmp_path / "partial"
    out.mkdir()
    for name, blob in _result_files(reference).items():
        if name != "chunk-000002.json":
            (out / name).write_bytes(blob)
    with pytest.raises(SweepError, match="incomplete"):
        sweep.load_sweep(out)
    part = sweep.load_sweep(out, partial=True)
    assert part.missing_chunks == [2] and part.index.tolist() == [0, 1, 2, 3, 6, 7, 8, 9, 10, 11]
    # a chunk file of another sweep is refused by load_sweep, and recomputed by a resumed run
    foreign = json.loads((reference / "chunk-000001.json").read_text())
    (out / "chunk-000002.json").write_text(json.dumps(foreign))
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
    (out / "chunk-000001.json").unlink()
    (out / "chunk-000000.json").write_bytes(b"garbage")        # unreadable: recomputed, not trusted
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
    with pytest.raises(SweepError, match="chunk_size"):
        sweep.run_sweep(cup, tmp_path / "x", count=4, chunk_size=0)
    with pytest.raises(icr.InvalidOptionError):
        sweep.run_sweep(cup, tmp_path / "y", count=4, test="fast")
    (tmp_path / "file").write_text("")
    with pytest.raises(SweepError, match="not a folder"):
        sweep.run_sweep(cup, tmp_path / "file", count=4)


@pytest.mark.slow
def test_host_devices_change_speed_not_files(reference, tmp_path):
    # three XLA CPU devices (whatever the machine's CPUs: XLA makes them anyway) against the
    # reference run with the default (one per CPU here): the same result files byte for byte
    out = tmp_path / "three"
    r = subprocess.run(_cli(out, "--host-devices", "3"), cwd=REPO, env=_env(), capture_output=True, text=True,
                       timeout=600)
    assert r.returncode == 0, r.stderr
    assert "kernels ran on 3 cpu device(s)" in r.stdout, r.stdout
    assert _result_files(out) == _result_files(reference)
    # an XLA_FLAGS device count set by the user is left alone
    env = dict(_env(), XLA_FLAGS="--xla_force_host_platform_device_count=1")
    r = subprocess.run(_cli(tmp_path / "one", "--host-devices", "2"), cwd=REPO, env=env, capture_output=True,
                       text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    assert "kernels ran on 1 cpu device(s)" in r.stdout, r.stdout
    assert _result_files(tmp_path / "one") == _result_files(reference)
    r = subprocess.run(_cli(tmp_path / "bad", "--host-devices", "0"), cwd=REPO, env=_env(), capture_output=True,
                       text=True, timeout=600)
    assert r.returncode == 2 and "--host-devices" in r.stderr


def test_drawn_hulls_are_reused_within_the_memory_budget(tmp_path, monkeypatch):
    """The sweep hands random_grasps' hulls to its batches up to HULL_MEMORY bytes; with the
    budget for about one and a half chunks, the first chunk gets hulls, the rest computes its own,
    and the files are those of a sweep that kept none."""
    import icr_jax.batch as batch
    cup = data.cup()
    seen = []
    real = batch.compute_icr_batch

    def spy(*a, **k):
        seen.append([h is not None for h in k["hulls"]])
        return real(*a, **k)

    monkeypatch.setattr(batch, "compute_icr_batch", spy)
    g, hulls = icr.random_grasps(cup, count=6, seed=7, return_hulls=True)   # the sweep's grasps
    size = [batch._hull_bytes(h) for h in hulls]
    monkeypatch.setattr(sweep, "HULL_MEMORY", size[0] + size[1] + size[2] // 2)
    sweep.run_sweep(cup, tmp_path / "some", count=6, seed=7, chunk_size=2)
    assert seen[0] == [True, True] and seen[-1] == [False, False], seen
    monkeypatch.setattr(sweep, "HULL_MEMORY", 0)
    seen.clear()
    sweep.run_sweep(cup, tmp_path / "none", count=6, seed=7, chunk_size=2)
    assert seen == [[False, False]] * 3
    assert _result_files(tmp_path / "some") == _result_files(tmp_path / "none")
    with pytest.raises(SweepError, match="hulls"):
        sweep.run_sweep(cup, tmp_path / "x", count=2, hulls=hulls[:2])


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


# every (model, test, dtype) is a kernel compile of seconds: the cup gets both tests, the other
# two models one each (tests/test_properties.py compares the dtypes more widely)
@pytest.mark.slow
@pytest.mark.parametrize("model, test", [("cup", "primitive"), ("cup", "lp"), ("Fish_5k", "lp"),
                                         ("sphere", "primitive")])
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
