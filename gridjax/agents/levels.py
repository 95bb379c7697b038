"""The high levels of the hierarchical agent, one per reduction (§7.5: "extension of the
hierarchical RL agent to multiple levels"): their blocks, their states and what each makes
of a step. The thesis builds two levels, so the design is gridjax's.

``reductions`` R₁ < R₂ < …, each a multiple of the one before (a block holds whole blocks
of the level below), stack a high level per reduction on the low level, finest first. The
first (R₁, HQ's ``reduction``) sets the low level's direction as the two-level agent's high
level does; with one reduction the agent is the two-level one step for step. Each level
k ≥ 2 chooses the desired direction of level k − 1:
- state: its block (§4.3); every level below the top also holds the direction desired by
  the level above it, as ``low_actions="absolute"`` gives the low level the direction
  (§4.3.2: "using the output of the high-level RL agent as an additional input"): its
  blocks × 4 states (:func:`level_states`).
- steps: a level's steps are the choices of the level below. It chooses anew, and learns,
  on entering a new block of its own ("only upon transition into a new state in the
  reduced state space", §6.3) or, with ``redirect_after``, after that many choices below
  without one. ``redirect_on_collision`` is the first level's alone: a collision is a
  cell's event, and re-choosing a coarse level's direction on each would teach it noise.
- reward: a level learns what the first level learns, read at its own blocks (the step's
  reward, or the stay's by ``high_reward``; the goal reward when its new block holds the
  goal), and every level with one above it also takes the low level's reward one level up
  (§4.3.2, §6.3), with ``HQParams.low_reward``'s magnitudes: by its block move against the
  direction above (``forward``, ``backward``, ``sideways``), ``collision`` for a choice in
  place after a blocked move below (a cell collision for the first level, a choice in place
  for the others; after a timeout it is a no-move), ``better_block`` on entering a block of
  the level above of higher value (read before that level learns); none for a move into
  or out of the goal's block of the level above or within it, where the level above has
  no way to point (and a bonus for entering it, with nothing to pay for leaving, would pay
  for going in and out). So a middle level serves the
  level above as the low level serves the high level, and still learns where the goal is,
  which the top level cannot see inside the goal's block.
- the goal's block: an episode does not end there for a level above the first, so its
  arrival there is the end of its task, learnt as the goal reward alone (no value of the
  next block: entering again cannot pay twice), and it chooses nothing there until it
  leaves (the level below seeks the goal alone). The first level is the two-level agent's
  high level, whose episode ends in its goal block (``termination="goal_block"``).
- traces: the levels the listing lacks clear theirs at each episode start, whatever
  ``keep_traces_between_episodes`` (quirk 1, the listing's two levels') says: a coarse
  level takes few steps in an episode, so a trace kept over episodes would credit the
  goal reward to the choices of earlier ones.
- parameters: each added level's α, λ, γ, ε (``HQParams.upper``) are the high level's
  unless given.
The listing's quirks belong to the two levels it has (the low level and the first high
level), and ``termination="goal_block"`` ends an episode in the first level's goal block.
"""

from __future__ import annotations

import dataclasses
import math
from typing import NamedTuple

import chex
import jax
import jax.numpy as jnp

from gridjax import features
from gridjax.agents.tabular import QParams, Table, TabularQ
from gridjax.env import NUM_ACTIONS

__all__ = ["Level", "Levels", "level_states", "Stay"]


def level_states(height: int, width: int, reductions) -> tuple[int, ...]:
    """Each high level's states, finest first: its blocks of the ``height`` × ``width``
    map, ×4 with the direction desired above it (every level but the top)."""
    blocks = [math.prod(features.reduced_size(height, width, r)) for r in reductions]
    return tuple(n * (NUM_ACTIONS if k < len(blocks) - 1 else 1) for k, n in enumerate(blocks))


@chex.dataclass(frozen=True)
class Level:
    """A high level's state: its table; direction: int32, the direction it desires of the
    level below; stay_reward: float, its reward summed since it chose the direction
    (``high_reward`` "sum" or "discounted"); stay_steps: int32, steps since then;
    stay_moves: int32, choices of the level below since then (steps for the first)."""
    table: Table
    direction: jax.Array
    stay_reward: jax.Array
    stay_steps: jax.Array
    stay_moves: jax.Array


class Stay(NamedTuple):
    """A high level's view of a step: its block after and before (flat indices), whether
    the block changed, whether the move of the level below was blocked, whether it chooses
    a direction anew, the step's reward (the goal reward when its new block holds the
    goal), its stay's reward as it learns it and as it is carried, its steps and moves since
    it chose, and the discount of a semi-Markov step (None: γ)."""
    block: jax.Array
    old_block: jax.Array
    moved: jax.Array
    blocked: jax.Array
    redirect: jax.Array
    reward: jax.Array
    learnt: jax.Array
    stay_reward: jax.Array
    steps: jax.Array
    moves: jax.Array
    discount: object


