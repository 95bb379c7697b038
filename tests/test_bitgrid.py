"""gridjax.bitgrid against NumPy and SciPy on the same boolean grids, at widths on both sides
of a word's 32 cells; and the packed blob fill against A.2.2's loop written cell by cell."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.ndimage

from gridjax import bitgrid, maps

SHAPES = [(1, 1), (5, 7), (13, 13), (32, 32), (9, 33), (4, 64), (40, 70)]


def random_grids(shape, share, count=20, seed=0):
    return np.random.default_rng(seed).random((count,) + shape) < share


@pytest.mark.parametrize("shape", SHAPES)
def test_pack_and_unpack_are_inverse_and_count_counts(shape):
    grids = random_grids(shape, 0.5)
    packed = jax.jit(jax.vmap(bitgrid.pack))(grids)
    assert packed.shape == (len(grids), shape[0], bitgrid.words(shape[1]))
    assert packed.dtype == jnp.uint32
    np.testing.assert_array_equal(bitgrid.unpack(packed, shape[1]), grids)
    np.testing.assert_array_equal(jax.vmap(bitgrid.count)(packed), grids.sum(axis=(1, 2)))
    full = bitgrid.pack(np.ones(shape, bool))  # the bits past the last column stay 0
    assert int(bitgrid.count(full)) == shape[0] * shape[1]


@pytest.mark.parametrize("width", [1, 7, 32, 33, 70])
def test_column_span_sets_the_columns_between_its_ends_clipped_to_the_grid(width):
    span = jax.jit(jax.vmap(bitgrid.column_span, in_axes=(0, 0, None)), static_argnums=2)
    ends = np.array([(a, b) for a in range(-2, width + 2) for b in range(-2, width + 3)])
    got = bitgrid.unpack(span(ends[:, 0], ends[:, 1], width), width)
    columns = np.arange(width)
    expected = (columns >= ends[:, :1]) & (columns <= ends[:, 1:])
    np.testing.assert_array_equal(got, expected)


@pytest.mark.parametrize("shape", SHAPES)
def test_spread_is_the_four_neighbourhood_closed_at_the_border(shape):
    grids = random_grids(shape, 0.1, seed=1)
    cross = np.array([[0, 1, 0], [1, 0, 1], [0, 1, 0]])
    expected = [scipy.ndimage.convolve(g.astype(int), cross, mode="constant") > 0 for g in grids]
    in_map = bitgrid.pack(np.ones(shape, bool))
    got = jax.vmap(lambda g: bitgrid.spread(bitgrid.pack(g)) & in_map)(grids)
    np.testing.assert_array_equal(bitgrid.unpack(got, shape[1]), np.array(expected))


@pytest.mark.parametrize("shape", SHAPES)
def test_fill_reachable_is_the_connected_component_of_the_sources(shape):
    passable = random_grids(shape, 0.6, seed=2)
    rng = np.random.default_rng(3)
    sources = np.zeros_like(passable)
    for grid, source in zip(passable, sources):
        source[rng.integers(shape[0]), rng.integers(shape[1])] = True
    nothing = np.zeros_like(passable)
    fill = jax.jit(jax.vmap(lambda p, s, stop: bitgrid.unpack(
        bitgrid.fill_reachable(bitgrid.pack(p), bitgrid.pack(s), bitgrid.pack(stop))[0],
        shape[1])))
    got = np.asarray(fill(passable, sources, nothing))
    for grid, source, reached in zip(passable, sources, got):
        labels, _ = scipy.ndimage.label(grid)  # 4-connectivity
        wanted = np.isin(labels, labels[source & grid]) & (labels > 0)
        np.testing.assert_array_equal(reached, wanted)
    # with a stop cell: what is reached holds it when it is reachable, and lies in the component
    stops = np.zeros_like(passable)
    for stop in stops:
        stop[rng.integers(shape[0]), rng.integers(shape[1])] = True
    stopped = np.asarray(fill(passable, sources, stops))
    assert not (stopped & ~got).any()
    np.testing.assert_array_equal((stopped & stops).any(axis=(1, 2)),
                                  (got & stops).any(axis=(1, 2)))


def cell_by_cell_blobs(key, height, width, density):
    """A.2.2's fill over a boolean grid, with the draws of :func:`maps._blob_obstacles`."""
    n_fill, max_blob = maps.fill_target(height, width, density)
    rows, cols = np.indices((height, width))
    mask, filled = np.zeros((height, width), bool), 0
    while filled < n_fill:
        key, k_row, k_col, k_size = jax.random.split(key, 4)
        row = np.floor(jax.random.uniform(k_row) * height)
        col = np.floor(jax.random.uniform(k_col) * width)
        side = np.floor(np.sqrt(np.floor(jax.random.uniform(k_size) * max_blob + 1)))
        square = (rows >= row) & (rows <= row + side) & (cols >= col) & (cols <= col + side)
        filled += int((square & ~mask).sum())
        mask |= square
    return mask


@pytest.mark.parametrize("height, width, density", [(16, 16, 0.3), (9, 40, 0.2)])
def test_packed_blob_fill_draws_the_cell_by_cell_fill(height, width, density):
    fill = jax.jit(maps._blob_obstacles, static_argnums=(1, 2))
    for seed in range(4):
        key = jax.random.key(seed)
        np.testing.assert_array_equal(
            bitgrid.unpack(fill(key, height, width, density), width),
            cell_by_cell_blobs(key, height, width, density))
