"""Table 6.1's last row: Q(λ) with α 0.7, λ 0.5, γ 0.9, ε 0.05 on 32×32 maps of density 0.2,
each trial on its own random map (the thesis: "100 trials in differing environments"),
300 episodes a trial, rewards −5 / −1 / +1000, at most 5000 steps an episode.

    .venv/bin/python examples/qlambda_table_6_1.py [--trials 100] [--episodes 300] [--size 32]
"""

import argparse
import time

import jax
import numpy as np

from gridjax import EnvParams, agents, maps, metrics
from gridjax.pool import run_trials


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--trials", type=int, default=100)
    parser.add_argument("--episodes", type=int, default=300)
    parser.add_argument("--size", type=int, default=32)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()

    agent = agents.make("qlambda", alpha=0.7, lam=0.5, gamma=0.9, epsilon=0.05)
    params = EnvParams(density=0.2, max_steps=5000)
    k_maps, k_trials = jax.random.split(jax.random.key(args.seed))
    grids = jax.vmap(lambda k: maps.random_map(k, args.size, args.size, 0.2))(
        jax.random.split(k_maps, args.trials))
    keys = jax.random.split(k_trials, args.trials)
    run = jax.jit(run_trials, static_argnums=4)

    start = time.perf_counter()
    compiled = run.lower(keys, grids, agent, params, args.episodes).compile()
    compile_s = time.perf_counter() - start
    start = time.perf_counter()
    result = compiled(keys, grids, agent, params)
    steps = np.asarray(result.steps)
    wall_s = time.perf_counter() - start

    s = metrics.summarise(steps, np.asarray(result.optimal), cap=params.max_steps + 1)
    print(f"{args.trials} trials x {args.episodes} episodes, {args.size}x{args.size}, "
          f"density 0.2, qlambda (thesis variant) alpha 0.7 lambda 0.5 gamma 0.9 eps 0.05")
    print(f"average time to completion: {s['average_time']:.1f} steps "
          f"(95% CI {s['average_time_ci'][0]:.1f}-{s['average_time_ci'][1]:.1f})")
    print(f"best performance:           {s['best_performance']:.1f} steps "
          f"(mean optimal distance {s['optimal_distance']:.1f})")
    print(f"episodes to reach best:     {s['episodes_to_best']}")
    print(f"per trial: best {s['trial_best_performance']:.1f} steps, reached at episode "
          f"{s['trial_episodes_to_best']:.0f} on average; capped episodes "
          f"{100 * s['capped_share']:.2f}%")
    print(f"compile {compile_s:.1f} s, run {wall_s:.1f} s, "
          f"{steps.sum() / wall_s / 1e6:.2f} M useful agent-steps/s (lock-step runner)")


if __name__ == "__main__":
    main()
