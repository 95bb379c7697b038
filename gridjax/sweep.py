"""Run a sweep config (:mod:`gridjax.config`) into a results directory
(:mod:`gridjax.results`): the thesis's experiments as one compiled pool per kind of point.

Groups run in batches, in order (a ``keep = "best"`` group decides the value later groups
use, so a batch ends with it). Within a batch, points that share a compiled program (their
kind, :attr:`config.Point.signature`, and trace class, :data:`TRACE_CLASSES`) run as one
pool of (point, trial) jobs, cut into chunks of at most ``chunk_jobs`` jobs. Each finished
chunk is saved at once, so a sweep stopped at any moment and run again redoes at most the
chunks that were running, and ends with the same results (whichever process ran which
chunk: chunks run in worker processes, one core each): a trial's result depends only on
its point, its index and the seed (and, through the trace size, on the largest γλ among the
points of its batch and kind when its own trace is long: sparse traces are exact to float
resolution whatever their size, so this changes values by rounding at most).
"""

from __future__ import annotations

import concurrent.futures
import dataclasses
import functools
import hashlib
import json
import os
import time
from pathlib import Path
from typing import Callable

import jax
import jax.numpy as jnp
import numpy as np

from gridjax import config as configs
from gridjax import maps, plots, pool, results, scheduling
from gridjax import workers as processes
from gridjax.agents import Agent
from gridjax.env import GridWorld
from gridjax.pool import compiler, executables

__all__ = ["CHUNK_LANES", "DEFAULT_LANES", "DEFAULT_NARROWEST", "Interrupted", "MAP_BATCH",
           "MIN_CHUNKS", "NARROW_FROM", "RESULTS_ROOT", "Stopped", "TRACE_CLASSES",
           "TRACE_SLOTS", "Workers", "config_from_dict", "load_config", "map_keys", "run",
           "trial_keys"]

DEFAULT_LANES = 128
"""A pool's lanes in a sweep's chunks unless told, on the CPU (on another backend
:data:`gridjax.pool.compiler.ACCELERATOR_LANES`)."""
DEFAULT_NARROWEST = 8
NARROW_FROM = 10_000
"""Trial-episodes in a chunk from which its pool narrows for the tail: a second batch width
costs a second compiled loop, worth it only when the run is long."""
CHUNK_LANES = 4
"""Jobs per chunk at most, in lanes: a chunk's lanes run about this many trials each (a
pool's tail idles lanes, a smaller share of a longer pool: RESULTS.md item 62)."""
MIN_CHUNKS = 2
"""Chunks a program's jobs make at least when it has at least one job per lane, or is the
only program of its batch (see :func:`_batches`): two workers then share it, which
balances a batch of a fast and a slow program (trials' lengths are unknown before they
run). A smaller program of a batch of several runs whole in one worker, which then
compiles it alone."""
TRACE_SLOTS = 8
TRACE_CLASSES = (8, 16)
"""The trace capacities a point's own is rounded up to, when it fits one: points of one
kind whose traces are longer share the largest of them (rounded up to a multiple of
:data:`TRACE_SLOTS`). A short trace is much cheaper per step, a long one about as dear
whatever its length, and each capacity is a program to compile (RESULTS.md item 63)."""
MAP_BATCH = 64
"""First maps drawn per call of the compiled map generator: one compile serves chunks of
every size (RESULTS.md item 64)."""
RESULTS_ROOT = Path("results")

load_config = configs.load
config_from_dict = configs.from_dict


def trial_keys(root, point_index, trial):
    """The key of each (point, trial) of a sweep whose key is ``root``
    (``jax.random.key(seed)``): the only randomness a trial has besides its map."""
    root = jax.random.fold_in(root, 0)
    return jax.vmap(lambda p, t: jax.random.fold_in(jax.random.fold_in(root, p), t))(
        jnp.asarray(point_index), jnp.asarray(trial))


