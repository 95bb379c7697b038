"""The thesis's stated conclusions (:data:`gridjax.thesis.published.CLAIMS`) checked against a
results directory: each claim measured for every agent of its kind in the results (the
listing's and the text's variant, and for the hierarchical agent both termination rules),
with a 95 % bootstrap interval over trials, and a verdict by a rule stated in
:data:`RULES`.

Time to completion is a trial's mean steps per episode (§6.1.1); a claim about agent A
against a baseline B compares A with the B of the same variant. Agents at one setting whose
trials share an index start on the same map (``maps = "per_trial"``), so trials are
resampled in pairs.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from gridjax import agents
from gridjax.results import Results
from gridjax.thesis import published
from gridjax.thesis.published import Claim

__all__ = ["agent_params", "BASELINE_VARIANT", "beside", "best_verdict", "bootstrap", "check",
           "combine", "DIRECTION", "direction_verdict", "MAGNITUDE_FACTOR",
           "magnitude_verdict", "Measurement", "MIN_TRIALS", "MIXED", "NOT_REPRODUCED",
           "NOT_RUN", "ONLY_DESCRIBED", "ONLY_REPORTED", "ONLY_TERMINATION", "ONLY_THESIS",
           "OPPOSITE", "Outcome", "parameter", "REPRODUCED", "RESAMPLES", "RULES", "TIED",
           "TOO_FEW"]

REPRODUCED = "reproduced"
TIED = "reproduced within noise"
DIRECTION = "reproduced in direction, not magnitude"
NOT_REPRODUCED = "not reproduced"
OPPOSITE = "not reproduced: the opposite holds"
ONLY_TERMINATION = "reproduced only with the thesis's termination rule"
ONLY_THESIS = "reproduced only with the thesis variant"
ONLY_DESCRIBED = "reproduced only with the described variant"
ONLY_REPORTED = "reproduced only with the reported variant"
MIXED = "mixed"
TOO_FEW = "too few trials to decide"
NOT_RUN = "not run"

MIN_TRIALS = 5
RESAMPLES = 2000
MAGNITUDE_FACTOR = 2.0

RULES = {
    REPRODUCED: "a magnitude claim (an improvement share or a ratio): the 95 % interval lies "
                "wholly on the claimed side of no effect and the size agrees: the claimed "
                f"value lies in the interval, or the estimate is within a factor "
                f"{MAGNITUDE_FACTOR:g} of it. A direction claim (a trend: the speed-up at "
                "the smallest value over that at the largest; a slow-down): the interval "
                "lies wholly on the claimed side of no effect. A best-value claim: the "
                "thesis's value has the least average time to completion.",
    TIED: "a best-value claim whose value is not the least, but whose 95 % interval of "
          "the difference to the least includes zero.",
    DIRECTION: "a magnitude claim significantly in the claimed direction whose size "
               "disagrees (the claimed value is outside the interval and more than a factor "
               f"{MAGNITUDE_FACTOR:g} from the estimate).",
    NOT_REPRODUCED: "the interval includes no effect (a magnitude or direction claim), or "
                    "the thesis's best value is significantly slower than the least.",
    OPPOSITE: "the interval lies wholly on the other side of no effect.",
    ONLY_TERMINATION: "the claim holds (reproduced or within noise) for every agent with "
                      "the thesis's termination rule and for none with the other rule.",
    ONLY_THESIS: "the claim holds for every agent of the listing's variant and for none "
                 "of the text's.",
    ONLY_DESCRIBED: "the claim holds for every agent of the text's variant and for none of "
                    "the listing's.",
    ONLY_REPORTED: "the claim holds for every agent of the reported variant (the "
                   "hierarchical agent's reading nearest the thesis's numbers) and for none "
                   "of the others.",
    MIXED: "the agents disagree in another way; the verdict for the thesis's own agent "
           "(the listing's variant with its termination rule) is given beside it.",
    TOO_FEW: f"fewer than {MIN_TRIALS} trials per point: no interval worth the name.",
    NOT_RUN: "the results directory, or the points the claim needs, are missing.",
}
"""Each verdict and the rule that gives it. Every agent of the claim's kind gets one of the
first five (or "too few trials"); the claim's verdict combines them: the one they share,
else the first of "only with the thesis's termination rule", "only with the thesis
variant", "only with the described variant", "only with the reported variant" that fits,
else "mixed"."""


@dataclasses.dataclass(frozen=True)
class Measurement:
    """A claim measured for one agent (``label``, against ``baseline`` when the claim
    compares two): the estimate and its 95 % interval, where it was measured (the value of
    the claim's parameter; for a best-value claim the value the data chose), the trials
    behind it and its verdict. ``primary``: the thesis's own agent."""
    label: str
    baseline: str | None
    variant: str
    thesis_termination: bool
    primary: bool
    estimate: float
    low: float
    high: float
    where: object
    trials: int
    verdict: str


@dataclasses.dataclass(frozen=True)
class Outcome:
    """A claim, its measurements (one per agent of its kind) and its combined verdict."""
    claim: Claim
    measurements: list
    verdict: str
    note: str = ""


def magnitude_verdict(estimate: float, low: float, high: float, claimed: float,
                      null: float) -> str:
    """The verdict on a claimed size ``claimed`` of an effect whose absence is ``null``
    (0 for an improvement share, 1 for a ratio), from its estimate and 95 % interval."""
    if low > null:
        agrees = (low <= claimed <= high
                  or claimed / MAGNITUDE_FACTOR <= estimate <= claimed * MAGNITUDE_FACTOR)
        return REPRODUCED if agrees else DIRECTION
    return OPPOSITE if high < null else NOT_REPRODUCED


def direction_verdict(low: float, high: float, null: float = 0.0) -> str:
    """The verdict on a claimed effect above ``null`` (its absence) from its 95 %
    interval."""
    return REPRODUCED if low > null else OPPOSITE if high < null else NOT_REPRODUCED


def best_verdict(claimed_is_best: bool, low: float) -> str:
    """The verdict on a claimed best value: ``low`` is the lower end of the 95 % interval
    of (its time − the least time)."""
    if claimed_is_best:
        return REPRODUCED
    return TIED if low <= 0 else NOT_REPRODUCED


def combine(measurements: list[Measurement]) -> tuple[str, str]:
    """A claim's verdict from its agents' (see :data:`RULES`), and a note naming the
    thesis's own agent's verdict where they are mixed."""
    if not measurements:
        return NOT_RUN, ""
    verdicts = {m.verdict for m in measurements}
    if len(verdicts) == 1:
        return verdicts.pop(), ""
    holds = lambda m: m.verdict in (REPRODUCED, TIED)
    splits = ((ONLY_TERMINATION, lambda m: m.thesis_termination),
              (ONLY_THESIS, lambda m: m.variant == "thesis"),
              (ONLY_DESCRIBED, lambda m: m.variant == "described"),
              (ONLY_REPORTED, lambda m: m.variant == "reported"))
    for verdict, side in splits:
        mine = [m for m in measurements if side(m)]
        other = [m for m in measurements if not side(m)]
        if mine and other and all(map(holds, mine)) and not any(map(holds, other)):
            return verdict, ""
    primary = [m for m in measurements if m.primary]
    note = f"the thesis's own agent: {primary[0].verdict}" if primary else ""
    return MIXED, note


def bootstrap(samples: list[np.ndarray], statistic, seed: int = 0):
    """``statistic(means)`` of the per-trial ``samples`` (one array per point) and its 95 %
    percentile interval over :data:`RESAMPLES` resamples of the trials, paired (the same
    trial indices for every sample) when the samples have the same length."""
    estimate = float(statistic([s.mean() for s in samples]))
    rng = np.random.default_rng(seed)
    lengths = {len(s) for s in samples}
    if len(lengths) == 1:
        index = rng.integers(0, lengths.pop(), size=(RESAMPLES, len(samples[0])))
        means = [s[index].mean(axis=1) for s in samples]
    else:
        means = [s[rng.integers(0, len(s), size=(RESAMPLES, len(s)))].mean(axis=1)
                 for s in samples]
    values = np.asarray(statistic(means), dtype=float)
    low, high = np.percentile(values, [2.5, 97.5])
    return estimate, float(low), float(high)


@dataclasses.dataclass(frozen=True)
class _Agent:
    label: str
    name: str
    variant: str
    thesis_termination: bool


def _agents(res: Results) -> list[_Agent]:
    found = {}
    for point in res.points:
        if point["label"] in found:
            continue
        spec = dict(point["agent"])
        agent = agents.make(spec.pop("name"), **spec)
        found[point["label"]] = _Agent(point["label"], agent.name, agent.variant,
                                       agent.termination
                                       == agents.make(agent.name, "thesis").termination)
    return list(found.values())


def agent_params(point: dict):
    """The parameters (a pytree) of a results directory's point's agent."""
    spec = dict(point["agent"])
    return agents.make(spec.pop("name"), **spec).params


def parameter(params, path: str) -> float:
    """The value at ``path`` (``"alpha"``, ``"high.alpha"``) of an agent's parameters."""
    for key in path.split("."):
        params = getattr(params, key)
    return float(params)


def beside(table: str, points: list[dict]) -> list[dict | None]:
    """The row of thesis table ``table`` for each point (None where it has none), matched
    agent by agent: each label's points in order against the table's rows."""
    rows: list = [None] * len(points)
    for label in dict.fromkeys(p["label"] for p in points):
        mine = [i for i, p in enumerate(points) if p["label"] == label]
        getters = [(lambda params: lambda path: parameter(params, path))(
            agent_params(points[i])) for i in mine]
        for i, row in zip(mine, published.beside(table, getters)):
            rows[i] = row
    return rows


def _swept_group(res: Results, param: str) -> int | None:
    """The group in which ``param`` is swept: its ``[[vary]]`` entry, or the grid."""
    raw = res.config["config"]
    if "vary" in raw:
        return next((g for g, entry in enumerate(raw["vary"]) if entry["param"] == param),
                    None)
    return 0 if param in raw.get("grid", {}) else None


def _same(a, b) -> bool:
    return abs(float(a) - float(b)) < 1e-9


def _trial_means(res: Results, label: str, param: str, group: int) -> dict:
    """{value of ``param``: per-trial mean steps} of ``label``'s points in ``group``."""
    found = {}
    for point in res.points:
        if point["label"] == label and point["group"] == group and param in point["values"]:
            found.setdefault(point["values"][param],
                             res.steps[point["index"]].mean(axis=1).astype(float))
    return found


def _lookup(series: dict, value):
    return next((s for v, s in series.items() if _same(v, value)), None)


BASELINE_VARIANT = {"reported": "described"}
"""The baseline's variant for an agent of another (the same by default): the reported
hierarchical agent is the described one with a reading of what the text leaves open, and is
compared with the described Q(λ)."""


def check(claim: Claim, res: Results | None) -> Outcome:
    """Measure ``claim`` on ``res`` (None: not run) for every agent of its kind."""
    if res is None:
        return Outcome(claim, [], NOT_RUN)
    group = _swept_group(res, claim.param)
    found = _agents(res)
    measurements = []
    for agent in (a for a in found if a.name == claim.agent):
        baseline = None
        if claim.baseline:
            variant = BASELINE_VARIANT.get(agent.variant, agent.variant)
            baseline = next((b for b in found if b.name == claim.baseline
                             and b.variant == variant), None)
            if baseline is None:
                continue
        measured = None if group is None else _measure(claim, res, group, agent, baseline)
        if measured is not None:
            measurements.append(measured)
    verdict, note = combine(measurements)
    return Outcome(claim, measurements, verdict, note)


def _measure(claim: Claim, res: Results, group: int, agent: _Agent,
             baseline: _Agent | None) -> Measurement | None:
    mine = _trial_means(res, agent.label, claim.param, group)
    theirs = _trial_means(res, baseline.label, claim.param, group) if baseline else {}
    if not mine:
        return None
    if claim.kind == "best":
        result = _best(claim, mine)
    elif claim.kind == "worse":
        result = _worse(claim, mine)
    elif claim.kind == "trend":
        result = _trend(mine, theirs)
    else:
        result = _compare(claim, mine, theirs)
    if result is None:
        return None
    (estimate, low, high), where, trials, verdict = result
    if trials < MIN_TRIALS:
        verdict = TOO_FEW
    return Measurement(agent.label, baseline.label if baseline else None, agent.variant,
                       agent.thesis_termination, agent.variant == "thesis"
                       and agent.thesis_termination, estimate, low, high, where, trials,
                       verdict)


def _best(claim: Claim, mine: dict):
    claimed = _lookup(mine, claim.value)
    if claimed is None:
        return None
    best_value = min(mine, key=lambda v: mine[v].mean())
    best = mine[best_value]
    interval = bootstrap([claimed, best], lambda m: m[0] - m[1])
    verdict = best_verdict(_same(best_value, claim.value), interval[1])
    return interval, best_value, len(claimed), verdict


def _worse(claim: Claim, mine: dict):
    at, versus = _lookup(mine, claim.at), _lookup(mine, claim.versus)
    if at is None or versus is None:
        return None
    interval = bootstrap([at, versus], lambda m: np.asarray(m[0]) / np.asarray(m[1]) - 1)
    return interval, claim.at, min(len(at), len(versus)), direction_verdict(*interval[1:])


def _improvement(m):
    return 1 - np.asarray(m[0]) / np.asarray(m[1])


def _compare(claim: Claim, mine: dict, theirs: dict):
    """An improvement share or a ratio at ``claim.at`` ("best": where the improvement is
    largest)."""
    common = [v for v in mine if _lookup(theirs, v) is not None]
    if claim.at == "best":
        if not common:
            return None
        at = max(common, key=lambda v: _improvement([mine[v].mean(),
                                                     _lookup(theirs, v).mean()]))
    else:
        at = claim.at
    a, b = _lookup(mine, at), _lookup(theirs, at)
    if a is None or b is None:
        return None
    if claim.kind == "ratio":
        interval = bootstrap([a, b], lambda m: np.asarray(m[1]) / np.asarray(m[0]))
        null = 1.0
    else:
        interval = bootstrap([a, b], _improvement)
        null = 0.0
    return (interval, at, min(len(a), len(b)),
            magnitude_verdict(*interval, claimed=claim.value, null=null))


def _trend(mine: dict, theirs: dict):
    """The speed-up over the baseline (T_baseline / T_agent) at the smallest value over
    that at the largest: above 1 when the advantage grows toward the smallest."""
    common = sorted((v for v in mine if _lookup(theirs, v) is not None), key=float)
    if len(common) < 2:
        return None
    first, last = common[0], common[-1]
    samples = [mine[first], _lookup(theirs, first), mine[last], _lookup(theirs, last)]
    speed_up = lambda a, b: np.asarray(b) / np.asarray(a)
    interval = bootstrap(samples, lambda m: speed_up(*m[:2]) / speed_up(*m[2:]))
    return (interval, (first, last), min(map(len, samples)),
            direction_verdict(*interval[1:], null=1.0))
