"""The thesis's agents, built by name: ``make(name, variant="thesis", **params_and_options)``.

- ``"qlambda"``: Watkins Q(λ) over cells (A.2.10 'QL').
- ``"forgetting"``: forgetting Q-learning (A.2.10 'FQ'): minimising, with μ;
  ``forgetting_rule="trace"`` forgets the pairs whose recency trace (decay
  ``recency_decay``) is below ``forget_threshold`` instead of those not visited in the last
  episode (§7.5, :mod:`gridjax.agents.tabular`).
- ``"penalty_value"``: §4.1's state-value agent (Eqs. 4.1–4.3).
- ``"feature"``: Q(λ) over the F×F patch around the agent (A.2.10 'FB').
- ``"hierarchical"``: high-level Q(λ) on the grid reduced by R, low-level feature learner on
  the patch in front in the desired direction (A.2.10 'HQ'), or with ``reductions`` (a list,
  finest first; ``reduction`` is its first) one high level per R (§7.5);
  ``high=dict(...)`` and ``low=dict(...)`` hold each level's α, λ, γ, ε, ``upper`` those
  of the levels above the high one (a dict for all, or a list; by default the high
  level's); ``low_reward`` (a name of ``LOW_REWARDS`` or a dict of :class:`LowReward`'s
  magnitudes) and ``redirect_after`` are its other parameters, and ``HQ_OPTIONS`` its
  readings of what the text leaves open (see :mod:`gridjax.agents.hierarchical`).

``variant="thesis"`` reproduces Appendix A's listing, quirks included; ``"described"`` does
what Chapters IV and VI describe; ``"reported"`` (the hierarchical agent alone) is the
described one with the reading of what the text leaves open that comes nearest what the
thesis reports (:data:`gridjax.agents.hierarchical.REPORTED`). Each quirk is a named
boolean option (see ``QUIRKS``), so a user can switch one at a time; ``termination``
(``"goal_cell"``, or ``"goal_block"``: the episode ends on entering the goal's block of
``reduction`` × ``reduction`` cells, the finest level's with ``reductions``, as the
thesis's hierarchical runs do) is an option of
every agent. ``detector`` (the feature and hierarchical agents') turns the patch into a
state: ``"patch"``, its bits (2^(F²) states), or ``"mlp"``, the class of §4.2's neural
feature detector (:mod:`gridjax.detectors`, 16 states), applied inside the compiled step;
its weights (``detector_weights``: a path to an ``.npz``, or a dict of arrays; by default
the detector that ships with the package) are parameters, traced. ``trace`` chooses the
trace layout of the table agents: ``"sparse"`` (exact to the dtype's resolution),
``"exact"`` (sparse, sized to evolve bit for bit as a dense trace) or ``"dense"``;
``rounding`` how their updates round
(:data:`gridjax.agents.rounding.ROUNDINGS`): by default the thesis variant in float64 rounds
each product before it is added, as the listing does, and everything else as XLA compiles
it (a fused multiply-add may round once).
"""

from __future__ import annotations

import dataclasses

import jax

from gridjax import detectors, features, maps
from gridjax.agents import traces
from gridjax.agents.feature import DETECTORS, FeatureAgent, FeatureParams, detected_states
from gridjax.agents.hierarchical import (HIGH_REWARDS, LOW_ACTIONS, LOW_REWARDS, REPORTED,
                                         HierarchicalAgent, HQParams, LowReward, low_states)
from gridjax.agents.levels import level_states
from gridjax.agents.penalty_value import INIT_VALUES, PenaltyValueAgent, PVParams
from gridjax.agents.qlambda import CellAgent
from gridjax.agents.rounding import ROUNDINGS, rounds_products
from gridjax.agents.tabular import QParams, TabularQ
from gridjax.validation import concrete

AGENTS = ("qlambda", "forgetting", "penalty_value", "feature", "hierarchical")
VARIANTS = ("thesis", "described", "reported")
TERMINATIONS = ("goal_cell", "goal_block")
TRACES = ("sparse", "exact", "dense")
FORGETTING_RULES = ("episode", "trace")

