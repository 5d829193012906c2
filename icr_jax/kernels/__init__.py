"""Stage 3, the device: the decision rule, the inclusion tests, the growth kernels, and on top
of them the public functional core (``icr.kernels.prepare``, ``vertex_tests``, ``grow``,
``finish``), pure functions of small pytrees that run under ``jax.jit`` and ``jax.vmap``.

Device modules (``_decision``, ``_inclusion``, ``_inclusion_lp``, ``_growth_common``,
``_growth``, ``_growth_native``, ``_zone_table``) import no host stage; ``_functional`` sits
above them and calls the host preparation and finishing.  The names below load on first use.
"""
from icr_jax._lazy import lazy_exports

__getattr__, __dir__, __all__ = lazy_exports(__name__, {
    "_functional": ("Capacity", "Setup", "Prepared", "Growth", "prepare", "vertex_tests", "grow", "finish",
                    "needed_capacity", "SUPPORTED_TESTS"),
})
