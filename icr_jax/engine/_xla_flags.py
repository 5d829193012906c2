"""The XLA CPU option that lets the native growth kernel run fast, and whether it is in force.

XLA's CPU compiler runs a while loop's body operation by operation unless the loop touches
less than about 1 kB, in which case it compiles the whole loop into one native function.  The
option ::

    --xla_backend_extra_options=xla_cpu_small_while_loop_byte_threshold=2000000000

raises that limit, so that every loop without a scatter, sort, custom call or library-fused
product is compiled natively.  icr_jax's sequential growth kernel (``growth.grow_native``) is
written for it; without the option the lane kernel (``growth.grow_many``) is faster and the
``"auto"`` kernel choice uses that instead.  bench/native_option.py measures both kernels
with and without the option.

The option is process-wide (every JAX loop in the process is compiled that way) and XLA reads
it once, when JAX initialises its backends.  So icr_jax never sets it on import; a program
asks for it explicitly, first thing::

    import icr_jax
    icr_jax.use_native_loops()      # before any JAX computation

The ``icr-jax`` command line, the bench scripts and the notebooks do so.
:func:`native_loops` answers whether the option is really in force: it compiles a small
probe loop and inspects the result, so the kernel choice never rests on the flag's text.
``ICR_JAX_NATIVE_LOOPS=0`` in the environment makes it answer False (the lane kernel).

Separately, the engine's lane-kernel calls are compiled with one per-program XLA option,
:data:`KERNEL_OPTIONS` (given to their jits by :func:`kernel_jit`, so nothing process-wide
changes): XLA's CPU compiler then emits fusions with its elemental emitters instead of its
fusion emitters, which compiles the lane kernel faster at warm run times within the
measurement's noise (``bench/compile_option.py``; figures in bench/README.md).  The native
kernel keeps XLA's defaults, under which it runs faster, and so does the dense strategy
(not measured).  The public kernels are plain jits; in a jit of your own they compile with
your options (``compiler_options=dict(KERNEL_OPTIONS)`` on the outermost ``jax.jit`` gives the
same).  ``ICR_JAX_KERNEL_OPTIONS=0`` in the environment, read on import, leaves XLA's
defaults.  The option names a CPU setting; other backends are expected to ignore it (not
checked on a GPU).
"""
from __future__ import annotations

import os
import warnings
from functools import lru_cache

__all__ = ["OPTION", "THRESHOLD", "KERNEL_OPTIONS", "kernel_jit", "use_native_loops", "native_loops"]

OPTION = "xla_cpu_small_while_loop_byte_threshold"
THRESHOLD = 2_000_000_000
_EXTRA = "--xla_backend_extra_options="

# jaxlib knows the option from before 0.8, the oldest JAX icr_jax supports (pyproject.toml);
# XLA refuses an unknown option at compile time: the engine then names ICR_JAX_KERNEL_OPTIONS=0
KERNEL_OPTIONS = (() if os.environ.get("ICR_JAX_KERNEL_OPTIONS", "1") == "0"
                  else (("xla_cpu_use_fusion_emitters", False),))


def kernel_jit(fun=None, *, static_argnames=()):
    """``jax.jit`` of ``fun`` with :data:`KERNEL_OPTIONS` as the program's compiler options (a
    decorator, with or without ``static_argnames``).

    ``fun`` may be a ``jax.jit``-ted function (its Python function is taken; give its static
    arguments again).  JAX refuses compiler options on a nested jit (ValueError), so the result
    must be called from the host, never inside another trace: the library's public kernels stay
    plain jits (usable in any jit, vmap or shard_map) and the engine calls such twins of them
    (runner.py).
    """
    if fun is None:
        return lambda f: kernel_jit(f, static_argnames=static_argnames)
    import jax
    return jax.jit(getattr(fun, "__wrapped__", fun), static_argnames=static_argnames,
                   compiler_options=dict(KERNEL_OPTIONS) or None)


def unknown_option(err: BaseException) -> bool:
    """Whether ``err`` is XLA refusing a compiler option it does not know."""
    return "No such compile option" in str(err)


def backends_started() -> bool:
    """Whether JAX has started its backends in this process (XLA has read its flags then)."""
    try:
        from jax._src import xla_bridge
        started = getattr(xla_bridge, "backends_are_initialized", None)   # JAX's own test, where it has one
        return bool(started()) if started is not None else bool(getattr(xla_bridge, "_backends", {}))
    except Exception:  # pragma: no cover - a JAX without that module: assume started, change nothing
        return True


def _with_option(flags: str) -> str:
    """``flags`` with the option added (merged into an existing backend-options flag)."""
    entry = f"{OPTION}={THRESHOLD}"
    parts = flags.split()
    for i, p in enumerate(parts):
        if p.startswith(_EXTRA):            # the backend's options are one comma-separated flag
            parts[i] = p + ("," if p != _EXTRA else "") + entry
            break
    else:
        parts.append(_EXTRA + entry)
    return " ".join(parts)


def use_native_loops() -> bool:
    """Ask XLA to compile icr_jax's growth loop natively; call it before JAX starts.

    Adds the option to ``os.environ["XLA_FLAGS"]`` (merged into an existing
    ``--xla_backend_extra_options``).  A value the user already gave for the option is kept
    as it is.  Returns True if ``XLA_FLAGS`` now names the option.

    Warns (RuntimeWarning) and changes nothing if JAX's backends have already started without
    the option: XLA reads its flags only once, so the option could not take effect, and the
    lane kernel is used instead.
    """
    flags = os.environ.get("XLA_FLAGS", "")
    if OPTION in flags:
        return True
    if backends_started():
        warnings.warn("icr_jax.use_native_loops() was called after JAX started its backends, "
                      "so XLA's loop option cannot take effect in this process; call it before "
                      "the first JAX computation (the lane kernel is used meanwhile)",
                      RuntimeWarning, stacklevel=2)
        return False
    os.environ["XLA_FLAGS"] = _with_option(flags)
    return True


@lru_cache(maxsize=None)
def native_loops(backend: str = "cpu") -> bool:
    """Whether ``backend`` compiles a small probe while loop into one native call.

    The answer is fixed once JAX has started (XLA reads its flags once), hence cached.
    """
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
        # abstract arguments: concrete ones would each compile (or load) a program of their own
        text = probe.lower(jax.ShapeDtypeStruct((4096,), jnp.int32),
                           jax.ShapeDtypeStruct((), jnp.int32)).compile().as_text()
        return "xla_cpu_small_call" in text
    except Exception:  # pragma: no cover - an unexpected backend or JAX: use the lane kernel
        return False
