"""What the feature-based and hierarchical agents perceive (thesis §4.2–4.3):
ReduceState (A.2.11) and the obstacle patch of GetArea (A.2.13) with its feature index.

Directions are actions (0 North, 1 East, 2 South, 3 West) or ``CENTRED`` (the listing's
direction 0). All functions are pure and jittable; ``size`` is static, ``direction`` may be
traced.
"""

from __future__ import annotations

import chex
import jax
import jax.numpy as jnp
import numpy as np

from gridjax import maps
from gridjax.maps import MOVES

__all__ = ["CENTRED", "feature_index", "in_patch", "patch", "reduce_state", "reduced_size"]

CENTRED = -1
"""The direction of a patch centred on the agent (GetArea's Direction 0)."""


def reduce_state(position, reduction) -> jax.Array:
    """The high-level state of a cell, ``ceil(x / R)`` in the listing's 1-based indices:
    ``position // R`` in 0-based ones (ReduceState, A.2.11)."""
    return jnp.asarray(position) // reduction


def reduced_size(height: int, width: int, reduction: int) -> tuple[int, int]:
    """The shape of the reduced grid, ``(ceil(H / R), ceil(W / R))`` (InitAgent, A.2.4)."""
    return -(-height // reduction), -(-width // reduction)


def _rotations(size: int) -> np.ndarray:
    """For k = 0..3, the flat indices that read a size×size patch rotated k times
    counter-clockwise (Matlab's and NumPy's rot90)."""
    index = np.arange(size * size).reshape(size, size)
    return np.stack([np.rot90(index, k).ravel() for k in range(4)])


def patch(grid: jax.Array, position, direction, size: int) -> jax.Array:
    """The ``size`` × ``size`` obstacle patch GetArea (A.2.13) returns: ``int8``, 1 for an
    obstacle or a cell outside the map, 0 for a free cell (start and goal count as free).

    ``CENTRED``: the patch centred on the agent. An action: the ``size`` rows (or columns)
    just beyond the agent in that direction, centred across it, rotated counter-clockwise
    ``direction`` times so that the direction points up (row 0 is the farthest row).
    ``size`` must be odd (the listing rounds an even one up).
    """
    grid = jnp.asarray(grid)
    chex.assert_rank(grid, 2)
    if size < 1 or size % 2 == 0:
        raise ValueError(f"feature_size: {size} is not an odd integer >= 1")
    obstacles = jnp.pad(grid == maps.OBSTACLE, size, constant_values=True).astype(jnp.int8)
    direction = jnp.asarray(direction, jnp.int32)
    corner = _corner(position, direction, size) + size
    window = jax.lax.dynamic_slice(obstacles, (corner[0], corner[1]), (size, size))
    turns = jnp.where(_centred(direction), 0, direction)
    return window.ravel()[jnp.asarray(_rotations(size))[turns]].reshape(size, size)


def _centred(direction) -> jax.Array:
    return (direction < 0) | (direction >= len(MOVES))


def _corner(position, direction, size: int) -> jax.Array:
    """The cell of the patch's unrotated window with the least row and column (the
    listing's xbl), which may lie outside the map."""
    direction = jnp.asarray(direction, jnp.int32)
    move = jnp.where(_centred(direction), 0, jnp.asarray(MOVES)[jnp.clip(direction, 0, 3)])
    offset = jnp.where(move == 0, -(size // 2), jnp.where(move > 0, 1, -size))
    return jnp.asarray(position, jnp.int32) + offset


def in_patch(cell, position, direction, size: int) -> jax.Array:
    """Whether ``cell`` lies within the patch :func:`patch` reads at ``position`` in
    ``direction``: bool."""
    corner = _corner(position, direction, size)
    cell = jnp.asarray(cell, jnp.int32)
    return ((cell >= corner) & (cell < corner + size)).all()


def feature_index(area: jax.Array) -> jax.Array:
    """The feature number of a patch, in [0, 2**(size²)): its cells read column-major (as
    Matlab's ``A(:)``) as binary digits, least significant first. The thesis never lists
    DecodeFeature; this is gridjax's choice (the listing's number would be this + 1)."""
    area = jnp.asarray(area)
    chex.assert_rank(area, 2)
    bits = area.T.ravel().astype(jnp.int32)
    return jnp.sum(bits << jnp.arange(bits.size, dtype=jnp.int32))
