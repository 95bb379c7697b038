"""gridjax.env against the NumPy transcription of StepEnv and StartTrial (A.2.5, A.2.8)."""

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import reference
from gridjax import maps
from gridjax.env import RESTART_WIDTH, EnvParams, GridWorld

MAP = maps.parse("""
    S . . # .
    . # . . .
    . # G . #
    . . . . .
""")
ENV = GridWorld(*MAP.shape)
PARAMS = EnvParams(obstacle_penalty=-5.0, step_penalty=-1.0, goal_reward=1000.0,
                   max_steps=30, dynamic_period=0, density=0.2)

reset = jax.jit(ENV.reset)
step = jax.jit(ENV.step)
reset_3x3 = jax.jit(GridWorld(3, 3).reset)


def test_every_move_from_every_cell_matches_step_env():
    """All four borders, obstacles, the goal, plain moves and the no-move actions."""
    _, state = reset(jax.random.key(0), PARAMS, MAP)
    cells = np.argwhere(MAP != maps.OBSTACLE)
    actions = np.array([0, 1, 2, 3, 4, 5, 6, -1])
    pos, act = np.repeat(cells, len(actions), 0), np.tile(actions, len(cells))

    def move(position, action):
        obs, _, reward, terminated, truncated = ENV.step_env(
            state.replace(position=position), action, PARAMS)
        return obs, reward, terminated, truncated

    obs, reward, terminated, truncated = jax.jit(jax.vmap(move))(jnp.asarray(pos), act)
    seen = set()
    for p, a, o, r, t, u in zip(pos, act, np.asarray(obs), np.asarray(reward),
                                np.asarray(terminated), np.asarray(truncated)):
        expected, expected_reward = reference.step_env(MAP, tuple(p), a, -5.0, -1.0, 1000.0)
        assert tuple(o) == expected and r == expected_reward, (p, a)
        assert t == (MAP[expected] == maps.GOAL) and not u
        seen.add(expected_reward)
    assert seen == {-5.0, -1.0, 1000.0}
    assert reward.dtype == jnp.result_type(float)


def test_rewards_are_parameters():
    _, state = reset(jax.random.key(0), PARAMS, MAP)
    params = PARAMS.replace(obstacle_penalty=5.0, step_penalty=1.0, goal_reward=-1000.0)
    rewards = [float(ENV.step_env(state.replace(position=jnp.array(p)), a, params)[2])
               for p, a in [((0, 0), 0), ((0, 0), 1), ((1, 2), 2)]]
    assert rewards == [5.0, 1.0, -1000.0]


def test_start_cell_is_uniform_among_start_cells():
    grid = maps.parse("S.S\n.#.\nS.G")
    keys = jax.random.split(jax.random.key(1), 3000)
    obs, _ = jax.vmap(reset_3x3, in_axes=(0, None, None))(keys, PARAMS, grid)
    cells, counts = np.unique(np.asarray(obs), axis=0, return_counts=True)
    assert [tuple(c) for c in cells] == [(0, 0), (0, 2), (2, 0)]
    assert (abs(counts - 1000) < 4 * np.sqrt(1000 * 2 / 3)).all()


def test_without_start_cells_the_agent_starts_on_any_empty_cell():
    grid = maps.parse("..#\n.#.\n..G")
    keys = jax.random.split(jax.random.key(2), 3000)
    obs, _ = jax.vmap(reset_3x3, in_axes=(0, None, None))(keys, PARAMS, grid)
    cells, counts = np.unique(np.asarray(obs), axis=0, return_counts=True)
    assert [tuple(c) for c in cells] == [tuple(c) for c in np.argwhere(grid == maps.EMPTY)]
    assert (abs(counts - 3000 / 6) < 4 * np.sqrt(3000 / 6)).all()


def walk(state, actions, params=PARAMS, key=jax.random.key(3)):
    out = []
    for i, action in enumerate(actions):
        obs, state, reward, terminated, truncated, info = step(
            jax.random.fold_in(key, i), state, action, params)
        out.append((tuple(np.asarray(obs)), float(reward), bool(terminated), bool(truncated),
                    tuple(np.asarray(info["final_observation"]))))
    return out, state


def test_reaching_the_goal_terminates_and_starts_the_next_episode():
    _, state = reset(jax.random.key(0), PARAMS, MAP)
    path = [1, 1, 2, 2]  # (0,0) -> (0,1) -> (0,2) -> (1,2) -> (2,2) goal
    out, state = walk(state, path)
    assert [o[4] for o in out] == [(0, 1), (0, 2), (1, 2), (2, 2)]
    assert [o[1] for o in out] == [-1.0, -1.0, -1.0, 1000.0]
    assert [o[2] for o in out] == [False, False, False, True]
    assert out[-1][0] == (0, 0)  # back on the start cell
    assert int(state.episode) == 2 and int(state.time) == 0


