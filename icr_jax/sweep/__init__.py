"""Sweeps: many random grasps x conditions, chunked, resumable, in this process or on Dask.

Modules: ``_driver`` (the sweep, its conditions and chunks), ``_files`` (chunk files and their
checks), ``_cluster`` (Dask workers).
"""
from icr_jax.sweep._driver import (FORMAT, ChunkRunner, Condition, SweepResult, SweepResults, chunk_seed, grid,
                                   load_sweep, object_fingerprint, run_sweep, sweep_arguments)

__all__ = ["run_sweep", "load_sweep", "Condition", "grid", "chunk_seed", "ChunkRunner", "SweepResult",
           "SweepResults", "sweep_arguments", "FORMAT", "object_fingerprint"]
