"""gridjax.maps against the NumPy transcription of RandomMap and OptimalDist (A.2.2–A.2.3)."""

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.ndimage

import reference
from gridjax import maps

SIZE = 16
DENSITY = 0.3  # high enough that about a fifth of the drawn maps are rejected
N_MAPS = 600

optimal_distance = jax.jit(jax.vmap(maps.optimal_distance))
sample_maps = jax.jit(jax.vmap(maps.sample_map, in_axes=(0, None, None, None)),
                      static_argnums=(1, 2))


# ----------------------------------------------------------------------------- parse

def test_parse_reads_text_and_arrays_alike():
    text = """
        S . # .
        . # G .
    """
    grid = maps.parse(text)
    assert grid.dtype == np.int8
    np.testing.assert_array_equal(grid, [[3, 0, 1, 0], [0, 1, 2, 0]])
    np.testing.assert_array_equal(maps.parse(grid.tolist()), grid)
    np.testing.assert_array_equal(maps.parse(maps.to_text(grid)), grid)


@pytest.mark.parametrize("bad, message", [
    ([[2, 0], [0, 2]], r"exactly one goal \(code 2\), found 2 at \(row 0, column 0\), \(row 1"),
    ([[0, 0], [0, 3]], r"exactly one goal \(code 2\), found 0"),
    ([[2, 0], [7, 3]], r"code 7 at row 1, column 0 is not one of"),
    ([[2]], r"at least 2x2, got 1x1"),
    ([2, 0, 3], r"2-D array, got 1 dimensions"),
    ("S.\nG", r"row 1 has 1 cells, row 0 has 2"),
    ("S.\nGx", r"character 'x' at row 1, column 1"),
    ([[2.5, 0], [0, 3]], r"code 2.5 at row 0, column 0"),
])
def test_parse_rejects_bad_maps_naming_what_and_where(bad, message):
    with pytest.raises(ValueError, match=message):
        maps.parse(bad)


def test_check_playable_names_a_cut_off_start():
    maps.check_playable("S.#G\n..#.\n....")
    with pytest.raises(ValueError, match="no path from the start cell at row 0, column 0"):
        maps.check_playable("S#G\n##.")
    with pytest.raises(ValueError, match="no start cell and no empty cell"):
        maps.check_playable("##G\n##.".replace(".", "#"))


# ----------------------------------------------------------------------------- distances

def reference_maps(count, size, density, seed, stats=None):
    rng = np.random.default_rng(seed)
    grids = []
    for _ in range(count):
        record = {}
        grids.append(reference.random_map(size, size, density, rng.random, stats=record))
        if stats is not None:
            stats.append(record)
    return np.stack(grids).astype(np.int8)


@pytest.fixture(scope="module")
def reference_sample():
    stats = []
    grids = reference_maps(N_MAPS, SIZE, DENSITY, seed=1, stats=stats)
    return grids, stats


def test_bfs_equals_reference_optimal_dist(reference_sample):
    grids, _ = reference_sample
    cut = grids[300:350].copy()  # the goal walled in: -1 is the answer
    for grid in cut:
        goal = tuple(np.argwhere(grid == maps.GOAL)[0])
        for dr, dc in reference_moves():
            r, c = goal[0] + dr, goal[1] + dc
            if 0 <= r < SIZE and 0 <= c < SIZE and grid[r, c] != maps.START:
                grid[r, c] = maps.OBSTACLE
    keys = jax.random.split(jax.random.key(5), 100)
    mazes = jax.vmap(lambda k: maps.random_map(k, SIZE, SIZE, 0.4, generator="iid"))(keys)
    everything = np.concatenate([grids[:300], cut, np.asarray(mazes)])
    expected = [reference.optimal_dist(grid) for grid in everything]
    assert expected.count(-1) >= 40 and max(expected) > 2 * SIZE
    np.testing.assert_array_equal(optimal_distance(jnp.asarray(everything)), expected)


