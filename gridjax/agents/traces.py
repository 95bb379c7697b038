"""Eligibility traces (thesis §2, A.2.10): accumulating, decayed by γλ after a greedy action
and cleared after an exploratory one.

Two representations with one interface (``update``, ``decay_or_clear``, ``clear``,
``read``, ``write_back``, ``reload``), both over a flat table ``q`` of ``size`` entries:

- :class:`SparseTrace`, for the hot path: a ring of ``capacity`` (entry, weight, value)
  slots, one per recent step, each entry in at most one of them. A visit puts its entry in
  the next slot (the head), moving it there if the ring held it; the slot's previous entry,
  last visited ``capacity`` steps ago, leaves. The trace holds the current Q value of each
  entry it holds (``value``): an update ``Q += s·e`` then adds to ``capacity`` slot values,
  with no scatter into the table, and an entry goes back into the table only when it leaves
  or at :func:`write_back`. (A scatter of ``capacity`` entries into the table at every
  step cost about as much as the rest of a Q(λ) step.) An entry leaves after
  ``capacity`` decays, so with ``trace_capacity(decay, dtype, exact=True)`` no weight
  leaves before it has underflowed to zero and the table evolves bit for bit as with the
  dense trace; with ``exact=False`` weights leave it once below the dtype's resolution
  (``eps``).
- :class:`DenseTrace`: one weight per entry, as the listing stores it; for tests.

The entries a sparse trace holds are current only in the trace: :func:`read` merges them,
and after :func:`write_back` ``q`` is the whole table.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import jax
import jax.numpy as jnp

from gridjax.agents.rounding import product
import numpy as np

__all__ = ["clear", "decay_or_clear", "DenseTrace", "empty_dense", "empty_sparse", "MAX_CAPACITY",
           "read", "reload", "SparseTrace", "to_dense", "trace_capacity", "update", "write_back"]

MAX_CAPACITY = 4096


class SparseTrace(NamedTuple):
    """A ring of ``capacity`` slots, one per recent step: ``index``: int32[capacity], the
    table entry each slot holds (``size`` for none); ``weight``: float[capacity];
    ``value``: float[capacity], the current Q value of each slot's entry; ``head``: int32,
    the slot the next visit goes to."""
    index: jax.Array
    weight: jax.Array
    value: jax.Array
    head: jax.Array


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
                       jnp.zeros(capacity, dtype), jnp.int32(0))


def empty_dense(size: int) -> DenseTrace:
    return DenseTrace(jnp.zeros(size, jnp.result_type(float)))


def read(q: jax.Array, trace, entries) -> jax.Array:
    """Q at ``entries`` (int32[...]): the trace's value where it holds the entry, else the
    table's (see :func:`_held`)."""
    entries = jnp.asarray(entries, jnp.int32)
    stored = q[entries]
    if isinstance(trace, DenseTrace):
        return stored
    return _held(trace.index == entries[..., None], trace.value, stored)


def _held(match, value, stored):
    """The ``value`` of the one slot that ``match`` marks (over the last axis), else
    ``stored``. An entry is in one slot at most, so a sum over the slots is that value
    exactly (a −0 comes back as +0, an equal number); XLA's CPU code for a max over the
    slots is twice as dear per step at 24 and 32 slots. (XLA fuses other multiply-adds
    around a sum than around a max: with ``rounding="fused"`` a value may differ in its
    last bit from what the max gave. RESULTS.md item 85.)"""
    return jnp.where(match.any(axis=-1), jnp.where(match, value, 0).sum(axis=-1), stored)


def update(q: jax.Array, trace, entry, scale, active=True, rounded: bool = False):
    """``e[entry] += 1; Q += scale·e`` (A.2.10: an accumulating trace, then the update in
    the listing's order ``V + (α·δ)·e``); returns ``(q, trace)``. With ``active`` false
    (traced) both come back unchanged; with ``rounded`` (static) each product ``scale·e`` is
    rounded before it is added, as in the listing (:func:`gridjax.agents.rounding.product`).

    A sparse trace puts the entry in its head slot, with the weight and value it had if it
    held it (its old slot then empty, as an unused one: no entry, weight and value 0), else
    with weight 1 and its value from ``q``, and adds to the values it holds. The head
    slot's entry, last visited ``capacity`` steps ago, leaves: updated by its own weight,
    its value goes back into ``q``."""
    entry = jnp.asarray(entry, jnp.int32)
    scale = jnp.where(active, scale, 0)
    if isinstance(trace, DenseTrace):
        weight = trace.weight.at[entry].add(jnp.asarray(active, trace.weight.dtype))
        return q + product(scale, weight, rounded), DenseTrace(weight)
    capacity, size = trace.index.shape[0], q.shape[0]
    slots = jnp.arange(capacity)
    head = trace.head
    match = trace.index == entry
    weight = jnp.where(match, trace.weight, 0).sum() + 1
    value = _held(match, trace.value, q[entry])
    leaving = trace.index[head]
    q = q.at[jnp.where(active & (leaving != entry), leaving, size)].set(
        trace.value[head] + product(scale, trace.weight[head], rounded), mode="drop")
    at_head = active & (slots == head)
    emptied = active & match
    weights = jnp.where(at_head, weight, jnp.where(emptied, 0, trace.weight))
    return q, SparseTrace(
        jnp.where(at_head, entry, jnp.where(emptied, size, trace.index)), weights,
        jnp.where(at_head, value, jnp.where(emptied, 0, trace.value))
        + product(scale, weights, rounded),
        (head + active) % capacity)


def decay_or_clear(trace, keep, factor, active=True):
    """``e ← factor·e`` when ``keep`` (the next action was greedy), else ``e ← 0``; with
    ``active`` false (traced) ``e`` is kept."""
    return trace._replace(weight=jnp.where(
        active, jnp.where(keep, factor * trace.weight, 0), trace.weight))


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
