"""Which reading of the hierarchical agent does what the thesis reports (§6.3, Table 6.3,
Figure 6.10, §7.2.2)? The readings are those of what §4.3.2, §6.3 and the listing leave
open (the options of :mod:`gridjax.agents.hierarchical`).

The search is one factor at a time, not a full factorial (3·2·4·3·2·2·2·2·2 readings):
from the described variant, each factor of :data:`FACTORS` in turn has its other values run
with the rest of the best reading so far, and the reading nearest the thesis
(:func:`distance`) becomes the best. Each reading runs as two sweeps
(:mod:`gridjax.sweep`): Table 6.3's row (:class:`Scale`: 32×32, density 0.2, α_high 0.3,
α_low 0.9, λ 0.5, γ 0.9, ε 0.05 at both levels, 300 episodes, episodes ending on entering
the goal's block as A.3.3's do) and Figure 6.10's sizes (16 to 64, 200 episodes),
beside Q(λ) (the described variant, Table 6.1's α 0.7,
ending at the goal cell) on the same maps. A sweep is saved as it finishes and resumes from
its chunks, so a stopped study continues where it stopped.
"""

from __future__ import annotations

import dataclasses
import json
import math
import time
from pathlib import Path

import numpy as np

from gridjax import config, metrics, results, sweep
from gridjax.thesis import report, reproduce

__all__ = ["BASE", "BOOTSTRAP", "confirm", "CONFIRMED", "distance", "ENV", "FACTORS", "GOAL",
           "OUT", "QLAMBDA", "run", "Scale", "summarise_reading", "THESIS"]

OUT = report.RESULTS_DIR / "hq_study"


@dataclasses.dataclass(frozen=True)
class Scale:
    """The study's sweeps: Table 6.3's row (its map side and episodes) and Figure 6.10's
    sizes (their episodes, as ``sweeps/figure_6_07_and_10.toml``); the ratio to Q(λ) of
    :func:`distance` is at the largest size."""
    table_size: int = 32
    table_episodes: int = 300
    sizes: tuple = (16, 32, 48, 64)
    size_episodes: int = 200


ENV = dict(density=0.2, obstacle_penalty=-5.0, step_penalty=-1.0, goal_reward=1000.0,
           max_steps=5000, maps="per_trial")
BASE = dict(name="hierarchical", variant="described", termination="goal_block",
            reduction=5, feature_size=3,
            high=dict(alpha=0.3, lam=0.5, gamma=0.9, epsilon=0.05),
            low=dict(alpha=0.9, lam=0.5, gamma=0.9, epsilon=0.05))
QLAMBDA = dict(label="qlambda", name="qlambda", variant="described", alpha=0.7, lam=0.5,
               gamma=0.9, epsilon=0.05)
THESIS = dict(average_time=67.9, best=42.0, optimal=29.0, ratio_64=10.0)
"""Table 6.3's row at α_high 0.3, α_low 0.9 (average time, best, its optimal distance) and
§7.2.2's "improvement of nearly an order of magnitude" over Q(λ) at 64×64."""
GOAL = dict(average_time=100.0, best=63.0, capped_share=0.01, ratio_64=3.0)
"""What a reading must do at 100 trials to count as the thesis's HQ: average time and best
within 1.5× of Table 6.3's (at most), under 1 % of episodes capped, and at 64×64 at least
3× as fast as Q(λ) on the same maps."""

FACTORS = (
    ("low_reward", {"better_block": {}, "direction": {"low_reward": "direction"},
                    "direction_collision_5": {"low_reward": dict(
                        collision=-5.0, better_block=15.0, forward=10.0, backward=-50.0)}}),
    ("redirect_on_collision", {"no": {}, "yes": {"redirect_on_collision": True}}),
    ("redirect_after", {"never": {}, **{str(k): {"redirect_after": k} for k in (10, 20, 40)}}),
    ("high_reward", {"step": {}, "sum": {"high_reward": "sum"},
                     "discounted": {"high_reward": "discounted"}}),
    ("clear_low_traces_on_block", {"no": {}, "yes": {"clear_low_traces_on_block": True}}),
    ("low_actions", {"relative": {}, "absolute": {"low_actions": "absolute"}}),
    ("low_sees_goal", {"no": {}, "yes": {"low_sees_goal": True}}),
    ("keep_traces_between_episodes", {"no": {}, "yes": {"keep_traces_between_episodes": True}}),
    ("termination", {"goal_block": {}, "goal_cell": {"termination": "goal_cell"}}),
)
"""Each factor's values (their changes to :data:`BASE`), the described variant's first."""
_NEAREST = dict(low_reward="direction_collision_5", redirect_on_collision="yes",
                redirect_after="10", clear_low_traces_on_block="yes")
