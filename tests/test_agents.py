"""Q(λ) and forgetting Q against the NumPy transcription of the listing (A.2.4–A.2.10, A.3).

Exactness tests run in float64, as Matlab does: in float32 value ties break differently
after a while (DESIGN §4)."""

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import reference
import reference_agents
from gridjax import agents, maps
from gridjax.agents import traces
from gridjax.env import EnvParams, GridWorld
from gridjax.pool import run_trial, run_trials

QL_REWARDS = (-5.0, -1.0, 1000.0)
FQ_REWARDS = (5.0, 1.0, -1000.0)
N_EPISODES = 30
MAX_STEPS = 400

trial = jax.jit(run_trial, static_argnums=4)


def thesis_maps():
    """Three 8x10 maps with one start cell: two from the reference generator, one by hand
    (one shape, so that each agent compiles once)."""
    rng = np.random.default_rng(11)
    return [reference.random_map(8, 10, 0.2, rng.random).astype(np.int8),
            reference.random_map(8, 10, 0.3, rng.random).astype(np.int8),
            maps.parse("""
                S . . . # . . . . .
                . # # . # . . # # .
                . # . . . . # . . .
                . # . # # . . . # .
                . . . # G . # . # .
                # # . # # . # . . .
                . . . . . . # # # .
                . # # # . . . . . .
            """)]


def env_params(rewards, max_steps=MAX_STEPS):
    return EnvParams(obstacle_penalty=rewards[0], step_penalty=rewards[1],
                     goal_reward=rewards[2], max_steps=max_steps)


CASES = [("qlambda", "QL", QL_REWARDS, dict(alpha=0.7, lam=0.5, gamma=0.9)),
         ("qlambda", "QL", QL_REWARDS, dict(alpha=0.3, lam=0.7, gamma=0.9)),
         ("forgetting", "FQ", FQ_REWARDS, dict(alpha=0.7, lam=0.5, gamma=0.9, mu=0.95)),
         ("forgetting", "FQ", FQ_REWARDS, dict(alpha=0.5, lam=0.7, gamma=0.9, mu=0.9))]


@pytest.mark.parametrize("trace", ["dense", "exact"])
@pytest.mark.parametrize("name, kind, rewards, params", CASES)
def test_greedy_thesis_agent_matches_the_listing_episode_for_episode(name, kind, rewards,
                                                                     params, trace):
    with jax.enable_x64(True):
        for grid in thesis_maps():
            agent = agents.make(name, epsilon=0.0, trace=trace, **params)
            listing = reference_agents.run_trial(
                kind, grid, rewards, tuple(params[k] for k in ("alpha", "lam", "gamma"))
                + (0.0,) + ((params["mu"],) if kind == "FQ" else ()), N_EPISODES, MAX_STEPS,
                np.random.default_rng(0).random)
            ours = trial(jax.random.key(0), grid, agent, env_params(rewards), N_EPISODES)
            np.testing.assert_array_equal(ours.steps, listing["steps"])
            assert int(ours.optimal) == listing["optimal_dist"]
            values = agent.learner(*grid.shape).values(ours.agent)
            np.testing.assert_allclose(values, listing["agent"]["V"], rtol=1e-12, atol=1e-12)
    assert (listing["steps"] == MAX_STEPS + 1).any() or listing["steps"][0] > 2 * int(
        ours.optimal)  # the comparison covers learning, not only converged episodes


def test_greedy_agent_takes_the_listings_actions_step_for_step():
    grid = thesis_maps()[2]
    with jax.enable_x64(True):
        agent = agents.make("qlambda", epsilon=0.0, trace="exact")
        listing = reference_agents.run_trial("QL", grid, QL_REWARDS, (0.7, 0.5, 0.9, 0.0), 3,
                                             MAX_STEPS, np.random.default_rng(0).random)
        env, learner = GridWorld(*grid.shape), agent.learner(*grid.shape)
        params = env_params(QL_REWARDS, MAX_STEPS + 1)
        step_env, step_agent = jax.jit(env.step_env), jax.jit(learner.step)
        start = jax.jit(learner.start_episode)
        key = jax.random.key(0)
        _, env_state = env.reset(key, params, grid)
        state = learner.init(env_state)
        for actions in listing["actions"]:
            env_state = env_state.replace(position=jnp.array((0, 0)), time=0)
            state = start(key, state, agent.params, env_state)
            taken = []
            while True:
                taken.append(int(state.action))
                _, env_state, reward, goal, capped = step_env(env_state, state.action, params)
                state = step_agent(key, state, agent.params, env_state, reward, params)
                if goal or capped:
                    break
            assert taken == actions