def test_several_start_cells_give_the_nearest_ones_distance(reference_sample):
    """The listing's passes lock a cell's distance on first reach, so with several start
    cells OptimalDist can overstate (a thesis defect; its random maps have one start). BFS
    gives the nearest start's distance: the least of the listing's single-start answers."""
    grids, _ = reference_sample
    rng = np.random.default_rng(2)
    several = grids[:60].copy()
    nearest = []
    for grid in several:
        free = np.argwhere(grid == maps.EMPTY)
        for cell in free[rng.choice(len(free), 3, replace=False)]:
            grid[tuple(cell)] = maps.START
        singles = []
        for cell in np.argwhere(grid == maps.START):
            single = np.where(grid == maps.START, maps.EMPTY, grid)
            single[tuple(cell)] = maps.START
            singles.append(reference.optimal_dist(single))
        reached = [d for d in singles if d >= 0]
        nearest.append(min(reached) if reached else -1)
    ours = np.asarray(optimal_distance(jnp.asarray(several)))
    np.testing.assert_array_equal(ours, nearest)
    listing = np.array([reference.optimal_dist(grid) for grid in several])
    assert (ours <= listing).all() and (ours < listing).any()


def reference_moves():
    return [reference.decode_action(a) for a in range(4)]


def test_distance_field_is_a_shortest_path_field(reference_sample):
    grids, _ = reference_sample
    fields = jax.jit(jax.vmap(maps.distance_field))(grids[:50],
                                                    jax.vmap(maps.goal_position)(grids[:50]))
    for grid, dist in zip(grids[:50], np.asarray(fields)):
        assert (dist[grid == maps.OBSTACLE] == -1).all()
        assert dist[grid == maps.GOAL].item() == 0
        start = tuple(np.argwhere(grid == maps.START)[0])
        assert dist[start] == reference.optimal_dist(grid)
        padded = np.pad(dist, 1, constant_values=-1)
        neighbours = np.stack([padded[:-2, 1:-1], padded[2:, 1:-1],
                               padded[1:-1, :-2], padded[1:-1, 2:]])
        reached = dist > 0
        # Each reached cell has a neighbour one move closer, and none two or more closer.
        closer = np.where(neighbours >= 0, neighbours, np.iinfo(np.int32).max).min(axis=0)
        np.testing.assert_array_equal(closer[reached], dist[reached] - 1)
        # Unreached free cells have no reached neighbour.
        assert ((neighbours >= 0).any(axis=0) <= (dist >= 0) | (grid == maps.OBSTACLE)).all()


def test_distance_field_from_an_obstacle_is_unreachable_everywhere():
    grid = maps.parse("S#\n.G")
    assert (np.asarray(maps.distance_field(grid, (0, 1))) == -1).all()
    np.testing.assert_array_equal(maps.distance_field(grid, (1, 1)), [[2, -1], [1, 0]])


# ----------------------------------------------------------------------------- random_map

def components(grids):
    """Sizes of the 4-connected obstacle components of each map."""
    sizes = []
    for grid in grids:
        labels, count = scipy.ndimage.label(grid == maps.OBSTACLE)
        sizes.append(np.bincount(labels.ravel())[1:])
    return sizes


def assert_same_mean(ours, theirs, name, z=4.0):
    ours, theirs = np.asarray(ours, float), np.asarray(theirs, float)
    error = np.sqrt(ours.var() / len(ours) + theirs.var() / len(theirs))
    assert abs(ours.mean() - theirs.mean()) <= z * error, (
        f"{name}: gridjax {ours.mean():.3f} vs reference {theirs.mean():.3f} (se {error:.3f})")


def test_random_map_statistics_match_the_reference_generator(reference_sample):
    theirs, stats = reference_sample
    sample = sample_maps(jax.random.split(jax.random.key(0), N_MAPS), SIZE, SIZE, DENSITY)
    assert bool(sample.found.all())
    ours = np.asarray(sample.grid)
    for grids in (ours, theirs):
        assert ((grids == maps.GOAL).sum(axis=(1, 2)) == 1).all()
        assert ((grids == maps.START).sum(axis=(1, 2)) == 1).all()
    assert_same_mean((ours == maps.OBSTACLE).sum(axis=(1, 2)),
                     (theirs == maps.OBSTACLE).sum(axis=(1, 2)), "obstacle count")
    ours_sizes, theirs_sizes = components(ours), components(theirs)
    assert_same_mean([len(s) for s in ours_sizes], [len(s) for s in theirs_sizes],
                     "obstacle components per map")
    assert_same_mean([s.max() for s in ours_sizes], [s.max() for s in theirs_sizes],
                     "largest obstacle component")
    assert_same_mean(np.asarray(sample.attempts) > 1, [s["attempts"] > 1 for s in stats],
                     "share of maps needing a redraw")
    assert_same_mean(np.asarray(sample.attempts), [s["attempts"] for s in stats],
                     "attempts per map")
    assert 0.05 < np.mean([s["attempts"] > 1 for s in stats]) < 0.6  # the test has teeth
    assert_same_mean(optimal_distance(ours), [reference.optimal_dist(g) for g in theirs[:300]],
                     "optimal distance")


