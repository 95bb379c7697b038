"""One trial (thesis A.3): an agent learning on one map for a number of episodes, as a
pure function; and ``run_trials``, the same vmapped over keys and/or maps.

This runner moves all trials in lock step: a batch takes as long as its longest trial.
"""

from __future__ import annotations

import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from gridjax import features, maps
from gridjax.agents import Agent
from gridjax.env import EnvParams, EnvState, GridWorld
from gridjax.validation import concrete


class TrialResult(NamedTuple):
    """steps: int32[n_episodes], steps taken in each episode; optimal: int32, the shortest
    start-to-goal distance of the trial's first map; agent: the final agent state (its
    value tables); env: the final environment state."""
    steps: jax.Array
    optimal: jax.Array
    agent: object
    env: EnvState


class _Lane(NamedTuple):
    """A trial in progress: its key, steps taken, episodes finished, steps per episode, the
    first map's optimal distance, the states, and whether it waits for its next episode."""
    key: jax.Array
    t: jax.Array
    episode: jax.Array
    steps: jax.Array
    optimal: jax.Array
    env: EnvState
    agent: object
    waiting: jax.Array


def restart_slots(lanes: int) -> int:
    """Lanes a batch starts a new episode for in one step; an episode lasts tens of steps,
    so a few suffice, and a lane beyond them waits one step (its result is unchanged)."""
    return min(lanes, 4 + lanes // 16)


class _Trial:
    """One trial's pieces for a ``height`` × ``width`` map: its start, a step, the start of
    the next episode (StartTrial: the rare work, done only for the lanes that need it)."""

    def __init__(self, agent: Agent, env_params: EnvParams, n_episodes: int, height: int,
                 width: int, dynamic: bool):
        self.agent, self.n_episodes = agent, n_episodes
        self.env = GridWorld(height, width, dynamic=dynamic)
        self.learner = agent.learner(height, width)
        cap = env_params.max_steps + (1 if agent.cap_counts_extra_step else 0)
        self.env_params = env_params.replace(max_steps=cap)

    def begin(self, key, grid) -> _Lane:
        k_reset, k_first, k_loop = jax.random.split(key, 3)
        _, env_state = self.env.reset(k_reset, self.env_params, grid)
        state = self.learner.start_episode(k_first, self.learner.init(env_state),
                                           self.agent.params, env_state)
        return _Lane(k_loop, jnp.int32(0), jnp.int32(0), jnp.zeros(self.n_episodes, jnp.int32),
                     maps.optimal_distance(env_state.grid), env_state, state,
                     jnp.asarray(False))

    def running(self, lane: _Lane):
        return lane.episode < self.n_episodes

    def _ended(self, env_state: EnvState):
        if self.agent.termination == "goal_cell":
            return env_state.grid[env_state.position[0], env_state.position[1]] == maps.GOAL
        block = lambda cell: features.reduce_state(cell, self.agent.reduction)
        return (block(env_state.position) == block(env_state.goal)).all()

    def step(self, lane: _Lane) -> _Lane:
        """StepEnv and StepAgent, then the goal and cap tests (A.3). A lane whose episode
        ended waits for :meth:`next_episode`; one whose trial ended, or that waits, idles."""
        agent, learner, params = self.agent, self.learner, self.env_params
        k_step = jax.random.fold_in(lane.key, 2 * lane.t)
        _, env_state, reward, _, truncated = self.env.step_env(
            lane.env, learner.action(lane.agent), params)
        state = learner.step(k_step, lane.agent, agent.params, env_state, reward, params)
        done = self._ended(env_state) | truncated
        last = lane.episode + 1 == self.n_episodes
        state = jax.lax.cond(done & last, lambda s: learner.end_episode(s, agent.params),
                             lambda s: s, state)
        stepped = lane._replace(
            t=lane.t + 1, episode=lane.episode + done, env=env_state, agent=state,
            steps=lane.steps.at[lane.episode].set(
                jnp.where(done, env_state.time, lane.steps[lane.episode])),
            waiting=done & ~last)
        active = self.running(lane) & ~lane.waiting
        return jax.tree_util.tree_map(lambda a, b: jnp.where(active, a, b), stepped, lane)

    def next_episode(self, lane: _Lane) -> _Lane:
        """End-of-episode learning, then StartTrial (A.2.5) for the next episode."""
        agent, learner = self.agent, self.learner
        k_env, k_agent = jax.random.split(jax.random.fold_in(lane.key, 2 * lane.t + 1))
        state = learner.end_episode(lane.agent, agent.params)
        env_state = self.env.start_episode(k_env, lane.env, self.env_params)
        state = learner.start_episode(k_agent, state, agent.params, env_state)
        return lane._replace(env=env_state, agent=state, waiting=jnp.asarray(False))

    def advance(self, lanes: _Lane) -> _Lane:
        """One step of a batch of lanes: every lane steps, then the waiting ones (at most
        :func:`restart_slots` of them) start their next episode."""
        lanes = jax.vmap(self.step)(lanes)
        slots = restart_slots(lanes.waiting.shape[0])

        def restart(lanes):
            (chosen,) = jnp.nonzero(lanes.waiting, size=slots, fill_value=-1)
            picked = jax.tree_util.tree_map(lambda x: x[jnp.maximum(chosen, 0)], lanes)
            restarted = jax.vmap(self.next_episode)(picked)
            target = jnp.where(chosen >= 0, chosen, lanes.waiting.shape[0])  # -1: dropped
            return jax.tree_util.tree_map(lambda x, y: x.at[target].set(y, mode="drop"),
                                          lanes, restarted)

        return jax.lax.cond(lanes.waiting.any(), restart, lambda lanes: lanes, lanes)

    def run(self, lanes: _Lane) -> TrialResult:
        lanes = jax.lax.while_loop(lambda lanes: jax.vmap(self.running)(lanes).any(),
                                   self.advance, lanes)
        return TrialResult(lanes.steps, lanes.optimal, lanes.agent, lanes.env)


def _as_grid(grid):
    grid = maps.parse(grid) if isinstance(grid, str) else grid
    if concrete(grid) is not None:
        maps.check_playable(grid)
    return jnp.asarray(grid, jnp.int8)


def _may_be_dynamic(env_params: EnvParams) -> bool:
    period = concrete(env_params.dynamic_period)
    return period is None or bool(np.any(period > 0))


@functools.partial(jax.jit, static_argnames=("n_episodes", "dynamic"))
def _run_batch(keys, grids, agent: Agent, env_params: EnvParams, n_episodes: int,
               dynamic: bool):
    trial = _Trial(agent, env_params, n_episodes, *grids.shape[-2:], dynamic)
    lanes = jax.vmap(trial.begin, in_axes=(0, 0 if grids.ndim == 3 else None))(keys, grids)
    return trial.run(lanes)


def run_trial(key, grid, agent: Agent, env_params: EnvParams, n_episodes: int) -> TrialResult:
    """Run ``n_episodes`` episodes of ``agent`` on ``grid`` (a dynamic trial when
    ``env_params.dynamic_period`` > 0): the A.3 scripts' loop of StartTrial, StepEnv,
    StepAgent and the goal and cap tests. Compiled once per agent kind and map size."""
    result = _run_batch(jnp.asarray(key)[None], _as_grid(grid)[None], agent, env_params,
                        n_episodes=n_episodes, dynamic=_may_be_dynamic(env_params))
    return jax.tree_util.tree_map(lambda x: x[0], result)


def run_trials(keys, grids, agent: Agent, env_params: EnvParams,
               n_episodes: int) -> TrialResult:
    """``run_trial`` for a batch: over ``keys`` (shape [n]) and ``grids`` ([n, H, W], or one
    map [H, W] shared by all trials). All trials step together, a finished one idling until
    the last is done; each gives what it would give alone, whatever the batch. Concrete maps
    are checked first (see :func:`maps.check_playable`)."""
    return _run_batch(keys, _as_grid(grids), agent, env_params, n_episodes=n_episodes,
                      dynamic=_may_be_dynamic(env_params))
