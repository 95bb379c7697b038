"""The hierarchical agent 'HQ' (§4.3–4.4, §6.3, A.2.4, A.2.5, A.2.10).

High level: Q(λ) over the map reduced by R (block = cell // R, A.2.11); its action is a
desired direction. It learns only when the agent enters a new block, from that step's reward,
or the goal reward when the new block holds the goal. Low level: the feature learner over the
F×F patch in front of the agent in the desired direction (A.2.13); its action is relative to
that direction, and the agent executes it turned by the direction.

Options (quirks of the listing, all on in the thesis variant):
- ``no_wrap_around``: the executed action is ``low + direction`` with no wrap-around, so
  4–6 are "no move" (quirk 2); off: ``(low + direction) mod 4``.
- ``first_action_north``: StartTrial's low-level EGreedy on the 2-D table always gives
  action 0, executed unturned: every episode's first move is North (quirk 3).
- ``low_reward_as_coded``: the low-level reward is ``5·r + (direction == previous low
  action) + bonus``; off: §6.3's −100 for a collision, +5 for entering a block of higher
  value, −1 otherwise.
- ``bonus_after_high_update``: the bonus (max Q of the new block − max Q of the old) is
  computed after the high level has moved to the new block, so it is always 0 (quirk 4);
  off: computed before.
"""

from __future__ import annotations

import dataclasses

import chex
import jax
import jax.numpy as jnp

from gridjax import features
from gridjax.agents.feature import feature_of
from gridjax.agents.tabular import QParams, Table, TabularQ
from gridjax.env import NUM_ACTIONS, EnvParams, EnvState

COLLISION_REWARD, BETTER_BLOCK_REWARD, STEP_REWARD = -100.0, 5.0, -1.0
"""§6.3's low-level rewards."""


@chex.dataclass(frozen=True)
class HQParams:
    high: QParams
    low: QParams


@chex.dataclass(frozen=True)
class HQState:
    """high, low: the two learners' tables; direction: int32, the desired direction;
    position: int32[2], the agent's cell; action: int32, the action to execute."""
    high: Table
    low: Table
    direction: jax.Array
    position: jax.Array
    action: jax.Array


@dataclasses.dataclass(frozen=True)
class HierarchicalAgent:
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

    @property
    def reduced_shape(self) -> tuple[int, int]:
        return features.reduced_size(self.height, self.width, self.reduction)

    def _block(self, cell):
        block = features.reduce_state(cell, self.reduction)
        return block[0] * self.reduced_shape[1] + block[1]

    def _turn(self, low_action, direction):
        turned = low_action + direction
        return turned if self.no_wrap_around else turned % NUM_ACTIONS

    def init(self, env_state: EnvState) -> HQState:
        return HQState(high=self.high.init(), low=self.low.init(), direction=jnp.int32(0),
                       position=env_state.position, action=jnp.int32(0))

    def start_episode(self, key, state: HQState, params: HQParams,
                      env_state: EnvState) -> HQState:
        """StartTrial's HQ branch (A.2.5)."""
        k_high, k_low = jax.random.split(key)
        high = self.high.begin(k_high, state.high, params.high, self._block(env_state.position))
        direction = high.action
        feature = feature_of(env_state, direction, self.feature_size)
        if self.first_action_north:
            low = self.low.begin(k_low, state.low, params.low, feature, action=0)
            action = low.action
        else:
            low = self.low.begin(k_low, state.low, params.low, feature)
            action = self._turn(low.action, direction)
        return HQState(high=high, low=low, direction=direction,
                       position=env_state.position, action=action)

    def step(self, key, state: HQState, params: HQParams, env_state: EnvState, reward,
             env_params: EnvParams, active=True) -> HQState:
        """StepAgent's HQ branch (A.2.10); with ``active`` false the state comes back
        unchanged."""
        k_high, k_low = jax.random.split(key)
        block, old_block = self._block(env_state.position), state.high.state
        moved_block = block != old_block
        reward = jnp.where(moved_block & (block == self._block(env_state.goal)),
                           env_params.goal_reward, reward)
        high = self.high.learn(k_high, state.high, params.high, block, reward,
                               active & moved_block)
        direction = jnp.where(moved_block, high.action, state.direction)
        if self.bonus_after_high_update:
            bonus = jnp.zeros_like(reward)
        else:
            bonus = jnp.where(moved_block, self.high.row(state.high, block).max()
                              - self.high.row(state.high, old_block).max(), 0)
        if self.low_reward_as_coded:
            low_reward = 5 * reward + (direction == state.low.action) + bonus
        else:
            collided = (env_state.position == state.position).all() & (
                state.action < NUM_ACTIONS)
            low_reward = jnp.where(collided, COLLISION_REWARD,
                                   jnp.where(bonus > 0, BETTER_BLOCK_REWARD, STEP_REWARD))
        feature = feature_of(env_state, direction, self.feature_size)
        low = self.low.learn(k_low, state.low, params.low, feature,
                             jnp.asarray(low_reward, reward.dtype), active)
        keep = lambda new, old: jnp.where(active, new, old)
        return HQState(high=high, low=low, direction=keep(direction, state.direction),
                       position=keep(env_state.position, state.position),
                       action=keep(self._turn(low.action, direction), state.action))

    def end_episode(self, state: HQState, params: HQParams) -> HQState:
        return state

    def flush(self, state: HQState) -> HQState:
        return state.replace(high=self.high.flush(state.high), low=self.low.flush(state.low))

    def action(self, state: HQState) -> jax.Array:
        return state.action

    def values(self, state: HQState) -> tuple[jax.Array, jax.Array]:
        """(high-level Q as float[H/R, W/R, 4], low-level Q as float[features, 4])."""
        return (self.high.values(state.high).reshape(*self.reduced_shape, NUM_ACTIONS),
                self.low.values(state.low))
