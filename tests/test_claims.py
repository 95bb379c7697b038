"""Verdicts on the thesis's claims, from hand-made results that must give each verdict."""

from pathlib import Path

import numpy as np
import pytest

from gridjax import results
from gridjax.thesis import claims, published

HQ = {f"hq-{variant}-{end}": {"name": "hierarchical", "variant": variant,
                              "termination": f"goal_{end}"}
      for variant in ("thesis", "described") for end in ("block", "cell")}
QL = {f"ql-{variant}": {"name": "qlambda", "variant": variant}
      for variant in ("thesis", "described")}


def claim(result: str, kind: str) -> published.Claim:
    return next(c for c in published.CLAIMS if c.result == result and c.kind == kind)


def made(tables: dict, param: str, means: dict, trials: int = 30, spread: float = 0.03,
         vary: bool = False) -> results.Results:
    """Results of the agents ``tables`` ({label: agent table}) at each value of ``param``,
    every trial's mean steps drawn around ``means[label][value]`` (relative spread
    ``spread``, their mean exactly that); one [[vary]] group if ``vary``, else a grid."""
    rng = np.random.default_rng(7)
    values = sorted({v for by_value in means.values() for v in by_value})
    points, steps = [], []
    for label, table in tables.items():
        for value in values:
            if value not in means[label]:
                continue
            points.append({"index": len(points), "group": 0, "label": label,
                           "values": {param: value}, "agent": table, "env": {}})
            noise = rng.standard_normal(trials)
            noise = (noise - noise.mean()) / noise.std()  # the mean exactly as given
            trial_means = means[label][value] * (1 + spread * noise)
            steps.append(np.repeat(trial_means[:, None], 2, axis=1))
    group = ({"vary": [{"param": param, "values": values, "keep": "best"}]} if vary
             else {"grid": {param: values}})
    return results.Results(Path("made"), np.array(steps), np.ones((len(points), trials)),
                           points, [], {"config": dict(name="made", **group)}, {})


def at_period_1(hq: dict, ql: float = 100.0, **kwargs) -> results.Results:
    """Figure 6.12's agents at dynamic periods 1 and 100: the hierarchical ones' times at
    period 1 as given, Q(λ)'s ``ql``; at period 100 all equal."""
    tables = {label: HQ[label] for label in hq} | QL
    means = {label: {1: time, 100: 50.0} for label, time in hq.items()}
    means |= {label: {1: ql, 100: 50.0} for label in QL}
    return made(tables, "env.dynamic_period", means, **kwargs)


THIRTY_FIVE = claim("Figure 6.12", "improvement")


@pytest.mark.parametrize("time, verdict", [
    (65.0, claims.REPRODUCED),        # 35 % faster, as claimed
    (80.0, claims.REPRODUCED),        # 20 %: within a factor 2 of 35 %
    (95.0, claims.DIRECTION),         # 5 % faster: significant, but 7x too small
    (100.0, claims.NOT_REPRODUCED),   # no difference
    (150.0, claims.OPPOSITE),         # slower
])
def test_a_magnitude_claim_for_the_thesis_agent(time, verdict):
    outcome = claims.check(THIRTY_FIVE, at_period_1({"hq-thesis-block": time}))
    [measured] = outcome.measurements
    assert measured.primary and measured.baseline == "ql-thesis" and measured.where == 1
    assert measured.trials == 30 and measured.low < measured.estimate < measured.high
    assert measured.verdict == verdict and outcome.verdict == verdict


