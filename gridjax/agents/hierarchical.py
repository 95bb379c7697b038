"""The hierarchical agent 'HQ' (§4.3–4.4, §6.3, A.2.4, A.2.5, A.2.10).

High level: Q(λ) over the map reduced by R (block = cell // R, A.2.11); its action is a
desired direction. It learns, and chooses a direction, when the agent enters a new block
("it receives reward and state information only upon transition into a new state in the
reduced state space", §6.3), from that step's reward, or the goal reward when the new block
holds the goal. Low level: the feature learner over the F×F patch in front of the agent in
the desired direction (A.2.13), or over its class by §4.4's neural feature detector
(``detector="mlp"``, :mod:`gridjax.detectors`); its action is relative to that direction,
and the agent executes it turned by the direction.

Options (quirks of the listing, all on in the thesis variant):
- ``no_wrap_around``: the executed action is ``low + direction`` with no wrap-around, so
  4–6 are "no move" (quirk 2); off: ``(low + direction) mod 4``.
- ``first_action_north``: StartTrial's low-level EGreedy on the 2-D table always gives
  action 0, executed unturned: every episode's first move is North (quirk 3).
- ``low_reward_as_coded``: the low-level reward is ``5·r + (direction == previous low
  action) + bonus``; off: the magnitudes of ``HQParams.low_reward``.
- ``bonus_after_high_update``: the bonus (max Q of the new block − max Q of the old) is
  computed after the high level has moved to the new block, so it is always 0 (quirk 4);
  off: computed before.

Options where the text leaves HQ open (the thesis and described variants take the first
reading named, the reported one :data:`REPORTED`'s):
- ``high_reward``: what the high level learns from when it chooses a direction. "step":
  the last step's reward (A.2.10 as listed); "sum": the rewards summed since the direction
  was chosen (§6.3's "receives reward ... only upon transition" read as the stay's reward);
  "discounted": that sum discounted within the stay, Σ γ^i r_i, and the next block's value
  discounted by γ^k after a k-step stay (semi-Markov Q-learning).
- ``redirect_on_collision``: the direction is also chosen anew, and the high level learns
  from a transition to its own block, when a move hits an obstacle ("the low-level agent
  would attempt to move in that direction unless obstacles were in the way", §4.3.2).
  ``HQParams.redirect_after`` (traced) does the same after that many steps without a new
  direction (0: never).
- ``HQParams.low_reward`` (traced magnitudes, :class:`LowReward`): §6.3's "a large (-100)
  penalty if a collision with an obstacle results, a small bonus (+5) if the high-level
  agent detects a transition to a state ... with a higher value function, and a small
  penalty (-1) on each action that produces no other results", or §4.3.2's "It should be
  rewarded for travel in the direction chosen by the high-level agent ... heavily penalized
  for travel in the wrong direction or for impacting obstacles, and slightly penalized for
  each step taken" (:data:`LOW_REWARDS`).
- ``low_sees_goal``: the low level's state also says whether the goal lies in its patch
  (§4.3.2: "the low-level agent could use the state of the nearby environment"); twice
  the states.
- ``low_actions``: "relative" (turned by the direction) or "absolute" (executed as chosen;
  the state then also holds the direction, four times the states: "the low-level agent
  generates the actions ..., using the output of the high-level RL agent as an additional
  input", §4.3.2).
- ``clear_low_traces_on_block``: the low level's trace is cleared on entering a new block,
  so a block's rewards reach only the actions taken in it (kept: "It is important for
  correct learning that the low-level agent associates the rewards seen with all actions
  taken to achieve that reward", §7.2.2).

Levels: with ``reductions`` R₁ < R₂ < … the agent has a high level per reduction, each
choosing the desired direction of the level below on its own reduced grid and learning on
its own block transitions (§7.5; gridjax's design, in :mod:`gridjax.agents.levels`); with
one reduction it is the agent above, step for step.
"""

from __future__ import annotations

import dataclasses

import chex
import jax
import jax.numpy as jnp

from gridjax import features
from gridjax.agents import rounding, traces
from gridjax.agents.feature import detected_states, seen_state
from gridjax.agents.levels import Level, Levels, Stay
from gridjax.agents.tabular import QParams, Table, TabularQ
from gridjax.env import NUM_ACTIONS, EnvParams, EnvState
from gridjax.validation import check_range

__all__ = ["HierarchicalAgent", "HIGH_REWARDS", "HQParams", "HQState", "LOW_ACTIONS",
           "LOW_REWARDS", "low_states", "LowReward", "REPORTED"]

HIGH_REWARDS = ("step", "sum", "discounted")
LOW_ACTIONS = ("relative", "absolute")


