"""The feature-based agent 'FB' (§4.2, A.2.4, A.2.10, A.2.12, A.2.13): Q(λ) whose state is
the F×F obstacle patch centred on the agent, numbered by :func:`features.feature_index`
(2^(F²) states: 512 for F = 3), or with ``detector="mlp"`` the class an MLP gives it
(§4.2's neural feature detector, Figure 4.1: :mod:`gridjax.detectors`, 16 states), its
weights in the parameters (:class:`FeatureParams`).

As printed, StartTrial's first FB action comes from EGreedy on the 2-D table, which always
gives action 0 (``first_action_north``), and its exploration is HGreedy's, which always picks
action 0 (``exploration_picks_first_action`` of the table)."""

from __future__ import annotations

import dataclasses

import chex
import jax

from gridjax import detectors, features
from gridjax.agents.tabular import QParams, Table, TabularQ
from gridjax.env import EnvParams, EnvState

__all__ = ["DETECTORS", "detected_states", "FeatureAgent", "FeatureParams", "seen_state"]

DETECTORS = ("patch", "mlp")
"""What turns a patch into a state: its bits (the thesis's DecodeFeature), or the class of
an MLP feature detector (:mod:`gridjax.detectors`)."""


@chex.dataclass(frozen=True)
class FeatureParams(QParams):
    """Q(λ)'s parameters and the feature detector's weights (traced: one compile serves
    every detector of one shape), a dict as :func:`gridjax.detectors.load` gives it."""
    detector: dict = None


def detected_states(detector: str, size: int) -> int:
    """How many states ``detector`` tells apart: 2^(F²) patches, or the MLP's classes."""
    return len(detectors.CLASSES) if detector == "mlp" else 2 ** (size ** 2)


def seen_state(grid, position, direction, size: int, detector: str = "patch",
               params: FeatureParams | None = None) -> jax.Array:
    """The state an agent at ``position`` sees in ``direction`` (DecodeState): the patch's
    feature index, or with ``detector="mlp"`` the class of the MLP whose weights
    ``params.detector`` holds."""
    area = features.patch(grid, position, direction, size)
    if detector == "patch":
        return features.feature_index(area)
    return detectors.classify(params.detector, area)


@dataclasses.dataclass(frozen=True)
class FeatureAgent:
    """The learner of "feature": ``table`` over 2^(F²) features, or the MLP's classes with
    ``detector="mlp"``."""
    feature_size: int
    table: TabularQ
    first_action_north: bool = True
    detector: str = "patch"

    def init(self, env_state: EnvState) -> Table:
        return self.table.init()

    def start_episode(self, key, state: Table, params: QParams, env_state: EnvState) -> Table:
        feature = seen_state(env_state.grid, env_state.position, features.CENTRED,
                             self.feature_size, self.detector, params)
        return self.table.begin(key, state, params, feature,
                                action=0 if self.first_action_north else None)

    def step(self, key, state: Table, params: QParams, env_state: EnvState, reward,
             env_params: EnvParams, active=True) -> Table:
        feature = seen_state(env_state.grid, env_state.position, features.CENTRED,
                             self.feature_size, self.detector, params)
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
