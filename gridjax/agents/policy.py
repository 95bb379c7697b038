"""An agent's value table read as a map, for display (:func:`gridjax.render.value_map`):
per cell the value of its greedy action and that action.

- "qlambda": max over a of Q(s, a) and its argmax (A.2.7 EGreedy without exploration);
- "forgetting": min and argmin (FGreedy, A.2.7), FQ minimising penalties;
- "penalty_value": V(s) and Eq. 4.2's greedy move;
- "feature": Q of the patch each cell shows (§4.2), or of its class with the MLP detector,
  max and argmax;
- "hierarchical": the high level's Q on the grid reduced by R (§4.3), max and argmax: one
  value and one desired direction per block (with more levels, the finest high level's,
  under the directions the levels above choose greedily there).

Ties go to the lowest action, as the agents break them.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from gridjax import detectors, features

__all__ = ["greedy_map", "GreedyMap"]


class GreedyMap(NamedTuple):
    """values: float[h, w], the value of each cell's greedy action (of each block for the
    hierarchical agent); actions: int32[h, w], that action (0 North, 1 East, 2 South,
    3 West)."""
    values: jax.Array
    actions: jax.Array


def _greedy(q: jax.Array, minimise: bool) -> GreedyMap:
    if minimise:
        return GreedyMap(q.min(axis=-1), jnp.argmin(q, axis=-1).astype(jnp.int32))
    return GreedyMap(q.max(axis=-1), jnp.argmax(q, axis=-1).astype(jnp.int32))


def greedy_map(agent, state, grid) -> GreedyMap:
    """The greedy values and actions of ``agent`` (from :func:`gridjax.agents.make`) in its
    learner state ``state`` (a trial's ``TrialResult.agent``) on the map ``grid``
    (int8[H, W]; the feature and penalty-value agents read it). Pure and jittable."""
    grid = jnp.asarray(grid)
    height, width = grid.shape
    learner = agent.learner(height, width)
    if agent.name in ("qlambda", "forgetting"):
        return _greedy(learner.values(state), learner.table.minimise)
    if agent.name == "hierarchical":
        return _greedy(learner.greedy_values(state), learner.high.minimise)
    cells = jnp.stack(jnp.indices((height, width)), axis=-1).reshape(-1, 2)
    if agent.name == "penalty_value":
        actions = jax.vmap(lambda cell: learner.greedy_action(state.values, grid, cell))(cells)
        return GreedyMap(learner.values(state), actions.reshape(height, width))
    read = (features.feature_index if learner.detector == "patch"
            else lambda area: detectors.classify(agent.params.detector, area))
    seen = jax.vmap(lambda cell: read(
        features.patch(grid, cell, features.CENTRED, learner.feature_size)))(cells)
    q = learner.values(state)[seen].reshape(height, width, -1)
    return _greedy(q, learner.table.minimise)
