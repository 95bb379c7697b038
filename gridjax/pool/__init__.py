"""A pool of trials run on a batch of lanes (DESIGN §3): one compiled program for many
trials of one agent kind and map size, whatever their parameters.

Each lane runs one trial at a time and takes the next job when its trial ends; when no
jobs are left and few lanes are busy, the busy ones may go on in a narrower batch, so the
tail of long trials does not hold idle lanes. A trial's result depends only on its job
(key, map, parameters), never on the lane that ran it, the lane count or the pool's size.

The package, by concept: :mod:`~gridjax.pool.program` (the compiled lane program: begin,
advance, restarts, hand-in), :mod:`~gridjax.pool.runner` (the host runner: segments,
hand-outs, narrowing), :mod:`~gridjax.pool.devices` (a pool's jobs over every local
device), :mod:`~gridjax.pool.planning` (the host's plans: when to hand out,
which widths, what a lane has left), :mod:`~gridjax.pool.compiler` (XLA's options) and
:mod:`~gridjax.pool.executables` (compiled pieces shared between processes). This module
runs pools and trials.
"""

from __future__ import annotations

import time

import jax
import jax.numpy as jnp

from gridjax import maps
from gridjax.agents import Agent
from gridjax.env import EnvParams, may_be_dynamic
from gridjax.pool import devices, executables, program
from gridjax.pool.compiler import (COMPILER_OPTIONS, SMALL_LOOPS_FLAG, default_lanes,
                                   with_small_loops)
from gridjax.pool.planning import lane_widths
from gridjax.pool.program import Jobs, PoolResult
from gridjax.pool.runner import Segmented, reporting
from gridjax.trial import TrialResult
from gridjax.validation import check_range, concrete

__all__ = ["COMPILER_OPTIONS", "DEFAULT_LANES", "Jobs", "PoolResult", "SMALL_LOOPS_FLAG",
           "compile_pool", "lane_widths", "reporting", "run_pool", "run_trial",
           "run_trials", "with_small_loops"]

DEFAULT_LANES = 256
"""Lanes a pool runs on unless told, on the CPU (:func:`compiler.default_lanes`): at most
one per job."""


def _lanes(lanes: int | None) -> int:
    return default_lanes(DEFAULT_LANES) if lanes is None else lanes


def _static(agent: Agent, n_episodes: int, height: int, width: int, n_rows: int, *,
            dynamic: bool = True, generator: str = "blob",
            max_attempts: int = maps.DEFAULT_MAX_ATTEMPTS, lanes: int | None = None,
            narrowest: int | None = None, keep_final: bool = False) -> dict:
    kind = Agent(agent.name, agent.variant, None, agent.options, agent.capacities)
    return dict(agent_kind=kind, n_episodes=n_episodes, height=height, width=width,
                dynamic=dynamic, generator=generator, max_attempts=max_attempts,
                widths=lane_widths(_lanes(lanes), n_rows, narrowest), keep_final=keep_final)


def run_pool(jobs: Jobs, agent: Agent, n_episodes: int, height: int, width: int, *,
             n_jobs=None, report: bool = False, **options) -> PoolResult:
    """Run the first ``n_jobs`` (traced; all by default) of ``jobs`` for ``n_episodes``
    each, on ``lanes`` lanes, narrowing to ``narrowest`` lanes for the tail (see
    :func:`lane_widths`). ``agent`` gives the kind, options and trace sizes; each job
    carries its own parameters. Compiled once per agent kind, shapes and ``options``
    (``dynamic``, ``generator``, ``max_attempts``, ``lanes``, ``narrowest``,
    ``keep_final``); rows of ``jobs`` beyond ``n_jobs`` are padding. ``report``: progress
    goes to the :class:`reporting` sinks (the pool then runs from the host in segments, so
    not inside another function's ``jit``). Not traced, it runs on every local device
    where there are several (:func:`devices.run_on_devices`, or
    :class:`devices.SegmentedOnDevices` when reported)."""
    n_rows = jobs.key.shape[0]
    check_range("n_jobs", n_jobs, 0, n_rows, integer=True)  # a row each
    n_jobs = jnp.asarray(n_rows if n_jobs is None else n_jobs, jnp.int32)
    static = _static(agent, n_episodes, height, width, n_rows, **options)
    if isinstance(jobs.key, jax.core.Tracer):
        if report:
            raise ValueError("report: a pool inside a jit cannot report progress; "
                             "use report=False")
        return program.run_nested(jobs, n_jobs, **static)
    if report:
        return _segmented(static, None, None, n_rows, options)(jobs, n_jobs)
    local = jax.local_devices()
    if len(local) > 1:
        return devices.run_on_devices(jobs, int(n_jobs), static,
                                      _lanes(options.get("lanes")),
                                      options.get("narrowest"), local)
    return program.run_jit(jobs, n_jobs, **static)


