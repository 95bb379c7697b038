"""Tabular Watkins Q(λ) over integer states (thesis §2, A.2.7, A.2.10), the learner inside
every agent of the thesis but the penalty-value one: Q(λ) over cells, FQ, FB over features
and both levels of HQ.

Per step from (s, a) to s′ with reward r (A.2.10):
  a′ = ε-greedy(Q[s′]);  a* = argbest Q[s′], replaced by a′ when Q[s′, a′] equals it;
  δ = r + γ·Q[s′, a*] − Q[s, a];  e[s, a] += 1;  Q += (α·δ)·e;
  e ← (γλ)·e if a′ = a* else e ← 0.
Forgetting (FQ, A.2.5, A.2.10) also sets f[s, a] = 1, and at each episode start, after the
first action is chosen, Q ← Q∘f and f ← μ, so the values of pairs not visited decay to 0.
Here f is kept as the episode of each pair's last visit (f = 1 for the pairs visited in the
episode that ended, μ for the others), so an episode start writes Q alone.

Trace-based forgetting (``forgetting_rule="trace"``, §7.5's "an eligibility trace based
method to determine which states have not been visited in a long time, and thus which
states the forgetting mechanism should be applied to"; gridjax's reading): each pair has a
replacing recency trace, set to 1 when the pair is updated and decayed by ρ every step, and
an episode start applies FQ's Q ← μ·Q to the pairs whose trace has fallen below θ. The trace
is kept as the step of each pair's last update, so a step writes one stamp, as FQ's does,
and an episode start computes ρ^(steps since) for the table.
"""

from __future__ import annotations

import dataclasses

import chex
import jax
import jax.numpy as jnp

from gridjax.agents import traces
from gridjax.agents import rounding
from gridjax.env import NUM_ACTIONS
from gridjax.validation import check_range

__all__ = ["QParams", "Table", "TabularQ"]


@chex.dataclass(frozen=True)
class QParams:
    """α learning rate, λ trace decay, γ discount, ε exploration, μ forgetting (FQ only);
    trace-based forgetting's ρ ``recency_decay`` and θ ``forget_threshold`` (its pairs of
    recency below θ are forgotten). Concrete values are checked: α, λ, ε, θ in [0, 1], γ in
    [0, 1), μ and ρ in (0, 1]."""
    alpha: float = 0.7
    lam: float = 0.5
    gamma: float = 0.9
    epsilon: float = 0.05
    mu: float = 1.0
    recency_decay: float = 0.99
    forget_threshold: float = 0.01

    def __post_init__(self):
        for name in ("alpha", "lam", "epsilon", "forget_threshold"):
            check_range(name, getattr(self, name), 0, 1)
        check_range("gamma", self.gamma, 0, 1, high_open=True)
        for name in ("mu", "recency_decay"):
            check_range(name, getattr(self, name), 0, 1, low_open=True)


@chex.dataclass(frozen=True)
class Table:
    """A learner's state. q: float[states·4], Q[state, action] flat; trace: a
    :mod:`traces` trace over it, which holds the current values of the entries it holds
    (``q`` is the whole table after :meth:`TabularQ.flush`, as at a trial's end;
    :meth:`TabularQ.values` is at any time); visited: int32[states·4], FQ's f as the
    episode in which each entry was last visited, or with trace-based forgetting the step
    (empty without forgetting); episodes: int32, episodes begun; steps: int32, steps
    learned from (counted with trace-based forgetting alone); state: int32, the current
    state; action: int32, the chosen action."""
    q: jax.Array
    trace: object
    visited: jax.Array
    episodes: jax.Array
    steps: jax.Array
    state: jax.Array
    action: jax.Array


