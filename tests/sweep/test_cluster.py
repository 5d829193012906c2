"""Sweeps on Dask (icr_jax.sweep._cluster): the same bytes as one process, and nothing lost when a
worker dies mid-task.

One LocalCluster of 2 single-threaded worker processes for the slow tests; tiny sweeps of the
cup.  The worker plugin's own set-up runs quick, on stand-in workers.
"""
from __future__ import annotations

import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest

distributed = pytest.importorskip("distributed", reason="the cluster extra (pip install 'icr-jax[cluster]')")

import icr_jax as icr  # noqa: E402
from icr_jax import data
from icr_jax.sweep import _driver as sweep
from icr_jax.sweep._files import read_json  # noqa: E402

REPO = Path(__file__).resolve().parents[2]
# the module on one xdist worker (--dist loadgroup), so its module fixtures are built once; the
# tests on the LocalCluster are slow (its start and its workers' compiles take tens of seconds)
pytestmark = pytest.mark.xdist_group("test_cluster")

CONDS = sweep.grid([icr.Frictional(mu=0.5, edges=6)], [icr.InsphereTWS(0.75)], ["primitive", "lp"])
KW = dict(conditions=CONDS, count=8, seed=4, chunk_size=2)


def _result_files(folder: Path) -> dict:
    return {p.name: p.read_bytes() for p in sorted(folder.iterdir())
            if p.is_file() and not p.name.startswith("timing-")}


@pytest.fixture(scope="module")
def one_process(tmp_path_factory):
    out = tmp_path_factory.mktemp("cluster") / "one"
    sweep.run_sweep(data.cup(), out, **KW)
    return out


@pytest.fixture(scope="module")
def client():
    from icr_jax.sweep._cluster import local_client
    os.environ["PYTHONPATH"] = str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", "")
    c, cluster = local_client(2)
    yield c
    c.close()
    cluster.close()


@pytest.mark.slow
def test_two_workers_write_the_same_bytes(one_process, client, tmp_path):
    out = tmp_path / "two"
    s = sweep.run_sweep(data.cup(), out, client=client, **KW)
    assert s["computed_chunks"] == 4
    assert _result_files(out) == _result_files(one_process)
    # the chunks ran on the workers, not in this process
    pids = {int(v) for v in client.run(os.getpid).values()}
    ran = {read_json(str(p))["pid"] for p in out.glob("timing-00-*.json")}
    assert ran <= pids and os.getpid() not in ran


@pytest.mark.slow
def test_a_killed_worker_loses_nothing(one_process, client, tmp_path):
    """SIGKILL the worker that holds a task when the first chunk comes back: the scheduler runs
    its task again elsewhere, and the folder ends exactly as the one-process sweep's."""
    killed = []

    def kill_a_busy_worker(line):
        if killed:
            return
        busy = [w for w, keys in client.processing().items() if keys]
        if busy:
            pid = client.run(os.getpid, workers=[busy[0]])[busy[0]]
            os.kill(pid, signal.SIGKILL)
            killed.append(pid)

    out = tmp_path / "killed"
    kw = dict(KW, count=12)
    sweep.run_sweep(data.cup(), out, client=client, progress=kill_a_busy_worker, **kw)
    assert killed, "no worker was busy when the first chunk came back"
    ref = tmp_path / "ref12"
    sweep.run_sweep(data.cup(), ref, **kw)
    assert _result_files(out) == _result_files(ref)
    assert sweep.load_sweep(out).complete


@pytest.mark.slow
def test_workers_writing_the_files_give_the_same_bytes(one_process, client, tmp_path):
    """worker_writes=True: the workers write the chunk files into the folder (shared storage:
    here the local disk), the driver only checks them and writes the rest."""
    out = tmp_path / "shared"
    s = sweep.run_sweep(data.cup(), out, client=client, worker_writes=True, **KW)
    assert s["computed_chunks"] == 4
    assert _result_files(out) == _result_files(one_process)
    assert not [p for p in out.iterdir() if ".tmp-" in p.name]
    assert len(list(out.glob("timing-00-*.json"))) == 4


def test_worker_writes_needs_a_client_and_parallel_none(tmp_path):
    with pytest.raises(icr.InvalidOptionError, match="worker_writes=True needs client="):
        sweep.run_sweep(data.cup(), tmp_path / "s", worker_writes=True, **KW)
    with pytest.raises(icr.InvalidOptionError, match="parallel= is for a sweep in one process"):
        sweep.run_sweep(data.cup(), tmp_path / "s", client=object(), parallel=2, **KW)
    assert not (tmp_path / "s").exists()


@pytest.mark.slow
def test_cli_workers_2_same_bytes(one_process, tmp_path):
    """``icr-jax sweep ... --workers 2`` (a LocalCluster of its own) against the in-process sweep."""
    out = tmp_path / "cli"
    cmd = [sys.executable, "-m", "icr_jax", "sweep", "cup", "--mu", "0.5", "--edges", "6", "--test", "primitive",
           "lp", "--count", "8", "--seed", "4", "--chunk-size", "2", "--workers", "2", "--out", str(out), "-q"]
    env = dict(os.environ, PYTHONPATH=str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    r = subprocess.run(cmd, cwd=REPO, env=env, capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    assert _result_files(out) == _result_files(one_process)


@pytest.mark.slow
def test_slurm_example_builds_its_job_script():
    """The dask-jobqueue example of docs/sweeps.md: the job script it would submit (no queue here)."""
    jq = pytest.importorskip("dask_jobqueue", reason="dask-jobqueue (in the cluster extra)")
    with jq.SLURMCluster(cores=1, processes=1, memory="4GB", walltime="02:00:00", queue="normal",
                         job_script_prologue=["source ~/venv/bin/activate"],
                         scheduler_options={"dashboard_address": ":0"}) as cluster:
        script = cluster.job_script()
    for line in ("#SBATCH -p normal", "#SBATCH -n 1", "#SBATCH --cpus-per-task=1", "#SBATCH --mem=4G",
                 "#SBATCH -t 02:00:00", "source ~/venv/bin/activate"):
        assert line in script, script
    assert "distributed.cli.dask_worker" in script and "--nthreads 1" in script


class _StandIn:
    """What SweepWorker.setup reads of a Dask worker: its task threads (``state.nthreads``)."""

    def __init__(self, nthreads):
        self.state = type("State", (), {"nthreads": nthreads})()


@pytest.mark.parametrize("given, want", [(None, 3), (2, 2)])
def test_worker_plugin_uses_the_workers_threads(given, want):
    from icr_jax.sweep._cluster import SweepWorker
    obj = data.cup()
    args = sweep.sweep_arguments(obj, CONDS, 8, 4, 4, 2, "float32")
    kw = {} if given is None else {"threads": given}
    plugin = SweepWorker(obj, CONDS, args, kw, zone_rows="chunk")
    plugin.setup(_StandIn(3))
    try:
        assert plugin.runner is not None
        assert plugin.batch_kwargs["threads"] == want          # a user's threads= wins
        assert plugin.runner.batch_kwargs["threads"] == want
        assert kw == ({} if given is None else {"threads": given})   # the caller's dict is untouched
    finally:
        plugin.teardown(_StandIn(3))
    assert plugin.runner is None
