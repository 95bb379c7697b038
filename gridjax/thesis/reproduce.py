"""Reproducing the thesis: every sweep config in ``sweeps/`` that names a thesis result (its
``thesis`` key) run into ``reproduction/results/<name>/``, resuming what exists, then the
knowledge-transfer experiment of §5.3 (:mod:`gridjax.thesis.transfer`); ``gridjax reproduce`` then
writes the report (:mod:`gridjax.thesis.report`).

A finished results directory of the same config is kept as it is (its ``chunks/`` need not
be there: they are not committed); an unfinished one is continued; one from another config
(another ``--trials``, say) is an error naming it.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Callable

from gridjax import config, sweep
from gridjax.thesis import report, transfer as transfer_experiment

__all__ = ["finished", "run", "select", "SWEEPS", "thesis_configs", "TRANSFER"]

SWEEPS = Path("sweeps")
TRANSFER = "transfer"
"""The name of §5.3's experiment among the results (``--only transfer``)."""


def thesis_configs(sweeps=SWEEPS) -> list[config.Config]:
    """The configs of ``sweeps`` that name a thesis result, by name."""
    found = [config.load(path) for path in sorted(Path(sweeps).glob("*.toml"))]
    return [cfg for cfg in found if cfg.thesis]


def select(configs: list[config.Config], only=None) -> tuple[list[config.Config], bool]:
    """The configs named in ``only`` (all when None) and whether the transfer experiment
    is among them; an unknown name is an error listing the names."""
    if not only:
        return configs, True
    names = [cfg.name for cfg in configs] + [TRANSFER]
    unknown = [name for name in only if name not in names]
    if unknown:
        raise ValueError(f"--only: {unknown[0]!r} is not one of {tuple(names)}")
    return [cfg for cfg in configs if cfg.name in only], TRANSFER in only


def finished(cfg: config.Config, out: Path) -> bool:
    """Whether ``out`` holds the finished results of ``cfg``; an error if it holds those of
    another config."""
    record, manifest = out / "config.json", out / "manifest.json"
    if not manifest.exists():
        return False
    if json.loads(record.read_text())["config"] != cfg.raw:
        raise ValueError(f"results: {out} holds a finished sweep of another config (another "
                         f"--trials?); remove it, or rerun with the settings it was run "
                         f"with")
    return True


def run(configs: list[config.Config], out=report.RESULTS_DIR, *, trials: int | None = None,
        transfer: bool = True, on_start: Callable | None = None,
        lanes: int | None = None, workers: int | None = None,
        executor=None) -> list[Path]:
    """Run each config into ``out/<name>`` (``trials`` per point if given), skipping the
    finished, on one set of :class:`sweep.Workers` (``workers`` of them), or on ``executor``
    (a :class:`gridjax.ray_executor.RayExecutor`, closed at the end), so each program
    compiles once; then §5.3's experiment if ``transfer``, in this process
    (:func:`gridjax.thesis.transfer.run_default` into ``out/transfer``). ``on_start(name)`` is
    called before each run and may return the run's ``on_progress`` (see
    :func:`gridjax.sweep.run`). Returns the directories run or kept."""
    out = Path(out)
    done = []
    with executor if executor is not None else sweep.Workers(workers) as shared:
        for cfg in configs:
            cfg = cfg.replace(trials=trials)
            directory = out / cfg.name
            if not finished(cfg, directory):
                progress = on_start(cfg.name) if on_start else None
                sweep.run(cfg, directory, on_progress=progress, lanes=lanes, executor=shared)
            done.append(directory)
    if transfer:
        if on_start:
            on_start(TRANSFER)
        transfer_experiment.run_default(out / TRANSFER, trials=trials)
        done.append(out / TRANSFER)
    return done
