"""The batch path on top of the core: the Engine (pools, buffers, compiled shapes), its Method,
the schedule of kernel calls, the host preparation stream, XLA's options and the compile cache.
The names below load on first use.
"""
from icr_jax._lazy import lazy_exports

__getattr__, __dir__, __all__ = lazy_exports(__name__, {
    "_cache": ("enable_compilation_cache", "default_cache_dir"),
    "_engine": ("Engine", "EngineCache", "default_engines"),
    "_method": ("Method",),
    "_xla_flags": ("use_native_loops", "native_loops", "KERNEL_OPTIONS"),
})
