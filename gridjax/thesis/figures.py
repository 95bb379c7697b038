"""The thesis's numbers drawn beside gridjax's, so that a reader of REPRODUCTION.md sees the
gap at a glance: for each table, the average time to completion against each parameter the
table varies, with the thesis's rows as crosses; for each figure whose claim names a number
(Figures 6.5, 6.10, 6.11 and 6.12), the speed-up over the claim's baseline against the
figure's parameter, with the claimed value marked."""

from __future__ import annotations

from pathlib import Path

from gridjax import plots, results
from gridjax.thesis import claims, published

__all__ = ["NUMBERED", "claim_plot", "draw", "table_plot"]

NUMBERED = ("ratio", "improvement")
"""The kinds of claim that name a number to mark."""


def table_plot(res: results.Results, group: int, param: str) -> Path:
    """Where the plot of a table's group (one ``[[vary]]`` entry) with the thesis's rows
    goes."""
    return res.directory / "plots" / f"thesis_group{group}_{param.replace('.', '_')}.png"


def claim_plot(res: results.Results, claim: published.Claim) -> Path:
    """Where the speed-up plot of a numbered claim goes."""
    name = claim.result.lower().replace(" ", "_").replace(".", "_")
    return res.directory / "plots" / f"thesis_{name}_{claim.kind}.png"


def draw(result: str, res: results.Results) -> list[Path]:
    """The plots of ``result`` (a table or a figure of :data:`published.FIGURES`) drawn
    from ``res`` into its ``plots/``; returns their paths."""
    drawn = []
    if result in published.TABLES:
        theirs = claims.beside(result, res.points)
        for group, entry in enumerate(res.config["config"].get("vary", [])):
            drawn.append(_table(res, result, theirs, group, entry["param"]))
    for claim in published.CLAIMS:
        if claim.result == result and claim.kind in NUMBERED:
            drawn.append(_claim(res, claim))
    return drawn


def _table(res, result: str, theirs: list, group: int, param: str) -> Path:
    rows = [row for row in res.summary if int(row["group"]) == group]
    first = rows[0]["label"]
    found = sorted((float(row[param]), theirs[int(row["point"])]["average_time"])
                   for row in rows if row["label"] == first and theirs[int(row["point"])])
    reference = {f"thesis ({result})": tuple(zip(*found))} if found else None

    def draw(ax):
        plots.metric_against(ax, rows, param, optimal=True, reference=reference)
        ax.set_title(f"{result}: average time to completion, gridjax beside the thesis")

    path = table_plot(res, group, param)
    results.write_atomic(path, plots.png(draw))
    return path


def _claim(res, claim: published.Claim) -> Path:
    """The speed-up T_baseline / T_agent of each agent of the claim's kind over its
    baseline, against the claim's parameter, and the thesis's number."""
    outcome = claims.check(claim, res)
    claimed = claim.value if claim.kind == "ratio" else 1 / (1 - claim.value)
    means = {}
    for row in res.summary:
        if claim.param in row and row[claim.param] != "":
            means[row["label"], float(row[claim.param])] = float(row["average_time"])

    def draw(ax):
        for m in outcome.measurements:
            values = sorted(v for label, v in means if label == m.label
                            and (m.baseline, v) in means)
            ax.plot(values, [means[m.baseline, v] / means[m.label, v] for v in values],
                    marker="o", label=f"{m.label} over {m.baseline}")
        if claim.at == "best":
            ax.axhline(claimed, color="k", linestyle=":", label=f"thesis: {claim.summary}")
        else:
            ax.plot([float(claim.at)], [claimed], "kx", markersize=10, markeredgewidth=2,
                    linestyle="none", label=f"thesis: {claim.summary}")
        ax.axhline(1.0, color="grey", linewidth=0.8)
        ax.set_yscale("log")
        ax.set_xlabel(claim.param)
        ax.set_ylabel("speed-up: T_baseline / T_agent")
        ax.set_title(f"{claim.result}: speed-up over the baseline, gridjax beside the thesis")
        ax.legend(fontsize="small")

    path = claim_plot(res, claim)
    results.write_atomic(path, plots.png(draw))
    return path
