"""One trial (thesis A.3): an agent learning on one map for a number of episodes, as a
pure function; and ``run_trials``, the same vmapped over keys and/or maps.

This runner moves all trials in lock step: a batch takes as long as its longest trial.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from gridjax import features, maps
from gridjax.agents import Agent
from gridjax.env import EnvParams, EnvState, GridWorld


class TrialResult(NamedTuple):
    """steps: int32[n_episodes], steps taken in each episode; optimal: int32, the shortest
    start-to-goal distance of the trial's first map; agent: the final agent state (its
    value tables); env: the final environment state."""
    steps: jax.Array
    optimal: jax.Array
    agent: object
    env: EnvState


def run_trial(key, grid, agent: Agent, env_params: EnvParams, n_episodes: int) -> TrialResult:
    """Run ``n_episodes`` episodes of ``agent`` on ``grid`` (a dynamic trial when
    ``env_params.dynamic_period`` > 0): the A.3 scripts' loop of StartTrial, StepEnv,
    StepAgent and the goal and cap tests. Jittable with ``n_episodes`` static."""
    grid = jnp.asarray(grid) if not isinstance(grid, str) else jnp.asarray(maps.parse(grid))
    height, width = grid.shape
    env, learner = GridWorld(height, width), agent.learner(height, width)
    k_reset, k_first, k_loop = jax.random.split(key, 3)
    cap = env_params.max_steps + (1 if agent.cap_counts_extra_step else 0)
    env_params = env_params.replace(max_steps=cap)
    _, env_state = env.reset(k_reset, env_params, grid)
    optimal = maps.optimal_distance(env_state.grid)
    state = learner.start_episode(k_first, learner.init(env_state), agent.params, env_state)

    def ended(env_state):
        if agent.termination == "goal_cell":
            return env_state.grid[env_state.position[0], env_state.position[1]] == maps.GOAL
        block = lambda cell: features.reduce_state(cell, agent.reduction)
        return (block(env_state.position) == block(env_state.goal)).all()

    def body(carry):
        t, episode, steps, env_state, state = carry
        k_step, k_env, k_agent = jax.random.split(jax.random.fold_in(k_loop, t), 3)
        _, env_state, reward, _, truncated = env.step_env(
            env_state, learner.action(state), env_params)
        state = learner.step(k_step, state, agent.params, env_state, reward, env_params)
        done = ended(env_state) | truncated
        steps = steps.at[episode].set(jnp.where(done, env_state.time, steps[episode]))

        def next_episode(operand):
            env_state, state = operand
            state = learner.end_episode(state, agent.params)
            env_state = env.start_episode(k_env, env_state, env_params)
            return env_state, learner.start_episode(k_agent, state, agent.params, env_state)

        last = episode + 1 == n_episodes
        env_state, state = jax.lax.cond(
            done & ~last, next_episode, lambda operand: operand, (env_state, state))
        state = jax.lax.cond(done & last, lambda s: learner.end_episode(s, agent.params),
                             lambda s: s, state)
        return t + 1, episode + done, steps, env_state, state

    init = (jnp.int32(0), jnp.int32(0), jnp.zeros(n_episodes, jnp.int32), env_state, state)
    _, _, steps, env_state, state = jax.lax.while_loop(
        lambda carry: carry[1] < n_episodes, body, init)
    return TrialResult(steps, optimal, state, env_state)


def run_trials(keys, grids, agent: Agent, env_params: EnvParams,
               n_episodes: int) -> TrialResult:
    """``run_trial`` vmapped over ``keys`` (shape [n]) and ``grids`` ([n, H, W], or one map
    [H, W] shared by all trials)."""
    grids = jnp.asarray(grids)
    grid_axis = 0 if grids.ndim == 3 else None
    return jax.vmap(run_trial, in_axes=(0, grid_axis, None, None, None))(
        keys, grids, agent, env_params, n_episodes)
