"""The feature-based and hierarchical agents against the NumPy transcription of the listing
(A.2.4–A.2.13, A.3.3), in float64."""

import jax
import numpy as np
import pytest

import reference
import reference_agents
from gridjax import agents, maps
from gridjax.env import EnvParams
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
