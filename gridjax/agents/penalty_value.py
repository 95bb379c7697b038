"""The penalty-value agent of §4.1 (Eqs. 4.1–4.3), which Appendix A never lists.

A state value V(S), initialised to the distance to the goal. After each step from s to s′
with penalty p (the environment's reward, so give it penalties: e.g. +5 / +1 / +1):
  V(s) ← (1 − α)·V(s) + α·(p + γ·V(s′))                                  (4.1)
it moves greedily, to argmin over a of 100·O(S′) + V(S′), where O(S′) = 1 when the move
would hit an obstacle or the border (S′ is then the current cell), ties to North first (4.2);
and after each episode V ← μ·V (4.3). It is deterministic: it has no ε and no trace.

The initial distance is Manhattan's by default: it needs only the goal's position, which is
the prior knowledge §4.1 speaks of, while the BFS distance ("bfs") presumes the whole map is
known, which in a static map makes the first episode optimal and leaves nothing to learn.
Cells with no path (and obstacles) start at H·W under "bfs".
"""

from __future__ import annotations

import dataclasses

import chex
import jax
import jax.numpy as jnp

from gridjax import maps
from gridjax.agents import rounding
from gridjax.env import MOVES, EnvParams, EnvState
from gridjax.validation import check_range

__all__ = ["INIT_VALUES", "OBSTACLE_SCALE", "PenaltyValueAgent", "PVParams", "PVState"]

INIT_VALUES = ("manhattan", "bfs")
OBSTACLE_SCALE = 100.0


@chex.dataclass(frozen=True)
class PVParams:
    """α learning rate in [0, 1], γ in [0, 1), μ forgetting in (0, 1]."""
    alpha: float = 0.1
    gamma: float = 0.9
    mu: float = 1.0

    def __post_init__(self):
        check_range("alpha", self.alpha, 0, 1)
        check_range("gamma", self.gamma, 0, 1, high_open=True)
        check_range("mu", self.mu, 0, 1, low_open=True)


@chex.dataclass(frozen=True)
class PVState:
    """values: float[H·W], V by cell; position: int32[2]; action: int32."""
    values: jax.Array
    position: jax.Array
    action: jax.Array


@dataclasses.dataclass(frozen=True)
class PenaltyValueAgent:
    height: int
    width: int
    init_values: str = "manhattan"
    rounding: str = "fused"

    def _cell(self, position):
        return position[0] * self.width + position[1]

    def greedy_action(self, values, grid, position) -> jax.Array:
        """Eq. 4.2: the action from ``position`` on ``grid`` given V (``values``, by cell)."""
        targets = position + jnp.asarray(MOVES)
        inside = ((targets >= 0) & (targets < jnp.array([self.height, self.width]))).all(1)
        rows = jnp.clip(targets[:, 0], 0, self.height - 1)
        cols = jnp.clip(targets[:, 1], 0, self.width - 1)
        blocked = ~inside | (grid[rows, cols] == maps.OBSTACLE)
        reached = jnp.where(blocked, self._cell(position), rows * self.width + cols)
        return jnp.argmin(OBSTACLE_SCALE * blocked + values[reached]).astype(jnp.int32)

    def init(self, env_state: EnvState) -> PVState:
        dtype = jnp.result_type(float)
        rows, cols = jnp.indices((self.height, self.width))
        if self.init_values == "manhattan":
            values = jnp.abs(rows - env_state.goal[0]) + jnp.abs(cols - env_state.goal[1])
        else:
            dist = maps.distance_field(env_state.grid, env_state.goal)
            values = jnp.where(dist < 0, self.height * self.width, dist)
        return PVState(values=values.ravel().astype(dtype), position=env_state.position,
                       action=jnp.int32(0))

    def start_episode(self, key, state: PVState, params: PVParams,
                      env_state: EnvState) -> PVState:
        return state.replace(position=env_state.position,
                             action=self.greedy_action(state.values, env_state.grid,
                                                          env_state.position))

    def step(self, key, state: PVState, params: PVParams, env_state: EnvState, reward,
             env_params: EnvParams, active=True) -> PVState:
        """Eq. 4.1, then Eq. 4.2 from the new cell; with ``active`` false the state comes
        back unchanged."""
        s, s_next = self._cell(state.position), self._cell(env_state.position)
        rounded = rounding.rounded(self.rounding)  # Eq. 4.1 in its own order, as the text's
        learned = (rounding.product(1 - params.alpha, state.values[s], rounded)
                   + rounding.product(params.alpha, reward + rounding.product(
                       params.gamma, state.values[s_next], rounded), rounded))
        values = state.values.at[s].set(jnp.where(active, learned, state.values[s]))
        keep = lambda new, old: jnp.where(active, new, old)
        action = self.greedy_action(values, env_state.grid, env_state.position)
        return PVState(values=values, position=keep(env_state.position, state.position),
                       action=keep(action, state.action))

    def end_episode(self, state: PVState, params: PVParams) -> PVState:
        """Eq. 4.3."""
        return state.replace(values=params.mu * state.values)

    def flush(self, state: PVState) -> PVState:
        """The state as it is: V has no trace holding values apart."""
        return state

    def action(self, state: PVState) -> jax.Array:
        return state.action

    def values(self, state: PVState) -> jax.Array:
        """V as float[H, W]."""
        return state.values.reshape(self.height, self.width)
