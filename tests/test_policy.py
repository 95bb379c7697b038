"""Greedy value maps of every agent kind from hand-set tables, and recorded episodes."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from gridjax import agents, features, maps
from gridjax.agents import policy
from gridjax.env import EnvParams, GridWorld
from gridjax.playback import play_episode

MAP = maps.parse("""
    S . .
    . # .
    . . G
""")
PARAMS = EnvParams(max_steps=50)
_, STATE = jax.jit(GridWorld(3, 3, dynamic=False).reset)(jax.random.key(0), PARAMS, MAP)
greedy_map = jax.jit(policy.greedy_map)  # compiled once per agent kind
seen_features = jax.jit(jax.vmap(jax.vmap(
    lambda grid, r, c: features.feature_index(features.patch(grid, jnp.stack([r, c]),
                                                             features.CENTRED, 3)),
    (None, None, 0)), (None, 0, None)))


def with_q(agent, q_by_state_action: dict, shape=(3, 3)):
    """The agent's initial learner state with Q[state, action] set as given."""
    learner = agent.learner(*shape)
    state = learner.init(STATE)
    table = state.high if agent.name == "hierarchical" else state
    q = table.q
    for (s, a), value in q_by_state_action.items():
        q = q.at[s * 4 + a].set(value)
    table = table.replace(q=q)
    return state.replace(high=table) if agent.name == "hierarchical" else table


def test_qlambda_maps_max_and_argmax_and_forgetting_min_and_argmin():
    q = {(0, 1): 5.0, (0, 2): 3.0, (5, 2): -1.0, (5, 3): -2.0}  # cells 0 = (0,0), 5 = (1,2)
    values, actions = greedy_map(agents.make("qlambda"), with_q(agents.make("qlambda"), q), MAP)
    assert values.shape == (3, 3) and actions.dtype == jnp.int32
    assert float(values[0, 0]) == 5.0 and int(actions[0, 0]) == 1
    assert float(values[1, 2]) == 0.0 and int(actions[1, 2]) == 0  # ties: the lowest
    assert (np.asarray(actions)[[0, 1, 2], [1, 1, 1]] == 0).all()
    fq = agents.make("forgetting")
    values, actions = greedy_map(fq, with_q(fq, q), MAP)
    assert float(values[1, 2]) == -2.0 and int(actions[1, 2]) == 3
    assert float(values[0, 0]) == 0.0 and int(actions[0, 0]) == 0


def test_penalty_value_maps_v_and_the_eq_4_2_move():
    agent = agents.make("penalty_value")
    state = agent.learner(3, 3).init(STATE)  # V = Manhattan distance to the goal (2, 2)
    values, actions = greedy_map(agent, state, MAP)
    np.testing.assert_array_equal(values, [[4, 3, 2], [3, 2, 1], [2, 1, 0]])
    # (0, 0): East and South both reach V 3, East first; (0, 1): South is the obstacle
    # (+100), so East to V 2; (1, 0): East is the obstacle, so South to V 2.
    assert int(actions[0, 0]) == 1 and int(actions[0, 1]) == 1 and int(actions[1, 0]) == 2
    assert int(actions[0, 2]) == 2 and int(actions[2, 1]) == 1


def test_feature_agent_maps_the_patch_each_cell_shows():
    agent = agents.make("feature")
    seen = np.asarray(seen_features(MAP, jnp.arange(3), jnp.arange(3)))
    # Top-left corner: border above and to the left, the obstacle at (1, 1); read
    # column-major as bits, least significant first.
    corner = np.array([[1, 1, 1], [1, 0, 0], [1, 0, 1]]).T.ravel() @ (2 ** np.arange(9))
    assert seen[0, 0] == corner
    values, actions = greedy_map(agent, with_q(agent, {(int(corner), 2): 7.0}), MAP)
    # Only cells whose patch is the corner's get 7 (South).
    np.testing.assert_array_equal(np.asarray(values) == 7.0, seen == corner)
    assert int(actions[0, 0]) == 2 and float(values[0, 0]) == 7.0


