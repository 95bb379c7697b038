"""Throughput of gridjax's sweep engine on the thesis's workloads (W1–W5), with two
baselines measured in the same run: the NumPy transcription of the listing on a sample of
trials, and a lock-step batch (every trial in its own lane, the batch as long as its
slowest trial).

    python benchmarks/throughput.py                       # every workload, full size
    python benchmarks/throughput.py --scale 0.1           # a tenth of the trials
    python benchmarks/throughput.py --workload W1 --json OUT.json
    python benchmarks/throughput.py --workload W1 --rounding listing   # products rounded
    python benchmarks/throughput.py --workload ENV        # the environment alone
    python benchmarks/throughput.py --yardstick ../shared/yardstick/qlam.c \
        --only W1 W2 W3 ENV --scale-of W3=0.2             # ratios to the C loop

Each workload runs in a fresh process (so its peak memory is its own) as a sweep through
:func:`gridjax.sweep.run`, and reports useful agent-steps/s (steps the agents took / run
seconds, compile seconds apart), lane utilisation (useful lane-steps / lane-steps computed)
and peak resident memory. ``ENV`` is the environment alone (:mod:`environment`),
``ENV-small-loops`` the same in a process whose XLA emits small loops as one kernel, as the
sweep's workers do (:data:`gridjax.pool.compiler.SMALL_LOOPS_FLAG`). With
``--yardstick``, the C loop of :mod:`yardstick` runs before and after the workloads and every
rate is also given as a ratio to it (``yardstick_ratio``).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "benchmarks"))
WORKLOADS = ("W1", "W2", "W3", "W4", "W5", "reference", "lock-step", "ENV", "ENV-small-loops")
QL = {"name": "qlambda", "variant": "thesis"}


def _config(name, trials, episodes, agents, env, grid=None, vary=None):
    raw = {"name": name, "seed": 0, "trials": trials, "episodes": episodes, "env": env}
    raw["agents" if len(agents) > 1 else "agent"] = agents if len(agents) > 1 else agents[0]
    if grid:
        raw["grid"] = grid
    if vary:
        raw["vary"] = vary
    return raw


def workloads(scale: float) -> dict:
    """The configs of W1–W5 with trial counts multiplied by ``scale``."""
    n = lambda trials: max(2, round(trials * scale))
    env32 = {"size": 32, "density": 0.2, "maps": "per_job"}
    table = json.loads(json.dumps(_table_6_1()))
    table["trials"] = n(100)
    return {
        "W1": _config("W1", n(1000), 300, [QL], env32),
        "W2": table,
        "W3": _config("W3", n(1000), 300, [
            {"name": "hierarchical", "variant": "thesis", "label": "hq-thesis"},
            {"name": "hierarchical", "variant": "described", "label": "hq-described"}],
            env32),
        "W4": _config("W4", n(1000), 300, [
            dict(QL, label="ql"),
            {"name": "forgetting", "variant": "thesis", "mu": 0.99, "label": "fq",
             "env": {"obstacle_penalty": 5.0, "step_penalty": 1.0, "goal_reward": -1000.0}}],
            dict(env32, dynamic_period=1)),
        "W5": _config("W5", n(100), 200, [QL], {"density": 0.2, "maps": "per_job"},
                      grid={"env.size": list(range(8, 65, 8))}),
    }


def _table_6_1() -> dict:
    """sweeps/table_6_1.toml with the listing's agent only: the table's 15 rows."""
    from gridjax import config

    raw = config.load(ROOT / "sweeps" / "table_6_1.toml").raw
    raw["agent"] = next(a for a in raw.pop("agents") if a["variant"] == "thesis")
    return raw


def run_workload(name: str, scale: float, workers: int | None = None,
                 rounding: str | None = None) -> dict:
    """``name`` run as a sweep; ``rounding``, if given, is every agent's (see
    :mod:`gridjax.agents.rounding`)."""
    from gridjax import config, results, sweep

    raw = workloads(scale)[name]
    if rounding is not None:
        for agent in raw["agents"] if "agents" in raw else [raw["agent"]]:
            agent["rounding"] = rounding
    cfg = config.from_dict(raw)
    with tempfile.TemporaryDirectory() as out:
        started = time.perf_counter()
        sweep.run(cfg, Path(out) / name, workers=workers)
        wall = time.perf_counter() - started
        res = results.load(Path(out) / name)
        per_size = _rate_per_size(res, sorted((Path(out) / name / "chunks").glob("*.npz")))
    manifest = res.manifest
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    figures = {
        "workload": name, "scale": scale, "rounding": rounding or "auto",
        "points": manifest["points"],
        "trials": manifest["trials"], "episodes": manifest["episodes"],
        "workers": manifest["workers"],
        "total_agent_steps": manifest["agent_steps"], "wall_s": round(wall, 2),
        "compile_s": manifest["compile_s"], "run_s": manifest["run_s"],
        "useful_steps_per_s": manifest["useful_steps_per_s"],
        "lane_utilisation": manifest["lane_utilisation"],
        # this process and its workers together (each worker at most the largest one)
        "peak_rss_mb": round(rss + manifest["workers"] * manifest["worker_peak_rss_mb"], 1),
    }
    if len(per_size) > 1:
        figures["steps_per_s_per_core_by_size"] = per_size
    return figures


def _rate_per_size(res, chunk_files) -> dict:
    """Agent-steps per second of one core for each map size: each chunk's steps over its
    run seconds (compile excluded), summed per size."""
    from gridjax import results

    steps, seconds = {}, {}
    for path in chunk_files:
        chunk = results.load_arrays(path)
        size = str(res.points[int(chunk["point"][0])]["env"]["size"])
        steps[size] = steps.get(size, 0) + int(chunk["useful_steps"])
        seconds[size] = seconds.get(size, 0.0) + float(chunk["seconds"])
    return {size: round(steps[size] / seconds[size], 1) for size in steps}


def run_reference(trials: int) -> dict:
    """The NumPy transcription of the listing (tests/reference_agents.py), Q(λ) on 32×32."""
    sys.path.insert(0, str(ROOT / "tests"))
    import numpy as np
    import reference
    import reference_agents

    rng = np.random.default_rng(0)
    steps, started = 0, time.perf_counter()
    for _ in range(trials):
        grid = reference.random_map(32, 32, 0.2, rng.random)
        result = reference_agents.run_trial("QL", grid, (-5.0, -1.0, 1000.0),
                                            (0.7, 0.5, 0.9, 0.05), 20, 5000, rng.random)
        steps += int(np.sum(result["steps"]))
    wall = time.perf_counter() - started
    return {"workload": "numpy-reference", "trials": trials, "episodes": 20,
            "total_agent_steps": steps, "wall_s": round(wall, 2),
            "useful_steps_per_s": round(steps / wall, 1)}


def run_lockstep(trials: int) -> dict:
    """W1's agent as one lock-step batch: every trial in its own lane until the slowest
    ends (``run_trials`` with one lane per trial)."""
    import jax
    import numpy as np

    from gridjax import EnvParams, agents, maps, pool

    keys = jax.random.split(jax.random.key(0), trials)
    grids = jax.jit(jax.vmap(lambda k: maps.random_map(k, 32, 32, 0.2)))(keys)
    agent, params = agents.make("qlambda"), EnvParams()
    jobs = pool.Jobs(keys, pool._broadcast(agent.params, trials),
                     pool._broadcast(params, trials), grids)
    run, compile_s = pool.compile_pool(jobs, agent, 300, 32, 32, dynamic=False,
                                       lanes=trials)
    started = time.perf_counter()
    result = jax.tree_util.tree_map(np.asarray, run(jobs, trials))
    wall = time.perf_counter() - started
    steps = int(result.useful_steps)
    return {"workload": "lock-step", "trials": trials, "episodes": 300,
            "total_agent_steps": steps, "wall_s": round(wall, 2),
            "compile_s": round(compile_s, 2), "useful_steps_per_s": round(steps / wall, 1),
            "lane_utilisation": round(steps / float(result.lane_steps), 4)}


def _in_subprocess(args: list[str]) -> dict:
    with tempfile.NamedTemporaryFile(suffix=".json") as out:
        subprocess.run([sys.executable, __file__, *args, "--json", out.name], check=True)
        return json.loads(Path(out.name).read_text())


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--workload", choices=WORKLOADS, help="run this one alone")
    parser.add_argument("--only", nargs="+", choices=WORKLOADS, default=WORKLOADS[:-2],
                        help="the workloads of a whole run (default: all but ENV's)")
    parser.add_argument("--scale", type=float, default=1.0,
                        help="multiply every trial count by this (default 1)")
    parser.add_argument("--scale-of", action="append", default=[], metavar="NAME=FACTOR",
                        help="one workload's own scale in a whole run (repeatable)")
    parser.add_argument("--yardstick", metavar="PATH", help="qlam.c: run it before and "
                        "after the workloads and give every rate as a ratio to it")
    parser.add_argument("--workers", type=int, help="sweep worker processes (default: one "
                                                    "per core)")
    parser.add_argument("--rounding", choices=["auto", "listing", "fused"],
                        help="every agent's rounding option (default: the agent's own)")
    parser.add_argument("--json", help="write the figures as JSON to this file")
    args = parser.parse_args(argv)
    if args.workload:
        if args.workload.startswith("ENV"):
            import environment

            if args.workload == "ENV-small-loops":  # before JAX starts its backend
                from gridjax.pool import compiler

                os.environ["XLA_FLAGS"] = compiler.with_small_loops(
                    os.environ.get("XLA_FLAGS", ""))
            figures = environment.run() | {"workload": args.workload,
                                           "xla_flags": os.environ.get("XLA_FLAGS", "")}
        elif args.workload == "reference":
            figures = run_reference(max(2, round(10 * args.scale)))
        elif args.workload == "lock-step":
            figures = run_lockstep(max(2, round(1000 * args.scale)))
        else:
            figures = run_workload(args.workload, args.scale, args.workers, args.rounding)
        figures.setdefault("peak_rss_mb", round(
            resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024, 1))
        if args.json:
            Path(args.json).write_text(json.dumps(figures, indent=2) + "\n")
        print(json.dumps(figures))
        return 0
    import jax
    import yardstick

    scales = {name: float(factor) for name, factor in
              (item.split("=", 1) for item in args.scale_of)}
    extra = [] if args.workers is None else ["--workers", str(args.workers)]
    before = yardstick.measure(args.yardstick) if args.yardstick else None
    rows = [_in_subprocess(["--workload", w, "--scale", str(scales.get(w, args.scale))]
                           + extra) for w in args.only]
    report = {"machine": f"{platform.machine()}, {platform.processor() or 'cpu'}",
              "python": platform.python_version(), "jax": jax.__version__,
              "date": time.strftime("%Y-%m-%d %H:%M"), "scale": args.scale,
              "scale_of": scales, "rows": rows}
    if args.yardstick:
        after = yardstick.measure(args.yardstick)
        report["yardstick"] = {"before": before, "after": after,
                               "steps_per_s": yardstick.ratios(rows, before, after)}
    text = json.dumps(report, indent=2) + "\n"
    if args.json:
        Path(args.json).write_text(text)
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
