"""One episode of an agent, recorded for viewing: the loop of the A.3 scripts (StartTrial,
then StepEnv and StepAgent until the goal test or the cap) for a single episode, keeping
the cells the agent visited. The agent learns as it goes, as it does in a trial; give it
ε = 0 (``agent.params.replace(epsilon=0.0)``) to watch its greedy policy."""

from __future__ import annotations

import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp

from gridjax.env import EnvParams, EnvState, GridWorld, may_be_dynamic

__all__ = ["Episode", "play_episode"]


class Episode(NamedTuple):
    """grid: int8[H, W], the episode's map. positions: int32[max_steps + 1, 2], the start
    cell and the cell after each step, the last one repeated after the episode's end.
    rewards: float[max_steps], each step's reward, 0 after the end. length: int32, the
    steps taken. agent, env: the learner and environment states after the episode."""
    grid: jax.Array
    positions: jax.Array
    rewards: jax.Array
    length: jax.Array
    agent: object
    env: EnvState


@functools.partial(jax.jit, static_argnames=("max_steps", "dynamic"))
def _play(key, agent, agent_state, env_state: EnvState, env_params: EnvParams,
          max_steps: int, dynamic: bool) -> Episode:
    height, width = env_state.grid.shape
    env = GridWorld(height, width, dynamic=dynamic)
    learner = agent.learner(height, width)
    k_env, k_agent, k_run = jax.random.split(key, 3)
    env_state = env.start_episode(k_env, env_state, env_params)
    agent_state = learner.start_episode(k_agent, agent_state, agent.params, env_state)

    def step(carry, key):
        env_state, agent_state, over = carry
        _, new_env, reward, _, truncated = env.step_env(env_state, learner.action(agent_state),
                                                        env_params)
        new_agent = learner.step(key, agent_state, agent.params, new_env, reward, env_params)
        env_state, agent_state = jax.tree_util.tree_map(
            lambda old, new: jnp.where(over, old, new), (env_state, agent_state),
            (new_env, new_agent))
        ended = over | agent.episode_over(new_env) | truncated
        return (env_state, agent_state, ended), (env_state.position,
                                                 jnp.where(over, 0, reward), ~over)

    first = env_state.position
    (env_state, agent_state, over), (positions, rewards, taken) = jax.lax.scan(
        step, (env_state, agent_state, jnp.asarray(False)), jax.random.split(k_run, max_steps))
    agent_state = learner.flush(jax.lax.cond(
        over, lambda s: learner.end_episode(s, agent.params), lambda s: s, agent_state))
    return Episode(grid=env_state.grid, positions=jnp.concatenate([first[None], positions]),
                   rewards=rewards, length=taken.sum(dtype=jnp.int32), agent=agent_state,
                   env=env_state)


def play_episode(key, agent, agent_state, env_state: EnvState, env_params: EnvParams,
                 max_steps: int = 200) -> Episode:
    """Start the next episode of the trial at ``env_state`` (StartTrial, A.2.5) and run
    ``agent`` (from :func:`gridjax.agents.make`, in learner state ``agent_state``) in it
    until its goal test or ``max_steps`` steps (or the environment's cap) have passed.
    ``TrialResult.agent`` and ``TrialResult.env`` of a trial continue it. Compiled once
    per agent kind, map size and ``max_steps``."""
    return _play(key, agent, agent_state, env_state, env_params, max_steps=max_steps,
                 dynamic=may_be_dynamic(env_params))