QUIRKS = {
    "keep_traces_between_episodes": "traces are never cleared, not even between episodes",
    "cap_counts_extra_step": "a capped episode counts max_steps + 1 steps (A.3's count)",
    "first_action_north": "StartTrial's first FB/HQ action is always 0, executed unturned",
    "exploration_picks_first_action": "HGreedy's random branch always picks action 0",
    "no_wrap_around": "HQ executes low + direction unwrapped: 4-6 are no move",
    "low_reward_as_coded": "HQ's low reward is 5*r + (direction == low action) + bonus",
    "bonus_after_high_update": "HQ's better-block bonus is computed too late: always 0",
}
HQ_OPTIONS = {
    "high_reward": HIGH_REWARDS,
    "redirect_on_collision": (False, True),
    "low_sees_goal": (False, True),
    "low_actions": LOW_ACTIONS,
    "clear_low_traces_on_block": (False, True),
}
"""The hierarchical agent's readings of the text, each option's values, the thesis and
described variants' first."""
_AGENT_QUIRKS = {
    "qlambda": ("keep_traces_between_episodes", "cap_counts_extra_step"),
    "forgetting": ("keep_traces_between_episodes", "cap_counts_extra_step"),
    "penalty_value": ("cap_counts_extra_step",),
    "feature": ("keep_traces_between_episodes", "cap_counts_extra_step",
                "first_action_north", "exploration_picks_first_action"),
    "hierarchical": tuple(QUIRKS),
}
_Q_DEFAULTS = dict(alpha=0.7, lam=0.5, gamma=0.9, epsilon=0.05)
_PARAM_DEFAULTS = {"qlambda": _Q_DEFAULTS, "forgetting": dict(
    _Q_DEFAULTS, mu=0.95, recency_decay=QParams.recency_decay,
    forget_threshold=QParams.forget_threshold),
                   "penalty_value": dict(alpha=0.1, gamma=0.9, mu=1.0),
                   "feature": _Q_DEFAULTS, "hierarchical": {}}


@dataclasses.dataclass(frozen=True)
class Agent:
    """An agent: its kind and options (static, hashable) and its parameters (a pytree of
    numbers, traced under ``jit``). ``options`` is a tuple of (name, value) pairs."""
    name: str
    variant: str
    params: object
    options: tuple
    capacities: tuple

    def option(self, name: str):
        return dict(self.options)[name]

    @property
    def cap_counts_extra_step(self) -> bool:
        return self.option("cap_counts_extra_step")

    @property
    def termination(self) -> str:
        return self.option("termination")

    @property
    def reduction(self) -> int:
        return self.option("reduction")

    def episode_over(self, env_state) -> jax.Array:
        """Whether this agent's episode is over at ``env_state`` (A.3's goal test): on the
        goal cell, or with ``termination="goal_block"`` in the goal's block."""
        if self.termination == "goal_cell":
            return env_state.grid[env_state.position[0], env_state.position[1]] == maps.GOAL
        block = lambda cell: features.reduce_state(cell, self.reduction)
        return (block(env_state.position) == block(env_state.goal)).all()

    def learner(self, height: int, width: int):
        """The agent's pure functions for a ``height`` × ``width`` map: ``init``,
        ``start_episode``, ``step``, ``end_episode``, ``action`` and ``values``."""
        o = dict(self.options)
        if self.name == "penalty_value":
            return PenaltyValueAgent(height, width, init_values=o["init_values"],
                                     rounding=rounds_products(o["rounding"], self.variant))

        def table(n_states, capacity, listed=True, **kwargs):
            """A learner's table; ``listed``: of a level the listing has (its quirks)."""
            return TabularQ(n_states, keep_traces_between_episodes=listed and o[
                "keep_traces_between_episodes"], trace="dense" if o["trace"] == "dense"
                else "sparse", capacity=capacity,
                rounding=rounds_products(o["rounding"], self.variant), **kwargs)

        if self.name in ("qlambda", "forgetting"):
            fq = self.name == "forgetting"
            return CellAgent(height, width, table(
                height * width, self.capacities[0], minimise=fq, forgetting=fq,
                forgetting_rule=o.get("forgetting_rule", "episode")))
        feature_states = detected_states(o["detector"], o["feature_size"])
        if self.name == "hierarchical":
            feature_states = low_states(o["feature_size"], o["low_sees_goal"],
                                        o["low_actions"] == "absolute", o["detector"])
        low = table(feature_states, self.capacities[-1],
                    exploration_picks_first_action=o["exploration_picks_first_action"])
        if self.name == "feature":
            return FeatureAgent(o["feature_size"], low, o["first_action_north"], o["detector"])
        states = level_states(height, width, o["reductions"])
        return HierarchicalAgent(
            height, width, o["reduction"], o["feature_size"],
            high=table(states[0], self.capacities[0]), low=low,
            upper_reductions=o["reductions"][1:],
            upper=tuple(table(n, capacity, listed=False)
                        for n, capacity in zip(states[1:], self.capacities[1:-1])),
            **{name: o[name] for name in ("no_wrap_around", "first_action_north", "detector",
                                          "low_reward_as_coded", "bonus_after_high_update",
                                          *HQ_OPTIONS)})


