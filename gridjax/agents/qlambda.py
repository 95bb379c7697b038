"""Tabular Watkins Q(λ) (thesis §2, A.2.4, A.2.7, A.2.10) and its forgetting variant FQ
(A.2.5, A.2.10): one learner over a table Q[cell, action], maximising ("qlambda") or
minimising penalties with a forgetting trace ("forgetting").

Per step from (s, a) to s′ with reward r (A.2.10):
  a′ = ε-greedy(Q[s′]);  a* = argbest Q[s′], replaced by a′ when Q[s′, a′] equals it;
  δ = r + γ·Q[s′, a*] − Q[s, a];  e[s, a] += 1;  Q += (α·δ)·e;
  e ← (γλ)·e if a′ = a* else e ← 0.
FQ also sets f[s, a] = 1, and at each episode start, after the first action is chosen,
Q ← Q∘f and f ← μ (A.2.5), so the values of pairs not visited decay toward 0.
"""

from __future__ import annotations

import dataclasses

import chex
import jax
import jax.numpy as jnp

from gridjax.agents import traces
from gridjax.env import NUM_ACTIONS
from gridjax.validation import check_range


@chex.dataclass(frozen=True)
class QParams:
    """α learning rate, λ trace decay, γ discount, ε exploration, μ forgetting (FQ only).
    Concrete values are checked: α, λ, ε in [0, 1], γ in [0, 1), μ in (0, 1]."""
    alpha: float = 0.7
    lam: float = 0.5
    gamma: float = 0.9
    epsilon: float = 0.05
    mu: float = 1.0

    def __post_init__(self):
        for name in ("alpha", "lam", "epsilon"):
            check_range(name, getattr(self, name), 0, 1)
        check_range("gamma", self.gamma, 0, 1, high_open=True)
        check_range("mu", self.mu, 0, 1, low_open=True)


@chex.dataclass(frozen=True)
class QState:
    """q: float[cells·4], Q[cell, action] flat (cell = row·W + column); trace: a
    :mod:`traces` trace over it; forget: float[cells·4], FQ's f (ones for Q(λ));
    position: int32[2], the agent's cell; action: int32, its chosen action."""
    q: jax.Array
    trace: object
    forget: jax.Array
    position: jax.Array
    action: jax.Array


def epsilon_greedy(key, values: jax.Array, epsilon, minimise: bool) -> jax.Array:
    """EGreedy / FGreedy (A.2.7): with probability ε a uniform action among all four, else
    the best one, ties to the lowest index."""
    k_explore, k_action = jax.random.split(key)
    best = jnp.argmin(values) if minimise else jnp.argmax(values)
    explore = jax.random.uniform(k_explore) < epsilon
    return jnp.where(explore, jax.random.randint(k_action, (), 0, NUM_ACTIONS), best)


@dataclasses.dataclass(frozen=True)
class TabularQ:
    """The static part of a Q(λ) or FQ agent: table shape, trace layout and options.

    minimise, forgetting: FQ's argmin and forgetting trace.
    keep_traces_between_episodes: the listing never clears e (quirk 1); the described
        variant clears it at each episode start.
    trace: "sparse" (default, see :mod:`traces`) or "dense"; capacity for "sparse".
    """
    height: int
    width: int
    minimise: bool = False
    forgetting: bool = False
    keep_traces_between_episodes: bool = True
    trace: str = "sparse"
    capacity: int = 32

    @property
    def size(self) -> int:
        return self.height * self.width * NUM_ACTIONS

    def _entry(self, position, action):
        return (position[0] * self.width + position[1]) * NUM_ACTIONS + action

    def _row(self, q, position):
        return jax.lax.dynamic_slice(q, (self._entry(position, 0),), (NUM_ACTIONS,))

    def init(self) -> QState:
        dtype = jnp.result_type(float)
        trace = (traces.empty_dense(self.size) if self.trace == "dense"
                 else traces.empty_sparse(self.capacity, self.size))
        return QState(q=jnp.zeros(self.size, dtype), trace=trace,
                      forget=jnp.ones(self.size if self.forgetting else 0, dtype),
                      position=jnp.zeros(2, jnp.int32), action=jnp.int32(0))

    def start_episode(self, key, state: QState, params: QParams, position) -> QState:
        """StartTrial (A.2.5): the first action, ε-greedy at the start cell; then FQ forgets."""
        position = jnp.asarray(position, jnp.int32)
        action = epsilon_greedy(key, self._row(state.q, position), params.epsilon,
                                self.minimise)
        q, forget, trace = state.q, state.forget, state.trace
        if self.forgetting:
            q, forget = q * forget, jnp.full_like(forget, params.mu)
        if not self.keep_traces_between_episodes:
            trace = traces.clear(trace)
        return state.replace(q=q, forget=forget, trace=trace, position=position,
                             action=action)

    def step(self, key, state: QState, params: QParams, position, reward) -> QState:
        """StepAgent (A.2.10): learn from the step to ``position`` and choose the next action."""
        position = jnp.asarray(position, jnp.int32)
        row = self._row(state.q, position)
        new_action = epsilon_greedy(key, row, params.epsilon, self.minimise)
        best = jnp.argmin(row) if self.minimise else jnp.argmax(row)
        best = jnp.where(row[new_action] == row[best], new_action, best)
        entry = self._entry(state.position, state.action)
        delta = reward + params.gamma * row[best] - state.q[entry]
        trace = traces.visit(state.trace, entry)
        forget = state.forget.at[entry].set(1) if self.forgetting else state.forget
        q = traces.add_to(state.q, trace, params.alpha * delta)
        trace = traces.decay_or_clear(trace, new_action == best, params.gamma * params.lam)
        return state.replace(q=q, trace=trace, forget=forget, position=position,
                             action=new_action)

    def action(self, state: QState) -> jax.Array:
        return state.action

    def values(self, state: QState) -> jax.Array:
        """Q as float[H, W, 4]."""
        return state.q.reshape(self.height, self.width, NUM_ACTIONS)
