"""Table 6.1 on a two-node Ray cluster made on this machine (`ray start --head`, then a
second node joining it, one CPU each) beside the local executor's two workers, in one
sitting: whether the steps are equal, each command's wall time, the cluster's start and
Ray's overhead per chunk (its figures: RESULTS.md item 70). Everything Ray runs in a
network namespace of its own (loopback only: the script starts one with ``unshare -n``),
and the script ends every process it started, by pid.

    python benchmarks/ray_cluster.py                    # 10 trials of 300 episodes, twice
    python benchmarks/ray_cluster.py --trials 4 --repeats 1 --json OUT.json
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
ISOLATED = "GRIDJAX_RAY_BENCHMARK_ISOLATED"
PORT = 6390
ROUND_TRIPS = 50


def processes(namespace: str) -> list[int]:
    """The live processes in the network namespace ``namespace`` but this one: every one
    of them started by this script (Ray's agents take no environment to mark them by)."""
    found = []
    for proc in Path("/proc").iterdir():
        try:
            if (proc.name.isdigit() and int(proc.name) != os.getpid()
                    and os.readlink(proc / "ns" / "net") == namespace
                    and (proc / "stat").read_text().rsplit(")", 1)[1].split()[0] != "Z"):
                found.append(int(proc.name))
        except OSError:  # ended meanwhile
            pass
    return found


def timed(args: list[str], **options) -> float:
    started = time.perf_counter()
    subprocess.run(args, check=True, timeout=1800, **options)
    return time.perf_counter() - started


def round_trip_s(address: str) -> float:
    """Seconds a chunk-sized round trip takes on the cluster beyond its work: a task that
    does nothing, submitted and awaited one at a time (after one that sets the worker up)."""
    from gridjax import ray_executor

    with ray_executor.RayExecutor(address) as executor:
        executor.submit(os.getpid).result()
        started = time.perf_counter()
        for _ in range(ROUND_TRIPS):
            executor.submit(os.getpid).result()
        return (time.perf_counter() - started) / ROUND_TRIPS


def figures(directory: Path, command_s: float) -> dict:
    """A run's seconds: the command's, its manifest's wall and compile, and the chunks'
    own (each the run of its pool in its worker, compiles apart)."""
    from gridjax import results

    manifest = results.load(directory).manifest
    chunk_s = sum(float(results.load_arrays(path)["seconds"])
                  for path in (directory / "chunks").glob("*.npz"))
    return dict(command_s=round(command_s, 1), wall_s=manifest["wall_s"],
                compile_s=manifest["compile_s"], chunks_s=round(chunk_s, 1),
                load_average=round(os.getloadavg()[0], 1))


def measure(trials: int, lanes: int, repeats: int, root: Path) -> dict:
    """The local executor (two workers) and the cluster in turn, ``repeats`` times (each
    with a compilation cache of its own: cold the first time, warm after)."""
    from gridjax import results

    sweep = [sys.executable, "-m", "gridjax.cli", "sweep", str(ROOT / "sweeps/table_6_1.toml"),
             "--trials", str(trials), "--lanes", str(lanes), "--quiet"]
    ray = Path(sys.executable).with_name("ray")
    address = f"127.0.0.1:{PORT}"
    started = time.perf_counter()
    subprocess.run([ray, "start", "--head", "--port", str(PORT), "--num-cpus", "1",
                    "--include-dashboard", "false", "--disable-usage-stats"],
                   check=True, capture_output=True, timeout=300)
    subprocess.run([ray, "start", "--address", address, "--num-cpus", "1",
                    "--disable-usage-stats"], check=True, capture_output=True, timeout=300)
    runs = dict(cluster_start_s=round(time.perf_counter() - started, 1), local=[], ray=[],
                steps_equal=[])
    for repeat in range(repeats):
        local, cluster = root / f"local-{repeat}", root / f"ray-{repeat}"
        local_s = timed(sweep + ["--workers", "2", "--out", str(local)],
                        env=dict(os.environ, GRIDJAX_CACHE=str(root / "cache-local")))
        runs["local"].append(figures(local, local_s))
        ray_s = timed(sweep + ["--executor", "ray", "--address", address, "--cache-dir",
                               str(root / "cache-ray"), "--out", str(cluster)])
        runs["ray"].append(figures(cluster, ray_s))
        a, b = results.load(local), results.load(cluster)
        runs["steps_equal"].append(bool(np.array_equal(a.steps, b.steps)
                                        and np.array_equal(a.optimal, b.optimal)
                                        and a.summary == b.summary))
    runs["chunks"] = len(list(cluster.glob("chunks/*.npz")))
    runs["round_trip_ms"] = round(1000 * round_trip_s(address), 2)
    return dict(trials=trials, lanes=lanes, **runs)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--trials", type=int, default=10)
    parser.add_argument("--lanes", type=int, default=16)
    parser.add_argument("--repeats", type=int, default=2)
    parser.add_argument("--json", help="write the figures here too")
    args = parser.parse_args()
    if ISOLATED not in os.environ:  # into a network namespace of its own
        env = dict(os.environ, RAY_AUTH_MODE="disabled", **{ISOLATED: "1"})
        script = "ip link set lo up && exec " + " ".join(map(str, [sys.executable, *sys.argv]))
        sys.exit(subprocess.run(["unshare", "-n", "bash", "-c", script], env=env).returncode)
    try:
        with tempfile.TemporaryDirectory(prefix="gridjax-ray-") as root:
            measured = measure(args.trials, args.lanes, args.repeats, Path(root))
    finally:
        for pid in processes(os.readlink("/proc/self/ns/net")):
            os.kill(pid, signal.SIGKILL)
        pointer = Path(tempfile.gettempdir()) / "ray" / "ray_current_cluster"
        if pointer.exists() and pointer.read_text().strip() == f"127.0.0.1:{PORT}":
            pointer.unlink()  # `ray start`'s note of the cluster ended, for `ray.init()`
    print(json.dumps(measured, indent=2))
    if args.json:
        Path(args.json).write_text(json.dumps(measured, indent=2) + "\n")


if __name__ == "__main__":
    main()
