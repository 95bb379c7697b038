"""Beyond the thesis: what it proposes and never builds, measured with its own machinery.

- §4.2 and §4.4: a neural network "trained to recognize environmental features", whose
  output is the state of the feature-based agent and of the hierarchical agent's low level
  (:mod:`gridjax.detectors`, ``detector="mlp"``);
- §7.5: "extension of the hierarchical RL agent to multiple levels" (``reductions``);
- §7.5: "an eligibility trace based method to determine which states have not been visited
  in a long time, and thus which states the forgetting mechanism should be applied to"
  (``forgetting_rule="trace"``).

Each experiment is a sweep config in ``sweeps/`` (``beyond_<name>.toml``) run into
``reproduction/results/beyond/<name>/``; each of its questions (:data:`QUESTIONS`) compares
candidate agents with a baseline at every point of the grid, in pairs: trial i of every
agent starts on the same map. The measure is the thesis's average time to completion
(§6.1); the improvement is 1 − candidate's / baseline's, with its 95 % interval from
resampling the trials in pairs (:func:`gridjax.thesis.claims.bootstrap`), and the verdict
says whether the interval lies above 0 (faster), below it (slower) or holds it. The tables
go to ``reproduction/results/beyond/summary.md``, which the report includes.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Callable

import numpy as np

from gridjax import config, metrics, results, sweep
from gridjax.thesis import claims, reproduce

__all__ = ["compare", "configs", "OUT", "Question", "QUESTIONS", "run", "summarise",
           "SWEEPS", "VERDICTS"]

OUT = Path("reproduction") / "results" / "beyond"
SWEEPS = Path("sweeps")
VERDICTS = ("faster", "slower", "no significant difference")


@dataclasses.dataclass(frozen=True)
class Question:
    """A question an experiment answers: the candidates' labels against the baseline's, in
    the results of ``sweeps/beyond_<experiment>.toml``."""
    experiment: str
    text: str
    baseline: str
    candidates: tuple[str, ...]

    @property
    def config_path(self) -> Path:
        return SWEEPS / f"beyond_{self.experiment}.toml"


QUESTIONS = (
    Question("detector", "Does the MLP feature detector (16 states) learn faster than the "
             "512-state patch, as the feature agent alone (§4.2)?", "fb-patch", ("fb-mlp",)),
    Question("detector", "Does the MLP feature detector learn faster than the patch as the "
             "hierarchical agent's low level (§4.4)?", "hq-patch", ("hq-mlp",)),
    Question("levels", "Does a three-level hierarchical agent beat two levels at 128×128 "
             "(§7.5)?", "hq-two-levels", ("hq-three-levels",)),
    Question("forgetting", "Does trace-based forgetting beat FQ's rule in dynamic maps "
             "(Figure 6.4's set-up)?", "fq-episode", ("fq-trace-458", "fq-trace-4603")),
)


def compare(res: results.Results, baseline: str, candidate: str) -> list[dict]:
    """Per point of the grid (the swept values), the two agents' average times with 95 %
    intervals, the improvement 1 − candidate / baseline with its paired interval, the
    trials and the verdict."""
    rows = []
    by_label = {}
    for point in res.points:
        by_label.setdefault(point["label"], {})[_key(point["values"])] = point["index"]
    for key, base_index in by_label[baseline].items():
        if key not in by_label.get(candidate, {}):
            continue
        base = res.steps[base_index].mean(axis=1)
        other = res.steps[by_label[candidate][key]].mean(axis=1)
        estimate, low, high = claims.bootstrap([base, other], lambda m: 1 - m[1] / m[0])
        verdict = VERDICTS[0] if low > 0 else VERDICTS[1] if high < 0 else VERDICTS[2]
        rows.append(dict(values=dict(key), trials=len(base), baseline=_mean(base),
                         candidate=_mean(other), improvement=(estimate, low, high),
                         verdict=verdict))
    return rows


def _key(values: dict) -> tuple:
    return tuple(sorted(values.items()))


def _mean(per_trial: np.ndarray) -> tuple[float, float, float]:
    low, high = metrics.confidence_interval(per_trial)
    return float(per_trial.mean()), float(low), float(high)


def configs(questions=QUESTIONS) -> dict[str, config.Config]:
    """Each experiment's config, by name."""
    return {q.experiment: config.load(q.config_path) for q in questions}


