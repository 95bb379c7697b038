"""The Ray executor's scenarios, run on one local Ray instance (2 CPUs) by tests/test_ray.py
inside a network namespace of its own (loopback only); each scenario's outcome goes to
OUT/outcomes.json. Usage: python tests/ray_scenarios.py OUT"""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import ray

from gridjax import ray_executor, sweep

ROOT = Path(__file__).parents[1]
QUICK = ROOT / "sweeps/quick.toml"
SMALL = dict(trials=4, episodes=5)
LONGER = dict(trials=4, episodes=40)  # chunks long enough to report progress midway


def _descendants(root: int) -> set[int]:
    """The live processes below ``root``."""
    parents = {}
    for proc in Path("/proc").iterdir():
        try:
            if proc.name.isdigit():
                parents[int(proc.name)] = int((proc / "stat").read_text().rsplit(")", 1)[1]
                                              .split()[1])
        except OSError:
            pass
    found, frontier = set(), {root}
    while frontier:
        frontier = {pid for pid, parent in parents.items() if parent in frontier} - found
        found |= frontier
    return found


def _running_chunk() -> int | None:
    """A Ray worker of this instance that is running a task (its title ``ray::_call``)."""
    for pid in sorted(_descendants(os.getpid())):
        try:
            if Path(f"/proc/{pid}/cmdline").read_bytes().startswith(b"ray::_call"):
                return pid
        except OSError:
            pass
    return None


def _driver_killed(command: list[str], chunks: Path) -> list:
    """``command`` killed (SIGKILL) once it has saved a chunk, then run again to its end:
    the chunks saved when it was killed, and the second run's exit status and errors."""
    driver = subprocess.Popen(command, stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 300
    while not list(chunks.glob("*.npz")) and time.monotonic() < deadline:
        time.sleep(0.05)
    driver.kill()
    driver.wait()
    saved = len(list(chunks.glob("*.npz")))
    again = subprocess.run(command, capture_output=True, text=True, timeout=300)
    return [saved, again.returncode, again.stderr[-2000:]]


def _error(make) -> str | None:
    try:
        make()
    except ValueError as error:
        return str(error)
    return None


def main(out: Path) -> None:
    (out / "namespace").write_text(os.readlink("/proc/self/ns/net"))  # for the cleanup
    outcomes = {}
    cfg = sweep.load_config(QUICK)
    ray.init(address="local", num_cpus=2, include_dashboard=False, log_to_driver=False)
    try:
        with ray_executor.RayExecutor() as executor:
            outcomes["workers"] = executor.workers
            started = time.perf_counter()
            seen = []
            sweep.run(cfg.replace(**SMALL), out / "small", lanes=4, executor=executor,
                      on_progress=lambda *progress: seen.append(progress))
            outcomes["small_s"] = time.perf_counter() - started
            outcomes["last_progress"] = seen[-1]

            killed = []

            def kill_midway(done, total, steps):
                if not killed and 0 < steps and done < total:
                    pid = _running_chunk()
                    if pid is not None:
                        os.kill(pid, signal.SIGKILL)
                        killed.append(pid)

            sweep.run(cfg.replace(**LONGER), out / "killed", lanes=4, executor=executor,
                      on_progress=kill_midway)
            outcomes["killed"] = killed

        address = ray.get_runtime_context().gcs_address
        command = lambda sizes, name: [
            sys.executable, "-m", "gridjax.cli", "sweep", str(QUICK), "--trials",
            str(sizes["trials"]), "--episodes", str(sizes["episodes"]), "--lanes", "4",
            "--quiet", "--executor", "ray", "--address", address, "--out", str(out / name)]
        done = subprocess.run(command(SMALL, "command"), capture_output=True, text=True,
                              timeout=300)
        outcomes["command"] = [done.returncode, done.stderr[-2000:]]
        done = subprocess.run([
            sys.executable, "-m", "gridjax.cli", "reproduce", "--only", "table_6_2",
            "--trials", "1", "--lanes", "4", "--quiet", "--executor", "ray", "--address",
            address, "--out", str(out / "reproduce"), "--report", str(out / "R.md")],
            capture_output=True, text=True, timeout=300, cwd=QUICK.parents[1])
        outcomes["reproduce"] = [done.returncode, done.stderr[-2000:]]
        outcomes["driver_killed"] = _driver_killed(command(LONGER, "driver-killed"),
                                                   out / "driver-killed" / "chunks")

        ray_executor.DISTRIBUTION = "gridjax-not-installed"
        outcomes["no_gridjax"] = _error(ray_executor.RayExecutor)
    finally:
        ray.shutdown()
    outcomes["unreachable"] = _error(lambda: ray_executor.RayExecutor("127.0.0.1:9"))
    (out / "outcomes.json").write_text(json.dumps(outcomes))


if __name__ == "__main__":
    main(Path(sys.argv[1]))