CONFIRMED = (dict(_NEAREST, keep_traces_between_episodes="yes"), _NEAREST,
             dict(_NEAREST, redirect_after="never"))
"""The readings :func:`confirm` runs again by default: the study's best at 20 trials, it
without the last factor it kept (the listing's traces kept between episodes), and that
without ``redirect_after`` (whose values came nearest one another)."""
BOOTSTRAP = 2000


def _agent(reading: dict) -> dict:
    """The agent table of a reading (factor → value name)."""
    table = dict(BASE, label=_label(reading))
    for factor, values in FACTORS:
        table.update(values[reading.get(factor, next(iter(values)))])
    return table


def _label(reading: dict) -> str:
    changed = [f"{factor}={reading[factor]}" for factor, values in FACTORS
               if reading.get(factor, next(iter(values))) != next(iter(values))]
    return ",".join(changed) or "described"


def _configs(name: str, agent_tables: list[dict], trials: int,
             scale: Scale) -> dict[str, config.Config]:
    """The two sweeps of some readings: Table 6.3's row and Figure 6.10's sizes."""
    common = dict(seed=0, trials=trials, agents=agent_tables)
    return {
        "table": config.from_dict(dict(common, name=f"{name}-table",
                                       episodes=scale.table_episodes,
                                       env=dict(ENV, size=scale.table_size))),
        "sizes": config.from_dict(dict(common, name=f"{name}-sizes",
                                       episodes=scale.size_episodes, env=ENV,
                                       grid={"env.size": list(scale.sizes)})),
    }


def _run(cfg: config.Config, out: Path, workers) -> results.Results:
    if not reproduce.finished(cfg, out):
        sweep.run(cfg, out, workers=workers)
    return results.load(out)


def _ratio(ql_steps, hq_steps, rng) -> tuple[float, list[float]]:
    """Q(λ)'s average time over HQ's on the same maps (trial i on map i), with a paired
    bootstrap 95 % interval over trials."""
    ql, hq = ql_steps.mean(axis=1), hq_steps.mean(axis=1)
    draws = rng.integers(0, len(ql), (BOOTSTRAP, len(ql)))
    ratios = ql[draws].mean(axis=1) / hq[draws].mean(axis=1)
    return float(ql.mean() / hq.mean()), [float(x) for x in np.percentile(ratios, [2.5, 97.5])]


def summarise_reading(label: str, table: results.Results, sizes: results.Results,
                      qlambda: results.Results) -> dict:
    """A reading's measures: Table 6.3's row (:func:`gridjax.metrics.summarise`, its
    capped share from the sweep's summary), average time and ratio to Q(λ) at each size,
    and :func:`distance`."""
    index = [p["label"] for p in table.points].index(label)
    row = metrics.summarise(table.steps[index], table.optimal[index])
    row["capped_share"] = float(table.summary[index]["capped_share"])
    rng = np.random.default_rng(0)
    row["sizes"] = {}
    for i, point in enumerate(sizes.points):
        if point["label"] != label:
            continue
        size = point["values"]["env.size"]
        j = next(k for k, p in enumerate(qlambda.points) if p["values"]["env.size"] == size)
        if not np.array_equal(qlambda.optimal[j], sizes.optimal[i]):
            raise ValueError(f"hq_study: Q(λ)'s maps at size {size} are not the reading's")
        ratio, ci = _ratio(qlambda.steps[j], sizes.steps[i], rng)
        row["sizes"][str(size)] = dict(average_time=float(sizes.steps[i].mean()),
                                       qlambda_average_time=float(qlambda.steps[j].mean()),
                                       ratio=ratio, ratio_ci=ci,
                                       capped_share=float(sizes.summary[i]["capped_share"]))
    row["distance"] = distance(row)
    return row