@pytest.mark.parametrize("times, verdict", [
    ((65, 65, 65, 65), claims.REPRODUCED),
    ((65, 100, 65, 100), claims.ONLY_TERMINATION),
    ((65, 65, 100, 100), claims.ONLY_THESIS),
    ((100, 100, 65, 65), claims.ONLY_DESCRIBED),
    ((65, 100, 100, 65), claims.MIXED),
])
def test_the_verdicts_of_the_four_hierarchical_agents_combine(times, verdict):
    outcome = claims.check(THIRTY_FIVE, at_period_1(dict(zip(HQ, times))))
    assert len(outcome.measurements) == 4 and outcome.verdict == verdict
    baselines = {m.label: m.baseline for m in outcome.measurements}
    assert baselines["hq-described-cell"] == "ql-described"
    assert baselines["hq-thesis-cell"] == "ql-thesis"
    if verdict == claims.MIXED:
        assert outcome.note == f"the thesis's own agent: {claims.REPRODUCED}"


def test_too_few_trials_and_missing_results():
    few = claims.check(THIRTY_FIVE, at_period_1({"hq-thesis-block": 65.0}, trials=3))
    assert few.verdict == claims.TOO_FEW and few.measurements[0].trials == 3
    assert claims.check(THIRTY_FIVE, None).verdict == claims.NOT_RUN
    no_period_1 = made({"hq-thesis-block": HQ["hq-thesis-block"], "ql-thesis": QL["ql-thesis"]},
                       "env.dynamic_period", {"hq-thesis-block": {2: 60.0},
                                              "ql-thesis": {2: 100.0}})
    assert claims.check(THIRTY_FIVE, no_period_1).verdict == claims.NOT_RUN
    # A results directory without the claim's parameter swept: not run either.
    assert claims.check(claim("Figure 6.11", "improvement"), no_period_1).verdict == (
        claims.NOT_RUN)


def test_a_ratio_claim_and_a_trend_claim():
    sizes = made({"hq-thesis-block": HQ["hq-thesis-block"], "ql-thesis": QL["ql-thesis"]},
                 "env.size", {"hq-thesis-block": {8: 20.0, 64: 110.0},
                              "ql-thesis": {8: 20.0, 64: 1000.0}})
    outcome = claims.check(claim("Figure 6.10", "ratio"), sizes)
    assert outcome.verdict == claims.REPRODUCED
    assert outcome.measurements[0].estimate == pytest.approx(1000 / 110, rel=0.05)
    trend = claims.check(claim("Figure 6.12", "trend"), at_period_1({"hq-thesis-block": 65}))
    assert trend.verdict == claims.REPRODUCED and trend.measurements[0].where == (1, 100)
    later = made({"hq-thesis-block": HQ["hq-thesis-block"], "ql-thesis": QL["ql-thesis"]},
                 "env.dynamic_period", {"hq-thesis-block": {1: 100.0, 100: 30.0},
                                        "ql-thesis": {1: 100.0, 100: 50.0}})
    assert claims.check(claim("Figure 6.12", "trend"), later).verdict == claims.OPPOSITE


def test_forgetting_claims_use_the_period_where_it_helps_most():
    fq = {"name": "forgetting", "variant": "thesis"}
    dynamic = made({"fq-thesis": fq, "ql-thesis": QL["ql-thesis"]}, "env.dynamic_period",
                   {"fq-thesis": {1: 100.0, 10: 95.0}, "ql-thesis": {1: 100.0, 10: 100.0}})
    outcome = claims.check(claim("Figure 6.5", "improvement"), dynamic)
    assert outcome.verdict == claims.REPRODUCED and outcome.measurements[0].where == 10
    static = made({"fq-thesis": fq}, "agent.mu", {"fq-thesis": {0.98: 60.0, 1.0: 50.0}},
                  vary=True)
    assert claims.check(claim("Table 6.2", "worse"), static).verdict == claims.REPRODUCED


@pytest.mark.parametrize("times, spread, verdict", [
    ({0.1: 70.0, 0.3: 60.0, 0.5: 65.0}, 0.03, claims.REPRODUCED),
    ({0.1: 59.0, 0.3: 60.0, 0.5: 65.0}, 0.2, claims.TIED),
    ({0.1: 40.0, 0.3: 60.0, 0.5: 65.0}, 0.03, claims.NOT_REPRODUCED),
])
def test_a_best_value_claim(times, spread, verdict):
    hq = {"hq-thesis": {"name": "hierarchical", "variant": "thesis"}}
    res = made(hq, "agent.high.alpha", {"hq-thesis": times}, spread=spread, vary=True)
    outcome = claims.check(claim("Table 6.3", "best"), res)
    [measured] = outcome.measurements
    assert measured.primary and outcome.verdict == verdict
    assert measured.where == min(times, key=times.get)