@chex.dataclass(frozen=True)
class LowReward:
    """The low level's reward for a step (unless ``low_reward_as_coded``): ``collision``
    for a move into an obstacle or off the map; else ``better_block`` for entering a block
    of higher high-level value; else, by the move against the desired direction,
    ``forward`` (along it), ``backward`` (against it) or ``sideways`` (across it, or no
    move). The defaults are §6.3's −100, +5 and −1."""
    collision: float = -100.0
    better_block: float = 5.0
    forward: float = -1.0
    sideways: float = -1.0
    backward: float = -1.0

    def __post_init__(self):
        for name in ("collision", "better_block", "forward", "sideways", "backward"):
            check_range(f"low_reward.{name}", getattr(self, name))


LOW_REWARDS = {
    "better_block": LowReward(),
    "direction": LowReward(better_block=15.0, forward=10.0, backward=-50.0),
}
"""Named low-level rewards: §6.3's, and §4.3.2's direction-following one (+10 along the
direction, −50 against it, −1 across it, −100 for a collision, §6.3's +5 on top of a move
along it for a better block)."""

REPORTED = dict(
    low_reward=dict(collision=-5.0, better_block=15.0, forward=10.0, sideways=-1.0,
                    backward=-50.0),
    redirect_on_collision=True, redirect_after=10, clear_low_traces_on_block=True,
    keep_traces_between_episodes=True)
"""The ``reported`` variant: the described one (ending at the goal's block) with the reading
of what the text leaves open that came nearest the thesis's reported numbers in ``gridjax
hq-study`` (reproduction/results/hq_study/, confirmed in its confirm/):

- ``low_reward``: §4.3.2's "rewarded for travel in the direction chosen by the high-level
  agent" (+10), "heavily penalized for travel in the wrong direction" (−50), "slightly
  penalized for each step" (−1 across the direction), §6.3's bonus for a block of higher
  value on top of a move along it (+15); a collision costs what the environment charges
  for one (−5, A.3), not "heavily" (§4.3.2) nor §6.3's −100.
- ``redirect_on_collision``, ``redirect_after`` 10: the direction is chosen anew when the
  low level "would attempt to move in that direction unless obstacles were in the way"
  (§4.3.2) hits one, and after 10 steps in a block without a new one.
- ``clear_low_traces_on_block``: a block's rewards reach only the low-level actions taken
  in it.
- ``keep_traces_between_episodes``: the traces are not cleared at an episode's start, as
  the listing never clears them (quirk 1; the text says nothing of it). Its other quirks
  are off.
- ``high_reward`` "step" (A.2.10 as listed), relative low-level actions, the 3×3 patch
  alone (§6.3), as the described variant.
"""


@chex.dataclass(frozen=True)
class HQParams:
    """high, low: each level's Q(λ) parameters; low_reward: :class:`LowReward`;
    redirect_after: int, steps without a new direction after which the high level chooses
    one in its block (0: never; for a level above it, choices of the level below); upper:
    the Q(λ) parameters of the levels above the high one, finest first (none with two
    levels)."""
    high: QParams
    low: QParams
    low_reward: LowReward
    redirect_after: int = 0
    upper: tuple = ()

    def __post_init__(self):
        check_range("redirect_after", self.redirect_after, 0, integer=True)


@chex.dataclass(frozen=True)
class HQState:
    """high, low: the two learners' tables; direction: int32, the desired direction;
    position: int32[2], the agent's cell; action: int32, the action to execute;
    stay_reward: float, the high level's reward summed since it chose the direction
    (``high_reward`` "sum" or "discounted"); stay_steps: int32, steps since then; upper:
    a :class:`~gridjax.agents.levels.Level` for each level above the high one, finest
    first (none with two levels)."""
    high: Table
    low: Table
    direction: jax.Array
    position: jax.Array
    action: jax.Array
    stay_reward: jax.Array
    stay_steps: jax.Array
    upper: tuple = ()


def low_states(feature_size: int, sees_goal: bool, absolute: bool,
               detector: str = "patch") -> int:
    """The low level's states: 2^(F²) patches (or the MLP detector's classes), ×2 with the
    goal's presence, ×4 with the direction (absolute actions)."""
    return detected_states(detector, feature_size) * (2 if sees_goal else 1) * (
        NUM_ACTIONS if absolute else 1)


