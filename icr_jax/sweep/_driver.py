"""Durable sweeps: a grid of conditions over random grasps of one object, in independent chunks.

A sweep is a list of :class:`Condition` records (contact model, TWS, test, explore; :func:`grid`
builds a Cartesian product).  Conditions with the same contact model share their grasps: each
such *group* draws ``count`` random force-closure grasps, in chunks of ``chunk_size``, and every
condition of the group is computed on them, the hulls once per grasp (and the zones once where
the TWS is the same too).  Chunk k of group g draws its grasps from
``SeedSequence(seed, spawn_key=(contact key, k))`` (:func:`chunk_seed`), so any process can
compute any chunk from the header alone, in any order: one process, or many workers
(``client=``, :mod:`icr_jax.sweep._cluster`).  The folder holds:

* ``header.json``: the arguments (model fingerprint, conditions, count, fingers, seed, chunk
  size, dtype); no grasps.  Written once, atomically.  A later run into the same folder with
  other arguments is refused (:class:`~icr_jax.errors.SweepError`); with the same ones it resumes.
* ``chunk-GG-KKKKKK.json``: group GG's chunk KKKKKK: its grasps and one record per (condition,
  grasp), each file written to a temporary name, fsync'ed and renamed into place, so it exists
  whole or not at all.  A resumed sweep computes only the chunks without a file.
* ``summary.json``: counts and region sizes per condition, written at the end.
* ``timing-*.json``: seconds spent (not part of the result).

Every file but the timing files is a function of the arguments alone (keys sorted, floats as
Python's shortest round-trip ``repr``), so a sweep gives byte-identical files whether it ran in
one process, on any number of workers, or was killed and resumed.

    >>> from icr_jax import data, sweep, Frictional, InsphereTWS
    >>> conds = sweep.grid(contact=[Frictional(0.5, 8)], tws=[InsphereTWS(0.75)], test=["primitive", "lp"])
    >>> sweep.run_sweep(data.cup(), "out/sweep", conditions=conds, count=100, chunk_size=25)
    >>> res = sweep.load_sweep("out/sweep")
    >>> res.select(test="lp")[0].sizes.shape
    (100, 4)
"""
from __future__ import annotations

import os
import time
from typing import Callable, Optional, Sequence


from icr_jax.errors import InvalidMeshError, InvalidOptionError, SweepError, check_int
from icr_jax.mesh._object import GraspObject
from icr_jax.engine._method import Method
from icr_jax.sweep._files import (FORMAT, SUMMARY, SweepResult, SweepResults, atomic_write, canonical_json,
                          check_chunk, chunk_arrived, chunk_name, folder_path, load_sweep, object_fingerprint,
                          open_folder, summary_of, sweep_id, write_timing)
from icr_jax.sweep._chunks import ChunkRunner, Condition, chunk_seed, grid, sweep_arguments

__all__ = ["run_sweep", "load_sweep", "Condition", "grid", "chunk_seed", "ChunkRunner", "SweepResult",
           "SweepResults", "sweep_arguments", "FORMAT", "object_fingerprint"]


# ----------------------------------------------------------------------------- the sweep

def _conditions(obj, conditions, contact, tws, test, explore) -> list:
    from icr_jax.grasp._prepare import check_options, default_contact, default_tws
    if conditions is None:
        conditions = [Condition(default_contact() if contact is None else contact,
                                default_tws() if tws is None else tws, test, explore)]
    elif contact is not None or tws is not None or test != "primitive" or explore != "connected":
        raise InvalidOptionError("give conditions= or contact/tws/test/explore, not both")
    try:
        conditions = list(conditions)
    except TypeError:
        raise InvalidOptionError(f"conditions must be a sequence of sweep.Condition (see sweep.grid), "
                                 f"got {type(conditions).__name__}") from None
    if not conditions:
        raise InvalidOptionError("a sweep needs at least one condition")
    for i, c in enumerate(conditions):
        if not isinstance(c, Condition):
            raise InvalidOptionError(f"conditions[{i}] must be a sweep.Condition, got {type(c).__name__}")
        check_options(c.contact, c.tws, c.test, c.explore, obj)
    return conditions


