"""Q(λ) 'QL' and forgetting Q-learning 'FQ' over the map's cells (A.2.4, A.2.5, A.2.10):
a :class:`~gridjax.agents.tabular.TabularQ` whose state is the agent's cell, row·W + column.
FQ minimises penalties (give it rewards such as +5 / +1 / −1000) and forgets (§4.1)."""

from __future__ import annotations

import dataclasses

import jax

from gridjax.agents.tabular import QParams, Table, TabularQ
from gridjax.env import NUM_ACTIONS, EnvParams, EnvState

__all__ = ["CellAgent"]


@dataclasses.dataclass(frozen=True)
class CellAgent:
    """The learner of "qlambda" and "forgetting" on a ``height`` × ``width`` map."""
    height: int
    width: int
    table: TabularQ

    def _cell(self, env_state: EnvState):
        return env_state.position[0] * self.width + env_state.position[1]

    def init(self, env_state: EnvState) -> Table:
        return self.table.init()

    def start_episode(self, key, state: Table, params: QParams, env_state: EnvState) -> Table:
        return self.table.begin(key, state, params, self._cell(env_state))

    def step(self, key, state: Table, params: QParams, env_state: EnvState, reward,
             env_params: EnvParams, active=True) -> Table:
        return self.table.learn(key, state, params, self._cell(env_state), reward, active)

    def end_episode(self, state: Table, params: QParams) -> Table:
        return state

    def flush(self, state: Table) -> Table:
        return self.table.flush(state)

    def action(self, state: Table) -> jax.Array:
        return state.action

    def values(self, state: Table) -> jax.Array:
        """Q as float[H, W, 4]."""
        return self.table.values(state).reshape(self.height, self.width, NUM_ACTIONS)
