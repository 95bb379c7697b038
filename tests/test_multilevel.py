"""The hierarchical agent with several levels (``reductions``, §7.5): two levels are the
agent as it was before levels existed, step for step; three levels learn on their own
block transitions (hand-computed values on a corridor); one compile; bad input named."""

from pathlib import Path

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from gridjax import agents, config, maps
from gridjax.env import EnvParams, GridWorld
from gridjax.pool import run_trials

SIZE, DENSITY, MAP_SEED, TRIALS, EPISODES = (20, 20), 0.2, 5, 3, 25
ENV = EnvParams(max_steps=300)
CASES = {
    "thesis": dict(variant="thesis"),
    "described": dict(variant="described", high_reward="sum", low_actions="absolute",
                      low_sees_goal=True, low_reward="direction", redirect_after=7,
                      redirect_on_collision=True),
    "reported": dict(variant="reported", high=dict(alpha=0.3), low=dict(alpha=0.9)),
    "reported_discounted": dict(variant="reported", high_reward="discounted",
                                bonus_after_high_update=True, termination="goal_cell"),
}
"""Two-level agents in several readings: ``GOLDEN`` holds their trials as the agent ran
them at commit 27210d6, before it had levels, with today's traces (``gridjax/agents/
traces.py``, whose sums XLA contracts into multiply-adds as it compiles them), under the
tests' XLA flags (conftest.py), written by :func:`write_golden`."""
GOLDEN = Path(__file__).parent / "data" / "hq_two_levels.npz"


def trials(agent, grids) -> dict:
    """``agent``'s trials, one on each of ``grids``: each episode's steps and, at the end,
    each level's values and what the agent state holds besides."""
    keys = jax.random.split(jax.random.key(1), len(grids))
    result = run_trials(keys, grids, agent, ENV, EPISODES)
    learner, state = agent.learner(*SIZE), result.agent
    high, low = jax.vmap(learner.values)(state)
    return dict(steps=result.steps, high=high, low=low, direction=state.direction,
                position=state.position, action=state.action, stay_reward=state.stay_reward,
                stay_steps=state.stay_steps, high_state=state.high.state,
                high_action=state.high.action, low_state=state.low.state,
                low_action=state.low.action, episodes=state.high.episodes)


def write_golden(path=GOLDEN):
    """Write ``GOLDEN`` from the gridjax that is imported: run as ``XLA_FLAGS=--xla_backend_
    optimization_level=0 PYTHONPATH=<27210d6's tree with this tree's gridjax/agents/
    traces.py> python tests/test_multilevel.py``."""
    grids = np.asarray(jax.vmap(lambda key: maps.random_map(key, *SIZE, DENSITY))(
        jax.random.split(jax.random.key(MAP_SEED), TRIALS)))
    arrays = {"grids": grids}
    for name, kwargs in CASES.items():
        for key, value in trials(agents.make("hierarchical", **kwargs), grids).items():
            arrays[f"{name}/{key}"] = np.asarray(value)
    np.savez_compressed(path, **arrays)


@pytest.fixture(scope="module")
def golden():
    return np.load(GOLDEN)


def test_one_reduction_however_given_is_the_same_agent():
    made = [agents.make("hierarchical", "reported", **levels) for levels in (
        dict(), dict(reduction=5), dict(reductions=[5]), dict(reductions=(5,), reduction=5))]
    assert all(agent == made[0] for agent in made)
    assert made[0].reduction == 5 and made[0].option("reductions") == (5,)
    assert made[0].params.upper == () and len(made[0].capacities) == 2


@pytest.mark.parametrize("name", CASES)
def test_two_levels_are_the_agent_before_levels_step_for_step(golden, name):
    """Every episode's steps, each level's final values and the rest of the final state
    bit for bit as the agent ran before it had levels."""
    ours = trials(agents.make("hierarchical", reductions=[5], **CASES[name]), golden["grids"])
    for key, value in ours.items():
        np.testing.assert_array_equal(value, golden[f"{name}/{key}"], err_msg=key)


# --------------------------------------------------- three levels on a corridor, by hand

CORRIDOR = maps.parse("""
    S...........
    ...........G
""")
"""Reductions (2, 4): the first high level's blocks are columns 0-1, 2-3, ..., 10-11, the
top level's 0-3, 4-7, 8-11; the goal lies in the last block of each."""
ALPHA, GAMMA = 0.5, 0.9
EAST = 1
CORRIDOR_ENV = EnvParams(obstacle_penalty=-5.0, step_penalty=-1.0, goal_reward=1000.0,
                         max_steps=50)


def three_levels(**kwargs):
    """A greedy Q-learner (λ 0) at every level, reductions (2, 4), §4.3.2's low-level
    reward, and its learner on CORRIDOR."""
    level = dict(alpha=ALPHA, lam=0.0, gamma=GAMMA, epsilon=0.0)
    agent = agents.make("hierarchical", "described", trace="dense", reductions=[2, 4],
                        high=level, low=level, low_reward="direction", **kwargs)
    return agent, agent.learner(*CORRIDOR.shape)


