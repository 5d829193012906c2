"""XLA CPU settings icr_jax asks for before JAX starts, and whether they took effect.

``request()`` (called when icr_jax is imported) adds to ``XLA_FLAGS``::

    --xla_backend_extra_options=xla_cpu_small_while_loop_byte_threshold=2000000000

if JAX's backends are not initialised yet and the variable does not already set that option.
XLA's CPU compiler then compiles any while loop that holds no scatter, sort, custom call or
library-fused product into a single native function, instead of running its body operation by
operation (its default applies this only to loops touching under about 1 kB).  icr_jax's
sequential growth kernel (growth.grow_native) is written for it: on 64 cup grasps (measured at
c405541, before the kernel's later speed-ups) it took 0.33-0.49 ms of CPU per grasp with it,
0.71-0.73 ms without it, and the lane kernel 0.94-1.18 ms; "auto" uses it only with the option.  The option is process-wide: other JAX code
in the process gets the same treatment of its loops (it is what XLA's previous CPU runtime did
for every loop).  Set ``ICR_JAX_NATIVE_LOOPS=0`` before importing icr_jax to leave XLA_FLAGS
alone (the lane kernel is then used), or import icr_jax after JAX has started to the same effect.

``native_loops()`` checks, once per process, whether the CPU backend really compiles loops
natively (a small probe loop, compiled and inspected), so the kernel choice never rests on the
flag's text alone.
"""
from __future__ import annotations

import os
from functools import lru_cache

__all__ = ["OPTION", "request", "native_loops"]

OPTION = "xla_cpu_small_while_loop_byte_threshold"
THRESHOLD = 2_000_000_000
_EXTRA = "--xla_backend_extra_options="


def _backends_started() -> bool:
    try:
        from jax._src import xla_bridge
        started = getattr(xla_bridge, "backends_are_initialized", None)   # JAX's own test, where it has one
        return bool(started()) if started is not None else bool(getattr(xla_bridge, "_backends", {}))
    except Exception:  # pragma: no cover - a JAX without that module: assume started, change nothing
        return True


def request() -> bool:
    """Add the option to XLA_FLAGS if that can still take effect; True if XLA_FLAGS was changed."""
    if os.environ.get("ICR_JAX_NATIVE_LOOPS", "1") == "0" or _backends_started():
        return False
    flags = os.environ.get("XLA_FLAGS", "")
    if OPTION in flags:
        return False
    entry = f"{OPTION}={THRESHOLD}"
    parts = flags.split()
    for i, p in enumerate(parts):
        if p.startswith(_EXTRA):            # the backend's options are one comma-separated flag
            parts[i] = p + ("," if p != _EXTRA else "") + entry
            break
    else:
        parts.append(_EXTRA + entry)
    os.environ["XLA_FLAGS"] = " ".join(parts)
    return True


@lru_cache(maxsize=None)
def native_loops(backend: str = "cpu") -> bool:
    """Whether ``backend`` compiles a small probe while loop into one native call."""
    if os.environ.get("ICR_JAX_NATIVE_LOOPS", "1") == "0":
        return False
    import jax
    import jax.numpy as jnp
    from jax import lax

    try:
        if jax.default_backend() != backend:
            return False
        # a body touching 32 kB per step, above XLA's default size limit; a traced trip count,
        # so that XLA cannot unroll the loop away
        probe = jax.jit(lambda x, n: lax.fori_loop(0, n, lambda i, x: x * 3 + i, x))
        text = probe.lower(jnp.zeros((4096,), jnp.int32), jnp.int32(8)).compile().as_text()
        return "xla_cpu_small_call" in text
    except Exception:  # pragma: no cover - an unexpected backend or JAX: use the lane kernel
        return False