jax.tree_util.register_dataclass(Agent, data_fields=["params"],
                                 meta_fields=["name", "variant", "options", "capacities"])


def _take(name: str, given: dict, defaults: dict, cls):
    unknown = set(given) - set(defaults)
    if unknown:
        raise ValueError(f"{name}: unknown parameter {sorted(unknown)[0]!r}; parameters are "
                         f"{tuple(defaults)}")
    return cls(**dict(defaults, **given))


def _capacity(params: QParams, trace: str) -> int:
    if trace == "dense":
        return 1
    gamma, lam = concrete(params.gamma), concrete(params.lam)
    if gamma is None or lam is None:
        raise ValueError("trace: a sparse trace is sized from concrete gamma and lam; pass "
                         "numbers or arrays, or use trace='dense'")
    return traces.trace_capacity((gamma * lam).max(), exact=trace == "exact")


def make(name: str, variant: str = "thesis", **kwargs) -> Agent:
    """Build an agent. Parameters not given take the thesis's values (A.3: α 0.7, λ 0.5,
    γ 0.9, ε 0.05; μ 0.95; HQ's R 5 and F 3). Unknown names, options or out-of-range values
    raise ValueError naming them. Swept parameters may be arrays (one value per point); a
    sparse trace is then sized for the largest γλ among them."""
    if name not in AGENTS:
        raise ValueError(f"agent: {name!r} is not one of {AGENTS}")
    if variant not in VARIANTS:
        raise ValueError(f"variant: {variant!r} is not one of {VARIANTS}")
    if variant == "reported":
        if name != "hierarchical":
            raise ValueError(f"variant: 'reported' is a reading of the hierarchical agent "
                             f"alone; {name!r} has 'thesis' and 'described'")
        kwargs = dict(REPORTED, **kwargs)
    thesis = variant == "thesis"
    options = {quirk: thesis for quirk in _AGENT_QUIRKS[name]}
    # HQ's high level cannot see the goal cell inside the goal's block, so both variants end
    # its episodes at the block by default (A.3.3); "goal_cell" poses QL's task.
    options["termination"] = "goal_block" if name == "hierarchical" else "goal_cell"
    options["reduction"] = 5
    options["rounding"] = "auto"
    if name != "penalty_value":
        options["trace"] = "sparse"
    if name in ("feature", "hierarchical"):
        options["feature_size"] = 3
        options["detector"] = "patch"
    if name == "penalty_value":
        options["init_values"] = "manhattan"
    if name == "forgetting":
        options["forgetting_rule"] = "episode"
    if name == "hierarchical":
        options.update({key: values[0] for key, values in HQ_OPTIONS.items()})
        options["reductions"] = None  # (reduction,) unless given
    given = {key: kwargs.pop(key) for key in list(kwargs) if key in options}
    for key, value in given.items():
        if (key in QUIRKS or HQ_OPTIONS.get(key) == (False, True)) and not isinstance(
                value, bool):
            raise ValueError(f"{key}: {value!r} is not a bool")
    options.update(given)
    _check_options(options)
    if name == "hierarchical":
        options["reductions"] = _reductions(options["reductions"], given)
        options["reduction"] = options["reductions"][0]
    weights = _detector_weights(name, options, kwargs.pop("detector_weights", None))

    if name == "hierarchical":
        levels = {level: kwargs.pop(level, {}) for level in ("high", "low")}
        upper = _upper(kwargs.pop("upper", None), levels["high"],
                       len(options["reductions"]) - 1)
        low_reward = _low_reward(kwargs.pop("low_reward", None),
                                 options["low_reward_as_coded"])
        redirect_after = kwargs.pop("redirect_after", 0)
        if kwargs:
            raise ValueError(f"hierarchical: unknown parameter or option "
                             f"{sorted(kwargs)[0]!r}; give each level's alpha, lam, gamma, "
                             f"epsilon as high=dict(...) and low=dict(...) (and upper=, "
                             f"for the levels above the high one), parameters low_reward, "
                             f"redirect_after, options {tuple(options)}")
        params = HQParams(**{level: _take(f"hierarchical.{level}", given, _Q_DEFAULTS, QParams)
                             for level, given in levels.items()},
                          low_reward=low_reward, redirect_after=redirect_after, upper=upper)
        if weights is not None:
            params = params.replace(low=_with_detector(params.low, weights))
        capacities = tuple(_capacity(level, options["trace"])
                           for level in (params.high, *params.upper, params.low))
    else:
        cls = PVParams if name == "penalty_value" else QParams
        try:
            params = _take(name, kwargs, _PARAM_DEFAULTS[name], cls)
        except ValueError as error:
            if "unknown parameter" in str(error):
                raise ValueError(f"{error}; options are {tuple(options)}") from None
            raise
        if weights is not None:
            params = _with_detector(params, weights)
        capacities = () if name == "penalty_value" else (_capacity(params, options["trace"]),)
    return Agent(name=name, variant=variant, params=params,
                 options=tuple(sorted(options.items())), capacities=capacities)


