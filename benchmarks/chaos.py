"""A sweep killed again and again: Table 6.1 at a reduced size, run as the command a user
types, stopped by SIGKILL at 10 random moments and by SIGTERM at 5 more (in a random
order), the same command started again after each; then run to its end. It checks that no
process of a stopped run is left (counted from /proc: every process whose environment
holds the run's mark), that SIGTERM ends it with status 143 and one line saying what is
saved, that no half-written file is left, and that the results equal those of an
uninterrupted run (its figures: RESULTS.md item 67).

    python benchmarks/chaos.py                          # 10 trials of 300 episodes
    python benchmarks/chaos.py --trials 4 --kills 3 --terms 2 --json OUT.json
"""

from __future__ import annotations

import argparse
import json
import os
import random
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
MARK = "GRIDJAX_CHAOS_RUN"
LEFT_WITHIN_S = 10.0


def processes(mark: bytes) -> list[int]:
    """The live processes whose environment holds ``mark``."""
    found = []
    for proc in Path("/proc").iterdir():
        try:
            if proc.name.isdigit() and mark in (proc / "environ").read_bytes():
                if (proc / "stat").read_text().rsplit(")", 1)[1].split()[0] != "Z":
                    found.append(int(proc.name))
        except OSError:  # ended meanwhile
            pass
    return found


def chunks(out: Path) -> int:
    return len(list((out / "chunks").glob("*.npz")))


class Command:
    """The sweep command, started under a mark of its own each time."""

    started: list[subprocess.Popen] = []  # every command, to kill at the end

    def __init__(self, args: list[str], env: dict):
        self.args, self.env, self.runs = args, env, 0

    def start(self) -> tuple[subprocess.Popen, bytes]:
        self.runs += 1
        mark = f"{MARK}={os.getpid()}-{self.runs}"
        env = dict(self.env, **dict([mark.split("=")]))
        self.started.append(subprocess.Popen(self.args, env=env, stdout=subprocess.DEVNULL,
                                             stderr=subprocess.PIPE, text=True))
        return self.started[-1], mark.encode()


def left_after(mark: bytes, began: float) -> tuple[int, float]:
    """How many of the run's processes are left :data:`LEFT_WITHIN_S` after ``began`` at
    most, and the seconds from ``began`` until none was."""
    while (left := processes(mark)) and time.monotonic() - began < LEFT_WITHIN_S:
        time.sleep(0.02)
    for pid in left:  # not to outlive this script
        os.kill(pid, signal.SIGKILL)
    return len(left), time.monotonic() - began


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--config", default=str(ROOT / "sweeps/table_6_1.toml"))
    parser.add_argument("--trials", type=int, default=10)
    parser.add_argument("--episodes", type=int, default=300)
    parser.add_argument("--lanes", type=int, default=16,
                        help="lanes per batch: fewer make more, shorter chunks")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--kills", type=int, default=10)
    parser.add_argument("--terms", type=int, default=5)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--json", help="write the figures here too")
    args = parser.parse_args()
    rng = random.Random(args.seed)
    root = Path(tempfile.mkdtemp(prefix="gridjax-chaos-"))
    env = dict(os.environ, GRIDJAX_CACHE=str(root / "cache"))
    command = lambda out: Command(
        [sys.executable, "-m", "gridjax.cli", "sweep", args.config, "--trials",
         str(args.trials), "--episodes", str(args.episodes), "--lanes", str(args.lanes),
         "--workers", str(args.workers), "--quiet", "--out", str(out)], env)
    began = time.monotonic()
    try:
        # The uninterrupted run, twice: first to fill the CLI's cache with its programs (a
        # user's would hold them), then for its results, how long it takes and when its
        # first chunk is saved.
        whole, chaos = root / "whole", root / "chaos"
        for out in (root / "cold", whole):
            process, _ = command(out).start()
            started, first_s = time.monotonic(), None
            while process.poll() is None:
                if first_s is None and chunks(out):
                    first_s = time.monotonic() - started
                time.sleep(0.02)
            assert process.returncode == 0, process.stderr.read()
        whole_s = time.monotonic() - started
        total = chunks(whole)
        signals = [signal.SIGKILL] * args.kills + [signal.SIGTERM] * args.terms
        rng.shuffle(signals)
        sweep, log = command(chaos), []
        for number, sent in enumerate(signals, 1):
            saved = chunks(chaos)
            # a moment while it runs: its start, then the work that is left
            moment = rng.uniform(0, first_s + (whole_s - first_s) * (1 - saved / total))
            process, mark = sweep.start()
            try:
                process.wait(timeout=moment)
                finished = True  # before its signal
            except subprocess.TimeoutExpired:
                finished = False
                process.send_signal(sent)
            signalled = time.monotonic()
            process.wait(timeout=120)
            left, gone_s = left_after(mark, signalled)
            stderr = process.stderr.read()  # every holder of the pipe gone
            entry = dict(signal=sent.name, at_s=round(moment, 2), finished=finished,
                         status=process.returncode, left=left, gone_s=round(gone_s, 2),
                         chunks_before=saved, chunks_after=chunks(chaos),
                         partial_files=len(list(chaos.rglob(".*"))))
            if sent == signal.SIGTERM and not finished:
                lines = stderr.strip().splitlines()
                entry["line"] = lines[-1] if lines else ""
                entry["clean"] = (process.returncode == 143 and len(lines) == 1 and bool(
                    re.fullmatch(r"gridjax: terminated(; \d+ of \d+ chunks saved in \S+)?; "
                                 r"to continue, run: gridjax sweep .*", lines[0])))
            log.append(entry)
            print(f"{number:2d} {sent.name:7s} at {moment:5.1f} s: "
                  + ("finished first" if finished else f"status {process.returncode}")
                  + f", {entry['chunks_after']}/{total} chunks, {left} processes left "
                  f"({gone_s:.2f} s)" + (f"; {entry['line']}" if "line" in entry else ""),
                  flush=True)
        process, _ = sweep.start()
        _, stderr = process.communicate(timeout=600)
        assert process.returncode == 0, stderr
        steps = [np.load(out / "steps.npz") for out in (whole, chaos)]
        identical = (all(np.array_equal(steps[0][key], steps[1][key])
                         for key in ("steps", "optimal"))
                     and (whole / "summary.csv").read_bytes()
                     == (chaos / "summary.csv").read_bytes())
        delivered = [e for e in log if not e["finished"]]
        figures = dict(
            config=Path(args.config).name, trials=args.trials, episodes=args.episodes,
            lanes=args.lanes, workers=args.workers, chunks=total,
            uninterrupted_s=round(whole_s, 1),
            kills=sum(e["signal"] == "SIGKILL" for e in delivered),
            terms=sum(e["signal"] == "SIGTERM" for e in delivered),
            finished_before_signal=len(log) - len(delivered),
            terms_clean=sum(e.get("clean", False) for e in delivered),
            processes_left=sum(e["left"] for e in log),
            slowest_gone_s=max(e["gone_s"] for e in log),
            partial_files=max(e["partial_files"] for e in log),
            identical=identical, runs=sweep.runs, seconds=round(time.monotonic() - began, 1),
            log=log)
        print(json.dumps({k: v for k, v in figures.items() if k != "log"}))
        if args.json:
            Path(args.json).write_text(json.dumps(figures, indent=2) + "\n")
        whole = identical and not figures["processes_left"] and not figures["partial_files"]
        return 0 if whole else 1
    finally:
        for process in Command.started:
            process.kill()
            process.wait()
        shutil.rmtree(root, ignore_errors=True)


if __name__ == "__main__":
    sys.exit(main())