def test_an_episode_is_truncated_after_max_steps():
    _, state = reset(jax.random.key(0), PARAMS, MAP)
    out, state = walk(state, [0] * 31)  # North from the top row: never moves
    assert [o[3] for o in out].index(True) == 29
    assert all(o[1] == -5.0 for o in out) and not any(o[2] for o in out)
    assert int(state.episode) == 2 and int(state.time) == 1


def test_a_static_random_trial_is_a_blob_map_with_a_path():
    env = GridWorld(16, 16)
    keys = jax.random.split(jax.random.key(4), 1000)
    obs, states = jax.jit(jax.vmap(env.reset, in_axes=(0, None)))(keys, PARAMS)
    assert obs.shape == (1000, 2) and states.grid.shape == (1000, 16, 16)
    assert (jax.vmap(maps.optimal_distance)(states.grid) >= 0).all()
    assert (states.map_failures == 0).all() and (states.episode == 1).all()
    starts = states.grid[jnp.arange(1000), obs[:, 0], obs[:, 1]]
    assert (starts == maps.START).all()


def test_a_dynamic_trial_redraws_the_map_every_period_keeping_start_and_goal():
    env = GridWorld(12, 12)
    params = PARAMS.replace(dynamic_period=2, max_steps=1)
    run = jax.jit(lambda key, state: env.step(key, state, 0, params))
    _, state = env.reset(jax.random.key(5), params)
    grids, episodes = [np.asarray(state.grid)], [int(state.episode)]
    for i in range(8):  # max_steps 1: every step ends an episode
        _, state, *_ = run(jax.random.key(10 + i), state)
        grids.append(np.asarray(state.grid))
        episodes.append(int(state.episode))
    assert episodes == list(range(1, 10))
    changed = [not np.array_equal(a, b) for a, b in zip(grids, grids[1:])]
    assert changed == [e % 2 == 0 for e in episodes[1:]]  # before episodes 2, 4, 6, 8
    for grid in grids:
        assert grid[tuple(np.asarray(state.start))] == maps.START
        assert grid[tuple(np.asarray(state.goal))] == maps.GOAL
        assert int(maps.optimal_distance(grid)) >= 1
    assert int(state.map_failures) == 0


def test_a_dynamic_trial_on_a_given_map_keeps_its_goal_and_start():
    params = PARAMS.replace(dynamic_period=1, max_steps=1)
    _, state = ENV.reset(jax.random.key(6), params, MAP)
    assert tuple(np.asarray(state.goal)) == (2, 2) and tuple(np.asarray(state.start)) == (0, 0)
    assert state.grid[2, 2] == maps.GOAL and state.grid[0, 0] == maps.START


def test_step_compiles_once_and_vmaps_over_a_thousand_environments():
    env = GridWorld(8, 8)

    @jax.jit
    @chex.assert_max_traces(n=1)
    def rollout(keys, params):
        def one(key):
            k_reset, k_run = jax.random.split(key)
            _, state = env.reset(k_reset, params)

            def body(state, k):
                k_act, k_step = jax.random.split(k)
                action = jax.random.randint(k_act, (), 0, 4)
                _, state, reward, terminated, truncated, _ = env.step(k_step, state, action,
                                                                      params)
                return state, (reward, terminated | truncated)

            return jax.lax.scan(body, state, jax.random.split(k_run, 50))
        return jax.vmap(one)(keys)

    keys = jax.random.split(jax.random.key(7), 1000)
    for params in (PARAMS, PARAMS.replace(step_penalty=-2.0, dynamic_period=3, max_steps=7)):
        states, (rewards, done) = rollout(keys, params)
        assert rewards.shape == (1000, 50)
    assert int(done.sum()) >= 1000 * 7  # max_steps 7: at least 7 episodes ended per lane
    assert (states.episode >= 8).all()


@pytest.mark.parametrize("field, value, message", [
    ("density", 1.5, r"density: 1.5 is outside \[0, 1\]"),
    ("density", -0.1, r"density: -0.1 is outside \[0, 1\]"),
    ("max_steps", 0, r"max_steps: 0 is not an integer in \[1, inf\]"),
    ("dynamic_period", -1, r"dynamic_period: -1 is not an integer in \[0, inf\]"),
    ("dynamic_period", 2.5, r"dynamic_period: 2.5 is not an integer"),
    ("goal_reward", float("nan"), r"goal_reward: nan is outside"),
])
def test_bad_parameters_are_named(field, value, message):
    with pytest.raises(ValueError, match=message):
        EnvParams(**{field: value})


def test_bad_maps_are_refused_at_reset():
    with pytest.raises(ValueError, match="no path from the start cell"):
        ENV.reset(jax.random.key(0), PARAMS, "S#...\n##...\n..G..\n.....")
    with pytest.raises(ValueError, match="exactly one goal"):
        ENV.reset(jax.random.key(0), PARAMS, np.zeros((4, 5), np.int8))
    with pytest.raises(ValueError, match="map: shape 3x3 does not fit this 4x5 gridworld"):
        ENV.reset(jax.random.key(0), PARAMS, "S..\n...\n..G")
    with pytest.raises(ValueError, match="at least 2x2"):
        GridWorld(1, 5)