def map_keys(root, mode: str, point_index, group, trial):
    """The key each (point, trial) of a sweep whose key is ``root`` draws its first map
    from, per ``env.maps`` mode (:data:`config.MAP_MODES`): equal keys and equal densities
    give equal maps."""
    root = jax.random.fold_in(root, 1)
    zero = jnp.zeros_like(trial)
    outer, inner = {"per_trial": (group, trial), "per_job": (point_index, trial),
                    "per_point": (point_index, zero), "per_group": (group, zero),
                    "shared": (zero, zero)}[mode]
    root = jax.random.fold_in(root, list(configs.MAP_MODES).index(mode))
    return jax.vmap(lambda a, b: jax.random.fold_in(jax.random.fold_in(root, a), b))(
        jnp.asarray(outer), jnp.asarray(inner))


def _stack(trees):
    return jax.tree_util.tree_map(lambda *leaves: np.stack(leaves), *trees)


class _Program:
    """Points that share one compiled pool, and how to run a chunk of their jobs."""

    def __init__(self, points: list[configs.Point], made: list[Agent], capacities: tuple,
                 cfg: configs.Config, options: dict):
        self.points, self.cfg, self.options = points, cfg, options
        self.agent = Agent(made[0].name, made[0].variant, None, made[0].options, capacities)
        self.agent_params = _stack([a.params for a in made])
        self.env_params = _stack([p.env_params() for p in points])
        self.jobs = [(i, trial) for i in range(len(points)) for trial in range(cfg.trials)]

    def chunks(self, alone: bool) -> list[list[tuple[int, int]]]:
        """The jobs in chunks of at most ``options["chunk_jobs"]``, dealt out in turn (so
        each chunk holds every point's share, and the chunks cost about the same; the
        first is the largest); at least :data:`MIN_CHUNKS` of them when the program is
        ``alone`` in its batch or has a job per lane."""
        jobs, options = len(self.jobs), self.options
        least = MIN_CHUNKS if alone or jobs >= options["lanes"] else 1
        n = min(jobs, max(least, -(-jobs // options["chunk_jobs"])))
        return [self.jobs[i::n] for i in range(n)]

    def job_arrays(self, chunk: list[tuple[int, int]], rows: int, cache: dict):
        """The chunk's jobs padded to ``rows``, their first maps drawn, and the seconds
        spent compiling the map generator (0 when already compiled); a map that could not
        be drawn is an error naming its point."""
        drawn = -(-rows // MAP_BATCH) * MAP_BATCH
        local = np.array([i for i, _ in chunk] + [chunk[0][0]] * (drawn - len(chunk)))
        trial = np.array([t for _, t in chunk] + [chunk[0][1]] * (drawn - len(chunk)))
        index = np.array([p.index for p in self.points])[local]
        group = np.array([p.group for p in self.points])[local]
        take = lambda tree, rows: jax.tree_util.tree_map(lambda x: x[rows], tree)
        env_params = take(self.env_params, local)
        root = jax.random.key(self.cfg.seed)
        block = lambda start: (root, *take((index, group, trial, env_params),
                                           slice(start, start + MAP_BATCH)))
        draw, seconds = _job_generator(block(0), self.points[0], cache)
        keys, sample, optimal = jax.tree_util.tree_map(
            lambda *x: np.concatenate(x)[:rows],
            *(draw(*block(start)) for start in range(0, drawn, MAP_BATCH)))
        missing = np.flatnonzero(~sample.found[:len(chunk)])
        if missing.size:
            point = self.points[local[missing[0]]]
            height, width = point.size
            raise ValueError(
                f"env.density: {point.env['density']} leaves no path from start to goal in "
                f"{point.env['max_attempts']} attempts on a {height}x{width} map (point "
                f"{point.index}, {point.values or 'the base point'}); lower it")
        jobs = pool.Jobs(jax.random.wrap_key_data(keys), take(self.agent_params, local[:rows]),
                         take(env_params, slice(rows)), sample.grid, priority=optimal)
        return jobs, optimal, seconds

    def key(self, rows: int) -> tuple:
        """What the compiled pool for chunks of ``rows`` jobs depends on."""
        narrowest = (self.options["narrowest"] if rows * self.cfg.episodes >= NARROW_FROM
                     else None)
        return (self.points[0].signature, self.agent.capacities, self.cfg.episodes, rows,
                self.options["lanes"], narrowest)

    def compiled(self, jobs: pool.Jobs, cache: dict, shared_dir: Path | None = None):
        """The compiled pool for chunks of jobs shaped like ``jobs``, and the seconds spent
        compiling it (0 when already compiled); its pieces shared with other processes
        under ``shared_dir`` (see :class:`executables.SharedExecutables`), where given,
        and kept for later runs, under the program's key and its jobs' shapes and types."""
        height, width = self.points[0].size
        env = self.points[0].env
        key = self.key(jobs.key.shape[0])
        narrowest = key[-1]
        if key in cache:
            return cache[key], 0.0
        shared = None
        if shared_dir is not None:
            shapes = jax.tree_util.tree_map(lambda x: (x.shape, str(x.dtype)), jobs)
            digest = hashlib.sha256(repr((key, shapes)).encode()).hexdigest()[:24]
            kept = executables.kept_directory()
            shared = executables.SharedExecutables(
                shared_dir / digest, kept=None if kept is None else kept / digest)
        cache[key], seconds = pool.compile_pool(
            jobs, self.agent, self.cfg.episodes, height, width,
            dynamic=self.points[0].signature[-1], generator=env["generator"],
            max_attempts=env["max_attempts"], report=True, lanes=self.options["lanes"],
            narrowest=narrowest, shared=shared)
        return cache[key], seconds


@functools.partial(jax.jit, static_argnames=("mode", "height", "width", "generator",
                                             "max_attempts", "dynamic"))
def _draw_jobs(root, point_index, group, trial, env_params, mode: str, height: int,
               width: int, generator: str, max_attempts: int, dynamic: bool):
    """Jobs' trial keys (their data), first maps and the maps' optimal distances. The maps
    are drawn one after another (``lax.map``): under ``vmap`` each draw's loops (attempts,
    blobs, BFS rings) ran as long as the slowest lane's, with every carry selected per
    lane, slower to run and to compile (RESULTS.md item 66)."""
    env = GridWorld(height, width, generator, max_attempts, dynamic=dynamic)
    sample = jax.lax.map(lambda args: env.draw_map(*args),
                         (map_keys(root, mode, point_index, group, trial), env_params))
    return (jax.random.key_data(trial_keys(root, point_index, trial)), sample,
            jax.lax.map(maps.optimal_distance, sample.grid))


def _job_generator(args, point: configs.Point, cache: dict):
    """:func:`_draw_jobs` compiled for ``point``'s kind of map and arguments shaped like
    ``args``, and its compile seconds (0 when already compiled)."""
    height, width = point.size
    static = dict(mode=point.env["maps"], height=height, width=width,
                  generator=point.env["generator"], max_attempts=point.env["max_attempts"],
                  dynamic=point.signature[-1])
    key = ("maps", args[1].shape[0]) + tuple(static.values())
    if key in cache:
        return cache[key], 0.0
    start = time.perf_counter()
    cache[key] = _draw_jobs.lower(*args, **static).compile(
        compiler.on_backend(pool.COMPILER_OPTIONS))
    return cache[key], time.perf_counter() - start


def _trace_class(capacity: int, largest: int) -> int:
    """The trace capacity a program gives a point that needs ``capacity`` slots, when the
    longest trace of its kind in the batch needs ``largest`` (see :data:`TRACE_CLASSES`)."""
    return next((c for c in TRACE_CLASSES if capacity <= c),
                -(-largest // TRACE_SLOTS) * TRACE_SLOTS)


def _programs(points, cfg, options) -> list[_Program]:
    """The batch's points as programs: one per kind (:attr:`config.Point.signature`) and
    trace class (:func:`_trace_class`), in the order of their first points."""
    made = [p.make_agent() for p in points]
    largest: dict = {}
    for point, agent in zip(points, made):
        top = largest.get(point.signature, agent.capacities)
        largest[point.signature] = tuple(map(max, top, agent.capacities))
    by_key: dict = {}
    for point, agent in zip(points, made):
        capacities = tuple(map(_trace_class, agent.capacities, largest[point.signature]))
        by_key.setdefault((point.signature, capacities), []).append((point, agent))
    return [_Program([p for p, _ in members], [a for _, a in members], capacities, cfg,
                     options) for (_, capacities), members in by_key.items()]


def _cap(point: configs.Point) -> int:
    extra = point.make_agent().cap_counts_extra_step
    return point.env["max_steps"] + (1 if extra else 0)


def _point_record(point: configs.Point) -> dict:
    return {"index": point.index, "group": point.group, "label": point.label,
            "values": point.values, "agent": point.agent, "env": point.env}


@dataclasses.dataclass(frozen=True)
class _Task:
    """One chunk to run: enough to rebuild it in another process from the config, and its
    jobs, drawn (see :func:`_draw`)."""
    raw: dict
    kept: dict
    groups: tuple  # the batch
    program: int
    chunk: int
    alone: bool    # the only program of its batch
    options: dict
    path: str
    drawn: tuple = None  # (jobs, optimal distances)


def _draw(task: _Task, programs: list[_Program], cache: dict, seconds: dict) -> _Task:
    """``task`` with its jobs (trial keys, first maps) drawn in this process: the map
    generator compiles here, once (its seconds go to ``seconds`` under this process), not
    in every worker; a map that could not be drawn stops the sweep before its chunk
    runs."""
    program = programs[task.program]
    chunks = program.chunks(task.alone)
    jobs, optimal, compiled = program.job_arrays(chunks[task.chunk], len(chunks[0]), cache)
    seconds[os.getpid()] = seconds.get(os.getpid(), 0.0) + compiled
    return dataclasses.replace(task, drawn=(jobs, optimal))


def _run_task(task: _Task, sink: Callable, cache: dict,
              shared: Path | None = None) -> tuple[dict, float]:
    """Run one chunk (its program's pieces shared under ``shared``, see
    :meth:`_Program.compiled`): returns what its chunk file holds (the driver writes it,
    wherever the chunk ran) and the seconds spent compiling."""
    cfg = configs.from_dict(task.raw)
    points = [p for p in cfg.points(task.kept) if p.group in task.groups]
    program = _programs(points, cfg, task.options)[task.program]
    chunks = program.chunks(task.alone)
    chunk = chunks[task.chunk]
    jobs, optimal = task.drawn
    run_chunk, seconds = program.compiled(jobs, cache, shared)
    began, compiled_before = time.perf_counter(), run_chunk.compile_s
    with pool.reporting(sink):
        result = jax.tree_util.tree_map(np.asarray, run_chunk(jobs, len(chunk)))
    narrower_seconds = run_chunk.compile_s - compiled_before  # narrower batches compiled
    saved = {"point": np.array([program.points[i].index for i, _ in chunk]),
             "trial": np.array([t for _, t in chunk]),
             "steps": result.steps[:len(chunk)], "optimal": optimal[:len(chunk)],
             "useful_steps": np.uint64(result.useful_steps),
             "lane_steps": np.float64(result.lane_steps),
             "seconds": np.float64(time.perf_counter() - began - narrower_seconds)}
    return saved, seconds + narrower_seconds


def _work(task: _Task) -> tuple[dict, float, int, float]:
    mine = processes.local()
    sink = lambda finished, steps: mine["messages"].put((task.path, finished, steps))
    saved, seconds = _run_task(task, sink, mine["cache"], mine["shared"])
    return saved, seconds, os.getpid(), processes.peak_rss_mb()


class Workers(processes.Workers):
    """Where chunks run (see :class:`workers.Workers`): with ``with Workers(n) as workers:
    run(cfg, workers=workers)`` sweeps run one after another compile each program once."""

    preload = (__name__,)


class Stopped(Exception):
    """A sweep that could not go on (a file it could not write, a worker killed); the
    message names the cause and what is saved, from where the same run continues."""


class Interrupted(KeyboardInterrupt):
    """A sweep stopped by an interrupt; the message says how many chunks are saved."""


def _schedule(runner: Workers, tasks: list[_Task], draw: Callable, report: Callable):
    """Yield ``(task, saved, compile seconds, worker, its peak memory in MB)`` as each
    task ends on ``runner``, each task drawn (``draw(task)``, in this process) before it
    runs. Workers take one task at a time: the first ``count`` in the order given, then,
    when one is free, the one :func:`scheduling.longest` chooses; the others are drawn meanwhile, in
    order."""
    if not runner.workers:
        for task in tasks:
            sink = lambda finished, steps, task=task: report(task.path, finished, steps)
            yield (task, *_run_task(draw(task), sink, runner.cache), os.getpid(),
                   processes.peak_rss_mb())
        return
    running: dict = {}

    def begin(task: _Task) -> None:
        task = task if task.drawn is not None else draw(task)
        running[runner.submit(_work, task)] = task

    waiting = list(tasks)
    for task in waiting[:runner.workers]:  # each begins as soon as it is drawn
        begin(task)
    waiting = waiting[runner.workers:]
    seconds: dict[int, float] = {}  # a program's run seconds, from its first chunk
    held: dict[int, set] = {}  # the programs each worker has run
    reported: set[str] = set()  # chunks that reported progress: compiled
    ended: set[str] = set()  # chunks whose result came
    while running:
        undrawn = next((i for i, task in enumerate(waiting) if task.drawn is None), None)
        finished, _ = concurrent.futures.wait(
            running, timeout=0.25 if undrawn is None else 0,
            return_when=concurrent.futures.FIRST_COMPLETED)
        scheduling.drain(runner.messages, report, reported, ended)
        if not finished and undrawn is not None:
            waiting[undrawn] = draw(waiting[undrawn])
        for future in finished:
            task = running.pop(future)
            saved, compile_s, worker, peak_rss_mb = future.result()
            ended.add(task.path)
            seconds.setdefault(task.program, float(saved["seconds"]))
            held.setdefault(worker, set()).add(task.program)
            if waiting:  # to the worker now free: the only one not busy
                compiling = {t.program for t in running.values() if t.path not in reported}
                begin(waiting.pop(scheduling.longest(waiting, seconds, held[worker],
                                                     compiling)))
            elif running and runner.plots_in_workers:  # idle until the others end: ready
                runner.submit(plots.prepare)                # to draw the plots then
            yield task, saved, compile_s, worker, peak_rss_mb


def run(cfg: configs.Config, out=None, *, on_progress: Callable | None = None,
        lanes: int | None = None, narrowest: int = DEFAULT_NARROWEST,
        chunk_jobs: int | None = None, workers: int | Workers | None = None,
        executor=None) -> Path:
    """Run ``cfg`` into ``out`` (default ``results/<name>``), resuming what a previous run
    of the same config left there (a chunk file not whole is run again), holding ``out``'s
    :class:`results.Lock`. Chunks run where ``executor`` says, and this process writes
    their results: ``None`` or ``"local"``, in ``workers`` processes, one core each
    (default: one per core; 0 runs them in this process; or a :class:`Workers` to share);
    ``"ray"``, as tasks of the Ray cluster ``ray.init()`` finds or starts; or an executor
    to share (:class:`Workers`, :class:`gridjax.ray_executor.RayExecutor`). Workers start
    as new interpreters (:data:`workers.START_METHOD`): a calling script needs
    ``if __name__ == "__main__":``.
    ``on_progress(trials_done, trials_total, agent_steps)`` is called every few thousand
    steps. Returns the directory. An interrupt raises :class:`Interrupted`, a file unwritable
    or a worker killed :class:`Stopped`; both stop the workers, keeping finished chunks."""
    out = Path(out) if out is not None else RESULTS_ROOT / cfg.name
    lanes = compiler.default_lanes(DEFAULT_LANES) if lanes is None else lanes
    options = dict(lanes=lanes, narrowest=narrowest,
                   chunk_jobs=chunk_jobs or CHUNK_LANES * lanes)
    runner = lock = None
    total = len(cfg.points()) * cfg.trials
    started = time.perf_counter()
    compile_by_worker: dict[int, float] = {}
    run_by_worker: dict[int, float] = {}
    steps_run, peak_rss_mb = 0, 0.0
    kept: dict = {}
    chunk_results: list[dict] = []
    running: dict[str, tuple[int, int]] = {}

    def report(path=None, finished=0, steps=0):
        if path is not None:
            running[path] = (finished, steps)
        if on_progress:
            on_progress(sum(len(s["trial"]) for s in chunk_results)
                        + sum(f for f, _ in running.values()), total,
                        sum(int(s["useful_steps"]) for s in chunk_results)
                        + sum(s for _, s in running.values()))

    try:
        _claim(out, cfg)
        lock = results.Lock(out).acquire()
        runner = _runner(workers, executor)
        for batch in _batches(cfg.groups):
            programs = _programs([p for p in cfg.points(kept) if p.group in batch], cfg,
                                 options)
            tasks, keys = [], []
            alone = len(programs) == 1
            for p_index, program in enumerate(programs):
                chunks = program.chunks(alone)
                for c_index, chunk in enumerate(chunks):
                    path = out / "chunks" / f"g{batch[0]:02d}-p{p_index:02d}-c{c_index:04d}.npz"
                    jobs = [(program.points[i].index, trial) for i, trial in chunk]
                    saved = results.load_chunk(path, jobs, cfg.episodes)
                    if saved is None:
                        tasks.append(_Task(cfg.raw, kept, tuple(batch), p_index, c_index,
                                           alone, options, str(path)))
                        keys.append(program.key(len(chunks[0])))
                    else:
                        chunk_results.append(saved)
            draw = functools.partial(_draw, programs=programs, cache=runner.cache,
                                     seconds=compile_by_worker)
            dealt = scheduling.dealt(tasks, keys)
            for task, saved, seconds, worker, rss in _schedule(runner, dealt, draw, report):
                results.present(out)
                results.save_arrays(Path(task.path), **saved)
                peak_rss_mb = max(peak_rss_mb, rss)
                running.pop(task.path, None)
                chunk_results.append(saved)
                compile_by_worker[worker] = compile_by_worker.get(worker, 0.0) + seconds
                run_by_worker[worker] = (run_by_worker.get(worker, 0.0)
                                         + float(saved["seconds"]))
                steps_run += int(saved["useful_steps"])
                report()
            last = cfg.groups[batch[-1]]
            if last["keep"] == "best":
                points = [p for p in cfg.points(kept) if p.group == batch[-1]]
                kept = _keep_best(kept, last["param"], points, chunk_results)
        points = cfg.points(kept)
        steps = np.zeros((len(points), cfg.trials, cfg.episodes), np.int32)
        optimal = np.zeros((len(points), cfg.trials), np.int32)
        for saved in chunk_results:
            steps[saved["point"], saved["trial"]] = saved["steps"]
            optimal[saved["point"], saved["trial"]] = saved["optimal"]
        # Workers compile and run side by side: the seconds on the critical path.
        compile_s = max(compile_by_worker.values(), default=0.0)
        results.present(out)
        _write(out, cfg, points, steps, optimal, dict(
            wall_s=time.perf_counter() - started, compile_s=compile_s,
            run_s=max(run_by_worker.values(), default=0.0), workers=runner.workers,
            steps_run=steps_run, worker_peak_rss_mb=peak_rss_mb,
            agent_steps=sum(int(s["useful_steps"]) for s in chunk_results),
            lane_steps=sum(float(s["lane_steps"]) for s in chunk_results)),
            runner.map)
    except BaseException as error:
        stopped = _stopped(error, cfg, out, kept, options, runner)
        if stopped is None:
            raise
        raise stopped from error
    finally:
        if lock is not None:
            lock.release()
    if runner not in (workers, executor):
        runner.close()
    return out


def _runner(workers: int | Workers | None, executor):
    """Where chunks run: see :func:`run`'s ``executor``."""
    if executor in (None, "local"):
        return workers if isinstance(workers, Workers) else Workers(workers)
    if executor != "ray":
        return executor
    from gridjax import ray_executor  # Ray imported only when asked for

    return ray_executor.RayExecutor()


def _stopped(error: BaseException, cfg: configs.Config, out: Path, kept: dict,
             options: dict, runner: Workers | None) -> BaseException | None:
    """The workers stopped, and what ``error`` ends :func:`run` with, saying what is saved:
    :class:`Interrupted`, :class:`Stopped`, or ``None`` (``error`` is raised as it is)."""
    cause = runner.lost(error) if runner is not None else None
    if runner is not None:
        runner.close(failed=True)
    if isinstance(error, OSError):
        cause = f"{error.filename}: {error.strerror}" if error.filename else str(error)
    if cause is None and not isinstance(error, KeyboardInterrupt):
        return None
    saved = len(list((out / "chunks").glob("*.npz")))
    total = 0
    for batch in _batches(cfg.groups):  # undecided "best" values at their first
        programs = _programs([p for p in cfg.points(kept) if p.group in batch], cfg, options)
        total += sum(len(program.chunks(len(programs) == 1)) for program in programs)
    if cause is None:
        return Interrupted(f"{saved} of {total} chunks saved in {out}")
    return Stopped(f"results: {cause}; {saved} of {total} chunks saved in {out}; run again "
                   f"to continue once that is mended")


def _batches(groups: list[dict]) -> list[list[int]]:
    """The groups that run together, in order: a batch ends with a group whose best value
    (``keep = "best"``) the groups after it take."""
    batches: list[list[int]] = [[]]
    for index, entry in enumerate(groups):
        batches[-1].append(index)
        if entry["keep"] == "best" and index + 1 < len(groups):
            batches.append([])
    return batches


def _keep_best(kept: dict, param: str, points, chunk_results: list) -> dict:
    """For each agent, the value of ``param`` with the least average time to completion."""
    mean: dict[int, list] = {}
    for saved in chunk_results:
        for point, steps in zip(saved["point"], saved["steps"]):
            mean.setdefault(int(point), []).append(steps.mean())
    kept = {label: dict(values) for label, values in kept.items()}
    for label in dict.fromkeys(p.label for p in points):
        mine = [p for p in points if p.label == label]
        best = min(mine, key=lambda p: (np.mean(mean[p.index]), p.index))
        kept.setdefault(label, {})[param] = best.values[param]
    return kept


def _claim(out: Path, cfg: configs.Config) -> None:
    """Start ``out`` for ``cfg``, or check that what it holds came from the same config."""
    record = out / "config.json"
    if record.exists():
        if json.loads(record.read_text())["config"] != cfg.raw:
            raise ValueError(f"results: {out} holds a sweep with another config; remove it "
                             f"or choose another --out")
        return
    if out.exists() and any(out.iterdir()):
        raise ValueError(f"results: {out} exists and is not a results directory")
    results.write_json(record, {"config": cfg.raw, "points": []})


def _write(out: Path, cfg: configs.Config, points, steps, optimal, timing: dict,
           mapper: Callable) -> None:
    records = [_point_record(p) for p in points]
    results.write_json(out / "config.json", {"config": cfg.raw, "points": records})
    swept = sorted({path for p in points for path in p.values})
    values = {path: np.array([p.values.get(path, np.nan) for p in points], dtype=object
                             if any(isinstance(p.values.get(path), str) for p in points)
                             else float) for path in swept}
    results.save_arrays(out / "steps.npz", steps=steps, optimal=optimal,
                        labels=np.array([p.label for p in points]),
                        groups=np.array([p.group for p in points]),
                        **{f"value:{path}": v.astype(str) if v.dtype == object else v
                           for path, v in values.items()})
    rows = results.summary_rows(records, steps, optimal, [_cap(p) for p in points])
    results.write_summary(out / "summary.csv", rows)
    plots.write_all(out, records, steps, rows, mapper)
    run_s = timing["run_s"]
    results.write_json(out / "manifest.json", {
        "name": cfg.name, "seed": cfg.seed, "trials": cfg.trials, "episodes": cfg.episodes,
        "points": len(points), **results.versions(),
        "wall_s": round(timing["wall_s"], 3), "compile_s": round(timing["compile_s"], 3),
        "run_s": round(run_s, 3), "agent_steps": timing["agent_steps"],
        "useful_steps_per_s": round(timing["steps_run"] / run_s, 1) if run_s else None,
        "workers": timing["workers"],
        "worker_peak_rss_mb": round(timing["worker_peak_rss_mb"], 1),
        "lane_utilisation": round(timing["agent_steps"] / timing["lane_steps"], 4)
        if timing["lane_steps"] else None,
        "finished": time.strftime("%Y-%m-%dT%H:%M:%S%z")})