@dataclasses.dataclass(frozen=True)
class Levels:
    """The static part of the high levels on a ``height`` × ``width`` map: their
    ``reductions`` and ``tables``, finest first, and the options they share
    (``high_reward``, ``redirect_on_collision``: see :mod:`gridjax.agents.hierarchical`)."""
    height: int
    width: int
    reductions: tuple
    tables: tuple
    high_reward: str = "step"
    redirect_on_collision: bool = False

    def shape(self, k: int) -> tuple[int, int]:
        """Level ``k``'s reduced grid (InitAgent, A.2.4)."""
        return features.reduced_size(self.height, self.width, self.reductions[k])

    def block(self, cell, k: int):
        """The flat index of the block of level ``k`` holding ``cell`` (A.2.11)."""
        block = features.reduce_state(cell, self.reductions[k])
        return block[0] * self.shape(k)[1] + block[1]

    def state(self, k: int, block, above):
        """Level ``k``'s state: its block, with the direction desired above it (``above``;
        None at the top)."""
        if above is None:
            return block
        return block + math.prod(self.shape(k)) * above

    def stay(self, k: int, level: Level, q: QParams, redirect_after, cell, goal, reward,
             goal_reward, collided, below: Stay | None) -> Stay:
        """Level ``k``'s view of a step to ``cell``. The first steps with the agent, blocked
        by a collision; a level above steps when the level below chooses (``below``),
        blocked when that choice was made in place. A level chooses anew on a new block,
        after ``redirect_after`` steps (0: never), and the first also on a collision with
        ``redirect_on_collision``; a level above the first learns its arrival in the goal's
        block as the end of its task (no value of the next block) and chooses nothing
        there until it leaves."""
        block, old_block = self.block(cell, k), level.table.state
        if k + 1 < len(self.reductions):
            old_block = old_block % math.prod(self.shape(k))
        moved, goal_block = block != old_block, self.block(goal, k)
        arrived = moved & (block == goal_block)
        reward = jnp.where(arrived, goal_reward, reward)
        steps = level.stay_steps + 1
        if below is None:
            blocked, moves = collided, steps
        else:
            blocked, moves = below.redirect & ~below.moved, level.stay_moves + below.redirect
        redirect = moved | ((redirect_after > 0) & (moves >= redirect_after))
        if below is None and self.redirect_on_collision:
            redirect = redirect | collided
        learnt, discount, stay_reward = reward, None, level.stay_reward
        if self.high_reward == "sum":
            learnt = stay_reward = level.stay_reward + reward
        elif self.high_reward == "discounted":
            gamma = q.gamma
            learnt = stay_reward = level.stay_reward + gamma ** (steps - 1) * reward
            discount = gamma ** steps
        if k > 0:  # a level the listing lacks: its goal block ends its task
            redirect = redirect & (moved | (old_block != goal_block))
            discount = jnp.where(arrived, 0.0, q.gamma if discount is None else discount)
        return Stay(block, old_block, moved, blocked, redirect, reward, learnt, stay_reward,
                    steps, moves, discount)

    def bonus(self, k: int, stays: list[Stay], levels: list[Level]):
        """On entering a new block of level ``k``: its best value there less its best value
        in the block left, read before it learns (§6.3's "higher value function"); else 0."""
        table, stay = levels[k].table, stays[k]
        above = levels[k + 1].direction if k + 1 < len(levels) else None
        learner: TabularQ = self.tables[k]
        return jnp.where(stay.moved, learner.row(table, self.state(k, stay.block, above)).max()
                         - learner.row(table, table.state).max(), 0)

    def move(self, k: int, old_cell, cell) -> jax.Array:
        """The direction (0 North .. 3 West) of the move from ``old_cell`` to ``cell`` between
        blocks of level ``k``; −1 within a block."""
        step = (features.reduce_state(cell, self.reductions[k])
                - features.reduce_state(old_cell, self.reductions[k]))
        return jnp.select([step[0] < 0, step[1] > 0, step[0] > 0, step[1] < 0],
                          list(range(NUM_ACTIONS)), -1)

    def values(self, levels: list[Level]) -> list[jax.Array]:
        """Each level's Q, finest first: float[H/R, W/R, 4], with the direction desired
        above first, float[4, H/R, W/R, 4], for every level but the top."""
        values = []
        for k, (table, level) in enumerate(zip(self.tables, levels)):
            shape = (*self.shape(k), NUM_ACTIONS)
            values.append(table.values(level.table).reshape(
                shape if k + 1 == len(levels) else (NUM_ACTIONS, *shape)))
        return values

    def greedy_values(self, values: list[jax.Array]) -> jax.Array:
        """The first level's Q as float[H/R, W/R, 4] (from :meth:`values`), each block's row
        read under the direction the levels above choose greedily there."""
        q = values[-1]
        for k in reversed(range(len(values) - 1)):
            ratio = self.reductions[k + 1] // self.reductions[k]
            rows, cols = (jnp.arange(n) // ratio for n in self.shape(k))
            above = jnp.argmax(q, axis=-1)[rows[:, None], cols[None, :]]
            q = jnp.take_along_axis(values[k], above[None, :, :, None], axis=0)[0]
        return q
