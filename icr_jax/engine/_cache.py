"""The persistent compilation cache: one call, so that a later process compiles nothing it ran before.

:func:`enable_compilation_cache` turns on JAX's persistent compilation cache for every program,
however short its compile: JAX's default keeps only programs that took
``jax_persistent_cache_min_compile_time_secs`` (1 s) to compile, and most of icr_jax's kernels
compile in less.

The library never turns it on by itself; the command line does (and bench/table1.py), unless
``--no-compile-cache`` is given or ``JAX_COMPILATION_CACHE_DIR`` (or an earlier call) already
configured JAX's cache.  The folder only grows (a new version of JAX writes new entries beside
the old): delete it to reset it.
"""
from __future__ import annotations

import os
from pathlib import Path
from typing import Optional, Union

__all__ = ["enable_compilation_cache", "default_cache_dir"]


def default_cache_dir() -> Path:
    """``$XDG_CACHE_HOME/icr_jax/jax`` (``~/.cache/icr_jax/jax`` by default)."""
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "icr_jax" / "jax"


def enable_compilation_cache(path: Optional[Union[str, os.PathLike]] = None) -> Optional[Path]:
    """Turn on the persistent compilation cache in ``path`` (default ``default_cache_dir()``).

    Process-wide, from this call on (call it before the first kernel):

    * ``jax_compilation_cache_dir`` = ``path``;
    * ``jax_persistent_cache_min_compile_time_secs`` = 0 (s): every program is kept, not only
      those that compiled for at least JAX's default 1 s;
    * ``jax_persistent_cache_min_entry_size_bytes`` = -1: no size threshold, and none that JAX
      may pick for the file system.

    ``jax_persistent_cache_enable_xla_caches`` keeps JAX's default: the XLA caches it names
    (kernel and autotuning caches) are the GPU compiler's; the CPU compiler has none.

    A JAX cache configured already (``JAX_COMPILATION_CACHE_DIR``, or an earlier call) is kept
    as it is, thresholds included.  Returns the folder of JAX's cache, or None if ``path``
    cannot be created (the cache is then left off).
    """
    import jax

    current = jax.config.jax_compilation_cache_dir
    if current:
        return Path(current)
    p = Path(path) if path is not None else default_cache_dir()
    try:
        p.mkdir(parents=True, exist_ok=True)
    except OSError:
        return None
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", -1)
    jax.config.update("jax_compilation_cache_dir", str(p))
    return p