def test_each_level_learns_on_its_own_block_transitions():
    """East along the corridor from (0, 0) with every level preferring East (Q 1; the top
    level's 1, 2, 3 in its blocks). The first high level (state: block, direction above)
    learns at columns 2, 4, ..., 10: a step (−1) plus §4.3.2's +10 along the top's East;
    −1 plus the better-block +15 as the top enters a block of value 2 > 1; a step alone
    as the top enters the goal's block, and the goal reward in the goal's block inside
    it. The top level learns at columns 4 (a step, from its next block's value) and 8
    (the goal reward as the end of its task, no value of the block reached), and chooses
    nothing in the goal's block."""
    agent, learner = three_levels()
    _, env_state = GridWorld(*CORRIDOR.shape).reset(jax.random.key(0), CORRIDOR_ENV,
                                                     CORRIDOR)
    state = learner.init(env_state)
    first = np.zeros((6 * 4, 4))
    first[:, EAST] = 1.0  # state = block + 6 · direction above
    top = np.zeros((3, 4))
    top[:, EAST] = 1.0, 2.0, 3.0
    state = state.replace(high=state.high.replace(q=jnp.asarray(first.ravel(), float)),
                          upper=(state.upper[0].replace(table=state.upper[0].table.replace(
                              q=jnp.asarray(top.ravel(), float))),))
    state = jax.jit(learner.start_episode)(jax.random.key(1), state, agent.params, env_state)
    assert int(state.direction) == int(state.upper[0].direction) == EAST
    step = jax.jit(learner.step)
    for column in range(1, 11):
        env_state = env_state.replace(position=jnp.asarray([0, column], jnp.int32))
        state = step(jax.random.key(1 + column), state, agent.params, env_state,
                     jnp.asarray(-1.0, float), CORRIDOR_ENV)
    first_q, top_q, _ = learner.values(state)
    learnt = {0: -1 + 10, 1: -1 + 15, 2: -1 + 10, 3: -1, 4: 1000}  # block: its reward
    for block, reward in learnt.items():
        first[block + 6 * EAST, EAST] += ALPHA * (reward + GAMMA * 1 - 1)
    top[0, EAST] += ALPHA * (-1 + GAMMA * 2 - 1)
    top[1, EAST] += ALPHA * (1000 - 2)
    np.testing.assert_allclose(np.asarray(first_q).reshape(24, 4), first, rtol=1e-6)
    np.testing.assert_allclose(np.asarray(top_q).reshape(3, 4), top, rtol=1e-6)
    assert int(state.high.state) == 5 + 6 * EAST and int(state.upper[0].table.state) == 2
    assert int(state.stay_steps) == 0 and int(state.upper[0].stay_moves) == 1
    assert int(state.upper[0].stay_steps) == 2
    greedy = np.asarray(learner.greedy_values(state))  # every block under the top's East
    np.testing.assert_allclose(greedy, np.asarray(first_q)[EAST], rtol=1e-6)


def test_three_levels_compile_once_for_traced_parameters_under_vmap_and_jit():
    chex.clear_trace_counter()
    agent, learner = three_levels()
    _, env_state = GridWorld(*CORRIDOR.shape).reset(jax.random.key(0), CORRIDOR_ENV,
                                                     CORRIDOR)

    @jax.jit
    @chex.assert_max_traces(n=1)
    def batch(params, keys):
        def one(params, key):
            state = learner.start_episode(key, learner.init(env_state), params, env_state)
            moved = env_state.replace(position=jnp.asarray([0, 4], jnp.int32))
            state = learner.step(key, state, params, moved, jnp.float32(-1.0), CORRIDOR_ENV)
            return state.high.q, state.upper[0].table.q
        return jax.vmap(one)(params, keys)

    keys = jax.random.split(jax.random.key(3), 2)
    for alphas in ((0.1, 0.9), (0.5, 0.3)):
        made = [three_levels(upper=dict(alpha=a), redirect_after=k)[0].params
                for a, k in zip(alphas, (0, 4))]
        stacked = jax.tree_util.tree_map(lambda *x: jnp.stack(x), *made)
        first, top = batch(stacked, keys)
        assert first.shape == (2, 24 * 4) and top.shape == (2, 3 * 4)
    raw = dict(name="x", trials=1, episodes=1, env=dict(size=50), agent=dict(
        name="hierarchical", variant="reported", reductions=[5, 25]),
        grid={"agent.upper.alpha": [0.1, 0.7]})
    points = config.from_dict(raw).points()
    assert points[0].signature == points[1].signature
    made = [point.make_agent() for point in points]
    assert made[0].option("reductions") == (5, 25) and made[0].reduction == 5
    assert [agent.params.upper[0].alpha for agent in made] == [0.1, 0.7]
    assert made[0].params.upper[0].lam == made[0].params.high.lam


@pytest.mark.parametrize("kwargs, message", [
    (dict(reductions=[25, 5]), r"reductions: 5 after 25 is not a larger multiple of it"),
    (dict(reductions=[5, 12]), r"reductions: 12 after 5 is not a larger multiple of it"),
    (dict(reductions=[5, 5]), r"reductions: 5 after 5 is not a larger multiple of it"),
    (dict(reductions=[]), r"reductions: \[\] is not a non-empty list of integers >= 1"),
    (dict(reductions=5), r"reductions: 5 is not a non-empty list"),
    (dict(reductions=[5, 0]), r"reductions: 0 is not an integer >= 1"),
    (dict(reductions=[5, True]), r"reductions: True is not an integer >= 1"),
    (dict(reductions=[5, 25], reduction=3), r"reductions: the first, 5, is the high level's"),
    (dict(upper=dict(alpha=0.5)), r"upper: the agent has no level above the high one"),
    (dict(reductions=[2, 4], upper=[{}, {}]), r"upper: \[\{\}, \{\}\] is neither a dict"),
    (dict(reductions=[2, 4], upper=dict(mu=0.5)), r"hierarchical.upper\[0\]: unknown param"),
    (dict(reductions=[2, 4], upper=dict(alpha=2.0)), r"alpha: 2.0 is outside \[0, 1\]"),
])
def test_bad_levels_are_named(kwargs, message):
    with pytest.raises(ValueError, match=message):
        agents.make("hierarchical", "described", **kwargs)


if __name__ == "__main__":
    write_golden()