@dataclasses.dataclass(frozen=True)
class HierarchicalAgent:
    """The static part of HQ. ``reduction`` and ``high``: the first high level's R and
    table; ``upper_reductions`` and ``upper``: those of the levels above it, finest first
    (none with two levels)."""
    height: int
    width: int
    reduction: int
    feature_size: int
    high: TabularQ
    low: TabularQ
    no_wrap_around: bool = True
    first_action_north: bool = True
    low_reward_as_coded: bool = True
    bonus_after_high_update: bool = True
    high_reward: str = "step"
    redirect_on_collision: bool = False
    low_sees_goal: bool = False
    low_actions: str = "relative"
    clear_low_traces_on_block: bool = False
    detector: str = "patch"
    upper_reductions: tuple = ()
    upper: tuple = ()

    @property
    def reductions(self) -> tuple[int, ...]:
        """Every high level's R, finest first."""
        return (self.reduction, *self.upper_reductions)

    @property
    def reduced_shape(self) -> tuple[int, int]:
        return features.reduced_size(self.height, self.width, self.reduction)

    @property
    def high_levels(self) -> Levels:
        """The high levels' blocks and tables, finest first."""
        return Levels(self.height, self.width, self.reductions, self._tables(),
                      self.high_reward, self.redirect_on_collision)

    def _tables(self) -> tuple[TabularQ, ...]:
        return (self.high, *self.upper)

    def _level_states(self, state: HQState) -> list[Level]:
        """Every high level's state, finest first (the first one's moves are its steps)."""
        return [Level(table=state.high, direction=state.direction,
                      stay_reward=state.stay_reward, stay_steps=state.stay_steps,
                      stay_moves=state.stay_steps), *state.upper]

    def _with_level_states(self, state: HQState, levels: list[Level]) -> HQState:
        first, *upper = levels
        return state.replace(high=first.table, direction=first.direction,
                             stay_reward=first.stay_reward, stay_steps=first.stay_steps,
                             upper=tuple(upper))

    def _execute(self, low_action, direction):
        if self.low_actions == "absolute":
            return low_action
        turned = low_action + direction
        return turned if self.no_wrap_around else turned % NUM_ACTIONS

    def _low_state(self, env_state: EnvState, direction, params=None):
        """``params``: the low level's (:class:`FeatureParams` with ``detector="mlp"``)."""
        state = seen_state(env_state.grid, env_state.position, direction, self.feature_size,
                           self.detector, params)
        size = detected_states(self.detector, self.feature_size)
        if self.low_sees_goal:
            seen = features.in_patch(env_state.goal, env_state.position, direction,
                                     self.feature_size)
            state, size = state + size * seen.astype(jnp.int32), 2 * size
        if self.low_actions == "absolute":
            state = state + size * direction
        return state

    def _low_reward(self, rewards: LowReward, collided, better, move, direction):
        along = jnp.where(move == direction, rewards.forward,
                          jnp.where(move == (direction + 2) % NUM_ACTIONS, rewards.backward,
                                    rewards.sideways))
        return jnp.where(collided, rewards.collision,
                         jnp.where(better, rewards.better_block, along))

    def _following_reward(self, k: int, rewards: LowReward, stays: list[Stay],
                          levels: list[Level], old_cell, cell, goal):
        """The low level's reward one level up, for high level ``k`` below the top: its
        block move against the direction desired above it (:mod:`gridjax.agents.levels`);
        0 for a move of the level above into or out of the goal's block, or within it."""
        high, stay, above = self.high_levels, stays[k], stays[k + 1]
        following = self._low_reward(rewards, ~stay.moved & stay.blocked,
                                     high.bonus(k + 1, stays, levels) > 0,
                                     high.move(k, old_cell, cell), levels[k + 1].direction)
        goal_above = high.block(goal, k + 1)
        return jnp.where((above.old_block == goal_above) | (above.block == goal_above), 0,
                         following)

    def init(self, env_state: EnvState) -> HQState:
        zero = jnp.zeros((), jnp.result_type(float))
        upper = tuple(Level(table=table.init(), direction=jnp.int32(0), stay_reward=zero,
                            stay_steps=jnp.int32(0), stay_moves=jnp.int32(0))
                      for table in self.upper)
        return HQState(high=self.high.init(), low=self.low.init(), direction=jnp.int32(0),
                       position=env_state.position, action=jnp.int32(0), stay_reward=zero,
                       stay_steps=jnp.int32(0), upper=upper)

    def start_episode(self, key, state: HQState, params: HQParams,
                      env_state: EnvState) -> HQState:
        """StartTrial's HQ branch (A.2.5): each high level chooses a direction in its block,
        from the top down (a level's state holds the direction chosen above it); then the
        low level."""
        levels, tables = self._level_states(state), self._tables()
        qs = (params.high, *params.upper)
        *k_levels, k_low = jax.random.split(key, len(levels) + 1)
        high, direction = self.high_levels, None
        for k in reversed(range(len(levels))):
            block = high.block(env_state.position, k)
            table = tables[k].begin(k_levels[k], levels[k].table, qs[k],
                                    high.state(k, block, direction))
            direction = table.action
            levels[k] = levels[k].replace(
                table=table, direction=direction,
                stay_reward=jnp.zeros_like(levels[k].stay_reward),
                stay_steps=jnp.zeros_like(levels[k].stay_steps),
                stay_moves=jnp.zeros_like(levels[k].stay_moves))
        low_state = self._low_state(env_state, direction, params.low)
        if self.first_action_north:
            low = self.low.begin(k_low, state.low, params.low, low_state, action=0)
            action = low.action
        else:
            low = self.low.begin(k_low, state.low, params.low, low_state)
            action = self._execute(low.action, direction)
        return self._with_level_states(
            state.replace(low=low, position=env_state.position, action=action), levels)

    def step(self, key, state: HQState, params: HQParams, env_state: EnvState, reward,
             env_params: EnvParams, active=True) -> HQState:
        """StepAgent's HQ branch (A.2.10): from the bottom up, which high levels choose a
        direction anew at this step; from the top down, those learn and choose; then the
        low level. With ``active`` false the state comes back unchanged."""
        levels, tables = self._level_states(state), self._tables()
        qs = (params.high, *params.upper)
        *k_levels, k_low = jax.random.split(key, len(levels) + 1)
        collided = (env_state.position == state.position).all() & (
            state.action < NUM_ACTIONS)
        high, stays = self.high_levels, []
        for k, level in enumerate(levels):
            stays.append(high.stay(k, level, qs[k], params.redirect_after, env_state.position,
                                   env_state.goal, reward, env_params.goal_reward, collided,
                                   stays[-1] if stays else None))
        keep = lambda new, old: jnp.where(active, new, old)
        learnt, direction = list(levels), None
        for k in reversed(range(len(levels))):
            stay, level = stays[k], levels[k]
            learnt_reward = stay.learnt
            if k + 1 < len(levels):
                learnt_reward = learnt_reward + self._following_reward(
                    k, params.low_reward, stays, levels, state.position, env_state.position,
                    env_state.goal)
            table = tables[k].learn(k_levels[k], level.table, qs[k],
                                    high.state(k, stay.block, direction),
                                    learnt_reward, active & stay.redirect, stay.discount)
            direction = jnp.where(stay.redirect, table.action, level.direction)
            learnt[k] = Level(
                table=table, direction=keep(direction, level.direction),
                stay_reward=keep(jnp.where(stay.redirect, 0, stay.stay_reward),
                                 level.stay_reward),
                stay_steps=keep(jnp.where(stay.redirect, 0, stay.steps), level.stay_steps),
                stay_moves=keep(jnp.where(stay.redirect, 0, stay.moves), level.stay_moves))
        reward, moved_block = stays[0].reward, stays[0].moved
        if self.bonus_after_high_update:
            bonus = jnp.zeros_like(reward)
        else:
            bonus = high.bonus(0, stays, levels)
        if self.low_reward_as_coded:
            low_reward = (rounding.product(5, reward, self.low.rounded)
                          + (direction == state.low.action) + bonus)
        else:
            low_reward = self._low_reward(params.low_reward, collided, bonus > 0,
                                          state.action, state.direction)
        low_state = self._low_state(env_state, direction, params.low)
        low = self.low.learn(k_low, state.low, params.low, low_state,
                             jnp.asarray(low_reward, reward.dtype), active)
        if self.clear_low_traces_on_block:
            low = low.replace(trace=traces.decay_or_clear(low.trace, False, 1.0,
                                                          active & moved_block))
        return self._with_level_states(state.replace(
            low=low, position=keep(env_state.position, state.position),
            action=keep(self._execute(low.action, direction), state.action)), learnt)

    def end_episode(self, state: HQState, params: HQParams) -> HQState:
        return state

    def flush(self, state: HQState) -> HQState:
        return state.replace(high=self.high.flush(state.high), low=self.low.flush(state.low),
                             upper=tuple(level.replace(table=table.flush(level.table))
                                         for table, level in zip(self.upper, state.upper)))

    def action(self, state: HQState) -> jax.Array:
        return state.action

    def values(self, state: HQState) -> tuple[jax.Array, ...]:
        """Each high level's Q, finest first, then the low level's as float[low states, 4]:
        with two levels (high as float[H/R, W/R, 4], low); see
        :meth:`~gridjax.agents.levels.Levels.values` for more."""
        return (*self.high_levels.values(self._level_states(state)),
                self.low.values(state.low))

    def greedy_values(self, state: HQState) -> jax.Array:
        """The first high level's Q as float[H/R, W/R, 4], each block's row read under the
        direction the levels above choose greedily there (with two levels, its Q)."""
        high = self.high_levels
        return high.greedy_values(high.values(self._level_states(state)))
