"""REPRODUCTION.md: Chapter VI of the thesis beside gridjax's measurements, written from
the results directories alone (``reproduction/results/<config>/``, as ``gridjax
reproduce`` leaves them).

For every table, the thesis's rows (:data:`gridjax.thesis.published.TABLES`) beside the measured
ones with 95 % intervals and trial counts; for every figure, its caption and set-up, the
measured curve per agent with the optimal distance, and the plot; for every stated
conclusion (:data:`gridjax.thesis.published.CLAIMS`) its measurement and verdict
(:mod:`gridjax.thesis.claims`); then, each where it was run, the knowledge-transfer
experiment (§5.3), the study of HQ's readings and what the thesis proposes and never builds
(:mod:`gridjax.thesis.beyond`); the thesis's defects and gridjax's differences, and how to
rerun. A result whose directory is missing is reported as not run.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

from gridjax import results
from gridjax.thesis import claims, figures, published, transfer_report

__all__ = ["DIFFERENCES", "EARLIER_VERDICTS", "OUTPUT", "render", "RESULTS_DIR", "SECTIONS",
           "UNBOUNDED_BELOW", "write"]

RESULTS_DIR = Path("reproduction") / "results"
OUTPUT = Path("REPRODUCTION.md")
EARLIER_VERDICTS = "earlier_verdicts.json"
"""A file of the results root recording the verdicts of an earlier run (its trial count,
where they come from, and each claim's verdict), shown beside today's."""

SECTIONS = {
    "Table 6.1": ("table_6_1", ("qlambda",)),
    "Table 6.2": ("table_6_2", ("forgetting",)),
    "Table 6.3": ("table_6_3", ("hierarchical",)),
    "Figure 6.1": ("figure_6_01", ("qlambda",)),
    "Figure 6.2": ("figure_6_02", ("qlambda",)),
    "Figure 6.3": ("figure_6_03_to_05", ("qlambda",)),
    "Figure 6.4": ("figure_6_03_to_05", ("forgetting",)),
    "Figure 6.5": ("figure_6_03_to_05", ("qlambda", "forgetting")),
    "Figure 6.7": ("figure_6_07_and_10", ("hierarchical",)),
    "Figure 6.8": ("figure_6_08_and_11", ("hierarchical",)),
    "Figure 6.9": ("figure_6_09_and_12", ("hierarchical",)),
    "Figure 6.10": ("figure_6_07_and_10", ("hierarchical", "qlambda")),
    "Figure 6.11": ("figure_6_08_and_11", ("hierarchical", "qlambda")),
    "Figure 6.12": ("figure_6_09_and_12", ("hierarchical", "qlambda")),
}
"""Each thesis result: the config (in ``sweeps/``) whose results hold it, and the agent
kinds it shows."""

DIFFERENCES = [
    "Random numbers are not Matlab's, and gridjax computes in float32 where Matlab used "
    "float64 (value ties then break differently after a while): results can agree with "
    "the thesis statistically, never number for number.",
    "Best performance is the least value of the learning curve (steps per episode "
    "averaged over a point's trials) and episodes to reach best the first episode that "
    "reaches it: the reading of §6.1.1's \"actual best time to completion in that group "
    "of trials\" that fits Table 6.1's numbers (the least single episode of 100 trials "
    "of 300 episodes would be at or next to the optimal distance, not 37 for 27). The "
    "per-trial versions are in each summary.csv.",
    "The optimal distance is a breadth-first search; in a dynamic trial, that of the "
    "trial's first map (§5.2.3).",
    "A dynamic trial's start and goal are drawn distinct (in the listing a trial whose "
    "start equals its goal never ends).",
    "Settings the thesis does not state (dynamic periods, the set-ups of Table 6.2 and "
    "Figures 6.7–6.12) are chosen in each config's comments in `sweeps/` and listed "
    "under each result above.",
]
"""How gridjax's measurements differ from the thesis's, beyond the listing's quirks."""

_SYMBOLS = {"alpha": "α", "lam": "λ", "gamma": "γ", "mu": "μ", "epsilon": "ε",
            "high.alpha": "α_high", "low.alpha": "α_low", "size": "size",
            "density": "density", "dynamic_period": "dynamic period"}


def write(results_dir=RESULTS_DIR, output=OUTPUT) -> Path:
    """Write the report to ``output`` from the results under ``results_dir``, with the
    plots of :mod:`~gridjax.thesis.figures` drawn first."""
    output = Path(output)
    for result, (name, _) in SECTIONS.items():
        res, _ = _load(Path(results_dir) / name)
        if res is not None:
            figures.draw(result, res)
    results.write_atomic(output, render(results_dir, output.parent))
    return output


def render(results_dir=RESULTS_DIR, link_from=Path(".")) -> str:
    """The report as Markdown; links are relative to ``link_from``."""
    results_dir = Path(results_dir)
    loaded, states = {}, {}
    for name in dict.fromkeys(config for config, _ in SECTIONS.values()):
        loaded[name], states[name] = _load(results_dir / name)
    outcomes = {result: [claims.check(c, loaded[SECTIONS[result][0]])
                         for c in published.CLAIMS if c.result == result] for result in SECTIONS}
    link = lambda path: Path(os.path.relpath(path, link_from)).as_posix()
    parts = [_head(results_dir, link), _summary(outcomes), _changes(results_dir, outcomes),
             _rules()]
    for result, (name, kinds) in SECTIONS.items():
        parts.append(f"## {result}")
        if loaded[name] is None:
            parts.append(f"{_caption(result)}{states[name]}: `{link(results_dir / name)}` "
                         f"holds no finished results.")
            parts.extend(_claim_text(o) for o in outcomes[result])
            continue
        res = loaded[name]
        if result in published.TABLES:
            parts.append(_table_section(result, res, kinds, link))
        else:
            parts.append(_figure_section(result, res, kinds, link))
        parts.extend(_claim_text(o) for o in outcomes[result])
    parts += [_transfer(results_dir), _hq_study(results_dir, link),
              _beyond(results_dir, link), _defects(),
              _rerun(results_dir, loaded, states, link)]
    return "\n\n".join(part.rstrip() for part in parts if part) + "\n"


def _load(directory: Path):
    if not directory.exists():
        return None, "Not run"
    try:
        return results.load(directory), ""
    except ValueError:
        return None, "Not run (unfinished: `gridjax reproduce` continues it)"


def _head(results_dir: Path, link) -> str:
    return (
        "# Reproducing the thesis's Chapter VI\n\n"
        f"Generated by `gridjax report` from `{link(results_dir)}/` alone: do not edit by "
        "hand; rerun `gridjax reproduce` (which runs what is missing and rewrites this "
        "file) or `gridjax report`. The thesis is \"RL algorithms for robotic navigation in "
        "dynamic environments\"; its numbers are transcribed in "
        "`gridjax/thesis/published.py`. Every measured number comes with its 95 % interval "
        "over trials and the number of trials (n) behind it; a result run with fewer trials "
        "than the thesis's says so.\n\n"
        "Agents: `*-thesis` is the Matlab listing of Appendix A as printed, quirks included; "
        "`*-described` is what Chapters IV and VI describe; `hq-reported*` is the "
        "hierarchical agent's reading of what the text leaves open that comes nearest the "
        "thesis's numbers (see \"The hierarchical agent the thesis reports\" below), "
        "measured against the described Q(λ). For the hierarchical agent (HQ), `-block` "
        "ends an episode on entering the goal's 5×5 block (the thesis's rule, A.3.3) and "
        "`-cell` on reaching the goal cell, Q(λ)'s task.")


def _summary(outcomes: dict) -> str:
    lines = ["## Summary of the thesis's conclusions", "",
             "| result | claim (§) | measured, the thesis's own agent | verdict |",
             "| --- | --- | --- | --- |"]
    for result, found in outcomes.items():
        for o in found:
            primary = [m for m in o.measurements if m.primary]
            measured = _measured(o.claim, primary[0]) if primary else "—"
            lines.append(f"| {result} | {o.claim.summary} ({o.claim.section}) | {measured} "
                         f"| {_verdict(o)} |")
    return "\n".join(lines)


def _changes(results_dir: Path, outcomes: dict) -> str:
    """Each claim's verdict beside the one an earlier run gave it, where
    ``earlier_verdicts.json`` in ``results_dir`` records them."""
    path = results_dir / EARLIER_VERDICTS
    if not path.exists():
        return ""
    earlier = json.loads(path.read_text())
    now = {(o.claim.result, o.claim.summary): _verdict(o).replace("**", "")
           for found in outcomes.values() for o in found}
    lines = [f"### The verdicts of the run at {earlier['trials']} trials per point", "",
             f"As {earlier['source']} gave them, beside this report's; the reported "
             "hierarchical agent has joined the hierarchical claims since.", "",
             f"| result | claim | n = {earlier['trials']} | now | changed |",
             "| --- | --- | --- | --- | --- |"]
    for row in earlier["claims"]:
        current = now.get((row["result"], row["claim"]), "—")
        lines.append(f"| {row['result']} | {row['claim']} | {row['verdict']} | {current} | "
                     f"{'**yes**' if current != row['verdict'] else 'no'} |")
    return "\n".join(lines)


def _verdict(outcome: claims.Outcome) -> str:
    return f"**{outcome.verdict}**" + (f" ({outcome.note})" if outcome.note else "")


def _rules() -> str:
    lines = ["## How a verdict is decided", "",
             "A claim is measured for every agent of its kind in the result's directory "
             "(against the baseline of the same variant; the reported HQ against the described "
             "Q(λ)), with a 95 % percentile bootstrap "
             f"interval ({claims.RESAMPLES} resamples of the trials, paired by trial "
             "index: with maps = \"per_trial\" trial i of every agent at one setting starts "
             "on the same map). Time to completion is a "
             "trial's mean steps per episode. An improvement is 1 − T_agent / T_baseline; a "
             "ratio T_baseline / T_agent. An improvement claim is reported as the "
             "improvement unless the agent is more than twice as slow (an improvement below "
             f"{UNBOUNDED_BELOW:.0%}, which grows without bound as the agent slows): then as "
             "the speed-up T_baseline / T_agent, which lies between 0 and ½, its interval "
             "the improvement's mapped by 1 / (1 − improvement); the verdict is the same "
             "either way.", ""]
    lines += [f"- **{verdict}**: {rule}" for verdict, rule in claims.RULES.items()]
    return "\n".join(lines)


def _caption(result: str) -> str:
    figure = published.FIGURES.get(result)
    if figure is None:
        return ""
    setup = (f"The thesis's set-up: \"{figure.setup}\"" if figure.setup
             else "The thesis states no set-up for this figure.")
    return f"*{result}: {figure.caption}.* {setup}\n\n"


def _n(trials: int) -> str:
    reduced = (f", reduced from the thesis's {published.THESIS_TRIALS}"
               if trials < published.THESIS_TRIALS else "")
    return f"n = {trials} trials per point{reduced}"


def _settings(res: results.Results, kinds) -> str:
    raw = res.config["config"]
    env = res.points[0]["env"]
    swept = sorted({path for p in res.points for path in p["values"]})
    fixed = [f"{key} {env[key]}" for key in ("size", "density", "dynamic_period")
             if f"env.{key}" not in swept]
    axes = [f"{_symbol(path)} ∈ {{{', '.join(map(str, _values(res, path)))}}}"
            for path in swept]
    mine = _labels(res, kinds)
    return (f"Run here (`{raw['name']}`): {res.manifest['episodes']} episodes per trial, "
            f"{_n(res.manifest['trials'])}; {', '.join(fixed)}; at most "
            f"{env['max_steps']} steps; maps {env['maps']}; {'; '.join(axes)}. Agents: "
            f"{', '.join(f'`{label}`' for label in mine)}.")


def _values(res: results.Results, path: str) -> list:
    return sorted({p["values"][path] for p in res.points if path in p["values"]}, key=float)


def _symbol(path: str) -> str:
    return _SYMBOLS.get(path.split(".", 1)[1], path)


def _labels(res: results.Results, kinds) -> list[str]:
    return [label for label in dict.fromkeys(p["label"] for p in res.points)
            if next(p for p in res.points if p["label"] == label)["agent"]["name"] in kinds]


def _num(value: str | float, digits: int = 1) -> str:
    return f"{float(value):.{digits}f}"


def _with_ci(row: dict) -> str:
    return (f"{_num(row['average_time'])} [{_num(row['average_time_ci_low'])}, "
            f"{_num(row['average_time_ci_high'])}]")


def _plot(res: results.Results, link, group: int, param: str) -> str:
    path = res.directory / "plots" / f"group{group}_{param.replace('.', '_')}.png"
    return _image(path, f"{res.manifest['name']}: {param}", link)


def _image(path: Path, text: str, link) -> str:
    return f"![{text}]({link(path)})" if path.exists() else ""


def _table_section(result: str, res: results.Results, kinds, link) -> str:
    keys = [k for k in published.TABLES[result][0] if k not in published.MEASURES]
    rows = claims.beside(result, res.points)
    parts = [_settings(res, kinds)]
    for label in _labels(res, kinds):
        lines = [f"**`{label}`** ({_n(res.manifest['trials'])}; † a number the thesis "
                 "cannot have measured, see the defects below)", "",
                 "| " + " | ".join(_SYMBOLS.get(k, k) for k in keys) + " | thesis: avg | "
                 "gridjax: avg [95 % CI] | thesis in CI | thesis: best (opt) | gridjax: best "
                 "(opt) | thesis: episodes to best | gridjax: episodes to best | capped | n |",
                 "| " + " --- |" * (len(keys) + 9)]
        lines += [_table_row(result, keys, point, row, theirs)
                  for point, row, theirs in zip(res.points, res.summary, rows)
                  if point["label"] == label]
        parts.append("\n".join(lines))
    raw = res.config["config"]
    for group, entry in enumerate(raw.get("vary", [])):
        parts.append(_image(figures.table_plot(res, group, entry["param"]),
                            f"{result} beside the thesis: {entry['param']}", link)
                     or _plot(res, link, group, entry["param"]))
    return "\n\n".join(p for p in parts if p)


def _table_row(table: str, keys: list, point: dict, row: dict, theirs: dict | None) -> str:
    """A point's row: its parameters, then the thesis's and gridjax's measures side by
    side (the thesis's marked † where it cannot have measured them)."""
    params = claims.agent_params(point)
    suspect = lambda column: theirs is not None and published.TABLES[table].index(theirs) in (
        published.SUSPECT.get(table, {}).get(column, ()))
    given = lambda column: ("—" if theirs is None
                            else f"{theirs[column]}{'†' if suspect(column) else ''}")
    if theirs is None or suspect("average_time"):
        inside = "—"
    else:
        inside = ("yes" if float(row["average_time_ci_low"]) <= theirs["average_time"]
                  <= float(row["average_time_ci_high"]) else "no")
    best = "—" if theirs is None else f"{given('best_performance')} ({theirs['optimal_distance']})"
    cells = [f"{claims.parameter(params, k):g}" for k in keys] + [
        given("average_time"), _with_ci(row), inside, best,
        f"{_num(row['best_performance'])} ({_num(row['optimal_distance'])})",
        given("episodes_to_best"), row["episodes_to_best"],
        f"{100 * float(row['capped_share']):.1f} %", row["trials"]]
    return "| " + " | ".join(str(c) for c in cells) + " |"


def _figure_section(result: str, res: results.Results, kinds, link) -> str:
    raw = res.config["config"]
    param = next(iter(raw.get("grid", {})), None)
    parts = [_caption(result) + _settings(res, kinds)]
    if param is None:
        return parts[0]
    labels = _labels(res, kinds)
    lines = [f"Average time to completion [95 % CI] ({_n(res.manifest['trials'])}) and the "
             "mean optimal distance:", "",
             f"| {_symbol(param)} | " + " | ".join(f"`{label}`" for label in labels)
             + " | optimal |", "| --- |" + " --- |" * (len(labels) + 1)]
    for value in _values(res, param):
        here = [(p, row) for p, row in zip(res.points, res.summary)
                if p["values"].get(param) == value]
        cells = [str(value)]
        for label in labels:
            row = next((row for p, row in here if p["label"] == label), None)
            cells.append(_with_ci(row) if row else "—")
        cells.append(_num(here[0][1]["optimal_distance"]))
        lines.append("| " + " | ".join(cells) + " |")
    parts.append("\n".join(lines))
    parts.append(_plot(res, link, 0, param))
    parts += [_image(figures.claim_plot(res, claim), f"{result}: speed-up beside the thesis's "
                     "claim", link) for claim in published.CLAIMS
              if claim.result == result and claim.kind in figures.NUMBERED]
    return "\n\n".join(p for p in parts if p)


UNBOUNDED_BELOW = -1.0
"""An improvement (1 − T_agent / T_baseline) below which the report gives the speed-up
instead: the agent is then more than twice as slow, and the share has no lower bound."""


def _measured(claim, m: claims.Measurement) -> str:
    interval = lambda scale, unit: (f"{m.estimate * scale:+.1f}{unit} [{m.low * scale:+.1f}, "
                                    f"{m.high * scale:+.1f}]")
    where = f"{_symbol(claim.param)} {m.where}"
    if claim.kind == "best":
        best = f"best {_symbol(claim.param)} = {m.where:g}"
        if abs(m.where - claim.value) < 1e-9:
            return f"{best}, as claimed (n = {m.trials})"
        return (f"{best}; {claim.value:g} is {interval(1, ' steps')} slower "
                f"(n = {m.trials})")
    if claim.kind == "worse":
        return (f"{interval(100, ' %')} slower at {where} than at {claim.versus:g} "
                f"(n = {m.trials})")
    if claim.kind == "ratio":
        return (f"{m.estimate:.2f}× [{m.low:.2f}, {m.high:.2f}] at {where} "
                f"(n = {m.trials})")
    if claim.kind == "trend":
        first, last = m.where
        return (f"speed-up at {_symbol(claim.param)} {first} over that at {last}: "
                f"{m.estimate:.2f}× [{m.low:.2f}, {m.high:.2f}] (n = {m.trials})")
    if m.estimate < UNBOUNDED_BELOW:
        low, estimate, high = (1 / (1 - x) for x in (m.low, m.estimate, m.high))
        return (f"speed-up {estimate:.3f}× [{low:.3f}, {high:.3f}] at {where}: "
                f"{1 / estimate:.0f} times as slow (n = {m.trials})")
    return f"improvement {interval(100, ' %')} at {where} (n = {m.trials})"


def _claim_text(outcome: claims.Outcome) -> str:
    claim = outcome.claim
    lines = [f"> \"{claim.quote}\" ({claim.section})", "",
             f"Claim: {claim.summary}. Verdict: {_verdict(outcome)}."]
    if outcome.measurements:
        lines += ["", "| agent | against | measured | verdict |", "| --- | --- | --- | --- |"]
        for m in outcome.measurements:
            own = " (the thesis's own)" if m.primary else ""
            against = f"`{m.baseline}`" if m.baseline else "—"
            lines.append(f"| `{m.label}`{own} | {against} | {_measured(claim, m)} | "
                         f"{m.verdict} |")
    return "\n".join(lines)


def _hq_study(results_dir: Path, link) -> str:
    """The study of the hierarchical agent's readings (``gridjax hq-study``), from the
    tables it wrote, where it was run."""
    head = "## The hierarchical agent the thesis reports (§4.3–§6.3)"
    directory = results_dir / "hq_study"
    study, confirmed = directory / "summary.md", directory / "confirm" / "summary.md"
    if not study.exists():
        return f"{head}\n\nNot run: `{link(directory)}` holds no study (`gridjax hq-study`)."
    parts = [head, (
        "Neither the listing's HQ (stuck by its quirks) nor the text's comes near what the "
        "thesis reports for it. Every place where §4.3.2, §4.4, §6.3, Figure 6.6 and the "
        "listing leave HQ's design open is an option of the agent "
        "(`gridjax.agents.hierarchical`); `gridjax hq-study` tried them one factor at a "
        "time from the described agent, on Table 6.3's row and at Figure 6.10's sizes "
        "beside Q(λ) on the same maps, keeping each step's reading nearest the thesis. "
        "The nearest became the `reported` variant (`hq-reported*` in the results above). "
        "What it reaches (below, and in Table 6.3 and Figures 6.7–6.12 above) it reaches on "
        "the thesis's task, its episodes ending at the goal's block while Q(λ)'s end at the "
        "goal cell; `hq-reported-cell` in Figures 6.10–6.12 is the same agent on Q(λ)'s "
        "task. No reading tried comes near \"nearly an order of magnitude\" at 64×64. "
        f"The study's tables are in `{link(directory)}/`."),
        "### One factor at a time", study.read_text().strip()]
    if confirmed.exists():
        parts += ["### The nearest readings again, at 100 trials", confirmed.read_text().strip()]
    return "\n\n".join(parts)


def _beyond(results_dir: Path, link) -> str:
    """What the thesis proposes and never builds, measured (``gridjax beyond``), from the
    tables it wrote, where it was run."""
    head = "## Beyond the thesis"
    summary = results_dir / "beyond" / "summary.md"
    if not summary.exists():
        return (f"{head}\n\nNot run: `{link(summary.parent)}` holds no summary "
                f"(`gridjax beyond`).")
    return f"{head}\n\n{summary.read_text().strip()}"


def _transfer(results_dir: Path) -> str:
    """§5.3's experiment (:func:`transfer_report.report_section`), where it was run."""
    head = "## Knowledge transfer (§5.3)"
    directory = results_dir / "transfer"
    if not directory.exists():
        return f"{head}\n\nNot run: `{directory.as_posix()}` does not exist."
    return transfer_report.report_section(directory)  # under that same heading


def _defects() -> str:
    lines = ["## Differences from the thesis, and its defects", "",
             "Defects of the thesis that bear on these results:", ""]
    lines += [f"- **{where}.** {what}" for where, what in published.DEFECTS]
    lines += ["", "How gridjax's measurements differ:", ""]
    lines += [f"- {what}" for what in DIFFERENCES]
    return "\n".join(lines)


def _rerun(results_dir: Path, loaded: dict, states: dict, link) -> str:
    lines = ["## How to rerun", "",
             "    gridjax reproduce                     # every result, resuming what exists",
             "    gridjax reproduce --trials 20         # fewer trials per point, for time",
             "    gridjax reproduce --only table_6_1    # some results (config names)",
             "    gridjax report                        # this file, from the results alone",
             "",
             "Each result is a sweep config in `sweeps/` (its comments cite the thesis and "
             "give every setting chosen where the thesis is silent), run into "
             f"`{link(results_dir)}/<config>/`. The README's \"Reproducing the thesis\" "
             "gives the estimated cost of each. The runs behind this report:", "",
             "| config | points | trials | episodes | agent-steps | wall s | compile s | "
             "M agent-steps/s | finished |",
             "| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | --- |"]
    steps = wall = 0.0
    for name, res in loaded.items():
        if res is None:
            lines.append(f"| `{name}` | {states[name].lower()} | | | | | | | |")
            continue
        m = res.manifest
        steps, wall = steps + m["agent_steps"], wall + m["wall_s"]
        lines.append(f"| `{name}` | {m['points']} | {m['trials']} | {m['episodes']} | "
                     f"{m['agent_steps']:,} | {m['wall_s']:.0f} | {m['compile_s']:.0f} | "
                     f"{m['agent_steps'] / m['wall_s'] / 1e6:.2f} | "
                     f"{m['finished']} on {m['machine']} |")
    transfer_s = sum(json.loads(path.read_text())["wall_s"]
                     for path in sorted((results_dir / "transfer").glob("*/manifest.json")))
    if wall:
        lines += ["", f"In all: {steps:,.0f} agent-steps in {wall / 60:.1f} minutes of sweeps "
                  f"({steps / wall / 1e6:.2f} M agent-steps/s, compiling included), and "
                  f"{transfer_s / 60:.1f} minutes of §5.3's experiments."]
    return "\n".join(lines)