def _detector_weights(name: str, options: dict, given):
    """The MLP detector's weights for ``detector="mlp"`` (checked against F): loaded from a
    path, given as a dict of arrays, or by default the shipped ones; None for "patch"."""
    if options.get("detector", "patch") == "patch":
        if given is not None:
            raise ValueError(f"detector_weights: given, but {name!r} "
                             + ("has detector='patch'; give detector='mlp'"
                                if "detector" in options else "has no feature detector"))
        return None
    size = options["feature_size"]
    if given is None:
        return detectors.default_weights(size)
    if isinstance(given, dict):
        detectors.check_weights(given, size)
        return dict(given)
    return detectors.load(given, size)


def _with_detector(params: QParams, weights: dict) -> FeatureParams:
    return FeatureParams(**{field.name: getattr(params, field.name)
                            for field in dataclasses.fields(params)}, detector=weights)


def _reductions(reductions, given: dict) -> tuple[int, ...]:
    """HQ's reductions, finest first: ``reductions`` (a list or tuple) or, without it,
    (``reduction``,)."""
    if reductions is None:
        return (given.get("reduction", 5),)
    allowed = ("a non-empty list of integers >= 1, increasing, each a multiple of the one "
               "before (each level's R, finest first)")
    if not isinstance(reductions, (list, tuple)) or not reductions:
        raise ValueError(f"reductions: {reductions!r} is not {allowed}")
    for r in reductions:
        if isinstance(r, bool) or not isinstance(r, int) or r < 1:
            raise ValueError(f"reductions: {r!r} is not an integer >= 1; give {allowed}")
    for finer, coarser in zip(reductions, reductions[1:]):
        if coarser <= finer or coarser % finer:
            raise ValueError(f"reductions: {coarser} after {finer} is not a larger multiple "
                             f"of it (a level's block holds whole blocks of the level below); "
                             f"give {allowed}")
    if "reduction" in given and given["reduction"] != reductions[0]:
        raise ValueError(f"reductions: the first, {reductions[0]}, is the high level's R, "
                         f"but reduction is {given['reduction']}; give one of them")
    return tuple(reductions)


