"""The feature-based and hierarchical agents against the NumPy transcription of the listing
(A.2.4–A.2.13, A.3.3), in float64."""

import json
from pathlib import Path

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import reference
import reference_agents
from gridjax import agents, config, maps
from gridjax.agents.hierarchical import LOW_ACTIONS
from gridjax.env import EnvParams, GridWorld
from gridjax.pool import run_trial, run_trials

REWARDS = (-5.0, -1.0, 1000.0)
N_EPISODES = 25
MAX_STEPS = 300

trial = jax.jit(run_trial, static_argnums=4)


def grids(size=(10, 12), count=3, density=0.2, seed=21):
    rng = np.random.default_rng(seed)
    return [reference.random_map(*size, density, rng.random).astype(np.int8)
            for _ in range(count)]


def env_params(max_steps=MAX_STEPS):
    return EnvParams(obstacle_penalty=REWARDS[0], step_penalty=REWARDS[1],
                     goal_reward=REWARDS[2], max_steps=max_steps)


def listing_hq(grid, high, low, reduction, n_episodes=N_EPISODES, rng=None,
               max_steps=MAX_STEPS):
    rand = (rng or np.random.default_rng(0)).random
    return reference_agents.run_trial("HQ", grid, REWARDS, tuple(high) + (reduction,),
                                      n_episodes, max_steps, rand, params2=tuple(low) + (3,))


