"""The penalty-value agent (§4.1, Eqs. 4.1–4.3) against its NumPy transcription."""

import jax
import numpy as np
import pytest

import reference
import reference_agents
from gridjax import agents, maps
from gridjax.env import EnvParams
from gridjax.pool import run_trial

PENALTIES = (5.0, 1.0, 1.0)  # obstacle, step, goal: penalties, as Eq. 4.1's p
N_EPISODES = 20
MAX_STEPS = 300

trial = jax.jit(run_trial, static_argnums=4)

# The goal behind a wall that the Manhattan distance ignores: there is something to learn.
TRAP = maps.parse("""
    S . . . . . . . . . . .
    . . . . . . . . . . . .
    . # # # # # # # # . . .
    . . . . . . . . # . . .
    . . . . G . . . # . . .
    . . . . . . . . # . . .
    . # # # # # # # # . . .
    . . . . . . . . . . . .
    . . . . . . . . . . . .
    . . . . . . . . . . . .
""")


@pytest.mark.parametrize("init_values", ["manhattan", "bfs"])
def test_penalty_value_agent_matches_its_transcription(init_values):
    rng = np.random.default_rng(31)
    grids = [reference.random_map(10, 12, 0.25, rng.random).astype(np.int8) for _ in range(2)]
    grids.append(TRAP)
    params = EnvParams(obstacle_penalty=PENALTIES[0], step_penalty=PENALTIES[1],
                       goal_reward=PENALTIES[2], max_steps=MAX_STEPS)
    with jax.enable_x64(True):
        for alpha, gamma, mu in ((0.1, 0.9, 1.0), (0.5, 0.8, 0.9)):
            agent = agents.make("penalty_value", alpha=alpha, gamma=gamma, mu=mu,
                                init_values=init_values)
            for grid in grids:
                listing = reference_agents.run_trial("PV", grid, PENALTIES, (alpha, gamma, mu),
                                                     N_EPISODES, MAX_STEPS,
                                                     np.random.default_rng(0).random,
                                                     params2=init_values)
                ours = trial(jax.random.key(0), grid, agent, params, N_EPISODES)
                np.testing.assert_array_equal(ours.steps, listing["steps"])
                np.testing.assert_allclose(agent.learner(*grid.shape).values(ours.agent),
                                           listing["agent"]["V"], rtol=1e-12)
                if grid is TRAP and init_values == "manhattan":
                    assert listing["steps"][0] > listing["steps"][-1] >= listing["optimal_dist"]


@pytest.mark.parametrize("kwargs, message", [
    (dict(alpha=-0.1), r"alpha: -0.1 is outside \[0, 1\]"),
    (dict(gamma=1.0), r"gamma: 1.0 is outside \[0, 1\)"),
    (dict(mu=0.0), r"mu: 0.0 is outside \(0, 1\]"),
    (dict(epsilon=0.1), r"penalty_value: unknown parameter 'epsilon'"),
    (dict(init_values="euclid"), r"init_values: 'euclid' is not one of"),
])
def test_bad_parameters_are_named(kwargs, message):
    with pytest.raises(ValueError, match=message):
        agents.make("penalty_value", **kwargs)
