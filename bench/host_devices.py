"""XLA settings of the bench scripts, made before JAX starts its backend, and their compilation cache.

``split_cpu()`` asks for XLA's native-loop option (``icr_jax.use_native_loops()``, as the
command line does) and for one XLA CPU device per core.  ``compile_cache()`` turns on the
persistent compilation cache (``icr_jax.enable_compilation_cache()``, as the command line does)
unless ``--no-compile-cache`` is given; every bench script using JAX calls it, except
``compile_option.py``, which measures compiling.

On a CPU, XLA runs one device's growth kernel largely on one thread: the kernel is a loop of
small steps that its intra-op thread pool does not split.  ``compute_icr_batch`` spreads the
finger problems of the lane kernel (the LP test) over all local devices (``devices=None``), so
with the CPU split into one device per core (``XLA_FLAGS=--xla_force_host_platform_device_count=N``)
both cores run kernels.  The primitive test's native kernel uses one device
by default (its calls run beside the Qhull pool; a second device only added overhead).
Regions do not depend on it (the sharded path is tested against the single-device one).

Users get the same by exporting that flag before starting Python (``icr-jax sweep`` sets it
itself); the scripts do it for themselves unless ``--host-devices 1`` is given or XLA_FLAGS
already names a device count.
"""
from __future__ import annotations

import os
import sys


def requested(argv) -> int:
    """The ``--host-devices N`` value in ``argv`` (default: the CPUs this process may use)."""
    n = str(len(os.sched_getaffinity(0)))
    for i, a in enumerate(argv):
        if a == "--host-devices" and i + 1 < len(argv):
            n = argv[i + 1]
        elif a.startswith("--host-devices="):
            n = a.split("=", 1)[1]
    if not n.isdigit() or int(n) < 1:
        raise SystemExit(f"--host-devices must be an integer >= 1, got {n!r}")
    return int(n)


def compile_cache(argv=None):
    """``icr_jax.enable_compilation_cache()`` (its default folder) unless ``argv`` (default
    ``sys.argv[1:]``) holds ``--no-compile-cache``.  Returns the folder in use, or None."""
    if "--no-compile-cache" in (sys.argv[1:] if argv is None else argv):
        return None
    from icr_jax.engine import enable_compilation_cache

    return enable_compilation_cache()


NO_CACHE_HELP = ("do not use the persistent compilation cache (~/.cache/icr_jax/jax, "
                 "icr_jax.enable_compilation_cache); every kernel then compiles in this run")


def split_cpu(argv=None) -> str:
    """Add the native-loop option and the device-count flag to XLA_FLAGS; return XLA_FLAGS.

    Must run before JAX creates its CPU backend (the first array or device query); the scripts
    record ``jax.devices()`` in their output, so a run can be checked afterwards.  The flag is
    set by ``icr_jax.cli.split_host_cpu``, as for ``icr-jax sweep --host-devices``.
    """
    from icr_jax.cli._main import split_host_cpu   # imports JAX without starting its backend
    from icr_jax.engine._xla_flags import use_native_loops

    use_native_loops()
    split_host_cpu(requested(sys.argv[1:] if argv is None else argv))
    return os.environ.get("XLA_FLAGS", "")