def distance(row: dict) -> float:
    """The distance of a reading to the thesis: the mean |log| of three ratios, each of a
    measure to the thesis's: average time over the optimal distance at Table 6.3's row
    (67.9 / 29), best over the optimal (42 / 29), and the ratio to Q(λ) at the largest
    size, 64×64 (10).
    Over the optimal distance, because the thesis's row ran on one map of optimal 29 and
    the study's trials each on their own map."""
    optimal = row["optimal_distance"]
    terms = (row["average_time"] / optimal / (THESIS["average_time"] / THESIS["optimal"]),
             row["best_performance"] / optimal / (THESIS["best"] / THESIS["optimal"]),
             row["sizes"][max(row["sizes"], key=int)]["ratio"] / THESIS["ratio_64"])
    return float(np.mean([abs(math.log(t)) for t in terms]))


def run(out=OUT, *, trials: int = 20, workers: int | None = None, scale: Scale = Scale(),
        factors=FACTORS, on_step=None) -> dict:
    """Run the study into ``out`` (resuming), write ``summary.json``, ``summary.csv`` and
    ``summary.md`` there after each step, and return the summary. ``on_step(index, factor,
    best_label)`` is called as each step starts."""
    out = Path(out)
    started = time.perf_counter()
    best: dict = {}
    rows: list[dict] = []
    with sweep.Workers(workers) as shared:
        ql = _run(_configs("qlambda", [QLAMBDA], trials, scale)["sizes"], out / "qlambda",
                  shared)
        steps = [("base", {"base": {}})] + list(factors)
        for index, (factor, values) in enumerate(steps):
            current = best.get(factor, next(iter(values)))
            readings = [dict(best, **{factor: value}) for value in values
                        if factor == "base" or value != current]
            if on_step:
                on_step(index, factor, _label(best))
            tables = [_agent(r) for r in readings]
            name = f"{index:02d}-{factor}"
            ran = {kind: _run(cfg, out / "steps" / name / kind, shared)
                   for kind, cfg in _configs(name, tables, trials, scale).items()}
            for reading, table in zip(readings, tables):
                summary = summarise_reading(table["label"], ran["table"], ran["sizes"], ql)
                rows.append(dict(step=index, factor=factor, reading=reading,
                                 label=table["label"], **summary))
            candidates = [r for r in rows if r["step"] == index] + [
                r for r in rows if r["label"] == _label(best) and r["step"] < index]
            chosen = min(candidates, key=lambda r: r["distance"])
            best = {k: v for k, v in chosen["reading"].items() if k != "base"}
            chosen["chosen_at_step"] = index
            _write(out, rows, best, trials, scale, time.perf_counter() - started)
    return json.loads((out / "summary.json").read_text())


def confirm(readings=CONFIRMED, out=OUT / "confirm", *, trials: int = 100,
            workers: int | None = None, scale: Scale = Scale()) -> dict:
    """Run ``readings`` (each factor → value name, as the study's) again at ``trials``
    trials beside Q(λ) into ``out``, with :data:`GOAL`'s verdicts; write and return the
    summary (as :func:`run`'s, each reading with its ``goal``)."""
    out = Path(out)
    started = time.perf_counter()
    tables = [_agent(r) for r in readings]
    with sweep.Workers(workers) as shared:
        ql = _run(_configs("qlambda", [QLAMBDA], trials, scale)["sizes"], out / "qlambda",
                  shared)
        ran = {kind: _run(cfg, out / kind, shared)
               for kind, cfg in _configs("confirm", tables, trials, scale).items()}
    rows = []
    for reading, table in zip(readings, tables):
        row = summarise_reading(table["label"], ran["table"], ran["sizes"], ql)
        largest = row["sizes"][max(row["sizes"], key=int)]["ratio"]
        goal = dict(average_time=row["average_time"] <= GOAL["average_time"],
                    best=row["best_performance"] <= GOAL["best"],
                    capped_share=row["capped_share"] < GOAL["capped_share"],
                    ratio_64=largest >= GOAL["ratio_64"])
        rows.append(dict(step="confirm", factor="", reading=reading, label=table["label"],
                         goal=dict(goal, met=all(goal.values())), **row))
    search = f"the closest readings of the study again, at {trials} trials"
    _write(out, rows, min(rows, key=lambda r: r["distance"])["reading"], trials, scale,
           time.perf_counter() - started, search)
    return json.loads((out / "summary.json").read_text())


