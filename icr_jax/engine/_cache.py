"""JAX's persistent compilation cache, for repeated runs of the same kernel shapes.

Each distinct kernel shape (contact model, zone capacity, batch layout) compiles in a few
seconds; with the cache a later process loads it instead of compiling it again.  The library never turns it on by itself; the command line
does, unless ``--no-compile-cache`` or ``JAX_COMPILATION_CACHE_DIR`` already says otherwise.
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
    """Point JAX's persistent compilation cache at ``path`` (default ``default_cache_dir()``).

    Keeps an already configured cache (``JAX_COMPILATION_CACHE_DIR``).  Returns the folder in
    use, or None if it cannot be created (the cache is then simply off).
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
    jax.config.update("jax_compilation_cache_dir", str(p))
    return p
