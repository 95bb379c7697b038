"""Trace-based forgetting (§7.5, ``forgetting_rule="trace"``): against the NumPy
transcription of the listing's FQ with the rule added, against Q(λ) when the threshold never
fires, and by hand on a table."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import reference_agents
from gridjax import agents
from gridjax.agents.tabular import QParams, TabularQ
from test_agents import FQ_REWARDS, MAX_STEPS, QL_REWARDS, env_params, thesis_maps, trial

RULE = dict(forgetting_rule="trace", recency_decay=0.9, forget_threshold=0.05)
"""ρ^28 = 0.052, ρ^29 = 0.047: a pair not updated in the last 29 steps is forgotten."""
EPISODES = 20


def test_greedy_agent_matches_the_listing_with_the_rule_added():
    params = dict(alpha=0.7, lam=0.5, gamma=0.9, mu=0.9)
    with jax.enable_x64(True):
        forgot_any = False
        for grid in thesis_maps():
            agent = agents.make("forgetting", epsilon=0.0, trace="dense", **params, **RULE)
            listing = reference_agents.run_trial(
                "FQ", grid, FQ_REWARDS, (0.7, 0.5, 0.9, 0.0, 0.9, 0.9, 0.05), EPISODES,
                MAX_STEPS, np.random.default_rng(0).random)
            ours = trial(jax.random.key(0), grid, agent, env_params(FQ_REWARDS), EPISODES)
            np.testing.assert_array_equal(ours.steps, listing["steps"])
            values = agent.learner(*grid.shape).values(ours.agent)
            np.testing.assert_allclose(values, listing["agent"]["V"], rtol=1e-12, atol=1e-12)
            unforgetting = reference_agents.run_trial(
                "FQ", grid, FQ_REWARDS, (0.7, 0.5, 0.9, 0.0, 1.0), EPISODES, MAX_STEPS,
                np.random.default_rng(0).random)
            forgot_any |= not np.array_equal(unforgetting["agent"]["V"], listing["agent"]["V"])
    assert forgot_any  # the rule fired: the values differ from FQ's without forgetting


def test_a_threshold_that_never_fires_is_q_lambda_on_negated_rewards(variant="thesis"):
    """θ = 0 forgets nothing, whatever μ: FQ minimising the penalties +5 / +1 / −1000 is then
    Q(λ) maximising −5 / −1 / +1000 step for step, with Q negated (rounding is symmetric)."""
    grid = thesis_maps()[0]
    fq = agents.make("forgetting", variant, epsilon=0.1, mu=0.5, forgetting_rule="trace",
                     forget_threshold=0.0)
    ql = agents.make("qlambda", variant, epsilon=0.1)
    ours = trial(jax.random.key(3), grid, fq, env_params(FQ_REWARDS), EPISODES)
    theirs = trial(jax.random.key(3), grid, ql, env_params(QL_REWARDS), EPISODES)
    np.testing.assert_array_equal(ours.steps, theirs.steps)
    np.testing.assert_array_equal(fq.learner(*grid.shape).values(ours.agent),
                                  -ql.learner(*grid.shape).values(theirs.agent))
    forgetting = agents.make("forgetting", variant, epsilon=0.1, mu=0.5)  # FQ's rule does
    fq_steps = trial(jax.random.key(3), grid, forgetting, env_params(FQ_REWARDS), EPISODES)
    assert not np.array_equal(fq_steps.steps, theirs.steps)


def test_an_episode_start_forgets_the_pairs_of_low_recency_by_hand():
    """Ten steps learned, ρ 0.5, θ 0.1: ρ^3 = 0.125 is kept, ρ^4 = 0.0625 is forgotten."""
    learner = TabularQ(2, minimise=True, forgetting=True, forgetting_rule="trace",
                       trace="dense")
    table = learner.init().replace(
        q=jnp.arange(1.0, 9.0), visited=jnp.array([10, 9, 7, 6, 0, 3, 8, 10], jnp.int32),
        steps=jnp.int32(10))
    params = QParams(epsilon=0.0, mu=0.5, recency_decay=0.5, forget_threshold=0.1)
    begun = jax.jit(learner.begin)(jax.random.key(0), table, params, 0)
    np.testing.assert_array_equal(begun.q, [1, 2, 3, 2, 2.5, 3, 7, 8])


def test_learning_stamps_the_pair_with_the_step_unless_inactive():
    learner = TabularQ(3, minimise=True, forgetting=True, forgetting_rule="trace")
    params = QParams(epsilon=0.0)
    table = learner.begin(jax.random.key(0), learner.init(), params, 1)
    learn = jax.jit(learner.learn)
    after = learn(jax.random.key(1), table, params, 2, 1.0, True)
    assert int(after.steps) == 1 and int(after.visited[1 * 4 + int(table.action)]) == 1
    idle = learn(jax.random.key(1), after, params, 0, 1.0, False)
    assert int(idle.steps) == 1
    np.testing.assert_array_equal(idle.visited, after.visited)
    batched = jax.vmap(learn, in_axes=(None, None, None, 0, None, 0))(
        jax.random.key(1), table, params, jnp.array([0, 2]), 1.0, jnp.array([True, False]))
    np.testing.assert_array_equal(batched.steps, [1, 0])


@pytest.mark.parametrize("kwargs, message", [
    (dict(forgetting_rule="sometimes"), r"forgetting_rule: 'sometimes' is not one of"),
    (dict(forget_threshold=1.5), r"forget_threshold: 1.5 is outside \[0, 1\]"),
    (dict(recency_decay=0.0), r"recency_decay: 0.0 is outside \(0, 1\]"),
])
def test_bad_rule_settings_are_named(kwargs, message):
    with pytest.raises(ValueError, match=message):
        agents.make("forgetting", **kwargs)


def test_the_rule_is_the_forgetting_agents_alone():
    with pytest.raises(ValueError, match="forgetting_rule"):
        agents.make("qlambda", forgetting_rule="trace")
