"""What both growth kernels (the lane kernel of ``_growth``, the sequential one of
``_growth_native``) share: the per-vertex states, the verdict rule with host overrides, the
run's output, and the gather of a problem's zone rows."""
from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from icr_jax.device._zone_table import ZoneTable

__all__ = ["UNKNOWN", "PASS", "FAIL", "verdict", "GrowthRun", "no_problems", "table_ids"]

UNKNOWN, PASS, FAIL = 0, 1, 2


def verdict(passes, decided, o, optimistic):
    """(ok, unsure) of tested vertices from their certified (passes, decided) and host overrides o
    (UNKNOWN / PASS / FAIL), all of one shape: an override wins; an undecided vertex counts as a
    member in an optimistic run and not in a pessimistic one, and is unsure unless overridden."""
    guess = jnp.where(optimistic, passes | ~decided, passes)
    ok = jnp.where(o == PASS, True, jnp.where(o == FAIL, False, guess))
    return ok, ~decided & (o == UNKNOWN)


class GrowthRun(NamedTuple):
    """Output of a growth kernel run over F finger problems (``kernels.Growth`` is the public
    one-grasp form).

    member: (F, S) bool region masks of the F finger problems (optimistic where ``undecided``).
    undecided: (F, S) bool vertices the device could not certify (and no override covered).
    overflow: (F,) bool, a queue ran out of capacity: that problem is incomplete, re-allocate.
    steps: () int32 loop iterations.
    """

    member: jax.Array
    undecided: jax.Array
    overflow: jax.Array
    steps: jax.Array


def no_problems(W) -> GrowthRun:
    """The GrowthRun of zero finger problems on a mesh with wrench table W (S+1, M, K)."""
    S = W.shape[0] - 1
    return GrowthRun(jnp.zeros((0, S), bool), jnp.zeros((0, S), bool), jnp.zeros((0,), bool), jnp.int32(0))


def table_ids(table: ZoneTable, f):
    """(Z, R) rows of problem f's zones in ``table.normals`` / ``table.offsets``: its grasp's own
    facet ids offset by its base, padding (-1) mapped to the table's last row, the padding row."""
    ids = table.facets[f]
    return jnp.where(ids >= 0, ids + table.base[f], table.normals.shape[0] - 1)
