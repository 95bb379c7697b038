"""Eligibility traces (thesis §2, A.2.10): accumulating, decayed by γλ after a greedy action
and cleared after an exploratory one.

Two representations with one interface (``update``, ``decay_or_clear``, ``clear``,
``read``, ``write_back``, ``reload``), both over a flat table ``q`` of ``size`` entries:

- :class:`SparseTrace`, for the hot path: at most ``capacity`` (entry, weight, value)
  slots, each entry at most once, the most recently visited first. The trace holds the
  current Q value of each entry it holds (``value``): an update ``Q += s·e`` then adds to
  ``capacity`` slot values, with no scatter into the table, and an entry goes back into
  the table only when a visit to a new entry pushes it out of the last slot (the least
  recently visited) or at :func:`write_back`. (A scatter of ``capacity`` entries into the
  table at every step cost about as much as the rest of a Q(λ) step.) With
  ``trace_capacity(decay, dtype, exact=True)`` no weight leaves the trace before it has
  underflowed to zero, so the table evolves bit for bit as with the dense trace; with
  ``exact=False`` weights leave it once below the dtype's resolution (``eps``).
- :class:`DenseTrace`: one weight per entry, as the listing stores it; for tests.

The entries a sparse trace holds are current only in the trace: :func:`read` merges them,
and after :func:`write_back` ``q`` is the whole table.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

MAX_CAPACITY = 4096


class SparseTrace(NamedTuple):
    """``index``: int32[capacity], the table entry of each slot (``size`` when empty), the
    most recently visited first; ``weight``: float[capacity]; ``value``: float[capacity],
    the current Q value of each slot's entry."""
    index: jax.Array
    weight: jax.Array
    value: jax.Array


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
    dtype = jnp.result_type(float)
    return SparseTrace(jnp.full(capacity, size, jnp.int32), jnp.zeros(capacity, dtype),
                       jnp.zeros(capacity, dtype))


def empty_dense(size: int) -> DenseTrace:
    return DenseTrace(jnp.zeros(size, jnp.result_type(float)))


def read(q: jax.Array, trace, entries) -> jax.Array:
    """Q at ``entries`` (int32[...]): the trace's value where it holds the entry, else the
    table's. The values a trace holds are finite, so a max of −∞ says it holds none: one
    reduction over the slots, not two (a bare Q(λ) step at 88 slots 22-45 % quicker, the
    same at 8 and 16)."""
    entries = jnp.asarray(entries, jnp.int32)
    stored = q[entries]
    if isinstance(trace, DenseTrace):
        return stored
    held = jnp.where(trace.index == entries[..., None], trace.value, -jnp.inf).max(axis=-1)
    return jnp.where(held > -jnp.inf, held, stored)


def update(q: jax.Array, trace, entry, scale):
    """``e[entry] += 1; Q += scale·e`` (A.2.10: an accumulating trace, then the update in
    the listing's order ``V + (α·δ)·e``); returns ``(q, trace)``.

    A sparse trace moves the entry to its first slot and adds to the values it holds. An
    entry it did not hold comes in with its value from ``q``; the last slot's entry then
    leaves, updated by its own weight, and its value goes back into ``q``. The entries a
    sparse trace holds are not current in ``q``, so the write is harmless for a step the
    caller discards (it keeps the old trace)."""
    entry = jnp.asarray(entry, jnp.int32)
    if isinstance(trace, DenseTrace):
        weight = trace.weight.at[entry].add(1)
        return q + scale * weight, DenseTrace(weight)
    slots = jnp.arange(trace.index.shape[0])
    match = trace.index == entry
    present = match.any()
    moved = jnp.where(present, jnp.where(match, slots, 0).sum(), slots[-1])
    weight = jnp.where(present, jnp.where(match, trace.weight, 0).sum() + 1, 1)
    value = jnp.where(present, jnp.where(match, trace.value, -jnp.inf).max(), q[entry])
    leaving = jnp.where(present, q.shape[0], trace.index[-1])
    q = q.at[leaving].set(trace.value[-1] + scale * trace.weight[-1], mode="drop")

    def to_front(x, first):
        return jnp.where(slots == 0, first, jnp.where(slots <= moved, jnp.roll(x, 1), x))

    weights = to_front(trace.weight, weight)
    return q, SparseTrace(to_front(trace.index, entry), weights,
                          to_front(trace.value, value) + scale * weights)


def decay_or_clear(trace, keep, factor):
    """``e ← factor·e`` when ``keep`` (the next action was greedy), else ``e ← 0``."""
    return trace._replace(weight=jnp.where(keep, factor * trace.weight, 0))


def clear(trace):
    return trace._replace(weight=jnp.zeros_like(trace.weight))


def write_back(q: jax.Array, trace) -> jax.Array:
    """The whole table: ``q`` with the values the trace holds written in."""
    if isinstance(trace, DenseTrace):
        return q
    return q.at[trace.index].set(trace.value, mode="drop")


def reload(q: jax.Array, trace):
    """The trace with the values it holds taken from ``q`` (after ``q`` changed as a
    whole)."""
    if isinstance(trace, DenseTrace):
        return trace
    return trace._replace(value=q.at[trace.index].get(mode="fill", fill_value=0))


def to_dense(trace, size: int) -> jax.Array:
    """The weights as a dense float[size] array."""
    if isinstance(trace, DenseTrace):
        return trace.weight
    return jnp.zeros(size, trace.weight.dtype).at[trace.index].add(trace.weight, mode="drop")
