"""Boolean grids packed 32 cells to a word, for the map generator's inner loops (A.2.2).

A grid ``bool[H, W]`` is held as ``uint32[H, ceil(W / 32)]``: column ``c`` is bit ``c % 32``
of word ``c // 32``, and the bits past column ``W − 1`` are 0. Filling a blob, counting the
filled cells and finding whether one cell can reach another then cost a few word operations
a row where the cell-by-cell forms cost a few a cell (benchmarks/RESULTS.md item 90).
Every function is pure and jittable; the grid's width is the only static argument.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

__all__ = ["column_span", "count", "fill_reachable", "pack", "spread", "unpack", "WORD",
           "words"]

WORD = 32
"""Cells a word holds."""

_ONES = np.uint32(0xFFFFFFFF)


def words(width: int) -> int:
    """Words a row of ``width`` cells takes."""
    return -(-width // WORD)


def pack(grid: jax.Array) -> jax.Array:
    """``bool[..., H, W]`` as ``uint32[..., H, words(W)]``."""
    width = grid.shape[-1]
    padded = jnp.pad(grid, [(0, 0)] * (grid.ndim - 1) + [(0, words(width) * WORD - width)])
    bits = padded.reshape(grid.shape[:-1] + (words(width), WORD)).astype(jnp.uint32)
    weights = jnp.left_shift(jnp.uint32(1), jnp.arange(WORD, dtype=jnp.uint32))
    return (bits * weights).sum(axis=-1, dtype=jnp.uint32)  # distinct bits: the sum is an or


def unpack(packed: jax.Array, width: int) -> jax.Array:
    """``uint32[..., H, words(W)]`` back to ``bool[..., H, W]``."""
    shifts = jnp.arange(WORD, dtype=jnp.uint32)
    bits = jnp.right_shift(packed[..., None], shifts) & 1
    return bits.reshape(packed.shape[:-1] + (-1,))[..., :width].astype(bool)


def column_span(first, last, width: int) -> jax.Array:
    """The row ``uint32[words(W)]`` whose columns ``first`` … ``last`` (int32, inclusive)
    are set, clipped to the grid; empty when ``last < first``."""
    starts = jnp.arange(words(width), dtype=jnp.int32) * WORD
    low = jnp.clip(first - starts, 0, WORD)
    high = jnp.clip(jnp.minimum(last + 1, width) - starts, low, WORD)
    below = lambda n: jnp.where(n >= WORD, _ONES,
                                jnp.left_shift(jnp.uint32(1), n.astype(jnp.uint32)) - 1)
    return below(high) & ~below(low)


def count(packed: jax.Array) -> jax.Array:
    """Cells set in a packed grid (int32)."""
    return jax.lax.population_count(packed).sum(dtype=jnp.int32)


def _east(x: jax.Array) -> jax.Array:
    """Every cell moved one column east; a word's top bit carries into the next word."""
    below = jnp.pad(x, [(0, 0)] * (x.ndim - 1) + [(1, 0)])[..., :-1]
    return jnp.left_shift(x, np.uint32(1)) | jnp.right_shift(below, np.uint32(WORD - 1))


def _west(x: jax.Array) -> jax.Array:
    """Every cell moved one column west; a word's bottom bit carries into the word before."""
    above = jnp.pad(x, [(0, 0)] * (x.ndim - 1) + [(0, 1)])[..., 1:]
    return jnp.right_shift(x, np.uint32(1)) | jnp.left_shift(above, np.uint32(WORD - 1))


def _south(x: jax.Array) -> jax.Array:
    """Every cell moved one row south (row + 1)."""
    return jnp.pad(x, [(0, 0)] * (x.ndim - 2) + [(1, 0), (0, 0)])[..., :-1, :]


def _north(x: jax.Array) -> jax.Array:
    """Every cell moved one row north (row − 1)."""
    return jnp.pad(x, [(0, 0)] * (x.ndim - 2) + [(0, 1), (0, 0)])[..., 1:, :]


def spread(reached: jax.Array) -> jax.Array:
    """The cells next to (4-neighbourhood) a reached cell, as one BFS ring grows.

    Cells pushed past the last column land in the padding bits; mask with the passable
    grid, whose padding bits are 0."""
    return _north(reached) | _south(reached) | _east(reached) | _west(reached)


def fill_reachable(passable: jax.Array, sources: jax.Array, stop: jax.Array):
    """BFS over packed grids (all three ``[H, Wd]``): the passable cells (4-neighbourhood)
    reachable from the passable ``sources``, grown one ring a round until none is left or
    a ``stop`` cell is reached, and the rings grown (int32), which is the stop cell's
    distance when one is reached. (Filling whole rows and columns a round, by shifts of 1,
    2, 4, … cells, takes fewer rounds but compiled twice as long, for no faster a map:
    benchmarks/RESULTS.md item 90.)"""

    def cond(carry):
        reached, frontier, _ = carry
        return frontier.any() & ~(reached & stop).any()

    def body(carry):
        reached, frontier, rings = carry
        new = spread(frontier) & passable & ~reached
        return reached | new, new, rings + 1

    reached = sources & passable
    reached, _, rings = jax.lax.while_loop(cond, body, (reached, reached, jnp.int32(0)))
    return reached, rings