def _upper(given, high: dict, n_upper: int) -> tuple[QParams, ...]:
    """The Q(λ) parameters of the levels above the high one: a dict for every one of them,
    or a list of one dict per level; what a level's dict leaves out is the high level's."""
    if given is None:
        given = [{}] * n_upper
    elif n_upper == 0:
        raise ValueError("upper: the agent has no level above the high one; give "
                         "reductions with more than one R")
    elif isinstance(given, dict):
        given = [given] * n_upper
    if (not isinstance(given, (list, tuple)) or len(given) != n_upper
            or not all(isinstance(level, dict) for level in given)):
        raise ValueError(f"upper: {given!r} is neither a dict of alpha, lam, gamma, epsilon "
                         f"nor a list of {n_upper} (one per reduction after the first)")
    return tuple(_take(f"hierarchical.upper[{i}]", dict(high, **level), _Q_DEFAULTS, QParams)
                 for i, level in enumerate(given))


def _low_reward(given, as_coded: bool) -> LowReward:
    """HQ's low-level reward magnitudes: §6.3's, a name of ``LOW_REWARDS``, or a dict of
    magnitudes (the others §6.3's)."""
    if given is None:
        return LOW_REWARDS["better_block"]
    if as_coded:
        raise ValueError("low_reward: the listing's low-level reward (low_reward_as_coded) "
                         "has no magnitudes to set; give low_reward_as_coded=False")
    if isinstance(given, str):
        if given not in LOW_REWARDS:
            raise ValueError(f"low_reward: {given!r} is not one of {tuple(LOW_REWARDS)} or a "
                             f"dict of magnitudes")
        return LOW_REWARDS[given]
    if not isinstance(given, dict):
        raise ValueError(f"low_reward: {given!r} is not one of {tuple(LOW_REWARDS)} or a "
                         f"dict of magnitudes")
    return _take("low_reward", given, dataclasses.asdict(LowReward()), LowReward)


def _check_options(options: dict) -> None:
    for key in ("high_reward", "low_actions"):
        if key in options and options[key] not in HQ_OPTIONS[key]:
            raise ValueError(f"{key}: {options[key]!r} is not one of {HQ_OPTIONS[key]}")
    if options["termination"] not in TERMINATIONS:
        raise ValueError(f"termination: {options['termination']!r} is not one of "
                         f"{TERMINATIONS}")
    if "trace" in options and options["trace"] not in TRACES:
        raise ValueError(f"trace: {options['trace']!r} is not one of {TRACES}")
    if "detector" in options and options["detector"] not in DETECTORS:
        raise ValueError(f"detector: {options['detector']!r} is not one of {DETECTORS}")
    if options["rounding"] not in ROUNDINGS:
        raise ValueError(f"rounding: {options['rounding']!r} is not one of {ROUNDINGS}")
    if "forgetting_rule" in options and options["forgetting_rule"] not in FORGETTING_RULES:
        raise ValueError(f"forgetting_rule: {options['forgetting_rule']!r} is not one of "
                         f"{FORGETTING_RULES}")
    if "init_values" in options and options["init_values"] not in INIT_VALUES:
        raise ValueError(f"init_values: {options['init_values']!r} is not one of "
                         f"{INIT_VALUES}")
    reduction = options["reduction"]
    if isinstance(reduction, bool) or not isinstance(reduction, int) or reduction < 1:
        raise ValueError(f"reduction: {reduction!r} is not an integer >= 1 (R)")
    size = options.get("feature_size", 1)
    if isinstance(size, bool) or not isinstance(size, int) or size < 1 or size % 2 == 0:
        raise ValueError(f"feature_size: {size!r} is not an odd integer >= 1 (F)")
    if size > 5:
        raise ValueError(f"feature_size: {size} gives 2**{size * size} features, too many "
                         f"for a table; use 1, 3 or 5")


__all__ = ["AGENTS", "Agent", "FORGETTING_RULES", "HQ_OPTIONS", "HQParams", "LOW_REWARDS",
           "LowReward", "PVParams", "QParams", "QUIRKS", "TERMINATIONS", "TRACES", "TabularQ",
           "VARIANTS", "make"]