@pytest.mark.parametrize("trace", ["dense", "exact"])
def test_greedy_feature_agent_matches_the_listing(trace):
    with jax.enable_x64(True):
        agent = agents.make("feature", epsilon=0.0, trace=trace)
        for grid in grids():
            listing = reference_agents.run_trial("FB", grid, REWARDS, (0.7, 0.5, 0.9, 0.0, 3),
                                                 N_EPISODES, MAX_STEPS,
                                                 np.random.default_rng(0).random)
            ours = trial(jax.random.key(0), grid, agent, env_params(), N_EPISODES)
            np.testing.assert_array_equal(ours.steps, listing["steps"])
            values = agent.learner(*grid.shape).values(ours.agent)
            np.testing.assert_allclose(values, listing["agent"]["F"], rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("reduction, high, low", [
    (5, (0.7, 0.5, 0.9, 0.0), (0.7, 0.5, 0.9, 0.0)),
    (3, (0.3, 0.5, 0.9, 0.0), (0.9, 0.7, 0.9, 0.0)),
])
def test_greedy_hierarchical_agent_matches_the_listing_stuck_trials_included(reduction, high,
                                                                            low):
    capped = 0
    with jax.enable_x64(True):
        agent = agents.make("hierarchical", trace="dense", reduction=reduction,
                            high=dict(zip(("alpha", "lam", "gamma", "epsilon"), high)),
                            low=dict(zip(("alpha", "lam", "gamma", "epsilon"), low)))
        for grid in grids() + grids((16, 16), 2, 0.2, seed=3):
            listing = listing_hq(grid, high, low, reduction)
            ours = trial(jax.random.key(0), grid, agent, env_params(), N_EPISODES)
            np.testing.assert_array_equal(ours.steps, listing["steps"])
            high_q, low_q = agent.learner(*grid.shape).values(ours.agent)
            np.testing.assert_allclose(high_q, listing["agent"]["high"]["V"], rtol=1e-12,
                                       atol=1e-9)
            np.testing.assert_allclose(low_q, listing["agent"]["low"]["F"], rtol=1e-12,
                                       atol=1e-9)
            capped += int((listing["steps"] == MAX_STEPS + 1).sum())
    assert capped > 0  # the listing's HQ gets stuck, and so does ours, in the same episodes


def test_exploring_hierarchical_agent_agrees_with_the_listing_in_distribution():
    grid = grids((8, 10), 1, seed=4)[0]
    rng = np.random.default_rng(8)
    high = low = (0.7, 0.5, 0.9, 0.1)
    listing = np.array([listing_hq(grid, high, low, 3, 8, rng, max_steps=150)["steps"]
                        for _ in range(40)])
    agent = agents.make("hierarchical", reduction=3, high=dict(epsilon=0.1),
                        low=dict(epsilon=0.1))
    keys = jax.random.split(jax.random.key(9), 400)
    ours = np.asarray(run_trials(keys, grid, agent, env_params(150), 8).steps)
    for episodes in (slice(0, 2), slice(2, 8)):
        a, b = ours[:, episodes].mean(axis=1), listing[:, episodes].mean(axis=1)
        se = np.sqrt(a.var() / len(a) + b.var() / len(b))
        assert abs(a.mean() - b.mean()) <= 4 * se, (episodes, a.mean(), b.mean())


def test_described_hierarchical_agent_gets_stuck_less_than_the_listings():
    """Measured: at 16x16, density 0.2, 400 steps, the thesis variant capped 48 % of
    episodes and the described one 24 % (with goal-cell termination 70 % and 45 %)."""
    keys = jax.random.split(jax.random.key(10), 24)
    grid_keys = jax.random.split(jax.random.key(11), 24)
    grid_batch = jax.vmap(lambda k: maps.random_map(k, 16, 16, 0.2))(grid_keys)
    params = env_params(max_steps=400)
    capped = {}
    for variant in ("thesis", "described"):
        agent = agents.make("hierarchical", variant)
        steps = np.asarray(run_trials(keys, grid_batch, agent, params, 20).steps)
        capped[variant] = (steps >= 400).mean()
    assert 0.2 < capped["thesis"] and capped["described"] < 0.75 * capped["thesis"], capped


def test_each_quirk_is_its_own_option():
    thesis = dict(agents.make("hierarchical").options)
    described = dict(agents.make("hierarchical", "described").options)
    for quirk in agents.QUIRKS:
        assert thesis[quirk] is True and described[quirk] is False
        one = dict(agents.make("hierarchical", **{quirk: False}).options)
        assert [k for k in agents.QUIRKS if one[k] != thesis[k]] == [quirk]
    assert thesis["termination"] == described["termination"] == "goal_block"
    assert dict(agents.make("qlambda").options)["termination"] == "goal_cell"


@pytest.mark.parametrize("name, kwargs, message", [
    ("feature", dict(feature_size=2), r"feature_size: 2 is not an odd integer >= 1"),
    ("feature", dict(feature_size=0), r"feature_size: 0 is not an odd integer >= 1"),
    ("hierarchical", dict(reduction=0), r"reduction: 0 is not an integer >= 1"),
    ("hierarchical", dict(high=dict(alpha=1.5)), r"alpha: 1.5 is outside \[0, 1\]"),
    ("hierarchical", dict(low=dict(mu=0.5)), r"hierarchical.low: unknown parameter 'mu'"),
    ("hierarchical", dict(alpha=0.5), r"hierarchical: unknown parameter or option 'alpha'"),
    ("hierarchical", dict(no_wrap_around="yes"), r"no_wrap_around: 'yes' is not a bool"),
])
def test_bad_parameters_are_named(name, kwargs, message):
    with pytest.raises(ValueError, match=message):
        agents.make(name, **kwargs)


# ------------------------------------------------ the readings of what the text leaves open

CORRIDOR = maps.parse("""
    .........
    S.......G
    .........
""")
"""Three 3 × 3 blocks (R = 3): the start's (columns 0-2), the next (3-5), the goal's."""
GAMMA, ALPHA = 0.9, 0.5
ENV = EnvParams(obstacle_penalty=-5.0, step_penalty=-1.0, goal_reward=1000.0, max_steps=50)


def hq(variant="described", **kwargs):
    """An HQ on CORRIDOR with R = 3, greedy, its tables dense, and its learner."""
    greedy = dict(alpha=ALPHA, gamma=GAMMA, epsilon=0.0)
    agent = agents.make("hierarchical", variant, trace="dense", reduction=3, high=greedy,
                        low=greedy, **kwargs)
    return agent, agent.learner(*CORRIDOR.shape)


def started(agent, learner, high_q=None):
    """The agent's state at the first episode's start on CORRIDOR, from (1, 0), with the
    high level's Q optionally set (float[2, 4]); and the environment's state."""
    _, env_state = GridWorld(*CORRIDOR.shape).reset(jax.random.key(0), ENV, CORRIDOR)
    state = learner.init(env_state)
    if high_q is not None:
        state = state.replace(high=state.high.replace(q=jnp.asarray(high_q, float).ravel()))
    return learner.start_episode(jax.random.key(1), state, agent.params, env_state), env_state


def walk(agent, learner, state, env_state, cells, rewards):
    """The agent's state after steps that took it to ``cells`` with ``rewards``."""
    for i, (cell, reward) in enumerate(zip(cells, rewards)):
        env_state = env_state.replace(position=jnp.asarray(cell, jnp.int32))
        state = learner.step(jax.random.key(2 + i), state, agent.params, env_state,
                             jnp.asarray(reward, float), ENV)
    return state


@pytest.mark.parametrize("high_reward, learnt", [
    ("step", ALPHA * (-1.0 + GAMMA * 2.0)),
    ("sum", ALPHA * (-3.0 + GAMMA * 2.0)),
    ("discounted", ALPHA * (-(1 + GAMMA + GAMMA ** 2) + GAMMA ** 3 * 2.0)),
])
def test_the_high_level_learns_a_stay_as_its_high_reward_option_says(high_reward, learnt):
    """Three steps east, the third into the goal-free block: the step's reward, the stay's
    sum, or its discounted sum with the next block's value discounted by γ³."""
    agent, learner = hq(high_reward=high_reward)
    high_q = np.zeros((3, 4))
    high_q[1, 0] = 2.0  # the next block's best value; the start block's North is chosen
    state, env_state = started(agent, learner, high_q)
    assert int(state.direction) == 0
    corridor = [[[0, 1], [0, 2], [0, 3]], [-1.0, -1.0, -1.0]]
    state = walk(agent, learner, state, env_state, *corridor)
    q = np.asarray(learner.values(state)[0]).reshape(-1, 4)
    np.testing.assert_allclose(q[0, 0], learnt, rtol=1e-6)
    assert int(state.stay_steps) == 0 and float(state.stay_reward) == 0.0


def test_the_semi_markov_high_level_prefers_the_shorter_stay_and_the_listed_one_does_not():
    """From the start block, direction North reached the next block in 2 steps and East in
    6 (−1 per step): the listed high level values both alike, the semi-Markov one prefers
    North."""
    preferred = {}
    for high_reward in ("step", "discounted"):
        agent, learner = hq(high_reward=high_reward)
        state, env_state = started(agent, learner)
        short = walk(agent, learner, state, env_state, [[0, 1], [0, 3]], [-1.0, -1.0])
        values = learner.values(short)[0].reshape(-1, 4)
        # The same stay's first move again, then East: the long way, from the same block.
        east = state.replace(high=state.high.replace(q=jnp.asarray(values).ravel(),
                                                     action=jnp.int32(1)), direction=1)
        long = walk(agent, learner, east, env_state, [[1, 1], [2, 1], [2, 2], [1, 2],
                                                      [0, 2], [0, 3]], [-1.0] * 6)
        q = np.asarray(learner.values(long)[0]).reshape(-1, 4)[0]
        preferred[high_reward] = (q[0], q[1])
    north, east = preferred["step"]
    assert north == pytest.approx(east)
    north, east = preferred["discounted"]
    assert north > east + 0.5


@pytest.mark.parametrize("kwargs, redirected", [
    (dict(), False),
    (dict(redirect_on_collision=True), True),
    (dict(redirect_after=2), True),
    (dict(redirect_after=3), False),
])
def test_the_direction_is_chosen_again_inside_a_block_as_the_options_say(kwargs, redirected):
    """A step, then a collision in the start block: the high level learns from a
    transition to its own block (its North now worth less) on a collision with
    ``redirect_on_collision``, or after ``redirect_after`` steps; else never."""
    agent, learner = hq(**kwargs)
    state, env_state = started(agent, learner)
    state = state.replace(action=jnp.int32(0))  # the last move was North, off the map
    state = walk(agent, learner, state, env_state, [[0, 0], [0, 0]], [-1.0, -5.0])
    q = np.asarray(learner.values(state)[0]).reshape(-1, 4)
    assert (q[0, 0] < 0) == redirected
    assert int(state.stay_steps) == (0 if redirected else 2)


@pytest.mark.parametrize("low_reward, cell, expected", [
    ("better_block", [0, 0], -1.0),
    ("better_block", [2, 0], -1.0),
    ("direction", [0, 0], 10.0),
    ("direction", [2, 0], -50.0),
    ("direction", [1, 1], -1.0),
    (dict(forward=3.0), [0, 0], 3.0),
])
def test_the_low_level_reward_follows_its_magnitudes(low_reward, cell, expected):
    """One step from (1, 0) with North desired and executed, to ``cell`` (a move north,
    south or east: §4.3.2's reward reads it against the direction); §6.3's reward is −1
    for any move. The low level's Q of the first patch gains α·reward."""
    agent, learner = hq(low_reward=low_reward)
    state, env_state = started(agent, learner)
    action = {(0, 0): 0, (2, 0): 2, (1, 1): 1}[tuple(cell)]
    state = state.replace(action=jnp.int32(action))
    first = (int(state.low.state), int(state.low.action))
    state = walk(agent, learner, state, env_state, [cell], [-1.0])
    low_q = np.asarray(learner.values(state)[1])
    np.testing.assert_allclose(low_q[first], ALPHA * expected, rtol=1e-6)


@pytest.mark.parametrize("low_reward, better, cell, action, expected", [
    (dict(collision=-7.0), False, [1, 0], 3, -7.0),  # West, off the map: the agent stays
    ("better_block", True, [1, 3], 1, 5.0),          # into a block of higher value
    ("direction", True, [1, 3], 1, 15.0),
    ("direction", False, [1, 3], 1, -1.0),
])
def test_collisions_and_better_blocks_take_their_magnitudes(low_reward, better, cell, action,
                                                            expected):
    agent, learner = hq(low_reward=low_reward)
    high_q = np.zeros((3, 4))
    high_q[1, 2] = 2.0 if better else -2.0
    state, env_state = started(agent, learner, high_q)
    first = (int(state.low.state), int(state.low.action))
    state = walk(agent, learner, state.replace(action=jnp.int32(action)), env_state, [cell],
                 [-1.0])
    np.testing.assert_allclose(np.asarray(learner.values(state)[1])[first], ALPHA * expected,
                               rtol=1e-6)


def test_the_low_level_sees_the_goal_and_the_direction_when_its_options_say():
    _, plain = hq()
    _, seeing = hq(low_sees_goal=True)
    _, absolute = hq(low_actions="absolute")
    _, env_state = GridWorld(*CORRIDOR.shape).reset(jax.random.key(0), ENV, CORRIDOR)
    near = env_state.replace(position=jnp.asarray([1, 6], jnp.int32))  # goal 2 east
    for direction in (0, 1):
        assert seeing._low_state(env_state, direction) == plain._low_state(env_state,
                                                                            direction)
    assert seeing._low_state(near, 1) == plain._low_state(near, 1) + 512
    assert seeing._low_state(near, 0) == plain._low_state(near, 0)
    assert absolute._low_state(near, 2) == plain._low_state(near, 2) + 2 * 512
    assert plain.low.n_states == 512 and seeing.low.n_states == 1024
    assert absolute.low.n_states == 2048


def test_absolute_low_level_actions_are_executed_as_chosen():
    relative, absolute = [hq(low_actions=actions) for actions in LOW_ACTIONS]
    for (agent, learner), executed in zip((relative, absolute), (2, 1)):
        state, env_state = started(agent, learner)
        turned = state.replace(direction=jnp.int32(1), low=state.low.replace(
            action=jnp.int32(1)))
        assert learner._execute(turned.low.action, turned.direction) == executed


def test_low_level_traces_are_cleared_on_entering_a_block_with_their_option():
    for clear in (False, True):
        agent, learner = hq(clear_low_traces_on_block=clear)
        state, env_state = started(agent, learner)
        state = walk(agent, learner, state, env_state, [[1, 1], [1, 2], [1, 3]], [-1.0] * 3)
        held = float(np.abs(np.asarray(state.low.trace.weight)).sum())
        assert (held == 0.0) == clear


def test_readings_that_differ_in_traced_values_compile_once_under_vmap_and_jit():
    chex.clear_trace_counter()
    agent, learner = hq(redirect_on_collision=True)
    _, env_state = GridWorld(*CORRIDOR.shape).reset(jax.random.key(0), ENV, CORRIDOR)

    @jax.jit
    @chex.assert_max_traces(n=1)
    def batch(params, keys):
        def one(params, key):
            state = learner.start_episode(key, learner.init(env_state), params, env_state)
            moved = env_state.replace(position=jnp.asarray([1, 1], jnp.int32))
            return learner.step(key, state, params, moved, jnp.float32(-1.0), ENV).low.q
        return jax.vmap(one)(params, keys)

    keys = jax.random.split(jax.random.key(3), 2)
    for low_reward, redirect_after in (("better_block", 0), ("direction", 20)):
        readings = [agents.make("hierarchical", "described", reduction=3,
                                redirect_on_collision=True, low_reward=r,
                                redirect_after=k).params
                    for r, k in ((low_reward, redirect_after), ("direction", 5))]
        stacked = jax.tree_util.tree_map(lambda *x: jnp.stack(x), *readings)
        assert batch(stacked, keys).shape[0] == 2
    points = [config.from_dict(dict(name="x", trials=1, episodes=1, agent=dict(
        name="hierarchical", variant="described", low_reward=r, redirect_after=k))).points()[0]
        for r, k in (("better_block", 0), ("direction", 20))]
    assert points[0].signature == points[1].signature


@pytest.mark.parametrize("kwargs, message", [
    (dict(high_reward="total"), r"high_reward: 'total' is not one of \('step', 'sum', "
                                r"'discounted'\)"),
    (dict(low_actions="turned"), r"low_actions: 'turned' is not one of \('relative', "
                                 r"'absolute'\)"),
    (dict(redirect_on_collision=1), r"redirect_on_collision: 1 is not a bool"),
    (dict(redirect_after=-1), r"redirect_after: -1 is not an integer in \[0, inf\]"),
    (dict(redirect_after=2.5), r"redirect_after: 2.5 is not an integer"),
    (dict(low_reward="towards"), r"low_reward: 'towards' is not one of \('better_block', "
                                 r"'direction'\)"),
    (dict(low_reward=dict(ahead=1.0)), r"low_reward: unknown parameter 'ahead'"),
    (dict(low_reward=dict(forward=float("nan"))), r"low_reward.forward: nan is outside"),
])
def test_bad_readings_are_named_with_their_allowed_values(kwargs, message):
    with pytest.raises(ValueError, match=message):
        agents.make("hierarchical", "described", **kwargs)


def test_the_listings_coded_low_reward_takes_no_magnitudes():
    with pytest.raises(ValueError, match=r"low_reward: the listing's low-level reward"):
        agents.make("hierarchical", low_reward="direction")


def test_the_reported_variant_is_the_studys_confirmed_reading():
    """``variant="reported"`` builds the agent of the reading that came nearest the thesis
    in the committed study (reproduction/results/hq_study/confirm/)."""
    path = Path(__file__).resolve().parents[1] / "reproduction/results/hq_study/confirm"
    table = json.loads((path / "summary.json").read_text())["best_agent"]
    table = {key: value for key, value in table.items() if key != "label"}
    studied = agents.make(table.pop("name"), **dict(table, variant="described"))
    reported = agents.make("hierarchical", "reported", high=table["high"], low=table["low"])
    assert reported.options == studied.options and reported.params == studied.params
    with pytest.raises(ValueError, match=r"variant: 'reported' is a reading of the hier"):
        agents.make("qlambda", "reported")
