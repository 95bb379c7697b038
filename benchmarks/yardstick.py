"""The yardstick: the plain C Watkins Q(λ) loop of ``shared/yardstick/qlam.c`` (its README
says what it computes), built with ``cc -O2`` when its binary is missing or older than the
source, and run as two processes at once in mode ``ringf``. A machine shared with others
swings 2–3× within an hour, so gridjax's rates are reported as ratios to this loop's,
measured in the same run (``throughput.py --yardstick PATH``).

    python benchmarks/yardstick.py ../shared/yardstick/qlam.c   # one measurement, as JSON
"""

from __future__ import annotations

import json
import os
import re
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

__all__ = ["EPISODES", "PROCESSES", "TRIALS", "build", "measure", "ratios"]

PROCESSES = 2
"""Processes run at once, one per core of the 2-core machine; their rates are added."""
TRIALS, EPISODES = 1000, 300
"""Each process's work: W1's trials × episodes (a few seconds on the 2-core machine)."""


def build(source) -> Path:
    """The binary of ``source``, compiled with ``cc -O2`` into the temporary directory when
    it is missing or older than the source (the source's directory may be read-only)."""
    source = Path(source).resolve()
    if not source.is_file():
        raise ValueError(f"yardstick: {source} is not a file")
    binary = Path(tempfile.gettempdir()) / "gridjax-yardstick" / source.stem
    if binary.exists() and binary.stat().st_mtime >= source.stat().st_mtime:
        return binary
    binary.parent.mkdir(parents=True, exist_ok=True)
    partial = binary.with_name(f"{binary.name}.{os.getpid()}")
    subprocess.run(["cc", "-O2", "-o", str(partial), str(source), "-lm"], check=True)
    partial.replace(binary)  # atomic: another run building at once sees a whole binary
    return binary


def measure(source, trials: int = TRIALS, episodes: int = EPISODES) -> dict:
    """Agent-steps per second of ``PROCESSES`` processes of mode ``ringf`` run at once
    (seeds 1, 2, ...), added, with each process's own rate."""
    binary = build(source)
    runs = [subprocess.Popen([str(binary), "ringf", "-t", str(trials), "-n", str(episodes),
                              "-s", str(seed)], stdout=subprocess.PIPE, text=True)
            for seed in range(1, PROCESSES + 1)]
    rates = []
    for run in runs:
        out, _ = run.communicate()
        if run.returncode:
            raise RuntimeError(f"yardstick: {binary} exited with {run.returncode}")
        rates.append(float(re.search(r"SUMMARY .*steps_per_s=(\S+)", out).group(1)))
    return {"steps_per_s": round(sum(rates), 1), "per_process": [round(r, 1) for r in rates],
            "load_average": [round(x, 2) for x in os.getloadavg()]}


def ratios(rows: list[dict], before: dict, after: dict) -> float:
    """The yardstick's rate, the median of the runs ``before`` and ``after`` the workloads,
    and each row's ``useful_steps_per_s`` (or ``steps_per_s``) as ``yardstick_ratio``."""
    rate = statistics.median([before["steps_per_s"], after["steps_per_s"]])
    for row in rows:
        for figures in [row] + row.get("rows", []):
            value = figures.get("useful_steps_per_s", figures.get("steps_per_s"))
            if value is not None:
                figures["yardstick_ratio"] = round(value / rate, 4)
    return rate


if __name__ == "__main__":
    print(json.dumps(measure(sys.argv[1])))
