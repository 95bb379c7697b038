"""The thesis's agents, built by name: ``make(name, variant="thesis", **params_and_options)``.

- ``"qlambda"``: Watkins Q(λ) (A.2.10 'QL').
- ``"forgetting"``: forgetting Q-learning (A.2.10 'FQ'): minimising, with μ.

``variant="thesis"`` reproduces the listing, quirks included; ``variant="described"`` does
what Chapter IV describes. Each quirk is a named option that can be set one at a time:

- ``keep_traces_between_episodes``: the listing never clears the trace (thesis: True).
- ``cap_counts_extra_step``: a capped episode counts max_steps + 1 steps, as the A.3 scripts
  count it (thesis: True).
- ``termination``: ``"goal_cell"`` or ``"goal_block"`` (the episode ends on entering the
  goal's block of ``reduction`` × ``reduction`` cells, as the thesis's hierarchical runs do).
- ``trace``: ``"sparse"`` (at most a few dozen entries, exact to the dtype's resolution),
  ``"exact"`` (sparse, sized so that the table evolves bit for bit as with a dense trace) or
  ``"dense"``.
"""

from __future__ import annotations

import dataclasses

import jax

from gridjax.agents import traces
from gridjax.agents.qlambda import QParams, QState, TabularQ
from gridjax.validation import concrete

AGENTS = ("qlambda", "forgetting")
VARIANTS = ("thesis", "described")
TERMINATIONS = ("goal_cell", "goal_block")
TRACES = ("sparse", "exact", "dense")
_PARAMS = {"qlambda": ("alpha", "lam", "gamma", "epsilon"),
           "forgetting": ("alpha", "lam", "gamma", "epsilon", "mu")}
_DEFAULTS = {"qlambda": dict(alpha=0.7, lam=0.5, gamma=0.9, epsilon=0.05),
             "forgetting": dict(alpha=0.7, lam=0.5, gamma=0.9, epsilon=0.05, mu=0.95)}
_QUIRKS = {"thesis": dict(keep_traces_between_episodes=True, cap_counts_extra_step=True),
           "described": dict(keep_traces_between_episodes=False, cap_counts_extra_step=False)}


@dataclasses.dataclass(frozen=True)
class Agent:
    """An agent: its kind and options (static) and its parameters (a traced pytree)."""
    name: str
    variant: str
    params: QParams
    keep_traces_between_episodes: bool
    cap_counts_extra_step: bool
    termination: str
    reduction: int
    trace: str
    capacity: int

    def learner(self, height: int, width: int) -> TabularQ:
        """The agent's pure functions for a ``height`` × ``width`` map."""
        return TabularQ(height, width, minimise=self.name == "forgetting",
                        forgetting=self.name == "forgetting",
                        keep_traces_between_episodes=self.keep_traces_between_episodes,
                        trace="dense" if self.trace == "dense" else "sparse",
                        capacity=self.capacity)


jax.tree_util.register_dataclass(
    Agent, data_fields=["params"],
    meta_fields=[f.name for f in dataclasses.fields(Agent) if f.name != "params"])


def make(name: str, variant: str = "thesis", **kwargs) -> Agent:
    """Build an agent; parameters not given take the thesis's values (A.3: α 0.7, λ 0.5,
    γ 0.9, ε 0.05, μ 0.95). Unknown names, options or out-of-range values raise ValueError.

    Swept parameters may be arrays (one value per point); the sparse trace is then sized for
    the largest γλ among them.
    """
    if name not in AGENTS:
        raise ValueError(f"agent: {name!r} is not one of {AGENTS}")
    if variant not in VARIANTS:
        raise ValueError(f"variant: {variant!r} is not one of {VARIANTS}")
    options = dict(_QUIRKS[variant], termination="goal_cell", reduction=5, trace="sparse")
    params = dict(_DEFAULTS[name])
    for key, value in kwargs.items():
        if key in params:
            params[key] = value
        elif key in options:
            options[key] = value
        else:
            raise ValueError(f"{name}: unknown parameter or option {key!r}; parameters are "
                             f"{_PARAMS[name]}, options {tuple(options)}")
    if options["termination"] not in TERMINATIONS:
        raise ValueError(f"termination: {options['termination']!r} is not one of "
                         f"{TERMINATIONS}")
    if options["trace"] not in TRACES:
        raise ValueError(f"trace: {options['trace']!r} is not one of {TRACES}")
    if not isinstance(options["reduction"], int) or options["reduction"] < 1:
        raise ValueError(f"reduction: {options['reduction']!r} is not an integer >= 1")
    q_params = QParams(**params)
    capacity = 1
    if options["trace"] != "dense":
        gamma, lam = concrete(q_params.gamma), concrete(q_params.lam)
        if gamma is None or lam is None:
            raise ValueError("trace: a sparse trace is sized from concrete gamma and lam; "
                             "pass numbers or arrays, or use trace='dense'")
        capacity = traces.trace_capacity((gamma * lam).max(),
                                         exact=options["trace"] == "exact")
    return Agent(name=name, variant=variant, params=q_params, capacity=capacity, **options)


__all__ = ["AGENTS", "Agent", "QParams", "QState", "TabularQ", "make"]