def test_described_variant_clears_traces_and_counts_max_steps():
    grid = thesis_maps()[0]
    thesis = trial(jax.random.key(0), grid, agents.make("qlambda", epsilon=0.0),
                   env_params(QL_REWARDS, 5), 3)
    described = trial(jax.random.key(0), grid,
                      agents.make("qlambda", "described", epsilon=0.0),
                      env_params(QL_REWARDS, 5), 3)
    np.testing.assert_array_equal(thesis.steps, [6, 6, 6])
    np.testing.assert_array_equal(described.steps, [5, 5, 5])
    assert float(jnp.abs(thesis.agent.trace.weight).sum()) > 0


def test_goal_block_termination_matches_the_listings_hierarchical_ending():
    """QL run with A.3.3's test (the episode ends in the goal's R x R block)."""
    grid = thesis_maps()[2]
    with jax.enable_x64(True):
        agent = agents.make("qlambda", epsilon=0.0, trace="dense", termination="goal_block",
                            reduction=3)
        ours = trial(jax.random.key(0), grid, agent, env_params(QL_REWARDS), N_EPISODES)
        listing = reference_agents.run_trial("QL", grid, QL_REWARDS, (0.7, 0.5, 0.9, 0.0),
                                             N_EPISODES, MAX_STEPS,
                                             np.random.default_rng(0).random,
                                             end_at_goal_block=3)
    np.testing.assert_array_equal(ours.steps, listing["steps"])
    assert listing["steps"][-1] < int(ours.optimal)


def test_exploring_agent_agrees_with_the_listing_in_distribution():
    grid = thesis_maps()[0]
    rng = np.random.default_rng(5)
    listing = np.array([reference_agents.run_trial("QL", grid, QL_REWARDS,
                                                   (0.7, 0.5, 0.9, 0.2), 15, MAX_STEPS,
                                                   rng.random)["steps"] for _ in range(60)])
    keys = jax.random.split(jax.random.key(6), 400)
    ours = np.asarray(run_trials(keys, grid, agents.make("qlambda", epsilon=0.2),
                                 env_params(QL_REWARDS), 15).steps)
    for episodes in (slice(0, 1), slice(1, 5), slice(5, 15)):
        a, b = ours[:, episodes].mean(axis=1), listing[:, episodes].mean(axis=1)
        se = np.sqrt(a.var() / len(a) + b.var() / len(b))
        assert abs(a.mean() - b.mean()) <= 4 * se, (episodes, a.mean(), b.mean())


def _trace_run(exact: bool, dtype, distinct: int, steps: int = 400):
    """A sparse and a dense trace driven by the same random visits, updates and clears,
    over more distinct entries than the sparse one holds (so entries leave it), with one
    step in ten inactive (a lane whose trial has ended: both must stay as they were)."""
    rng = np.random.default_rng(3)
    size, decay = 3 * distinct, 0.45
    capacity = traces.trace_capacity(decay, dtype, exact=exact)
    assert capacity < distinct

    @jax.jit
    def step(carry, entry, keep, scale, active):
        (q_s, sparse), (q_d, dense) = carry
        q_s, sparse = traces.update(q_s, sparse, entry, scale, active)
        q_d, dense = traces.update(q_d, dense, entry, scale, active)
        read = traces.read(q_s, sparse, entry), q_d[entry]
        return ((q_s, traces.decay_or_clear(sparse, keep, decay, active)),
                (q_d, traces.decay_or_clear(dense, keep, decay, active))), read

    carry = ((jnp.zeros(size, dtype), traces.empty_sparse(capacity, size)),
             (jnp.zeros(size, dtype), traces.empty_dense(size)))
    reads = []
    for _ in range(steps):
        carry, read = step(carry, rng.integers(distinct) * 3, rng.random() < 0.97,
                           dtype(rng.normal()), rng.random() < 0.9)
        reads.append(read)
    (q_s, sparse), (q_d, dense) = carry
    return traces.write_back(q_s, sparse), q_d, sparse, dense, np.array(reads)


def test_sparse_trace_evolves_bit_for_bit_as_the_dense_one():
    # float32: the exact capacity (a weight's steps to underflow) is about 110 slots
    q_s, q_d, sparse, dense, reads = _trace_run(True, np.float32, distinct=150)
    np.testing.assert_array_equal(reads[:, 0], reads[:, 1])
    np.testing.assert_array_equal(q_s, q_d)
    np.testing.assert_array_equal(traces.to_dense(sparse, q_d.shape[0]), dense.weight)


def test_sparse_trace_sized_to_eps_agrees_with_the_dense_one():
    with jax.enable_x64(True):
        q_s, q_d, *_ = _trace_run(False, np.float64, distinct=80)
    np.testing.assert_allclose(q_s, q_d, rtol=1e-13, atol=1e-13)
    assert traces.trace_capacity(0.45, np.float32) == 22
    assert traces.trace_capacity(0.45, np.float32, exact=True) > 100


