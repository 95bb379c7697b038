"""A sweep stopped from outside (SIGKILL, SIGTERM, a worker killed, a full disk) leaves no
process behind, says what it saved, and the same command then finishes with the results
of an uninterrupted run."""

import errno
import os
import re
import signal
import subprocess
import sys
import time
import uuid
from pathlib import Path

import numpy as np
import pytest

from gridjax import cli, results, sweep

ROOT = Path(__file__).parents[1]
QUICK = str(ROOT / "sweeps/quick.toml")
SMALL = ["--trials", "4", "--episodes", "5", "--lanes", "4"]  # 4 chunks of 4 trials
TIMEOUT_S = 300


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """The small sweep run whole, in this process."""
    cfg = sweep.load_config(QUICK).replace(trials=4, episodes=5)
    return results.load(sweep.run(cfg, tmp_path_factory.mktemp("whole") / "quick", lanes=4,
                                  workers=0))


@pytest.fixture
def cache(tmp_path_factory):
    """A compilation cache for one test's commands: each test's first compiles its pools,
    so that its chunks end seconds apart, not all at once from pools kept by another."""
    return str(tmp_path_factory.mktemp("cache"))


@pytest.fixture
def run(cache):
    """Start the small sweep as a command into a directory, on two workers; each of its
    processes is marked by its environment, and any left is killed at the end."""
    if not Path("/proc/self/environ").exists():
        pytest.skip("counts processes from /proc")
    marker = f"GRIDJAX_TEST_RUN={uuid.uuid4().hex}"
    env = dict(os.environ, GRIDJAX_CACHE=cache, **dict([marker.split("=")]))
    started = []

    def start(out: Path) -> subprocess.Popen:
        args = [sys.executable, "-m", "gridjax.cli", "sweep", QUICK, *SMALL, "--workers",
                "2", "--quiet", "--out", str(out)]
        started.append(subprocess.Popen(args, env=env, stderr=subprocess.PIPE, text=True))
        deadline = time.monotonic() + TIMEOUT_S
        while not list((out / "chunks").glob("*.npz")):  # a chunk saved: workers running
            assert started[-1].poll() is None and time.monotonic() < deadline
            time.sleep(0.05)
        return started[-1]

    start.marker = marker.encode()
    try:
        yield start
    finally:
        for process in started:
            process.kill()
            process.wait(timeout=60)
            process.stderr.close()
        for pid in _processes(start.marker):
            os.kill(pid, signal.SIGKILL)


def _processes(marker: bytes) -> dict[int, int]:
    """The live processes whose environment holds ``marker``, each with its parent."""
    found = {}
    for proc in Path("/proc").iterdir():
        try:
            if proc.name.isdigit() and marker in (proc / "environ").read_bytes():
                state, parent = (proc / "stat").read_text().rsplit(")", 1)[1].split()[:2]
                if state != "Z":
                    found[int(proc.name)] = int(parent)
        except OSError:  # ended meanwhile
            pass
    return found


def _left(marker: bytes, within_s: float = 10.0) -> dict[int, int]:
    deadline = time.monotonic() + within_s
    while (left := _processes(marker)) and time.monotonic() < deadline:
        time.sleep(0.05)
    return left


def _same(whole, out: Path) -> None:
    resumed = results.load(out)
    np.testing.assert_array_equal(whole.steps, resumed.steps)
    np.testing.assert_array_equal(whole.optimal, resumed.optimal)
    assert whole.summary == resumed.summary


def test_a_sigkilled_sweep_leaves_no_process_behind(run, tmp_path):
    victim = run(tmp_path / "killed")
    # the command, its fork server, two workers and multiprocessing's resource tracker
    assert len(_processes(run.marker)) == 5
    victim.kill()
    victim.wait(timeout=60)
    assert _left(run.marker) == {}


def test_sigterm_exits_143_saying_what_is_saved_and_the_rerun_completes(run, reference,
                                                                         tmp_path):
    out = tmp_path / "terminated"
    victim = run(out)
    victim.send_signal(signal.SIGTERM)
    _, stderr = victim.communicate(timeout=60)
    assert victim.returncode == 143
    (line,) = stderr.splitlines()
    command = " ".join(["gridjax", "sweep", QUICK, *SMALL, "--workers", "2", "--quiet",
                        "--out", str(out)])
    assert re.fullmatch(rf"gridjax: terminated; [123] of 4 chunks saved in {out}; to "
                        rf"continue, run: {re.escape(command)}", line), line
    assert _left(run.marker) == {}
    again = run(out)  # once a chunk is saved, to its end
    assert again.wait(timeout=TIMEOUT_S) == 0
    _same(reference, out)


def test_a_worker_killed_is_named_and_leaves_no_process_behind(run, tmp_path):
    out = tmp_path / "worker"
    victim = run(out)
    family = _processes(run.marker)
    worker = next(pid for pid, parent in family.items()
                  if family.get(parent) == victim.pid)  # a child of the fork server
    os.kill(worker, signal.SIGKILL)
    _, stderr = victim.communicate(timeout=60)
    assert victim.returncode == 1
    assert re.search(r"gridjax: error: results: a worker process was killed \(SIGKILL\), as "
                     rf"the kernel kills one when memory runs out; [123] of 4 chunks saved "
                     rf"in {out}", stderr), stderr
    assert _left(run.marker) == {}


def test_a_full_disk_names_the_file_leaves_nothing_half_written_and_the_rerun_completes(
        reference, tmp_path, monkeypatch, capsys):
    """The disk fills after the results directory's record and its first chunk."""
    out = tmp_path / "full"
    fsync, written = os.fsync, []

    def full(fd):
        written.append(fd)
        if len(written) > 2:
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        fsync(fd)

    monkeypatch.setattr(os, "fsync", full)
    args = ["sweep", QUICK, *SMALL, "--workers", "0", "--quiet", "--out", str(out)]
    assert cli.main(args) == 1
    assert (f"gridjax: error: results: {out / 'chunks' / 'g00-p00-c0001.npz'}: No space "
            f"left on device; 1 of 4 chunks saved in {out}; run again to continue once that "
            f"is mended: gridjax sweep") in capsys.readouterr().err
    assert sorted(p.name for p in out.rglob("*")) == ["chunks", "config.json",
                                                       "g00-p00-c0000.npz"]
    monkeypatch.undo()  # space freed
    assert cli.main(args) == 0
    _same(reference, out)
