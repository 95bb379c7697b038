"""gridjax.features against the NumPy transcription of GetArea and ReduceState."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import reference
from gridjax import features, maps

GRIDS = [maps.parse("""
    S . # . . #
    . # # . G .
    . . . # . .
    # . . . . #
    . . # . . .
"""), np.asarray(maps.random_map(jax.random.key(0), 7, 9, 0.3))]


def patches(grid, size):
    cells = np.argwhere(np.ones(grid.shape, bool))
    directions = np.array([features.CENTRED, 0, 1, 2, 3])
    pos, dirs = np.repeat(cells, len(directions), 0), np.tile(directions, len(cells))
    one = lambda p, d: (features.patch(grid, p, d, size),
                        features.feature_index(features.patch(grid, p, d, size)))
    area, index = jax.jit(jax.vmap(one))(jnp.asarray(pos), jnp.asarray(dirs))
    return pos, dirs, np.asarray(area), np.asarray(index)


@pytest.mark.parametrize("size", [1, 3, 5])
@pytest.mark.parametrize("grid", GRIDS, ids=["hand-made", "random"])
def test_patch_and_feature_index_match_get_area_in_every_direction(grid, size):
    pos, dirs, area, index = patches(grid, size)
    for p, d, a, i in zip(pos, dirs, area, index):
        expected = reference.get_area(grid, tuple(p), int(d), size)
        np.testing.assert_array_equal(a, expected, err_msg=f"cell {p}, direction {d}")
        assert i == reference.feature_number(expected)
    assert len(np.unique(index)) > 10 or size == 1


def test_patch_in_front_points_the_direction_up():
    grid = maps.parse("""
        . . # . .
        . . . . .
        . . S . G
        . . . . .
        . . . . .
    """)
    north, east = (np.asarray(features.patch(grid, (2, 2), d, 3)) for d in (0, 1))
    np.testing.assert_array_equal(north, [[1, 1, 1], [0, 1, 0], [0, 0, 0]])  # rows -1..0
    # East: columns 3..5 (5 off the map), rotated so the far column is row 0.
    np.testing.assert_array_equal(east, [[1, 1, 1], [0, 0, 0], [0, 0, 0]])


def test_feature_index_reads_bits_column_major():
    area = np.array([[1, 0, 0], [1, 0, 0], [0, 0, 1]])
    assert int(features.feature_index(area)) == 1 + 2 + 256


def test_reduce_state_matches_the_listing():
    cells = np.argwhere(np.ones((13, 11), bool))
    for r in (1, 2, 3, 5, 6):
        ours = np.asarray(jax.vmap(features.reduce_state, in_axes=(0, None))(cells, r))
        np.testing.assert_array_equal(ours, [reference.reduce_state(c, r) for c in cells])
    assert features.reduced_size(32, 32, 5) == (7, 7)


@pytest.mark.parametrize("size", [0, 2, 4])
def test_patch_size_must_be_odd(size):
    with pytest.raises(ValueError, match=f"feature_size: {size} is not an odd integer"):
        features.patch(GRIDS[0], (0, 0), 0, size)
