"""The public functional core (``icr.kernels.prepare``, ``vertex_tests``, ``grow``, ``finish``):
pure functions of small pytrees that run under ``jax.jit`` and ``jax.vmap``, on top of the
device kernels (:mod:`icr_jax.device`), the host preparation (:mod:`icr_jax.grasp`) and the
host finishing (:mod:`icr_jax.finish`).  ``_tables`` holds the device tables of an object.
The names below load on first use.
"""
from icr_jax._lazy import lazy_exports

__getattr__, __dir__, __all__ = lazy_exports(__name__, {
    "_functional": ("Capacity", "Setup", "Prepared", "Growth", "prepare", "vertex_tests", "grow", "finish",
                    "needed_capacity", "SUPPORTED_TESTS"),
})