@dataclasses.dataclass(frozen=True)
class TabularQ:
    """The static part of a tabular Q(λ) learner over ``n_states`` states.

    minimise: FGreedy/argmin (FQ) instead of EGreedy/argmax.
    forgetting: FQ's forgetting trace; forgetting_rule: which pairs an episode start
        forgets, "episode" (FQ's: those not visited in the episode that ended) or "trace"
        (those whose recency trace has fallen below θ).
    keep_traces_between_episodes: the listing never clears e (quirk 1).
    exploration_picks_first_action: HGreedy's random branch, which draws from
        ``size(V, 3)`` = 1 action of a 2-D table, so it always picks action 0 (quirk 3).
    trace: "sparse" or "dense"; capacity: slots of a sparse trace.
    rounding: "listing" (each product rounded before it is added, as in the listing),
        "fused" (as XLA compiles it) or "listing_in_float64" (the listing's in float64);
        see :mod:`gridjax.agents.rounding`.
    """
    n_states: int
    minimise: bool = False
    forgetting: bool = False
    forgetting_rule: str = "episode"
    keep_traces_between_episodes: bool = True
    exploration_picks_first_action: bool = False
    trace: str = "sparse"
    capacity: int = 32
    rounding: str = "fused"

    @property
    def size(self) -> int:
        return self.n_states * NUM_ACTIONS

    def init(self) -> Table:
        dtype = jnp.result_type(float)
        trace = (traces.empty_dense(self.size) if self.trace == "dense"
                 else traces.empty_sparse(self.capacity, self.size))
        return Table(q=jnp.zeros(self.size, dtype), trace=trace,
                     visited=jnp.zeros(self.size if self.forgetting else 0, jnp.int32),
                     episodes=jnp.int32(0), steps=jnp.int32(0), state=jnp.int32(0),
                     action=jnp.int32(0))

    @property
    def rounded(self) -> bool:
        """Whether products are rounded before they are added (static; read when traced)."""
        return rounding.rounded(self.rounding)

    def row(self, table: Table, state) -> jax.Array:
        """Q[state, :]."""
        entries = state * NUM_ACTIONS + jnp.arange(NUM_ACTIONS, dtype=jnp.int32)
        return traces.read(table.q, table.trace, entries)

    def _best(self, values):
        return jnp.argmin(values) if self.minimise else jnp.argmax(values)

    def choose(self, key, values: jax.Array, epsilon) -> jax.Array:
        """EGreedy / FGreedy / HGreedy (A.2.7): with probability ε a random action (uniform
        over four, or action 0 with ``exploration_picks_first_action``), else the best,
        ties to the lowest index."""
        draw = jax.random.uniform(key, (2,), dtype=jnp.result_type(float))
        explore = draw[0] < epsilon
        random_action = (jnp.int32(0) if self.exploration_picks_first_action
                         else jnp.floor(draw[1] * NUM_ACTIONS).astype(jnp.int32))
        chosen = jnp.where(explore, random_action, self._best(values))
        # The argmax of its one-hot is the action itself, computed as a reduction: XLA then
        # computes it once per lane, not again (random draws included) inside every
        # per-slot loop of the trace update that depends on it.
        return jnp.argmax(jnp.arange(NUM_ACTIONS) == chosen).astype(jnp.int32)

    def begin(self, key, table: Table, params: QParams, state, action=None) -> Table:
        """An episode's start (A.2.5): the first action, ε-greedy in ``state`` unless given;
        then FQ forgets, and without ``keep_traces_between_episodes`` the trace is cleared."""
        state = jnp.asarray(state, jnp.int32)
        if action is None:
            action = self.choose(key, self.row(table, state), params.epsilon)
        q, trace = table.q, table.trace
        if self.forgetting:  # Q ← Q∘f; f ← μ is then implied: no entry has this episode's stamp
            forget = jnp.where(self._recent(table, params), 1, params.mu).astype(q.dtype)
            q = traces.write_back(q, trace) * forget
            trace = traces.reload(q, trace)
        if not self.keep_traces_between_episodes:
            trace = traces.clear(trace)
        return table.replace(q=q, trace=trace, episodes=table.episodes + 1, state=state,
                             action=jnp.asarray(action, jnp.int32))

    def _recent(self, table: Table, params: QParams) -> jax.Array:
        """The pairs an episode start keeps unforgotten: bool[states·4]."""
        if self.forgetting_rule == "episode":
            return table.visited == table.episodes
        dtype = table.q.dtype
        since = (table.steps - table.visited).astype(dtype)
        return jnp.asarray(params.recency_decay, dtype) ** since >= params.forget_threshold

    def flush(self, table: Table) -> Table:
        """The table made whole: the values its trace holds written back into ``q`` (the
        trace keeps its entries, weights and values)."""
        return table.replace(q=traces.write_back(table.q, table.trace))

    def learn(self, key, table: Table, params: QParams, new_state, reward,
              active=True, discount=None) -> Table:
        """StepAgent (A.2.10): learn from the step to ``new_state`` and choose the next
        action. With ``active`` false (traced) the table comes back unchanged, at the cost
        of the trace's few entries rather than a copy of Q (Q gains 0·e, the trace is
        kept). ``discount`` replaces γ, in δ and in the trace's decay γλ (a semi-Markov
        step of k steps: γ^k)."""
        gamma = params.gamma if discount is None else discount
        new_state = jnp.asarray(new_state, jnp.int32)
        row = self.row(table, new_state)
        new_action = self.choose(key, row, params.epsilon)
        best = self._best(row)
        best = jnp.where(row[new_action] == row[best], new_action, best)
        entry = table.state * NUM_ACTIONS + table.action
        delta = (reward + rounding.product(gamma, row[best], self.rounded)
                 - traces.read(table.q, table.trace, entry))
        q, trace = traces.update(table.q, table.trace, entry, params.alpha * delta, active,
                                 self.rounded)
        visited = table.visited
        by_trace = self.forgetting and self.forgetting_rule == "trace"
        steps = table.steps + jnp.asarray(active, jnp.int32) if by_trace else table.steps
        if self.forgetting:  # f[s, a] = 1
            stamp = steps if by_trace else table.episodes
            visited = visited.at[entry].set(jnp.where(active, stamp, visited[entry]))
        trace = traces.decay_or_clear(trace, new_action == best, gamma * params.lam,
                                      active)
        keep = lambda new, old: jnp.where(active, new, old)
        return table.replace(q=q, visited=visited, trace=trace, steps=steps,
                             state=keep(new_state, table.state),
                             action=keep(new_action, table.action))

    def values(self, table: Table) -> jax.Array:
        """Q as float[states, 4]."""
        return traces.write_back(table.q, table.trace).reshape(self.n_states, NUM_ACTIONS)