def test_random_map_keeps_a_given_start_and_goal_and_always_has_a_path():
    keys = jax.random.split(jax.random.key(3), 1000)
    grids = jax.jit(jax.vmap(lambda k: maps.random_map(k, SIZE, SIZE, DENSITY, (2, 3),
                                                       (14, 1))))(keys)
    assert grids.shape == (1000, SIZE, SIZE) and grids.dtype == jnp.int8
    assert (grids[:, 2, 3] == maps.START).all() and (grids[:, 14, 1] == maps.GOAL).all()
    assert ((grids == maps.START).sum(axis=(1, 2)) == 1).all()
    assert (optimal_distance(grids) >= 13).all()
    assert len({np.asarray(g).tobytes() for g in grids}) == 1000


def test_random_map_compiles_once_for_every_density_and_key():
    @jax.jit
    @chex.assert_max_traces(n=1)
    def draw(key, density):
        return maps.random_map(key, 8, 8, density)

    obstacles = [int((draw(jax.random.key(i), d) == maps.OBSTACLE).sum())
                 for i, d in enumerate([0.0, 0.1, 0.2, 0.3])]
    assert obstacles[0] == 0 and obstacles[3] > obstacles[1]


def test_density_zero_gives_no_obstacles():
    grid = np.asarray(maps.random_map(jax.random.key(0), 8, 8, 0.0))
    assert (grid == maps.OBSTACLE).sum() == 0


@pytest.mark.parametrize("height, width, density, n_fill, max_blob", [
    (32, 32, 0.2, 204.8, 13), (16, 30, 0.1, 48, 3), (16, 16, 0.25, 64, 4), (8, 8, 0.0, 0, 0)])
def test_fill_target_is_the_listings_float64_value(height, width, density, n_fill, max_blob):
    filled, largest = maps.fill_target(height, width, density)
    assert float(filled) == pytest.approx(n_fill, rel=1e-5) and float(filled) <= n_fill
    assert int(largest) == max_blob


def test_iid_generator_fills_cells_with_the_given_probability():
    keys = jax.random.split(jax.random.key(4), 400)
    grids = jax.vmap(lambda k: maps.random_map(k, SIZE, SIZE, 0.1, generator="iid"))(keys)
    share = np.asarray((grids == maps.OBSTACLE).mean(axis=(1, 2)))
    assert abs(share.mean() - 0.1) < 0.01
    assert (optimal_distance(grids) >= 0).all()


@pytest.mark.parametrize("density, message", [
    (1.5, r"density: 1.5 is outside \[0, 1\]"),
    (-0.1, r"density: -0.1 is outside \[0, 1\]"),
])
def test_random_map_rejects_a_density_outside_the_unit_interval(density, message):
    with pytest.raises(ValueError, match=message):
        maps.random_map(jax.random.key(0), 8, 8, density)


def test_random_map_raises_when_no_map_has_a_path():
    with pytest.raises(ValueError, match=r"density: 1 leaves no path .* in 20 attempts"):
        maps.random_map(jax.random.key(0), 8, 8, 1.0, start=(0, 0), goal=(7, 7),
                        max_attempts=20)
    sample = maps.sample_map(jax.random.key(0), 8, 8, 1.0, (0, 0), (7, 7), max_attempts=20)
    assert not bool(sample.found) and int(sample.attempts) == 20