def _write(out: Path, rows: list[dict], best: dict, trials: int, scale: Scale,
           wall_s: float, search: str = "one factor at a time, in the order of FACTORS, "
                                          "from the best reading so far") -> None:
    manifests = [json.loads(p.read_text()) for p in sorted(out.glob("**/manifest.json"))]
    summary = dict(
        trials=trials, scale=dataclasses.asdict(scale), thesis=THESIS, goal=GOAL,
        best=_label(best), best_agent=_agent(best), search=search,
        sweeps_wall_s=round(sum(m["wall_s"] for m in manifests), 1),
        this_run_wall_s=round(wall_s, 1), readings=rows)
    results.write_json(out / "summary.json", summary)
    flat = [_flat(r) for r in rows]
    results.write_summary(out / "summary.csv", flat)
    results.write_atomic(out / "summary.md", _markdown(flat, summary, scale))


def _flat(row: dict) -> dict:
    flat = {key: row[key] for key in ("step", "factor", "label", "average_time")}
    flat["average_time_ci_low"], flat["average_time_ci_high"] = row["average_time_ci"]
    flat.update({key: row[key] for key in (
        "best_performance", "optimal_distance", "episodes_to_best", "trial_best_performance",
        "capped_share")})
    for size, s in row["sizes"].items():
        flat[f"average_time_{size}"] = s["average_time"]
        flat[f"ratio_{size}"] = s["ratio"]
    largest = row["sizes"][max(row["sizes"], key=int)]
    flat["ratio_largest_ci_low"], flat["ratio_largest_ci_high"] = largest["ratio_ci"]
    flat["distance"] = row["distance"]
    flat["chosen"] = "chosen_at_step" in row
    if "goal" in row:
        flat.update({f"goal_{key}": met for key, met in row["goal"].items()})
    return flat


def _markdown(flat: list[dict], summary: dict, scale: Scale) -> str:
    sizes, largest = " / ".join(map(str, scale.sizes)), max(scale.sizes)
    head = (f"| step | factor | reading | average time [95 % CI] | best (optimal) | episodes "
            f"to best | capped | average at {sizes} | × Q(λ) at {largest} [95 % CI] | "
            f"distance |")
    lines = [head, "| " + " | ".join(["---"] * 3 + ["---:"] * 7) + " |",
             f"| | thesis | Table 6.3, §7.2.2 | {THESIS['average_time']} | "
             f"{THESIS['best']:.0f} ({THESIS['optimal']:.0f}) | 40 | — | — | "
             f"≈ {THESIS['ratio_64']:.0f} | 0 |"]
    for r in flat:
        mark = " **(kept)**" if r["chosen"] else ""
        lines.append(
            f"| {r['step']} | {r['factor']} | `{r['label']}`{mark} | {r['average_time']:.1f} "
            f"[{r['average_time_ci_low']:.1f}, {r['average_time_ci_high']:.1f}] | "
            f"{r['best_performance']:.1f} ({r['optimal_distance']:.1f}) | "
            f"{r['episodes_to_best']} | {100 * r['capped_share']:.2f} % | "
            + " / ".join(f"{r[f'average_time_{s}']:.0f}" for s in scale.sizes)
            + f" | {r[f'ratio_{largest}']:.2f} [{r['ratio_largest_ci_low']:.2f}, "
              f"{r['ratio_largest_ci_high']:.2f}] | {r['distance']:.3f} |")
    return "\n".join([
        f"{summary['trials']} trials per reading and size; {summary['search']}; Table 6.3's "
        f"row: {scale.table_size}×{scale.table_size}, density 0.2, α_high 0.3, α_low 0.9, "
        f"{scale.table_episodes} episodes; sizes: {scale.size_episodes} episodes, Q(λ) on "
        f"the same maps (ending at the goal cell, HQ at the goal's block). Best: mean steps "
        f"per episode over trials, least over episodes. Distance: mean |log| of "
        f"average/optimal against 67.9/29, best/optimal against 42/29 and the ratio to Q(λ) "
        f"at {largest}×{largest} against 10. Best reading: "
        f"`{summary['best']}` (**kept**: the best reading after its step). Sweeps' wall "
        f"time: {summary['sweeps_wall_s']:.0f} s.", "",
        *lines, "",
        *[f"- `{r['label']}`: the goal (average ≤ {GOAL['average_time']:.0f}, best ≤ "
          f"{GOAL['best']:.0f}, capped < {100 * GOAL['capped_share']:.0f} %, ≥ "
          f"{GOAL['ratio_64']:.0f}× Q(λ) at {largest}) "
          + ("met" if r["goal_met"] else "missed: " + ", ".join(
              key[5:] for key in r if key.startswith("goal_") and key != "goal_met"
              and not r[key]))
          for r in flat if "goal_met" in r], ""])