def run_sweep(obj: GraspObject, out, conditions: Optional[Sequence[Condition]] = None, count: int = 1,
              n_fingers: int = 4, seed: int = 0, contact=None, tws=None, test: str = "primitive",
              explore: str = "connected", chunk_size: int = 64, dtype=None,
              progress: Optional[Callable[[str], None]] = None, bar: bool = False, client=None,
              worker_writes: bool = False, parallel: Optional[int] = None, zone_rows="chunk",
              **batch_kwargs) -> dict:
    """Run (or resume) a sweep into the folder ``out``; returns the summary.

    Args:
      obj: the object.  conditions: Condition records (:func:`grid`); or, instead, one condition
        from ``contact``, ``tws``, ``test``, ``explore`` (as :func:`icr_jax.compute_icr_batch`).
      count: grasps per contact model.  n_fingers: fingers per grasp.  seed: the sweep's seed.
      chunk_size: grasps per chunk file (one task).  dtype: device dtype (float32 default).
      progress: called with one line per chunk (e.g. ``print``).  bar: a tqdm progress bar.
      client: a ``dask.distributed.Client``: chunks become tasks on its workers
        (:mod:`icr_jax.sweep._cluster`); the files are the same as without.
      parallel: in one process, chunks computed at once (``ChunkRunner.run_all``; default 2
        where there are two host threads, else 1); speed only.  Above 1 the chunks share the
        cores, so a timing file's seconds include the others' share, and a kernel compile in
        one chunk counts as compile time in every chunk whose call it held up: use 1 for
        per-chunk timings.
      worker_writes: with ``client``, the workers write the chunk files into ``out`` themselves
        (atomically, as the driver would), so ``out`` must be storage they share with this
        process, at the same path; the driver checks each file and writes the timing files.
      zone_rows: the kernels' zone capacity (:func:`compute_regions`; default "chunk"); speed only.
      batch_kwargs: ``compute_icr_batch``'s implementation keywords: ``method=``, ``engines=``
        and the :class:`icr_jax.Method` fields (``threads``, ``lanes``, ...); they change speed,
        not results, and are not part of the sweep's identity (anything else is refused).
    Raises:
      SweepError: ``out`` holds a sweep with other arguments or of an older format, or files it
        cannot read.
      InvalidOptionError: bad sweep arguments (counts, conditions, keywords that contradict).
      ICRError: bad conditions (contact model, TWS, options), or too few force-closure grasps.
    """
    if not isinstance(obj, GraspObject):
        raise InvalidMeshError(f"a sweep needs a GraspObject (icr.load_object), got {type(obj).__name__}")
    conditions = _conditions(obj, conditions, contact, tws, test, explore)
    _check_modes(batch_kwargs, client, worker_writes, parallel, zone_rows)
    args = _checked_arguments(obj, conditions, count, n_fingers, seed, chunk_size, dtype)
    say = progress or (lambda line: None)
    out = folder_path(out)
    open_folder(out, args, say)   # after every check: a refused call leaves no header behind

    sid = sweep_id(args)
    n_chunks = -(-args["count"] // args["chunk_size"])
    tasks = [(g, k) for g in range(len(args["groups"])) for k in range(n_chunks)]
    todo = [t for t in tasks if not check_chunk(out, args, sid, *t)]
    t_all = time.perf_counter()
    _compute_chunks(out, obj, conditions, args, batch_kwargs, todo, len(tasks), say, bar, client, zone_rows,
                    worker_writes, parallel)
    summary = summary_of(load_sweep(out), n_chunks)
    atomic_write(os.path.join(out, SUMMARY), canonical_json(summary, pretty=True).encode())
    done = len(todo)
    write_timing(out, "summary", {"computed_chunks": done, "skipped_chunks": len(tasks) - done,
                                  "seconds": time.perf_counter() - t_all,
                                  "workers": None if client is None else len(client.scheduler_info()["workers"])})
    return dict(summary, computed_chunks=done, skipped_chunks=len(tasks) - done)


def _check_modes(batch_kwargs: dict, client, worker_writes: bool, parallel, zone_rows) -> None:
    """InvalidOptionError for run_sweep keywords that are unknown, out of range, or contradict
    each other or the sweep."""
    for k in ("hulls", "prepared"):
        if k in batch_kwargs:
            raise InvalidOptionError(f"run_sweep draws its own grasps and computes their hulls; {k}= cannot be given")
    # the rest are Method fields: Method.of refuses any other name, and bad values
    Method.of(batch_kwargs.get("method"),
              **{k: v for k, v in batch_kwargs.items() if k not in ("method", "engines")})
    if zone_rows not in (None, "chunk"):
        check_int("zone_rows", zone_rows, 1, hint=', "chunk" or None')
    if parallel is not None:
        check_int("parallel", parallel, 1)
    if worker_writes and client is None:
        raise InvalidOptionError("worker_writes=True needs client= (Dask workers that write the chunk files)")
    if parallel is not None and client is not None:
        raise InvalidOptionError("parallel= is for a sweep in one process; with client=, the workers run one chunk a task")


def _checked_arguments(obj, conditions, count, n_fingers, seed, chunk_size, dtype) -> dict:
    """The sweep's arguments record (:func:`sweep_arguments`) after checking the integers."""
    from icr_jax.kernels._tables import float_dtype

    count = check_int("count", count, 1)
    n_fingers = check_int("n_fingers", n_fingers, 1, obj.num_points)
    seed = check_int("seed", seed, 0)
    chunk_size = check_int("chunk_size", chunk_size, 1)
    return sweep_arguments(obj, conditions, count, n_fingers, seed, chunk_size, float_dtype(dtype).name)


def _compute_chunks(out, obj, conditions, args, batch_kwargs, todo, n_tasks, say, bar, client, zone_rows,
                    worker_writes=False, parallel=None):
    """Compute the chunks ``todo`` ((group, chunk) pairs) in this process, or as Dask tasks on
    ``client``, and write each one into ``out`` as it comes (or check the workers' files)."""
    if client is None:
        runner = ChunkRunner(obj, conditions, args, batch_kwargs, zone_rows, parallel)
        results = runner.run_all(todo)
    else:
        from icr_jax.sweep._cluster import run_chunks
        runner = None
        results = run_chunks(client, obj, conditions, args, batch_kwargs, todo, zone_rows=zone_rows,
                             out=os.path.abspath(out) if worker_writes else None)
    sid = sweep_id(args)
    try:
        _drive(out, results, n_tasks, len(todo), say, bar, lambda g, k: check_chunk(out, args, sid, g, k))
    finally:
        results.close()   # stops the drawing ahead (or the Dask tasks) if the driver stopped early
        if runner is not None:
            runner.close()


def _drive(out, results, n_tasks, n_todo, say, bar, check) -> None:
    """Write each finished chunk atomically as it comes (any order), with its timing and progress;
    a chunk that comes without its bytes was written by its worker and must be whole in ``out``
    (``check(g, k)``)."""
    pbar = None
    if bar and n_todo:
        from tqdm import tqdm
        pbar = tqdm(total=n_todo, unit="chunk", desc="sweep", initial=0)
    try:
        for i, (g, k, blob, timing) in enumerate(results):
            path = os.path.join(out, chunk_name(g, k))
            if blob is not None:
                atomic_write(path, blob)
            elif not chunk_arrived(check, out, g, k):
                raise SweepError(f"a worker wrote {chunk_name(g, k)}, but {out} holds no complete file of "
                                 f"that name: with worker_writes, the folder must be storage the workers "
                                 f"share with the driver, at the same path")
            write_timing(out, f"{g:02d}-{k:06d}", timing)
            if pbar is not None:
                pbar.update(1)
            say(f"chunk {i + 1}/{n_todo} computed (group {g}, chunk {k}; {n_tasks - n_todo} already done): "
                f"{timing['seconds']:.2f} s")
    finally:
        if pbar is not None:
            pbar.close()