def test_rewards_follow_jax_float_precision():
    with jax.enable_x64(True):
        _, state = ENV.reset(jax.random.key(0), PARAMS, MAP)
        reward = ENV.step_env(state, 1, PARAMS)[2]
        assert reward.dtype == jnp.float64


def test_a_density_that_leaves_no_path_is_refused_at_reset():
    env = GridWorld(8, 8, max_attempts=3)
    with pytest.raises(ValueError, match=r"density: 1 leaves no path .* in 3 attempts"):
        env.reset(jax.random.key(0), PARAMS.replace(density=1.0))


@pytest.mark.parametrize("period, density", [(0, 0.2), (1, 0.2), (2, 0.2), (1, 0.6)])
def test_a_batched_step_starts_the_ended_episodes_as_one_environment_does(period, density):
    """vmap(step), which starts only the ended episodes, lane by lane, against step of one
    environment at a time (``lax.map``: a plain ``start_episode(active=ended)``), on a
    static map (period 0: no start draws a map) and on dynamic ones (period 1: every start
    does; period 2: some lanes' do, others' not, in one step; density 0.6: some draws find
    no map, and keep the old one), params shared or batched, and vmap of vmap; more lanes
    than two batches of starts. With a concrete period of 0 the step's program has fewer
    loops than with a traced one: none for redraws."""
    env, lanes, steps = GridWorld(6, 6, generator="iid", max_attempts=2), 2 * RESTART_WIDTH + 2, 10
    keys = jax.random.split(jax.random.key(11), (steps, lanes))
    actions = jax.random.randint(jax.random.key(12), (steps, lanes), 0, 4)
    halves = lambda tree: jax.tree_util.tree_map(
        lambda x: x.reshape((2, lanes // 2) + x.shape[1:]), tree)

    @jax.jit
    def every_way(keys, state, actions, params):
        one_at_a_time = jax.lax.map(lambda a: env.step(*a, params), (keys, state, actions))
        many = jax.tree_util.tree_map(lambda x: jnp.broadcast_to(x, (lanes,) + x.shape),
                                      params)
        vmapped = jax.vmap(env.step, in_axes=(0, 0, 0, None))
        return one_at_a_time, (
            vmapped(keys, state, actions, params), jax.vmap(env.step)(keys, state, actions, many),
            jax.tree_util.tree_map(lambda x: x.reshape((lanes,) + x.shape[2:]), jax.vmap(
                vmapped, in_axes=(0, 0, 0, None))(*halves((keys, state, actions)), params)))

    params = jax.tree_util.tree_map(jnp.asarray, PARAMS.replace(max_steps=3,
                                                                 dynamic_period=period))
    _, state = jax.vmap(env.reset, in_axes=(0, None))(
        jax.random.split(jax.random.key(13), lanes), params)
    params = params.replace(density=jnp.asarray(density))
    state = state.replace(episode=state.episode + jnp.arange(lanes) % 2)  # half due at once
    if period == 0:  # with a concrete period of 0, the batched step makes no loop of redraws
        loops = lambda f, *args: str(jax.make_jaxpr(f)(keys[0], state, actions[0],
                                                       *args)).count("while[")
        concrete = jax.vmap(lambda *args: env.step(*args, PARAMS.replace(max_steps=3)))
        assert loops(concrete) < loops(jax.vmap(env.step, in_axes=(0, 0, 0, None)), params)
    ended, mixed = 0, False
    for t in range(steps):
        due = jax.vmap(env.redraw_due, in_axes=(0, None))(state, params)
        expected, batched = every_way(keys[t], state, actions[t], params)
        for got in batched:
            chex.assert_trees_all_equal(got, expected)
        state = expected[1]
        now = expected[3] | expected[4]
        ended += int(now.sum())
        mixed |= bool((now & due).any() & (now & ~due).any())
    assert 0 < ended < steps * lanes  # some lanes ended at some steps, not all
    assert mixed == (period == 2)  # a step starting both kinds, where there are both
    failures = int(state.map_failures.sum())
    assert (0 < failures < ended) if density > 0.5 else failures == 0


def test_a_batched_step_can_be_differentiated_in_its_rewards():
    """grad through vmap(step) (whose episode starts have no reverse-mode rule of their own)
    counts the steps that paid the step penalty."""
    env = GridWorld(*MAP.shape, generator="iid")
    keys = jax.random.split(jax.random.key(14), 4)
    _, state = jax.vmap(env.reset, in_axes=(0, None, None))(keys, PARAMS, MAP)
    state = state.replace(position=jnp.array([[0, 0], [0, 0], [3, 4], [2, 3]]))

    def rewards(penalty):
        params = PARAMS.replace(step_penalty=penalty, max_steps=1)
        return jax.vmap(env.step, in_axes=(0, 0, 0, None))(keys, state, jnp.arange(4),
                                                           params)[2].sum()

    # North and East from (0, 0): blocked, then a step; South from (3, 4): off the grid;
    # West from (2, 3) onto the goal
    assert float(jax.grad(rewards)(-1.0)) == 1.0