@pytest.mark.parametrize("kwargs, message", [
    (dict(start=(8, 0)), r"start: \(8, 0\) is outside the 8x8 map"),
    (dict(goal=(0, -1)), r"goal: \(0, -1\) is outside the 8x8 map"),
    (dict(generator="maze"), r"generator: 'maze' is not one of"),
])
def test_random_map_rejects_bad_arguments(kwargs, message):
    with pytest.raises(ValueError, match=message):
        maps.random_map(jax.random.key(0), 8, 8, 0.2, **kwargs)


def test_inactive_sample_draws_nothing():
    sample = maps.sample_map(jax.random.key(0), 8, 8, 0.2, active=False)
    assert int(sample.attempts) == 0 and not bool(sample.found)


@pytest.mark.parametrize("generator, fixed", [("blob", False), ("iid", True)])
def test_a_batch_of_draws_draws_each_lanes_maps_as_one_draw_does(generator, fixed):
    """vmap(sample_map), which makes the lanes' next attempts DRAW_WIDTH at a time, against
    one draw at a time (lax.map): more lanes than two gatherings, some inactive, densities
    batched up to 0.6 (draws that exhaust their attempts), start and goal drawn or fixed
    per lane, a key shared by all lanes, vmap of vmap, and a draw in a batched cond."""
    lanes, height, width = 2 * maps.DRAW_WIDTH + 5, 6, 9
    keys = jax.random.split(jax.random.key(21), lanes)
    density = jnp.linspace(0.0, 0.6, lanes)
    active = jnp.arange(lanes) % 5 != 1
    cells = jax.random.randint(jax.random.key(22), (lanes, 2, 2), 0, jnp.array([height, width]))
    start, goal = (cells[:, 0], cells[:, 1]) if fixed else (None, None)
    draw = lambda k, d, s, g, a: maps.sample_map(k, height, width, d, s, g, generator=generator,
                                                 max_attempts=4, active=a)
    if fixed:
        args = (keys, density, start, goal, active)
        one = lambda args: draw(*args)
    else:
        args = (keys, density, active)
        one = lambda args: draw(args[0], args[1], None, None, args[2])
    batch = lambda *args: one(args)
    halves = lambda tree: jax.tree_util.tree_map(lambda x: x[:lanes - 1].reshape(
        (2, (lanes - 1) // 2) + x.shape[1:]), tree)
    whole = lambda tree: jax.tree_util.tree_map(lambda x: x.reshape((-1,) + x.shape[2:]), tree)

    @jax.jit
    def every_way(args):
        shared = jax.vmap(batch, in_axes=(None,) + (0,) * (len(args) - 1))(args[0][0],
                                                                           *args[1:])
        # a cond on a batched predicate runs both branches batched, constants included
        in_cond = jax.vmap(lambda *args: jax.lax.cond(args[1] > 0.3, batch, batch, *args))
        return (jax.lax.map(one, args), jax.vmap(batch)(*args),
                whole(jax.vmap(jax.vmap(batch))(*halves(args))),
                jax.lax.map(one, (jnp.broadcast_to(args[0][0], (lanes,)),) + args[1:]), shared,
                in_cond(*args))

    alone, batched, nested, alone_shared, shared, in_cond = every_way(args)
    chex.assert_trees_all_equal(batched, alone)
    chex.assert_trees_all_equal(in_cond, alone)
    chex.assert_trees_all_equal(nested, jax.tree_util.tree_map(lambda x: x[:lanes - 1], alone))
    chex.assert_trees_all_equal(shared, alone_shared)
    assert (alone.attempts[~active] == 0).all()
    assert ((alone.attempts == 4) & ~alone.found & active).any()  # some ran out of attempts
    assert (alone.attempts > 1).any() and alone.found.any()


@pytest.mark.parametrize("max_attempts", [0, 2])
def test_a_batch_narrower_than_a_gathering_draws_as_one_draw_does(max_attempts):
    """Fewer lanes than DRAW_WIDTH, ``active`` shared by all lanes, and no attempt at all."""
    keys = jax.random.split(jax.random.key(23), 3)
    draw = lambda k: maps.sample_map(k, 6, 6, 0.5, max_attempts=max_attempts, active=True)
    batched, alone = jax.jit(lambda keys: (jax.vmap(draw)(keys), jax.lax.map(draw, keys)))(keys)
    chex.assert_trees_all_equal(batched, alone)
    assert (alone.attempts == 0).all() == (max_attempts == 0)


def test_sample_map_can_be_differentiated_through_in_its_density():
    """A map has no derivative in its density: grad through a draw, alone or batched, sees
    only what the caller does with the density."""
    keys = jax.random.split(jax.random.key(24), 5)
    kept = lambda key, density: jnp.where(maps.sample_map(key, 6, 6, density).found, density,
                                          0.0)
    alone, batched, found = jax.jit(lambda keys: (
        jax.grad(kept, argnums=1)(keys[0], 0.2),
        jax.grad(lambda d: jax.vmap(kept, in_axes=(0, None))(keys, d).sum())(0.2),
        jax.vmap(lambda k: maps.sample_map(k, 6, 6, 0.2).found)(keys)))(keys)
    assert float(alone) == float(found[0]) and float(batched) == float(found.sum())


def cell_by_cell_sample(key, height, width, density, start=None, goal=None, max_attempts=50):
    """RandomMap (A.2.2) cell by cell, with :func:`maps.sample_map`'s draws: the blob fill of
    test_bitgrid, the start and goal written over it, the path test by SciPy's labels."""
    from test_bitgrid import cell_by_cell_blobs

    def cell(key, given):
        if given is not None:
            return tuple(given)
        return tuple(int(jax.random.randint(k, (), 0, n, dtype=jnp.int32))
                     for k, n in zip(jax.random.split(key), (height, width)))

    grid, attempts, found = np.zeros((height, width), np.int8), 0, False
    while not found and attempts < max_attempts:
        key, k_attempt = jax.random.split(key)
        k_fill, k_start, k_goal = jax.random.split(k_attempt, 3)
        s, g = cell(k_start, start), cell(k_goal, goal)
        grid = np.where(cell_by_cell_blobs(k_fill, height, width, density), maps.OBSTACLE,
                        maps.EMPTY).astype(np.int8)
        grid[s], grid[g] = maps.START, maps.GOAL
        labels, _ = scipy.ndimage.label(grid != maps.OBSTACLE)
        found, attempts = bool((grid == maps.START).any() and labels[s] == labels[g]), attempts + 1
    return grid, attempts, found


@pytest.mark.parametrize("height, width, density, start, goal, max_attempts", [
    (9, 40, 0.3, None, None, 50), (2, 33, 0.2, (0, 0), (1, 32), 50),
    (40, 70, 0.25, None, None, 50), (8, 8, 1.0, (0, 0), (7, 7), 3),
    (6, 6, 0.2, (2, 2), (2, 2), 3), (5, 35, 0.0, None, None, 50)])
def test_sample_map_draws_the_cell_by_cell_generators_maps(height, width, density, start, goal,
                                                           max_attempts):
    draw = jax.jit(jax.vmap(lambda k: maps.sample_map(k, height, width, density, start, goal,
                                                      max_attempts=max_attempts)))
    keys = jax.random.split(jax.random.key(height * width), 2)
    sample = draw(keys)
    for key, grid, attempts, found in zip(keys, *sample):
        want = cell_by_cell_sample(key, height, width, density, start, goal, max_attempts)
        np.testing.assert_array_equal(grid, want[0])
        assert (int(attempts), bool(found)) == want[1:]
    # the packed BFS's distance is the one the cell-by-cell BFS finds from the start cell
    fields = jax.vmap(lambda g: maps.distance_field(g, maps.goal_position(g)))(sample.grid)
    starts = jnp.argmax((sample.grid == maps.START).reshape(len(keys), -1), axis=1)
    from_start = np.where(sample.found, fields.reshape(len(keys), -1)[jnp.arange(len(keys)),
                                                                      starts], -1)
    np.testing.assert_array_equal(optimal_distance(sample.grid), from_start)


def test_sample_map_in_float64_draws_the_cell_by_cell_generators_maps():
    with jax.enable_x64(True):
        key = jax.random.key(5)
        sample = jax.jit(lambda k: maps.sample_map(k, 9, 40, 0.3))(key)
        grid, attempts, found = cell_by_cell_sample(key, 9, 40, 0.3)
        np.testing.assert_array_equal(sample.grid, grid)
        assert (int(sample.attempts), bool(sample.found)) == (attempts, found)
