"""Stage 5: region growth (jit).

``grow_connected`` is the paper's breadth-first growth (Alg. 1) as a masked, fixed-shape
queue: per finger a queue of vertex ids with static capacity Q; each step tests the next
``chunk`` queued vertices of every finger at once, marks the passing ones as members and
enqueues their not-yet-seen neighbours.  Only the frontier is ever tested, so the work
is proportional to the regions and their boundary, not to the mesh.  A queue that would
overflow sets ``overflow`` and stops; the caller re-allocates (jax-md style) and reruns.

``decide_all`` tests every vertex against every finger (chunked over the vertex axis so
memory stays bounded); ``connected_component`` then gives the seed's component.  This is
the dense strategy (for ``explore="all"`` and for accelerators).

Undecided vertices (see inclusion.py) are treated optimistically as passing while
growing, so one run discovers every vertex whose decision can matter; the caller decides
those on the host and reruns with ``overrides`` (0 unknown, 1 pass, 2 fail), which gives
the exact regions in at most two runs.
"""
from __future__ import annotations

from functools import partial
from typing import NamedTuple

import jax
import jax.numpy as jnp
from jax import lax

from .inclusion import decide

__all__ = ["Growth", "grow_connected", "decide_all", "connected_component", "PASS", "FAIL", "UNKNOWN"]

UNKNOWN, PASS, FAIL = 0, 1, 2


class Growth(NamedTuple):
    """Output of a growth run.

    member: (N, S) bool region masks (optimistic where ``undecided``).
    undecided: (N, S) bool vertices the device could not certify (and no override covered).
    overflow: () bool, a queue ran out of capacity: results are incomplete, re-allocate.
    steps: () int32 loop iterations.
    """

    member: jax.Array
    undecided: jax.Array
    overflow: jax.Array
    steps: jax.Array


def _finger_init(seed, nbr, S, Q, C):
    queue = jnp.full((Q + C,), S, jnp.int32)
    enq = jnp.zeros((S + 1,), bool).at[S].set(True).at[seed].set(True)
    member = jnp.zeros((S + 1,), bool).at[seed].set(True)
    und = jnp.zeros((S + 1,), bool)
    state = (queue, jnp.int32(0), jnp.int32(0), enq, member, und, jnp.bool_(False))
    return _enqueue(state, nbr[seed], jnp.ones(nbr.shape[1], bool), S, Q, C)


def _enqueue(state, cand, mask, S, Q, C):
    queue, head, tail, enq, member, und, overflow = state
    cand = jnp.sort(jnp.where(mask, cand, S))
    first = cand != jnp.concatenate([jnp.full((1,), -1, cand.dtype), cand[:-1]])
    new = first & ~enq[cand]
    pos = tail + jnp.cumsum(new, dtype=jnp.int32) - 1
    fits = new & (pos < Q)
    overflow = overflow | jnp.any(new & (pos >= Q))
    queue = queue.at[jnp.where(fits, pos, Q + C)].set(cand, mode="drop")
    enq = enq.at[jnp.where(new, cand, S)].set(True)
    tail = jnp.minimum(tail + jnp.sum(new, dtype=jnp.int32), Q)
    return (queue, head, tail, enq, member, und, overflow)


def _finger_step(state, A, e, ov, band, W, nbr, test, S, Q, C):
    queue, head, tail, enq, member, und, overflow = state
    ids = lax.dynamic_slice(queue, (head,), (C,))
    valid = head + jnp.arange(C, dtype=jnp.int32) < tail
    ids = jnp.where(valid, ids, S)
    passes, decided = decide(test, A, e, W[ids], band)
    o = ov[ids]
    unsure = valid & ~decided & (o == UNKNOWN)
    ok = jnp.where(o == PASS, True, jnp.where(o == FAIL, False, passes | ~decided)) & valid
    member = member.at[ids].set(member[ids] | ok)
    und = und.at[ids].set(und[ids] | unsure)
    head = jnp.minimum(head + C, tail)
    state = (queue, head, tail, enq, member, und, overflow)
    D = nbr.shape[1]
    return _enqueue(state, nbr[ids].reshape(-1), jnp.repeat(ok, D), S, Q, C)