def _segmented(static: dict, jobs, shared, n_rows: int, options: dict) -> Segmented:
    """A pool run from the host in segments, on every local device where there are
    several (:class:`devices.SegmentedOnDevices`)."""
    count = jax.local_device_count()
    if count == 1:
        return Segmented(static, jobs, shared)
    return devices.SegmentedOnDevices(
        devices.local_static(static, _lanes(options.get("lanes")),
                             options.get("narrowest"), n_rows, count), jobs, shared)


def compile_pool(jobs: Jobs, agent: Agent, n_episodes: int, height: int, width: int, *,
                 report: bool = False, shared: executables.SharedExecutables | None = None,
                 **options):
    """:func:`run_pool` compiled ahead of time for jobs shaped like ``jobs``: returns
    ``(run, seconds)``, ``run(jobs, n_jobs)`` giving a :class:`PoolResult`. A reported
    pool is compiled in pieces, its narrower batches when a run first reaches them
    (``run.compile_s`` counts all; see :class:`Segmented`, on every local device where
    there are several), shared with other processes through ``shared`` (for one program,
    these options and jobs of these shapes)."""
    start = time.perf_counter()
    static = _static(agent, n_episodes, height, width, jobs.key.shape[0], **options)
    if report:
        run = _segmented(static, jobs, shared, jobs.key.shape[0], options)
    else:
        compiled = program.run_jit.lower(jobs, jnp.int32(0), **static).compile()
        run = lambda jobs, n_jobs: compiled(jobs, jnp.asarray(n_jobs, jnp.int32))
    return run, time.perf_counter() - start


def _as_grid(grid):
    grid = maps.parse(grid) if isinstance(grid, str) else grid
    if concrete(grid) is not None:
        maps.check_playable(grid)
    return jnp.asarray(grid, jnp.int8)


_optimal_distances = jax.jit(jax.vmap(maps.optimal_distance))


def _broadcast(tree, n: int):
    return jax.tree_util.tree_map(lambda x: jnp.broadcast_to(x, (n,) + jnp.shape(x)), tree)


def run_trials(keys, grids, agent: Agent, env_params: EnvParams, n_episodes: int, *,
               lanes: int | None = None) -> TrialResult:
    """Run ``n_episodes`` episodes of ``agent`` on each map, one trial per key: the A.3
    scripts' loop of StartTrial, StepEnv, StepAgent and the goal and cap tests (a dynamic
    trial when ``env_params.dynamic_period`` > 0). ``keys``: [n]; ``grids``: [n, H, W], or
    one map [H, W] for all. Each trial gives what it would give alone, whatever the batch.
    Concrete maps are checked first (see :func:`gridjax.maps.check_playable`)."""
    grids = _as_grid(grids)
    n = keys.shape[0]
    grids = jnp.broadcast_to(grids, (n,) + grids.shape[-2:])
    optimal = _optimal_distances(grids)
    jobs = Jobs(keys, _broadcast(agent.params, n), _broadcast(env_params, n), grid=grids,
                priority=optimal)
    result = run_pool(jobs, agent, n_episodes, *grids.shape[-2:],
                      dynamic=may_be_dynamic(env_params), lanes=lanes, keep_final=True)
    return TrialResult(result.steps, optimal, result.agent, result.env)


def run_trial(key, grid, agent: Agent, env_params: EnvParams, n_episodes: int) -> TrialResult:
    """:func:`run_trials` for one trial."""
    result = run_trials(jnp.asarray(key)[None], _as_grid(grid)[None], agent, env_params,
                        n_episodes)
    return jax.tree_util.tree_map(lambda x: x[0], result)
