"""Device data of one object and contact model: the wrench and neighbour tables with their
sentinel row, the device dtype, and the decision band around 0 within which the device leaves
a value undecided (the host decides it in float64)."""
from __future__ import annotations

from typing import Optional

import jax
import jax.numpy as jnp
import numpy as np

from icr_jax.errors import InvalidOptionError
from icr_jax.grasp._contact import ContactModel
from icr_jax.grasp._wrenches import wrench_table
from icr_jax.device._decision import band_for

__all__ = ["float_dtype", "device_tables", "decision_band"]


def float_dtype(dtype=None):
    """The device dtype: float32 unless ``dtype="float64"`` is asked for (that needs jax_enable_x64).

    Decisions do not depend on it: values within the rounding band of 0 are re-decided on the
    host in float64, so float32 (twice the SIMD width on a CPU) is the default.
    """
    try:
        jnp.dtype(dtype)
    except TypeError:
        raise InvalidOptionError(f"dtype must be float32 or float64, got {dtype!r}") from None
    if dtype is None or jnp.dtype(dtype) == jnp.float32:
        return jnp.dtype(jnp.float32)
    if jnp.dtype(dtype) == jnp.float64:
        if not jax.config.jax_enable_x64:
            raise InvalidOptionError('dtype="float64" needs jax.config.update("jax_enable_x64", True)')
        return jnp.dtype(jnp.float64)
    raise InvalidOptionError(f"dtype must be float32 or float64, got {dtype!r}")


def device_tables(obj, contact: ContactModel, dtype, wrenches: Optional[np.ndarray] = None):
    """(W (S+1, M, K), nbr (S+1, D) int32, wrench scale) on the device: the wrench and neighbour
    tables with a sentinel row S (zero wrenches; neighbours all S).  ``wrenches``: the caller's
    float64 ``wrench_table(obj, contact)`` (S, M, K), computed here when None.  Not cached
    here: an :class:`~icr_jax.engine.Engine` keeps its own."""
    W64 = wrench_table(obj, contact) if wrenches is None else wrenches
    S, M, K = W64.shape
    Wp = np.concatenate([W64, np.zeros((1, M, K))], axis=0)
    nb = obj.neighbor_table()
    nbp = np.concatenate([nb, np.full((1, nb.shape[1]), S, np.int32)], axis=0)
    scale = float(np.linalg.norm(W64, axis=-1).max())
    # converted on the host: jnp.asarray(Wp, dtype) would compile (or load) a conversion program
    return jax.device_put(Wp.astype(dtype)), jax.device_put(nbp.astype(np.int32)), scale


def decision_band(dtype, wscale: float, eps: np.ndarray) -> float:
    return band_for(dtype, wscale + float(np.abs(eps).max()) + 1e-9)
