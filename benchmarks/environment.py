"""The environment alone, as a user importing gridjax as a backend runs it: ``ENVS``
environments × ``STEPS`` uniformly random actions (the top two bits of one hash: ``randint``
makes two, and whether XLA drops the one a span of 4 does not need depends on the program
around it, RESULTS.md item 93) in one jitted ``lax.scan`` of the vmapped ``step``
(auto-reset included), in one process, beside gymnax's FourRooms stepped the same
way when gymnax is installed (the ``bench`` extra). Each scan sums the rewards and
observations it sees, so that nothing is left out by the compiler. The resets (a random map
drawn for each environment, where one is not given) are timed apart: ``steps_per_s`` is the
scan's, ``with_reset_steps_per_s`` counts them in.

    python benchmarks/throughput.py --workload ENV
"""

from __future__ import annotations

import resource
import statistics
import time

import numpy as np

__all__ = ["ENVS", "FOUR_ROOMS", "REPEATS", "STEPS", "run"]

ENVS, STEPS, REPEATS = 1000, 1000, 5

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
    """Jitted functions of a key: ``ENVS`` resets; ``STEPS`` vmapped steps from them."""
    import jax
    import jax.numpy as jnp

    def run(state, key):
        def body(carry, key):
            state, total = carry
            k_action, k_step = jax.random.split(key)
            actions = (jax.random.bits(k_action, (ENVS,), jnp.uint32) >> 30).astype(jnp.int32)
            obs, state, reward, *_ = jax.vmap(step)(jax.random.split(k_step, ENVS), state,
                                                   actions)
            return (state, total + reward.sum() + obs.sum()), None

        (_, total), _ = jax.lax.scan(body, (state, 0.0), jax.random.split(key, STEPS))
        return total

    return (jax.jit(lambda key: jax.vmap(reset)(jax.random.split(key, ENVS))[1]),
            jax.jit(run))


def _cpu_seconds() -> float:
    usage = resource.getrusage(resource.RUSAGE_SELF)
    return usage.ru_utime + usage.ru_stime


def _timed(function, *args) -> tuple:
    """Wall and process CPU seconds of one call."""
    import jax

    wall, cpu = time.perf_counter(), _cpu_seconds()
    jax.block_until_ready(function(*args))
    return time.perf_counter() - wall, _cpu_seconds() - cpu


def _figures(cases: dict) -> list:
    """Each case's steps per second of the scan (wall and process CPU), its resets'
    seconds, and its rate with the resets counted in: medians of ``REPEATS`` rounds, each
    timing every case once in turn after a call that compiles, so that the cases' ratios
    are measured in the same spells of a machine whose speed swings."""
    import jax

    key, run_key = jax.random.key(1), jax.random.key(2)
    ready = {}
    for name, (reset, step) in cases.items():
        reset, run = _rollout(reset, step)
        state = jax.block_until_ready(reset(key))
        jax.block_until_ready(run(state, run_key))
        ready[name] = reset, run, state
    times = {name: [] for name in ready}
    for _ in range(REPEATS):
        for name, (reset, run, state) in ready.items():
            times[name].append((_timed(reset, key)[0], *_timed(run, state, run_key)))
    rows = []
    for name, measured in times.items():
        reset_s, wall, cpu = (statistics.median(column) for column in zip(*measured))
        rows.append({"env": name, "steps_per_s": round(ENVS * STEPS / wall, 1),
                     "steps_per_cpu_s": round(ENVS * STEPS / cpu, 1),
                     "reset_s": round(reset_s, 4),
                     "with_reset_steps_per_s": round(ENVS * STEPS / (wall + reset_s), 1)})
        print(rows[-1], flush=True)
    return rows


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
    """gymnax's FourRooms when gymnax is importable (Navix and Jumanji are not measured)."""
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

    rows = _figures({**_gridjax_cases(), **_other_cases()})
    return {"workload": "ENV", "envs": ENVS, "steps": STEPS, "jax": jax.__version__,
            "rows": rows}
