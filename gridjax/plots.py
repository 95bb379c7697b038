"""A sweep's plots (matplotlib, written as PNG): the learning curve of every point with its
95 % band (:func:`gridjax.render.learning_curve`), and for each group the average time to
completion against the swept parameter, one line per agent, as the thesis's figures plot it
(§6.1)."""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np

from gridjax import results

__all__ = ["LOG_SPAN", "metric_against", "png", "prepare", "write_all"]

LOG_SPAN = 20.0


def _pyplot():
    """matplotlib's pyplot, on the Agg backend, imported when a plot is drawn: a sweep
    draws its plots in its workers, and its own process need not import it (RESULTS.md
    item 61)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def prepare() -> None:
    """Import what drawing a plot needs, ahead of the first."""
    from gridjax import render  # noqa: F401 (matplotlib with it)

    _pyplot()


def metric_against(ax, rows: list[dict], param: str, metric: str = "average_time",
                   optimal: bool = False, reference: dict | None = None):
    """``metric`` (with its 95 % interval when it has one) against ``param``, one line per
    agent label, and with ``optimal`` the mean optimal distance as a dashed line (the
    thesis's comparison to optimal solutions, §5.2.3); ``rows`` as
    :func:`results.summary_rows` makes them. ``reference`` maps a label to ``(x, y)``
    values measured elsewhere (a publication's), drawn as black crosses. A log scale when
    the values span more than :data:`LOG_SPAN`."""
    for label in dict.fromkeys(row["label"] for row in rows):
        mine = sorted((row for row in rows if row["label"] == label),
                      key=lambda row: float(row[param]))
        x = [float(row[param]) for row in mine]
        y = np.array([float(row[metric]) for row in mine])
        if f"{metric}_ci_low" in mine[0]:
            low = y - np.array([float(row[f"{metric}_ci_low"]) for row in mine])
            high = np.array([float(row[f"{metric}_ci_high"]) for row in mine]) - y
            ax.errorbar(x, y, yerr=[low, high], marker="o", capsize=3, label=label)
        else:
            ax.plot(x, y, marker="o", label=label)
    if optimal:
        distances: dict = {}
        for row in rows:
            distances.setdefault(float(row[param]), []).append(float(row["optimal_distance"]))
        x = sorted(distances)
        ax.plot(x, [np.mean(distances[v]) for v in x], "k--", label="optimal distance")
    values = [float(row[metric]) for row in rows]
    for label, (x, y) in (reference or {}).items():
        ax.plot(x, y, "kx", markersize=9, markeredgewidth=2, linestyle="none", label=label)
        values += [float(v) for v in y]
    if min(values) > 0 and max(values) > LOG_SPAN * min(values):
        ax.set_yscale("log")
    ax.set_xlabel(param)
    ax.set_ylabel(metric.replace("_", " "))
    ax.legend(fontsize="small")
    return ax


def png(draw, figsize=(6, 4)) -> bytes:
    """The figure ``draw(ax)`` draws on a new axes, as PNG bytes."""
    figure, ax = _pyplot().subplots(figsize=figsize)
    draw(ax)
    buffer = io.BytesIO()
    figure.savefig(buffer, format="png", dpi=100, bbox_inches="tight")
    _pyplot().close(figure)
    return buffer.getvalue()


def _label(point: dict) -> str:
    values = ", ".join(f"{path.split('.')[-1]}={value}" for path, value in
                       point["values"].items())
    return f"{point['label']} {values}".strip()


def _curves(group: int, steps: np.ndarray, labels: list[str]) -> bytes:
    from gridjax import render

    def draw(ax):
        render.learning_curve(steps, labels=labels, ax=ax, log=True)
        ax.set_title(f"group {group}: learning curves")

    return png(draw, figsize=(7, 4.5))


def _against(group: int, rows: list[dict], param: str) -> bytes:
    def draw(ax):
        metric_against(ax, rows, param, optimal=True)
        ax.set_title(f"group {group}: average time to completion")

    return png(draw)


def _draw(plot: tuple) -> bytes:
    """One plot of :func:`write_all` as PNG bytes: ``(function, *arguments)``."""
    return plot[0](*plot[1:])


def write_all(out, points: list[dict], steps: np.ndarray, rows: list[dict],
              mapper=map) -> list[Path]:
    """Every plot of a results directory under ``out/plots``; returns their paths. The
    plots are drawn through ``mapper`` (the builtin ``map``, or an executor's to draw them
    side by side)."""
    out = Path(out) / "plots"
    paths, plots = [], []
    for group in sorted({p["group"] for p in points}):
        index = [p["index"] for p in points if p["group"] == group]
        paths.append(out / f"curves_group{group}.png")
        plots.append((_curves, group, steps[index], [_label(points[i]) for i in index]))
        group_rows = [rows[i] for i in index]
        swept = [path for path in points[index[0]]["values"]
                 if len({str(r[path]) for r in group_rows}) > 1]
        for param in swept:
            try:
                [float(r[param]) for r in group_rows]
            except (TypeError, ValueError):
                continue  # a swept option (a name, a variant) has no axis
            paths.append(out / f"group{group}_{param.replace('.', '_')}.png")
            plots.append((_against, group, group_rows, param))
    for path, png in zip(paths, mapper(_draw, plots)):
        results.write_atomic(path, png)
    return paths