def test_hierarchical_agent_maps_its_high_level_on_the_reduced_grid():
    agent = agents.make("hierarchical", reduction=2)
    grid = np.zeros((5, 5), np.int8)
    grid[4, 4] = maps.GOAL
    q = {(3, 0): 2.0, (1, 3): 1.0}  # blocks of the 3x3 reduced grid, row-major
    state = with_q(agent, q, shape=(5, 5))
    values, actions = greedy_map(agent, state, grid)
    assert values.shape == (3, 3)
    assert float(values[1, 0]) == 2.0 and int(actions[1, 0]) == 0
    assert float(values[0, 1]) == 1.0 and int(actions[0, 1]) == 3


def test_greedy_map_is_the_same_under_jit():
    agent = agents.make("qlambda")
    state = with_q(agent, {(4, 2): 1.0, (8, 3): 2.0})
    eager = policy.greedy_map(agent, state, MAP)
    jitted = greedy_map(agent, state, jnp.asarray(MAP))
    for a, b in zip(eager, jitted):
        np.testing.assert_array_equal(a, b)


def test_episode_over_follows_the_agents_termination():
    grid = np.zeros((10, 10), np.int8)
    grid[9, 9] = maps.GOAL
    state = STATE.replace(grid=jnp.asarray(grid), goal=jnp.array([9, 9]))
    in_block = state.replace(position=jnp.array([5, 6]))
    assert bool(agents.make("hierarchical").episode_over(in_block))  # block (1, 1), R 5
    assert not agents.make("qlambda").episode_over(in_block)
    on_goal = state.replace(position=jnp.array([9, 9]))
    assert bool(agents.make("qlambda").episode_over(on_goal))


@pytest.fixture(scope="module")
def still_agent():
    """Q(λ) that neither learns nor explores (α = ε = 0), its table set to walk
    (0,0) → (0,1) → (0,2) → (1,2) → (2,2)."""
    agent = agents.make("qlambda", variant="described", alpha=0.0, epsilon=0.0)
    return agent, with_q(agent, {(0, 1): 1.0, (1, 1): 1.0, (2, 2): 1.0, (5, 2): 1.0})


def test_a_recorded_episode_follows_the_greedy_path(still_agent):
    agent, state = still_agent
    episode = play_episode(jax.random.key(1), agent, state, STATE, PARAMS, max_steps=8)
    assert int(episode.length) == 4
    np.testing.assert_array_equal(episode.positions, [[0, 0], [0, 1], [0, 2], [1, 2], [2, 2],
                                                      [2, 2], [2, 2], [2, 2], [2, 2]])
    np.testing.assert_array_equal(episode.rewards, [-1, -1, -1, 1000, 0, 0, 0, 0])
    np.testing.assert_array_equal(episode.grid, MAP)
    assert int(episode.env.episode) == int(STATE.episode) + 1
    np.testing.assert_array_equal(episode.agent.q, state.q)  # α = 0: nothing learnt


def test_recorded_episodes_vmap_and_stop_at_max_steps(still_agent):
    agent, state = still_agent
    stuck = state.replace(q=jnp.zeros_like(state.q))  # all ties: North, into the border
    states = jax.tree_util.tree_map(lambda *x: jnp.stack(x), state, stuck)
    play = lambda key, agent_state: play_episode(key, agent, agent_state, STATE, PARAMS,
                                                 max_steps=8)
    episodes = jax.vmap(play)(jax.random.split(jax.random.key(2), 2), states)
    assert episodes.length.tolist() == [4, 8]
    assert (np.asarray(episodes.positions[1]) == 0).all()
    assert (np.asarray(episodes.rewards[1]) == -5).all()
    np.testing.assert_array_equal(episodes.positions[0, 4], [2, 2])


def test_greedy_maps_vmap_over_learner_states():
    agent = agents.make("qlambda")
    states = jax.tree_util.tree_map(lambda *x: jnp.stack(x), with_q(agent, {(4, 2): 1.0}),
                                    with_q(agent, {(4, 3): 1.0}))
    values, actions = jax.vmap(policy.greedy_map, in_axes=(None, 0, None))(agent, states,
                                                                            MAP)
    assert actions[:, 1, 1].tolist() == [2, 3] and values[:, 1, 1].tolist() == [1.0, 1.0]
