"""The knowledge-transfer experiment of §5.3 (:mod:`gridjax.thesis.transfer`) as a section of
REPRODUCTION.md: per experiment, its set-up, each condition's mean steps per episode with
its 95 % interval, the paired differences and the verdict."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from gridjax.thesis.transfer import CONDITION_TEXT, CONDITIONS, DIFFERENCES

__all__ = ["report_section"]


def _fmt(x: float, digits: int = 1) -> str:
    return "n/a" if x is None or not np.isfinite(x) else f"{x:,.{digits}f}"


def _ci(entry: dict) -> str:
    lo, hi = entry["ci"]
    return f"[{_fmt(lo)}, {_fmt(hi)}]"


def _section(directory: Path) -> str:
    summary = json.loads((directory / "summary.json").read_text())
    s = summary["settings"]
    manifest_path = directory / "manifest.json"
    manifest = json.loads(manifest_path.read_text()) if manifest_path.exists() else {}
    lines = [f"### {s['variant']} variant, {s['termination']} termination"
             + (", greedy evaluation" if s["greedy"] else "")
             + (", learning during evaluation" if s.get("learn") else ""), ""]
    lines.append(
        f"{summary['n_pairs']} pairs of {s['size']}×{s['size']} maps (density "
        f"{s['density']}, mean optimal distance {_fmt(summary['optimal_distance']['mean'])}), "
        f"an HQ agent trained on each map for {s['train_episodes']} episodes (A.3.3: α 0.7, "
        f"λ 0.5, γ 0.9, ε 0.05 on both levels, R = 5, F = 3), then evaluated on its own map "
        f"for {s['eval_episodes']} episodes per condition with "
        + ("α as in training (each episode learning from the exchanged tables)"
           if s.get("learn") else "α = 0 on both levels") + " and "
        + ("ε = 0 (greedy)" if s["greedy"] else "ε = 0.05 as in training")
        + f"; episodes capped at {s['max_steps']} steps (counted as {summary['cap']}). "
        f"Seed {s['seed']}.")
    lines += ["", "| condition | tables | mean steps / episode | 95 % CI | pairs | capped |",
              "| --- | --- | ---: | --- | ---: | ---: |"]
    for name in CONDITIONS:
        c = summary["conditions"][name]
        lines.append(f"| {name} | {CONDITION_TEXT[name]} | {_fmt(c['mean'])} | {_ci(c)} | "
                     f"{c['n_pairs']} | {100 * c['capped_share']:.1f} % |")
    t = summary["training"]
    last = next(k for k in t if k.startswith("last_"))
    lines += ["", f"Training, for comparison: first episode {_fmt(t['first_episode']['mean'])} "
              f"{_ci(t['first_episode'])}, last {last.split('_')[1]} episodes "
              f"{_fmt(t[last]['mean'])} {_ci(t[last])} steps per episode; "
              f"{100 * t['capped_share']:.1f} % of training episodes capped.", "",
              "| paired difference (per pair) | mean | 95 % CI | relative |",
              "| --- | ---: | --- | ---: |"]
    for a, b in DIFFERENCES:
        d = summary["differences"][f"{a}-{b}"]
        rel = "n/a" if d["relative"] is None else f"{100 * d['relative']:+.1f} %"
        lines.append(f"| {a} − {b} | {_fmt(d['mean'])} | {_ci(d)} | {rel} |")
    v = summary["verdict"]
    th = v["thresholds"]
    lines += ["", f"**Verdict: {v['label']}** ({v['reason']}). Thresholds: completely "
              f"transferable if the CI of swapped − own includes 0 or lies within "
              f"{th['complete_margin']:.0%} of own (and its upper end within "
              f"{th['small_drop']:.0%}); unsuccessful if swapped is not significantly better "
              f"than untrained; inconclusive if the CI includes 0 but reaches beyond "
              f"{th['small_drop']:.0%}; mostly successful if the drop is significant but its "
              f"mean is at most {th['small_drop']:.0%} of own; otherwise unsuccessful (large "
              f"drop). No verdict if the trained agents are not significantly better than "
              f"untrained ones."]
    if manifest:
        lines += ["", f"Run time {_fmt(manifest['wall_s'])} s (training "
                  f"{_fmt(manifest['train_s'])} s, evaluation {_fmt(manifest['eval_s'])} s, "
                  f"compiling included) on {manifest['machine']}."]
    return "\n".join(lines) + "\n"


def report_section(path: Path) -> str:
    """A Markdown section on the transfer experiment(s) in ``path``: one experiment's
    directory, or a directory of them (as :func:`run_default` writes)."""
    path = Path(path)
    if (path / "summary.json").exists():
        directories = [path]
    else:
        directories = sorted(p for p in path.iterdir() if (p / "summary.json").exists()) \
            if path.is_dir() else []
    if not directories:
        raise ValueError(f"results: {path} holds no finished transfer experiment (run "
                         f"`gridjax transfer` first)")
    head = ["## Knowledge transfer (§5.3)", "",
            "Two hierarchical agents are trained on different random maps; their low-level "
            "value functions are exchanged; both are evaluated at once, without training "
            "(§5.3). The thesis describes this experiment but reports no results. "
            "Conditions: *own* (no swap), *swapped* (own high level, the other agent's "
            "low level: the transfer), *untrained low* (own high level, zero low level) and "
            "*untrained* (a fresh agent: performance at the beginning of training, §5.3's "
            "point of comparison). Means are over pairs of maps, with 95 % confidence "
            "intervals; differences are paired by pair, on common random numbers.", ""]
    return "\n".join(head) + "\n" + "\n".join(_section(d) for d in directories)
