"""The environment alone, as a user importing gridjax as a backend runs it: ``ENVS``
environments × ``STEPS`` uniformly random actions in one jitted ``lax.scan`` of the vmapped
``step`` (auto-reset included), in one process, beside gymnax's FourRooms (and Navix's or
Jumanji's gridworlds when they are installed) stepped the same way. Each scan sums the
rewards and observations it sees, so that nothing is left out by the compiler.

    python benchmarks/throughput.py --workload ENV
"""

from __future__ import annotations

import statistics
import time

import numpy as np

__all__ = ["ENVS", "FOUR_ROOMS", "REPEATS", "STEPS", "run"]

ENVS, STEPS, REPEATS = 1000, 1000, 3

FOUR_ROOMS = """
#############
#.....#.....#
#.....#.....#
#...........#
#.....#.....#
#.....#.....#
##.####.....#
#.....###.###
#.....#.....#
#.....#.....#
#...........#
#.....#....G#
#############"""
"""gymnax's FourRooms map (Sutton et al., 1999) with its default goal, as a gridjax map."""


def _rollout(reset, step):
    """A jitted function of a key: ``ENVS`` resets, then ``STEPS`` vmapped steps."""
    import jax

    def run(key):
        k_reset, k_steps = jax.random.split(key)
        _, state = jax.vmap(reset)(jax.random.split(k_reset, ENVS))

        def body(carry, key):
            state, total = carry
            k_action, k_step = jax.random.split(key)
            actions = jax.random.randint(k_action, (ENVS,), 0, 4)
            obs, state, reward, *_ = jax.vmap(step)(jax.random.split(k_step, ENVS), state,
                                                   actions)
            return (state, total + reward.sum() + obs.sum()), None

        (_, total), _ = jax.lax.scan(body, (state, 0.0), jax.random.split(k_steps, STEPS))
        return total

    return jax.jit(run)


def _rate(run) -> float:
    """Steps per second of ``run``: the median of ``REPEATS`` timed calls after one that
    compiles."""
    import jax

    jax.block_until_ready(run(jax.random.key(0)))
    seconds = []
    for repeat in range(REPEATS):
        started = time.perf_counter()
        jax.block_until_ready(run(jax.random.key(repeat + 1)))
        seconds.append(time.perf_counter() - started)
    return ENVS * STEPS / statistics.median(seconds)


def _gridjax_cases():
    import jax

    from gridjax import EnvParams, GridWorld, maps

    four_rooms = maps.parse(FOUR_ROOMS)
    map_32 = np.asarray(maps.random_map(jax.random.key(3), 32, 32, 0.2))
    params = EnvParams()
    fixed = lambda env, grid: (lambda key: env.reset(key, params, grid),
                               lambda key, state, action: env.step(key, state, action, params))
    drawn = lambda env, params: (lambda key: env.reset(key, params),
                                 lambda key, state, action: env.step(key, state, action, params))
    return {
        "gridjax GridWorld(13, 13), FourRooms map": fixed(GridWorld(13, 13), four_rooms),
        "gridjax GridWorld(13, 13), FourRooms map, onehot": fixed(
            GridWorld(13, 13, observation="onehot"), four_rooms),
        "gridjax GridWorld(32, 32), fixed map": fixed(GridWorld(32, 32), map_32),
        "gridjax GridWorld(32, 32), fixed map, onehot": fixed(
            GridWorld(32, 32, observation="onehot"), map_32),
        "gridjax GridWorld(32, 32), a random map per trial": drawn(GridWorld(32, 32),
                                                                   EnvParams()),
        "gridjax GridWorld(32, 32), a random map per episode (dynamic_period 1)": drawn(
            GridWorld(32, 32), EnvParams(dynamic_period=1)),
    }


def _other_cases():
    """gymnax's FourRooms, and Navix's and Jumanji's gridworlds, those importable."""
    cases = {}
    try:
        import gymnax
    except ImportError:
        return cases
    env, params = gymnax.make("FourRooms-misc")
    cases["gymnax FourRooms-misc"] = (lambda key: env.reset(key, params),
                                      lambda key, state, action: env.step(key, state, action,
                                                                          params))
    return cases


def run() -> dict:
    """Every case's steps per second, in one process."""
    import jax

    rows = []
    for name, (reset, step) in {**_gridjax_cases(), **_other_cases()}.items():
        rows.append({"env": name, "steps_per_s": round(_rate(_rollout(reset, step)), 1)})
        print(rows[-1], flush=True)
    return {"workload": "ENV", "envs": ENVS, "steps": STEPS, "jax": jax.__version__,
            "rows": rows}