def test_the_verdict_rules_by_hand():
    assert claims.magnitude_verdict(9.0, 8.0, 10.0, claimed=10.0, null=1.0) == claims.REPRODUCED
    assert claims.magnitude_verdict(3.0, 2.5, 3.5, claimed=10.0, null=1.0) == claims.DIRECTION
    assert claims.magnitude_verdict(1.1, 0.9, 1.3, claimed=10.0, null=1.0) == (
        claims.NOT_REPRODUCED)
    assert claims.magnitude_verdict(0.5, 0.4, 0.6, claimed=10.0, null=1.0) == claims.OPPOSITE
    assert claims.direction_verdict(0.1, 0.2) == claims.REPRODUCED
    assert claims.direction_verdict(-0.1, 0.2) == claims.NOT_REPRODUCED
    assert claims.best_verdict(False, -1.0) == claims.TIED
    assert set(claims.RULES) == {claims.REPRODUCED, claims.TIED, claims.DIRECTION,
                                 claims.NOT_REPRODUCED, claims.OPPOSITE,
                                 claims.ONLY_TERMINATION, claims.ONLY_THESIS,
                                 claims.ONLY_DESCRIBED, claims.ONLY_REPORTED, claims.MIXED,
                                 claims.TOO_FEW,
                                 claims.NOT_RUN}


def test_an_unbounded_improvement_is_reported_as_a_speed_up():
    """Hand-computed: an agent 100 times as slow as its baseline has the improvement
    1 − 100 = −9900 %; the report gives the speed-up 1 / (1 − improvement) = 0.01×."""
    from gridjax.thesis import report

    measured = lambda estimate, low, high: report._measured(claim("Figure 6.11", "improvement"),
                                                            claims.Measurement(
        label="hq", baseline="ql", variant="thesis", thesis_termination=True, primary=True,
        estimate=estimate, low=low, high=high, where=0.3, trials=20, verdict=claims.OPPOSITE))
    assert measured(-99.0, -199.0, -49.0) == (
        "speed-up 0.010× [0.005, 0.020] at density 0.3: 100 times as slow (n = 20)")
    assert measured(0.14, 0.05, 0.2).startswith("improvement +14.0 % [+5.0, +20.0]")
    assert measured(-0.5, -0.8, -0.2).startswith("improvement -50.0 %")


def test_the_reported_hierarchical_agent_is_measured_against_the_described_q_lambda():
    reported = {"name": "hierarchical", "variant": "reported", "termination": "goal_block"}
    res = made({"hq-reported-block": reported} | QL, "env.dynamic_period",
               {"hq-reported-block": {1: 50.0}, "ql-described": {1: 100.0},
                "ql-thesis": {1: 60.0}})
    outcome = claims.check(THIRTY_FIVE, res)
    [measured] = outcome.measurements
    assert measured.label == "hq-reported-block" and measured.baseline == "ql-described"
    assert outcome.verdict == claims.REPRODUCED  # 50 % faster: within a factor 2 of 35 %


def test_a_claim_that_only_the_reported_variant_reproduces_says_so():
    reported = {"name": "hierarchical", "variant": "reported", "termination": "goal_block"}
    tables = {"hq-reported-block": reported, "hq-described-block": HQ["hq-described-block"]}
    res = made(tables | QL, "env.dynamic_period",
               {"hq-reported-block": {1: 65.0}, "hq-described-block": {1: 130.0},
                "ql-described": {1: 100.0}, "ql-thesis": {1: 100.0}})
    assert claims.check(THIRTY_FIVE, res).verdict == claims.ONLY_REPORTED
