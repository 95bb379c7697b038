"""One trial (thesis A.3): an agent learning on one map for a number of episodes, as the
pieces a lane of :mod:`gridjax.pool` runs: its start, one step, the start of the next
episode. A lane carries its own parameters, so lanes of one batch may run different points
of a sweep."""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from gridjax import maps, rng
from gridjax.agents import Agent
from gridjax.env import EnvParams, EnvState, GridWorld

__all__ = ["Lane", "Trial", "TrialResult"]


class TrialResult(NamedTuple):
    """steps: int32[n_episodes], steps taken in each episode; optimal: int32, the shortest
    start-to-goal distance of the trial's first map; agent: the final agent state (its
    value tables); env: the final environment state."""
    steps: jax.Array
    optimal: jax.Array
    agent: object
    env: EnvState


class Lane(NamedTuple):
    """A trial in progress: its key (a :mod:`gridjax.rng` hash key), steps taken, episodes
    finished, steps per episode, the states, whether it waits for its next episode, and its
    parameters (``env_params.max_steps`` is the cap as the agent counts it)."""
    key: jax.Array
    t: jax.Array
    episode: jax.Array
    steps: jax.Array
    env: EnvState
    agent: object
    waiting: jax.Array
    agent_params: object
    env_params: EnvParams


class Trial:
    """A trial's pieces for ``agent`` (its kind and options; the parameters come with each
    lane) on ``height`` × ``width`` maps. ``dynamic=False`` promises static maps, so no map
    generator is compiled into episode starts."""

    def __init__(self, agent: Agent, n_episodes: int, height: int, width: int,
                 dynamic: bool, generator: str = "blob",
                 max_attempts: int = maps.DEFAULT_MAX_ATTEMPTS):
        self.agent, self.n_episodes = agent, n_episodes
        self.env = GridWorld(height, width, generator, max_attempts, dynamic=dynamic)
        self.learner = agent.learner(height, width)

    def begin(self, key, grid, agent_params, env_params: EnvParams,
              agent_state=None) -> Lane:
        """InitEnvironment on ``grid``, the agent's InitAgent and first StartTrial.
        ``agent_state`` (the learner's state, its value tables) replaces InitAgent's fresh
        one: the trial then starts from what an earlier trial learnt."""
        k_reset, k_first, k_loop = jax.random.split(key, 3)
        extra = 1 if self.agent.cap_counts_extra_step else 0
        env_params = env_params.replace(max_steps=env_params.max_steps + extra)
        _, env_state = self.env.reset(k_reset, env_params, grid)
        if agent_state is None:
            agent_state = self.learner.init(env_state)
        state = self.learner.start_episode(k_first, agent_state, agent_params, env_state)
        return Lane(rng.hash_key(k_loop), jnp.int32(0), jnp.int32(0),
                    jnp.zeros(self.n_episodes, jnp.int32), env_state, state,
                    jnp.asarray(False), agent_params, env_params)

    def running(self, lane: Lane):
        return lane.episode < self.n_episodes

    def step(self, lane: Lane) -> Lane:
        """StepEnv and StepAgent, then the goal and cap tests (A.3). A lane whose episode
        ended waits for :meth:`next_episode`; one whose trial ended, or that waits, idles:
        its state is kept element by element, never by copying its tables. The last
        episode's end-of-episode learning is left to :meth:`finish`."""
        active = self.running(lane) & ~lane.waiting
        k_step = jax.random.fold_in(lane.key, 2 * lane.t)
        _, env_state, reward, _, truncated = self.env.step_env(
            lane.env, self.learner.action(lane.agent), lane.env_params)
        state = self.learner.step(k_step, lane.agent, lane.agent_params, env_state, reward,
                                  lane.env_params, active)
        done = active & (self.agent.episode_over(env_state) | truncated)
        keep = lambda new, old: jnp.where(active, new, old)
        env = lane.env.replace(position=keep(env_state.position, lane.env.position),
                               time=keep(env_state.time, lane.env.time))
        return lane._replace(
            t=lane.t + active, episode=lane.episode + done, env=env, agent=state,
            steps=lane.steps.at[lane.episode].set(
                jnp.where(done, env_state.time, lane.steps[lane.episode]), mode="drop"),
            waiting=lane.waiting | (done & (lane.episode + 1 < self.n_episodes)))

    def finish(self, lane: Lane) -> Lane:
        """The last episode's end-of-episode learning, and the learner's tables made whole
        (``flush``: during a trial a trace holds the current values of its entries)."""
        state = self.learner.end_episode(lane.agent, lane.agent_params)
        return lane._replace(agent=self.learner.flush(state))

    def _episode_keys(self, lane: Lane):
        """The keys of the next episode's start: the environment's and the agent's."""
        return jax.random.split(jax.random.fold_in(lane.key, 2 * lane.t + 1))

    def redraw_due(self, lane: Lane) -> jax.Array:
        """Whether :meth:`next_episode` draws a new map (see :meth:`GridWorld.redraw_due`)."""
        return self.env.redraw_due(lane.env, lane.env_params)

    def redraw(self, lane: Lane) -> Lane:
        """The map redraw of :meth:`next_episode` alone; then call it with ``redrawn``."""
        k_env, _ = self._episode_keys(lane)
        return lane._replace(env=self.env.redraw(k_env, lane.env, lane.env_params))

    def next_episode(self, lane: Lane, redrawn: bool = False) -> Lane:
        """End-of-episode learning, then StartTrial (A.2.5) for the next episode; with
        ``redrawn`` (static) its map redraw has been done by :meth:`redraw`."""
        learner, params = self.learner, lane.agent_params
        k_env, k_agent = self._episode_keys(lane)
        state = learner.end_episode(lane.agent, params)
        env_state = self.env.start_episode(k_env, lane.env, lane.env_params, redrawn=redrawn)
        state = learner.start_episode(k_agent, state, params, env_state)
        return lane._replace(env=env_state, agent=state, waiting=jnp.asarray(False))
