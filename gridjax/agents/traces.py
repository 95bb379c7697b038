"""Eligibility traces (thesis §2, A.2.10): accumulating, decayed by γλ after a greedy action
and cleared after an exploratory one.

Two representations with one interface (``visit``, ``decay_or_clear``, ``clear``,
``add_to``), both over a flat table of ``size`` entries:

- :class:`SparseTrace`, for the hot path: at most ``capacity`` (entry, weight) pairs, each
  entry at most once. A visit adds 1 to the entry's weight, or takes the slot of the smallest
  weight. Updates touch ``capacity`` entries, not the whole table. With
  ``trace_capacity(decay, dtype, exact=True)`` no weight is ever dropped before it has
  underflowed to zero, so the table evolves bit for bit as with the dense trace; with
  ``exact=False`` weights are dropped once below the dtype's resolution (``eps``).
- :class:`DenseTrace`: one weight per entry, as the listing stores it; for tests.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

MAX_CAPACITY = 4096


class SparseTrace(NamedTuple):
    """``index``: int32[capacity], the table entry of each slot (``size`` when empty);
    ``weight``: float[capacity]."""
    index: jax.Array
    weight: jax.Array


class DenseTrace(NamedTuple):
    """``weight``: float[size], one weight per table entry."""
    weight: jax.Array


def trace_capacity(decay: float, dtype=None, exact: bool = False) -> int:
    """Slots a sparse trace needs for the largest decay factor γλ of a run.

    A weight is at most 1/(1 − γλ) (an entry visited at every step). ``exact``: steps until
    that weight, multiplied by γλ in ``dtype`` at each step, leaves the normal range (XLA
    flushes it to zero then); otherwise
    steps until it falls below ``eps`` of the dtype. Either way plus one slot for the visit.
    """
    dtype = np.dtype(jnp.result_type(float) if dtype is None else dtype)
    decay = float(decay)
    if not 0 <= decay < 1:
        raise ValueError(f"gamma*lam: {decay} is outside [0, 1)")
    if decay == 0:
        return 1
    if exact:
        weight, factor, steps = dtype.type(1 / (1 - decay)), dtype.type(decay), 0
        tiny = np.finfo(dtype).tiny  # XLA on CPU flushes subnormal results to zero
        while weight >= tiny and steps <= MAX_CAPACITY:
            weight, steps = weight * factor, steps + 1
    else:
        eps = float(np.finfo(dtype).eps)
        steps = math.ceil(math.log(eps * (1 - decay)) / math.log(decay))
    if steps + 1 > MAX_CAPACITY:
        raise ValueError(f"gamma*lam: {decay} needs a trace of {steps + 1} slots, more than "
                         f"{MAX_CAPACITY}; use a dense trace")
    return steps + 1


def empty_sparse(capacity: int, size: int) -> SparseTrace:
    return SparseTrace(jnp.full(capacity, size, jnp.int32),
                       jnp.zeros(capacity, jnp.result_type(float)))


def empty_dense(size: int) -> DenseTrace:
    return DenseTrace(jnp.zeros(size, jnp.result_type(float)))


def visit(trace, entry) -> SparseTrace | DenseTrace:
    """``e[entry] += 1``: an accumulating trace."""
    entry = jnp.asarray(entry, jnp.int32)
    if isinstance(trace, DenseTrace):
        return DenseTrace(trace.weight.at[entry].add(1))
    match = trace.index == entry
    present = match.any()
    slot = jnp.where(present, jnp.argmax(match), jnp.argmin(trace.weight))
    weight = jnp.where(present, trace.weight[slot] + 1, 1)
    return SparseTrace(trace.index.at[slot].set(entry), trace.weight.at[slot].set(weight))


def decay_or_clear(trace, keep, factor):
    """``e ← factor·e`` when ``keep`` (the next action was greedy), else ``e ← 0``."""
    return trace._replace(weight=jnp.where(keep, factor * trace.weight, 0))


def clear(trace):
    return trace._replace(weight=jnp.zeros_like(trace.weight))


def add_to(table: jax.Array, trace, scale) -> jax.Array:
    """``table + scale·e`` for a flat table, in the listing's order ``V + (α·δ)·e``."""
    if isinstance(trace, DenseTrace):
        return table + scale * trace.weight
    return table.at[trace.index].add(scale * trace.weight, mode="drop")


def to_dense(trace, size: int) -> jax.Array:
    """The weights as a dense float[size] array."""
    if isinstance(trace, DenseTrace):
        return trace.weight
    return jnp.zeros(size, trace.weight.dtype).at[trace.index].add(trace.weight, mode="drop")
