"""One process on two CPU host devices (a pool's jobs over both: gridjax.pool.devices)
against two processes of one device each, pinned to a core each (as a sweep's workers
are). Two ways: W1's agent and maps as one pool, the same jobs split the same way, each
pool's run timed after its compile (RESULTS.md item 71); or a workload of
benchmarks/throughput.py (W1, W2) as a sweep, its chunks in segments, in one process on
two devices against today's two worker processes, the two in turn, each in a fresh
process, cold (RESULTS.md items 80-84).

    python benchmarks/devices.py                 # 128 trials of 300 episodes, twice each
    python benchmarks/devices.py --trials 32 --repeats 1
    python benchmarks/devices.py --workload W1 --scale 0.05 --repeats 3
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DEVICES_FLAG = "--xla_force_host_platform_device_count=2"


def pool_run(trials: int, lanes: int, share: int | None) -> dict:
    """In this process: W1's jobs (``share`` of 2: the rows a device gets), run twice;
    the second run's seconds and the steps' checksum."""
    import jax
    import jax.numpy as jnp
    import numpy as np

    from gridjax import agents, maps, pool
    from gridjax.env import EnvParams
    from gridjax.pool import devices, program

    keys = jax.random.split(jax.random.key(0), trials)
    grids = jax.vmap(lambda key: maps.random_map(key, 32, 32, 0.2))(
        jax.random.split(jax.random.key(1), trials))
    optimal = jax.vmap(maps.optimal_distance)(grids)
    agent = agents.make("qlambda", variant="thesis")
    if share is not None:
        rows = devices.shares(np.asarray(optimal), trials, trials, 2)[share]
        keys, grids, optimal = keys[rows], grids[rows], optimal[rows]
    n = keys.shape[0]
    spread = lambda tree: jax.tree_util.tree_map(
        lambda x: jnp.broadcast_to(x, (n,) + jnp.shape(x)), tree)
    jobs = program.Jobs(keys, spread(agent.params), spread(EnvParams()), grids, priority=optimal)
    run = lambda: jax.block_until_ready(pool.run_pool(jobs, agent, 300, 32, 32, lanes=lanes,
                                                      dynamic=False))
    started = time.perf_counter()
    run()
    first = time.perf_counter() - started
    started = time.perf_counter()
    result = run()
    return dict(compile_and_run_s=first, run_s=time.perf_counter() - started,
                devices=len(jax.devices()), useful_steps=int(result.useful_steps),
                steps_sum=int(np.asarray(result.steps).sum()))


def sweep_run(workload: str, scale: float, workers: int, lanes: int) -> dict:
    """In this process: ``workload`` run as a sweep with ``workers`` worker processes (0:
    its chunks in this process, on every device it has); its seconds and its steps'
    checksum."""
    import jax
    import numpy as np

    sys.path.insert(0, str(ROOT / "benchmarks"))
    import throughput

    from gridjax import config, results, sweep

    cfg = config.from_dict(throughput.workloads(scale)[workload])
    with tempfile.TemporaryDirectory() as out:
        started = time.perf_counter()
        sweep.run(cfg, Path(out) / workload, workers=workers, lanes=lanes)
        wall = time.perf_counter() - started
        res = results.load(Path(out) / workload)
    manifest = res.manifest
    return dict(devices=len(jax.devices()), workers=workers, wall_s=round(wall, 2),
                compile_s=manifest["compile_s"], run_s=manifest["run_s"],
                agent_steps=manifest["agent_steps"],
                steps_sum=int(np.asarray(res.steps, np.int64).sum()))


def child(mode: str, *args, cpu: int | None = None) -> subprocess.Popen:
    """This script in a fresh process, running ``pool_run(*args)`` (or ``sweep_run``,
    where ``args`` start with a workload's name), on two host devices if ``mode`` is
    ``devices``."""
    flags = os.environ.get("XLA_FLAGS", "") + " " + (DEVICES_FLAG if mode == "devices" else "")
    from gridjax.pool import with_small_loops

    env = dict(os.environ, XLA_FLAGS=with_small_loops(flags.strip()))
    command = [sys.executable, __file__, "--child", json.dumps(args)]
    prefix = ["taskset", "-c", str(cpu)] if cpu is not None else []
    return subprocess.Popen(prefix + command, env=env, stdout=subprocess.PIPE, text=True)


def measure_sweep(workload: str, scale: float, lanes: int, first: str) -> dict:
    """``workload`` as a sweep in one process on two devices and with two worker
    processes, ``first`` first."""
    runs = {}
    for mode in (first, "processes" if first == "devices" else "devices"):
        workers = 0 if mode == "devices" else 2
        started = time.perf_counter()
        done = child(mode, workload, scale, workers, lanes)
        runs[mode] = json.loads(done.communicate()[0].splitlines()[-1])
        runs[mode]["command_s"] = round(time.perf_counter() - started, 2)
        runs[mode]["load_average"] = round(os.getloadavg()[0], 2)
    runs["same_steps"] = runs["devices"]["steps_sum"] == runs["processes"]["steps_sum"]
    return runs


def measure(trials: int, lanes: int) -> dict:
    started = time.perf_counter()
    one = child("devices", trials, lanes)
    devices = json.loads(one.communicate()[0])
    devices["wall_s"] = time.perf_counter() - started
    started = time.perf_counter()
    halves = [child("process", trials, lanes // 2, share, cpu=cpu) for share, cpu in
              zip((0, 1), sorted(os.sched_getaffinity(0)))]
    processes = [json.loads(p.communicate()[0]) for p in halves]
    return dict(devices=devices, processes=processes,
                processes_wall_s=time.perf_counter() - started,
                processes_run_s=max(p["run_s"] for p in processes),
                same_steps=devices["steps_sum"] == sum(p["steps_sum"] for p in processes),
                load_average=os.getloadavg()[0])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--trials", type=int, default=128)
    parser.add_argument("--lanes", type=int,
                        help="lanes of the pool (default 64), or of a sweep's chunks "
                             "(default: the sweep's)")
    parser.add_argument("--repeats", type=int, default=2)
    parser.add_argument("--workload", choices=["W1", "W2"],
                        help="run this workload of benchmarks/throughput.py as a sweep")
    parser.add_argument("--scale", type=float, default=0.05,
                        help="the workload's trials, as a share of the thesis's")
    parser.add_argument("--json", help="write the figures here too")
    parser.add_argument("--child", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.child:
        given = json.loads(args.child)
        run = sweep_run if isinstance(given[0], str) else pool_run
        print(json.dumps(run(*given)))
        return
    if args.workload:  # the two in turn, each first every other time
        from gridjax import sweep

        figures = [measure_sweep(args.workload, args.scale, args.lanes or sweep.DEFAULT_LANES,
                                 ("processes", "devices")[repeat % 2])
                   for repeat in range(args.repeats)]
    else:
        figures = [measure(args.trials, args.lanes or 64) for _ in range(args.repeats)]
    print(json.dumps(figures, indent=2))
    if args.json:
        Path(args.json).write_text(json.dumps(figures, indent=2) + "\n")


if __name__ == "__main__":
    main()
