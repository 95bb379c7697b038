"""The Ray executor's scenarios, run on one local Ray instance (2 CPUs) by tests/test_ray.py
inside a network namespace of its own (loopback only); each scenario's outcome goes to
OUT/outcomes.json. Usage: python tests/ray_scenarios.py OUT"""

import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import ray

from gridjax import ray_executor, sweep

ROOT = Path(__file__).parents[1]
QUICK = ROOT / "sweeps/quick.toml"
SMALL = dict(trials=4, episodes=5)
LONGER = dict(trials=4, episodes=40)  # chunks long enough to report progress midway
PORT = 6391
NODE = "GRIDJAX_RAY_NODE"  # its value, head or second, marks a node's processes
# the head finds a node gone within a second (Ray's default: 5 health checks 3 s apart)
HEALTH_CHECKS = dict(RAY_health_check_initial_delay_ms="0", RAY_health_check_period_ms="300",
                     RAY_health_check_timeout_ms="300", RAY_health_check_failure_threshold="2")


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


def _marked(marker: bytes) -> list[int]:
    """The live processes whose environment holds ``marker``."""
    found = []
    for proc in Path("/proc").iterdir():
        try:
            if proc.name.isdigit() and marker in (proc / "environ").read_bytes():
                found.append(int(proc.name))
        except OSError:
            pass
    return found


def _node_left(command: list[str]) -> dict:
    """A two-node cluster (``ray start --head``, a second node joining it, one CPU each,
    each with a temporary directory of its own), ``command`` run on it, and the second
    node's every process killed (SIGKILL) once it runs a chunk: the chunk's process, those
    killed, the command's exit status and errors, the cluster's start and the whole's
    seconds."""
    ray_cli = Path(sys.executable).with_name("ray")
    started = time.perf_counter()
    head, second = (Path(tempfile.mkdtemp(prefix=f"gjr{i}-", dir="/tmp")) for i in (1, 2))
    try:
        common = ["--num-cpus", "1", "--disable-usage-stats"]
        subprocess.run([ray_cli, "start", "--head", "--port", str(PORT), "--temp-dir", head,
                        "--include-dashboard", "false", *common], check=True, timeout=120,
                       capture_output=True, env=dict(os.environ, **HEALTH_CHECKS, **{NODE: "head"}))
        subprocess.run([ray_cli, "start", "--address", f"127.0.0.1:{PORT}", "--temp-dir",
                        second, *common], check=True, timeout=120, capture_output=True,
                       env=dict(os.environ, **{NODE: "second"}))
        outcome = dict(start_s=time.perf_counter() - started, chunk=None, killed=[])
        driver = subprocess.Popen(command, stderr=subprocess.PIPE, text=True)
        deadline = time.monotonic() + 120
        while outcome["chunk"] is None and driver.poll() is None and time.monotonic() < deadline:
            chunks = [pid for pid in _marked(f"{NODE}=second".encode()) if Path(
                f"/proc/{pid}/cmdline").read_bytes().startswith(b"ray::_call")]
            if chunks:
                time.sleep(0.3)  # into its pool's run
                outcome.update(chunk=chunks[0], killed=_marked(f"{NODE}=second".encode()))
                for pid in outcome["killed"]:
                    os.kill(pid, signal.SIGKILL)
            time.sleep(0.05)
        outcome.update(code=driver.wait(timeout=300), stderr=driver.stderr.read()[-2000:],
                       seconds=time.perf_counter() - started)
        return outcome
    finally:
        for pid in _marked(f"{NODE}=".encode()):
            os.kill(pid, signal.SIGKILL)
        shutil.rmtree(head, ignore_errors=True)
        shutil.rmtree(second, ignore_errors=True)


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
    # GPUs Ray is told of (none is here): each chunk's task asks for one, and gets its own
    ray.init(address="local", num_cpus=2, num_gpus=2, include_dashboard=False,
             log_to_driver=False)
    try:
        with ray_executor.RayExecutor() as executor:
            outcomes["workers"] = executor.workers
            visible = [executor.submit(os.getenv, "CUDA_VISIBLE_DEVICES")
                       for _ in range(2)]
            outcomes["gpus"] = [executor.gpus, sorted(task.result() for task in visible)]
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
        command = lambda sizes, name, address=address: [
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
    outcomes["node_left"] = _node_left(command(SMALL, "node-left", f"127.0.0.1:{PORT}"))
    outcomes["unreachable"] = _error(lambda: ray_executor.RayExecutor("127.0.0.1:9"))
    (out / "outcomes.json").write_text(json.dumps(outcomes))


if __name__ == "__main__":
    main(Path(sys.argv[1]))
