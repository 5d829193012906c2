"""On the host: what the device left undecided is decided in float64 (the primitive
rule, or an LP with HiGHS), and the regions are the connected components of the decisions.

Modules: ``_host`` (the float64 decisions).
"""