def run(out=OUT, *, trials: int | None = None, questions=QUESTIONS, experiments=None,
        workers=None, on_start: Callable | None = None) -> list[Path]:
    """Run every experiment of ``questions`` (their configs, or ``experiments``' by name)
    into ``out/<experiment>``, skipping the finished and continuing the unfinished
    (``trials`` per point if given), on one set of workers, then write ``out/summary.md``
    (:func:`summarise`); ``on_start(name)`` may return a run's ``on_progress``."""
    out = Path(out)
    done = []
    with sweep.Workers(workers) as shared:
        for name, cfg in (experiments or configs(questions)).items():
            cfg = cfg.replace(trials=trials)
            directory = out / name
            if not reproduce.finished(cfg, directory):
                progress = on_start(name) if on_start else None
                sweep.run(cfg, directory, on_progress=progress, executor=shared)
            done.append(directory)
    summarise(out, questions)
    return done


def summarise(out=OUT, questions=QUESTIONS) -> Path:
    """Write ``out/summary.md``, the body of REPRODUCTION.md's "Beyond the thesis": per
    question, its answers and table, from the results under ``out``."""
    out = Path(out)
    results.write_atomic(out / "summary.md", _markdown(out, questions) + "\n")
    return out / "summary.md"


def _markdown(out: Path, questions) -> str:
    parts = [(
        "What the thesis proposes and never builds (§4.2, §4.4, §7.5), built in gridjax and "
        "measured with the same sweeps: each question compares agents on the same maps "
        "trial for trial, by average time to completion (steps per episode over every "
        "episode of a trial). Improvement is 1 − candidate's / baseline's time, with a 95 % "
        "interval from resampling the trials in pairs; a verdict is *faster* or *slower* "
        "where that interval excludes 0. Each interval is for its point alone: among 20 "
        "points where two agents are equal, one is expected to exclude 0 by chance.")]
    for question in questions:
        directory = out / question.experiment
        parts.append(f"### {question.text}")
        try:
            res = results.load(directory)
        except ValueError:
            parts.append(f"Not run: `{directory.as_posix()}` holds no finished results "
                         f"(`gridjax beyond` runs `{question.config_path.as_posix()}`).")
            continue
        parts.append(_question_table(res, question, directory.as_posix()))
    return "\n\n".join(parts)


def _question_table(res: results.Results, question: Question, where: str) -> str:
    swept = sorted({name for point in res.points for name in point["values"]})
    head = [*swept, "baseline", "candidate", "n", "baseline's time", "candidate's time",
            "improvement [95 % CI]", "verdict"]
    answers = []
    for candidate in question.candidates:
        found = [row["verdict"] for row in compare(res, question.baseline, candidate)]
        counts = ", ".join(f"{verdict} at {found.count(verdict)}" for verdict in VERDICTS)
        answers.append(f"- `{candidate}` against `{question.baseline}`, at {len(found)} "
                       f"points: {counts}.")
    lines = [*answers, "", f"Set-up: `{question.config_path.as_posix()}` ({res.config['config']['description']}"
             f"), results in `{where}/`, {res.manifest['wall_s']:.0f} s.", "",
             "| " + " | ".join(head) + " |", "|" + " --- |" * len(head)]
    for candidate in question.candidates:
        for row in compare(res, question.baseline, candidate):
            improvement = "{:+.1%} [{:+.1%}, {:+.1%}]".format(*row["improvement"])
            cells = [*(str(row["values"][name]) for name in swept), question.baseline,
                     candidate, str(row["trials"]), _with_ci(row["baseline"]),
                     _with_ci(row["candidate"]), improvement, row["verdict"]]
            lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def _with_ci(mean: tuple[float, float, float]) -> str:
    return f"{mean[0]:.1f} [{mean[1]:.1f}, {mean[2]:.1f}]"
