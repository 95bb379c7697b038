"""One process on two CPU host devices (a pool's jobs over both: gridjax.pool.devices)
against two processes of one device each, pinned to a core each (as a sweep's workers
are), on W1's agent and maps: the same jobs, split the same way, each pool's run timed
after its compile (its figures: RESULTS.md item 71).

    python benchmarks/devices.py                 # 128 trials of 300 episodes, twice each
    python benchmarks/devices.py --trials 32 --repeats 1
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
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


def child(mode: str, trials: int, lanes: int, share: int | None = None,
          cpu: int | None = None) -> subprocess.Popen:
    flags = os.environ.get("XLA_FLAGS", "") + " " + (DEVICES_FLAG if mode == "devices" else "")
    from gridjax.pool import with_small_loops

    env = dict(os.environ, XLA_FLAGS=with_small_loops(flags.strip()))
    args = [sys.executable, __file__, "--child", json.dumps([trials, lanes, share])]
    prefix = ["taskset", "-c", str(cpu)] if cpu is not None else []
    return subprocess.Popen(prefix + args, env=env, stdout=subprocess.PIPE, text=True)


def measure(trials: int, lanes: int) -> dict:
    started = time.perf_counter()
    one = child("devices", trials, lanes)
    devices = json.loads(one.communicate()[0])
    devices["wall_s"] = time.perf_counter() - started
    started = time.perf_counter()
    halves = [child("process", trials, lanes // 2, share, cpu) for share, cpu in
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
    parser.add_argument("--lanes", type=int, default=64)
    parser.add_argument("--repeats", type=int, default=2)
    parser.add_argument("--json", help="write the figures here too")
    parser.add_argument("--child", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.child:
        print(json.dumps(pool_run(*json.loads(args.child))))
        return
    figures = [measure(args.trials, args.lanes) for _ in range(args.repeats)]
    print(json.dumps(figures, indent=2))
    if args.json:
        Path(args.json).write_text(json.dumps(figures, indent=2) + "\n")


if __name__ == "__main__":
    main()
