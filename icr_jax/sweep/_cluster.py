"""Sweep chunks as Dask tasks (``pip install "icr-jax[cluster]"``): ``run_sweep(..., client=...)``.

Every chunk of a sweep is one task.  The object, the conditions and the sweep's arguments go to
each worker once, in a :class:`SweepWorker` plugin (``Client.register_plugin``), which keeps a
:class:`~icr_jax.sweep.ChunkRunner` for the worker's lifetime (its sampling thread pool, and
through JAX its compiled kernels) and turns on JAX's persistent compilation cache there.  A task
draws its chunk's grasps from the header's seed alone and returns the chunk file's bytes; the
driver writes each file atomically as the task finishes, in any order.  With
``run_sweep(..., worker_writes=True)`` the worker writes the chunk file itself, atomically, into
the sweep folder, which must then be shared storage (e.g. a cluster file system) at the same
path on the workers and the driver; only the timing comes back, and the driver checks that the
file is there.

A worker that dies mid-task loses only that task: the scheduler runs it again on another worker
(up to its ``distributed.scheduler.allowed-failures``), and a task that raises is retried
``retries`` times.  The driver writes a chunk once, whoever computed it, so nothing is lost or
duplicated; a killed driver resumes from the chunk files like a one-process sweep.

    >>> from dask.distributed import Client, LocalCluster
    >>> cluster = LocalCluster(n_workers=2, threads_per_worker=1, processes=True)
    >>> sweep.run_sweep(obj, "out/grid", conditions=conds, count=1000, client=Client(cluster))
"""
from __future__ import annotations

import os
from typing import Iterator, Optional

from distributed import Client, LocalCluster, WorkerPlugin, as_completed, get_worker

from icr_jax.sweep._chunks import ChunkRunner
from icr_jax.errors import SweepError
from icr_jax.sweep._files import HEADER, atomic_write, chunk_name, read_json, sweep_id

__all__ = ["SweepWorker", "run_chunks", "local_client", "connect", "plugin_name"]


def plugin_name(sid: str) -> str:
    return f"icr_jax-sweep-{sid[:16]}"


class SweepWorker(WorkerPlugin):
    """Per-worker state of one sweep: loaded once when the plugin is registered (and on every
    worker that joins later), kept between the sweep's tasks, closed at teardown."""

    def __init__(self, obj, conditions, arguments: dict, batch_kwargs: dict, zone_rows=None,
                 cache_dir: Optional[str] = None):
        self.obj, self.conditions, self.arguments = obj, list(conditions), arguments
        self.batch_kwargs, self.zone_rows, self.cache_dir = dict(batch_kwargs), zone_rows, cache_dir
        self.runner = None

    def setup(self, worker) -> None:
        import jax

        from icr_jax.engine._cache import enable_compilation_cache
        enable_compilation_cache(self.cache_dir)
        if self.arguments["dtype"] == "float64":   # this worker process runs the sweep's kernels
            jax.config.update("jax_enable_x64", True)
        if self.batch_kwargs.get("threads") is None:
            # as many Qhull threads as the worker has task threads: the cluster already runs one
            # worker per core, and more threads per worker would only contend for the same cores
            self.batch_kwargs["threads"] = worker.state.nthreads
        self.runner = ChunkRunner(self.obj, self.conditions, self.arguments, self.batch_kwargs, self.zone_rows)

    def teardown(self, worker) -> None:
        if self.runner is not None:
            self.runner.close()
            self.runner = None


def compute_chunk(sid: str, g: int, k: int, out: Optional[str] = None):
    """The task: (g, k, chunk file bytes, timing), on the worker's kept runner of sweep ``sid``;
    with ``out`` (the sweep folder, shared with the driver) the worker writes the chunk file
    there and returns None for the bytes.  A retried task writes the same bytes again."""
    if out is not None:
        _check_shared_folder(out, sid)   # before the work: a folder it cannot reach fails at once
    plugin = get_worker().plugins[plugin_name(sid)]
    blob, timing = plugin.runner.run(g, k)
    if out is None:
        return g, k, blob, timing
    atomic_write(os.path.join(out, chunk_name(g, k)), blob)
    return g, k, None, timing


def _check_shared_folder(out: str, sid: str) -> None:
    """SweepError unless ``out`` (as this worker sees it) holds the header of sweep ``sid``."""
    path = os.path.join(out, HEADER)
    try:
        header = read_json(path)
        same = sweep_id(header["arguments"]) == sid
    except (SweepError, KeyError, TypeError):
        same = False
    if not same:
        raise SweepError(f"worker_writes: this worker cannot read the sweep's header at {path}; the sweep "
                         f"folder must be storage the workers share with the driver, at the same path")


def run_chunks(client: Client, obj, conditions, arguments: dict, batch_kwargs: dict, todo, zone_rows=None,
               retries: int = 2, cache_dir: Optional[str] = None, out: Optional[str] = None) -> Iterator[tuple]:
    """Submit one task per (group, chunk) of ``todo``; yield (g, k, bytes, timing) as they finish
    (bytes None where the workers write the files into ``out`` themselves)."""
    if not todo:
        return
    sid = sweep_id(arguments)
    name = plugin_name(sid)
    client.register_plugin(SweepWorker(obj, conditions, arguments, batch_kwargs, zone_rows, cache_dir), name=name)
    futures = []
    try:
        futures = [client.submit(compute_chunk, sid, g, k, out, key=f"icr_jax-chunk-{sid[:12]}-{g:02d}-{k:06d}",
                                 retries=retries) for g, k in todo]
        for fut in as_completed(futures):
            yield fut.result()
            fut.release()
    finally:
        try:
            client.cancel([f for f in futures if not f.done()])   # the driver stopped early
            client.unregister_worker_plugin(name)
        except Exception:  # pragma: no cover - the cluster may be gone; its workers take the plugin along
            pass


def local_client(n_workers: int):
    """(Client, LocalCluster) of ``n_workers`` single-threaded worker processes, no dashboard."""
    cluster = LocalCluster(n_workers=n_workers, threads_per_worker=1, processes=True, dashboard_address=None)
    return Client(cluster), cluster


def connect(address: str):
    """(Client, None) of the existing cluster whose scheduler is at ``address``."""
    return Client(address), None