@partial(jax.jit, static_argnames=("test", "queue_capacity", "chunk"))
def grow_connected(W, nbr, seeds, A, e, overrides, band, *, test, queue_capacity, chunk=16) -> Growth:
    """Breadth-first growth of every finger's region from its seed.

    Args:
      W: (S+1, M, K) primitive wrenches of every vertex plus one sentinel row.
      nbr: (S+1, D) int32 neighbour table padded with the sentinel S (row S all sentinel).
      seeds: (N,) int32 grasp vertex ids.
      A: (N, Z, R, K), e: (N, Z, R) padded search zones (zones.py).
      overrides: (N, S+1) int8 host decisions (UNKNOWN / PASS / FAIL).
      band: () decision margin (inclusion.band_for).
      test: "primitive" or "lp".  queue_capacity: Q.  chunk: vertices tested per finger per step.
    """
    S = W.shape[0] - 1
    Q, C = int(queue_capacity), int(chunk)
    init = jax.vmap(lambda s: _finger_init(s, nbr, S, Q, C))(seeds)
    step = jax.vmap(lambda st, a, ee, o: _finger_step(st, a, ee, o, band, W, nbr, test, S, Q, C))

    def cond(carry):
        st, _ = carry
        _, head, tail, *_, overflow = st
        return jnp.any(head < tail) & ~jnp.any(overflow)

    def body(carry):
        st, k = carry
        return step(st, A, e, overrides), k + 1

    st, steps = lax.while_loop(cond, body, (init, jnp.int32(0)))
    _, _, _, _, member, und, overflow = st
    return Growth(member[:, :S], und[:, :S], jnp.any(overflow), steps)


@partial(jax.jit, static_argnames=("test", "chunk"))
def decide_all(W, A, e, overrides, band, *, test, chunk=256):
    """Certified decisions of every vertex for every finger.

    Args: as ``grow_connected`` (W may have the sentinel row or not).
    Returns:
      passes (N, S'), undecided (N, S') with S' = W.shape[0]; overrides applied.
    """
    S = W.shape[0]
    n_chunks = -(-S // chunk)
    Wp = jnp.concatenate([W, jnp.zeros((n_chunks * chunk - S,) + W.shape[1:], W.dtype)], axis=0)
    Wc = Wp.reshape((n_chunks, chunk) + W.shape[1:])

    def one(wc):
        return jax.vmap(lambda a, ee: decide(test, a, ee, wc, band))(A, e)

    passes, decided = lax.map(one, Wc)                      # (n_chunks, N, chunk)
    passes = jnp.moveaxis(passes, 1, 0).reshape(A.shape[0], -1)[:, :S]
    decided = jnp.moveaxis(decided, 1, 0).reshape(A.shape[0], -1)[:, :S]
    o = overrides[:, :S]
    ok = jnp.where(o == PASS, True, jnp.where(o == FAIL, False, passes))
    return ok, ~decided & (o == UNKNOWN)


@jax.jit
def connected_component(ok, nbr, seeds):
    """(N, S) masks of the components of ``ok`` (N, S) that contain each seed (seed always in).

    ``nbr`` is the (S+1, D) sentinel-padded neighbour table.
    """
    N, S = ok.shape
    okp = jnp.concatenate([ok, jnp.zeros((N, 1), bool)], axis=1)
    start = jnp.zeros((N, S + 1), bool).at[jnp.arange(N), seeds].set(True)

    def cond(c):
        return c[1]

    def body(c):
        m, _ = c
        new = m | (okp & jnp.any(m[:, nbr], axis=-1))
        return new, jnp.any(new != m)

    m, _ = lax.while_loop(cond, body, (start, jnp.bool_(True)))
    return m[:, :S]