def test_run_trials_takes_one_map_per_trial():
    keys = jax.random.split(jax.random.key(7), 8)
    maps_ = jax.vmap(lambda k: maps.random_map(k, 8, 8, 0.2))(keys)
    per_map = run_trials(keys, maps_, agents.make("forgetting"), env_params(FQ_REWARDS), 3)
    assert per_map.steps.shape == (8, 3) and (per_map.steps >= 1).all()
    np.testing.assert_array_equal(per_map.optimal, optimal_distances(maps_))


optimal_distances = jax.vmap(maps.optimal_distance)


@pytest.mark.parametrize("kwargs, message", [
    (dict(alpha=1.4), r"alpha: 1.4 is outside \[0, 1\]"),
    (dict(gamma=1.0), r"gamma: 1.0 is outside \[0, 1\)"),
    (dict(gamma=-0.1), r"gamma: -0.1 is outside \[0, 1\)"),
    (dict(epsilon=1.5), r"epsilon: 1.5 is outside \[0, 1\]"),
    (dict(lam=-0.5), r"lam: -0.5 is outside \[0, 1\]"),
    (dict(termination="goal_room"), r"termination: 'goal_room' is not one of"),
    (dict(beta=0.3), r"qlambda: unknown parameter 'beta'"),
])
def test_bad_parameters_are_named(kwargs, message):
    with pytest.raises(ValueError, match=message):
        agents.make("qlambda", **kwargs)


@pytest.mark.parametrize("name, kwargs, message", [
    ("forgetting", dict(mu=0.0), r"mu: 0.0 is outside \(0, 1\]"),
    ("forgetting", dict(mu=1.2), r"mu: 1.2 is outside \(0, 1\]"),
    ("sarsa", {}, r"agent: 'sarsa' is not one of"),
    ("qlambda", dict(variant="printed"), r"variant: 'printed' is not one of"),
])
def test_bad_agents_are_named(name, kwargs, message):
    with pytest.raises(ValueError, match=message):
        agents.make(name, **kwargs)


@pytest.mark.parametrize("name", agents.AGENTS)
def test_every_agent_vmaps_over_a_thousand_trials_and_compiles_once(name):
    chex.clear_trace_counter()  # chex counts traces per code location, across parameters
    grid = maps.random_map(jax.random.key(12), 8, 8, 0.2)
    keys = jax.random.split(jax.random.key(13), 1000)

    @jax.jit
    @chex.assert_max_traces(n=1)
    def batch(keys, agent, params):
        return run_trials(keys, grid, agent, params, 2).steps

    rewards = QL_REWARDS if name in ("qlambda", "feature", "hierarchical") else FQ_REWARDS
    for alpha in (0.7, 0.2):
        kwargs = (dict(high=dict(alpha=alpha), low=dict(alpha=alpha))
                  if name == "hierarchical" else dict(alpha=alpha))
        steps = batch(keys, agents.make(name, **kwargs), env_params(rewards, 50))
        assert steps.shape == (1000, 2) and (steps >= 1).all() and (steps <= 51).all()


def test_a_trials_result_depends_only_on_its_key_and_map():
    """Lanes wait their turn to start an episode when many end at once: that must not
    change what any trial does."""
    grid = thesis_maps()[1]
    keys = jax.random.split(jax.random.key(14), 40)
    agent = agents.make("forgetting", epsilon=0.1)
    params = env_params(FQ_REWARDS, 3)  # every episode is capped at once: lanes queue up
    batch = run_trials(keys, grid, agent, params, 6)
    alone = trial(keys[17], grid, agent, params, 6)
    reordered = run_trials(keys[::-1], grid, agent, params, 6)
    np.testing.assert_array_equal(batch.steps[17], alone.steps)
    np.testing.assert_array_equal(batch.agent.q[17], alone.agent.q)
    np.testing.assert_array_equal(reordered.steps[::-1], batch.steps)
    np.testing.assert_array_equal(reordered.agent.q[::-1], batch.agent.q)


def test_a_dynamic_trial_redraws_the_map_and_keeps_learning():
    grid = thesis_maps()[0]
    params = env_params(QL_REWARDS).replace(dynamic_period=1, density=0.2)
    result = trial(jax.random.key(15), grid, agents.make("qlambda"), params, 6)
    final = np.asarray(result.env.grid)
    assert not np.array_equal(final, grid) and int(result.env.episode) == 6
    assert final[tuple(np.asarray(result.env.goal))] == maps.GOAL
    assert int(maps.optimal_distance(final)) >= 1 and (np.asarray(result.steps) >= 1).all()
