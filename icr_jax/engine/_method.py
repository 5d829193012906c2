"""How the regions are computed: one frozen config of implementation choices.

The regions never depend on a :class:`Method` (every kernel, capacity and batching gives the
same regions, bit for bit); only the time and memory do.  What a user decides about the
problem itself (contact model, TWS, test, exploration, dtype) stays in the main signatures.
"""
from __future__ import annotations

import dataclasses
from typing import NamedTuple, Optional

from icr_jax.errors import InvalidOptionError, check_int
from icr_jax.engine._xla_flags import native_loops

__all__ = ["Method", "KERNELS", "STRATEGIES"]

STRATEGIES = ("auto", "frontier", "dense")
KERNELS = ("auto", "lanes", "native")


# grasps per kernel call where the Method leaves it open (compute_icr uses 1)
DEFAULT_BATCH_SIZE = 64


def _positive(name: str, v, allow_none: bool = False) -> None:
    if not (v is None and allow_none):
        check_int(name, v, 1)


class Plan(NamedTuple):
    """A Method resolved for one test and exploration."""

    strategy: str   # "frontier" or "dense"
    native: bool    # growth.grow_native rather than growth.grow_many


@dataclasses.dataclass(frozen=True)
class Method:
    """Implementation choices of the engine (all optional; none changes a region).

    Attributes:
      strategy: "frontier" (test only the growing regions' neighbours), "dense" (test every
        vertex, then components) or "auto" (frontier for explore="connected", else dense).
      kernel: frontier growth kernel: "lanes" (``growth.grow_many``: every test, every backend),
        "native" (``growth.grow_native``: primitive test, one problem and one vertex at a time,
        on a CPU whose XLA compiles loops natively, see ``icr_jax.engine._xla_flags``) or "auto"
        ("native" where it can run, else "lanes").
      lanes: finger problems grown side by side in the lane kernel.
      chunk: vertices per finger tested per growth step of the lane kernel.
      batch_size: grasps per kernel call (the last call is padded); default ``DEFAULT_BATCH_SIZE``
        (64), and 1 in ``compute_icr`` (one grasp, one-grasp kernels).  Lowered so that a call's
        (grasps x fingers x vertices) masks stay under 2^26 entries, and to 32 for the native
        kernel, whose calls start as soon as that many grasps are prepared.
      threads: host threads for Qhull (default: the CPUs available, at most 8).
      devices: JAX devices the finger problems are spread over (default: all local devices
        for the lane kernel, one for the native kernel).
      min_zone_rows: run every grasp whose zones fit in this many facets (rounded up to a
        multiple of 32) at exactly that capacity, so that calls with different hulls share one
        compiled kernel; grasps that need more rows get their own capacity bucket.
      queue_capacity: the growth queues' first capacity Q (default min(S, 2048)); a queue that
        overflows is re-allocated 4x larger and the call reruns.
      max_queue_capacity: the largest Q the engine may allocate (default S, which always
        suffices); an overflow at this bound raises CapacityError.
    """

    strategy: str = "auto"
    kernel: str = "auto"
    lanes: int = 16
    chunk: int = 8
    batch_size: Optional[int] = None
    threads: Optional[int] = None
    devices: Optional[int] = None
    min_zone_rows: Optional[int] = None
    queue_capacity: Optional[int] = None
    max_queue_capacity: Optional[int] = None

    def __post_init__(self):
        if self.strategy not in STRATEGIES:
            raise InvalidOptionError(f"strategy must be one of {STRATEGIES}, got {self.strategy!r}")
        if self.kernel not in KERNELS:
            raise InvalidOptionError(f"kernel must be one of {KERNELS}, got {self.kernel!r}")
        for name in ("lanes", "chunk"):
            _positive(name, getattr(self, name))
        for name in ("batch_size", "threads", "devices", "min_zone_rows", "queue_capacity", "max_queue_capacity"):
            _positive(name, getattr(self, name), allow_none=True)

    @classmethod
    def of(cls, method: Optional["Method"] = None, **knobs) -> "Method":
        """``method`` (default ``Method()``) with the fields named in ``knobs`` replaced."""
        base = cls() if method is None else method
        if not isinstance(base, Method):
            raise InvalidOptionError(f"method must be an icr_jax.Method, got {type(base).__name__}")
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(knobs) - names)
        if unknown:
            raise InvalidOptionError(f"unknown option(s) {unknown}; the Method fields are {sorted(names)}")
        return dataclasses.replace(base, **knobs) if knobs else base

    def plan(self, test: str, explore: str) -> Plan:
        """The strategy and kernel for ``test`` and ``explore`` (InvalidOptionError where the
        kernel asked for cannot run them)."""
        strategy = self.strategy
        if strategy == "auto":
            strategy = "frontier" if explore == "connected" else "dense"
        if self.kernel == "lanes":
            return Plan(strategy, False)
        fits = test == "primitive" and explore == "connected" and strategy == "frontier"
        if self.kernel == "native":
            if not fits:
                raise InvalidOptionError(f"kernel='native' grows connected regions with the primitive test "
                                         f"(strategy 'frontier'), not test={test!r}, explore={explore!r}, "
                                         f"strategy={strategy!r}")
            if not native_loops():
                raise InvalidOptionError("kernel='native' needs XLA to compile its loops natively on the CPU "
                                         "(see icr_jax.engine._xla_flags); use kernel='lanes'")
            return Plan(strategy, True)
        return Plan(strategy, fits and native_loops())
