"""The device: what runs under ``jax.jit``.  The decision rule (``_decision``), the
inclusion tests (``_inclusion``, with the LP certificates of ``_inclusion_lp``), the growth
kernels (``_growth``: many problems in lanes; ``_growth_native``: one vertex at a time; their
shared pieces in ``_growth_common``) and the zone table they read (``_zone_table``).

These modules import nothing from the host stages, the engine, sweeps, the command line or
the plots, and nothing that imports scipy or trimesh (tests/test_architecture.py).
"""
