"""The feature-based agent 'FB' (§4.2, A.2.4, A.2.10, A.2.12, A.2.13): Q(λ) whose state is
the F×F obstacle patch centred on the agent, numbered by :func:`features.feature_index`
(2^(F²) states: 512 for F = 3).

As printed, StartTrial's first FB action comes from EGreedy on the 2-D table, which always
gives action 0 (``first_action_north``), and its exploration is HGreedy's, which always picks
action 0 (``exploration_picks_first_action`` of the table)."""

from __future__ import annotations

import dataclasses

import jax

from gridjax import features
from gridjax.agents.tabular import QParams, Table, TabularQ
from gridjax.env import EnvParams, EnvState

__all__ = ["feature_of", "FeatureAgent"]


def feature_of(env_state: EnvState, direction, size: int) -> jax.Array:
    """The feature index of the patch the agent sees in ``direction`` (DecodeState)."""
    return features.feature_index(
        features.patch(env_state.grid, env_state.position, direction, size))


@dataclasses.dataclass(frozen=True)
class FeatureAgent:
    """The learner of "feature": ``table`` over 2^(F²) features."""
    feature_size: int
    table: TabularQ
    first_action_north: bool = True

    def init(self, env_state: EnvState) -> Table:
        return self.table.init()

    def start_episode(self, key, state: Table, params: QParams, env_state: EnvState) -> Table:
        feature = feature_of(env_state, features.CENTRED, self.feature_size)
        return self.table.begin(key, state, params, feature,
                                action=0 if self.first_action_north else None)

    def step(self, key, state: Table, params: QParams, env_state: EnvState, reward,
             env_params: EnvParams, active=True) -> Table:
        feature = feature_of(env_state, features.CENTRED, self.feature_size)
        return self.table.learn(key, state, params, feature, reward, active)

    def end_episode(self, state: Table, params: QParams) -> Table:
        return state

    def flush(self, state: Table) -> Table:
        return self.table.flush(state)

    def action(self, state: Table) -> jax.Array:
        return state.action

    def values(self, state: Table) -> jax.Array:
        """Q as float[features, 4]."""
        return self.table.values(state)
