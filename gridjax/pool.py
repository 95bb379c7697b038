"""A pool of trials run on a batch of lanes (DESIGN §3): one compiled program for many
trials of one agent kind and map size, whatever their parameters.

Each lane runs one trial at a time; a lane whose trial ends hands its steps to the results
and takes the next job of the pool, those expected to last longest first. When no jobs are
left and few lanes are busy, the busy ones may be gathered into a narrower batch, so the
tail of long trials does not hold idle lanes (a pool run in segments does so where that
finishes sooner, its compile included). Episode and trial starts, the rare work, run only
for the few lanes that need them. A trial's result depends only on its job (key, map,
parameters), never on the lane that ran it, the lane count or the pool's size.
"""

from __future__ import annotations

import functools
import heapq
import itertools
import os
import time
from typing import Callable, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from gridjax import executables, maps, rng
from gridjax.agents import Agent
from gridjax.env import EnvParams, may_be_dynamic
from gridjax.trial import Lane, Trial, TrialResult
from gridjax.validation import check_range, concrete

DEFAULT_LANES = 256
STEPS_PER_ITERATION = 4
"""Steps every lane takes in one pool iteration, before the episode starts and trial
hand-ins that came due: they cost more than a step, and a lane whose episode ended in an
iteration's first steps waits out the rest (an episode lasts tens of steps). W1's pool on
one core: 2.3 M agent-steps/s with one step, 2.8-2.9 M with four."""
REPORT_EVERY = 1024
"""Iterations of a pool's widest batch between two progress reports."""
COMPILER_OPTIONS = {"xla_cpu_use_fusion_emitters": False,
                    "xla_cpu_experimental_ynn_fusion_type": ""} | (
    {} if "xla_backend_optimization_level" in os.environ.get("XLA_FLAGS", "")
    else {"xla_backend_optimization_level": 1})
"""XLA options a pool is compiled with: XLA's older CPU loop emitters run a pool's many
small per-lane fusions faster (1.1-1.2 M against 0.8-1.0 M agent-steps/s, W1 on one core)
and compile faster; no YNNPACK fusions, which XLA otherwise makes of a wide batch's trace
reads (a max over slots of [lanes, 4, slots] values) and which keep its loop from being
emitted as one kernel (:data:`SMALL_LOOPS_FLAG`): a bare 16-slot Q(λ) step on 128 lanes
24.9 → 12.4 µs, Table 6.1's 16-slot chunks' widest batch 31 → 19 µs per step; LLVM's
optimisation level 1 (unless ``XLA_FLAGS`` sets one) compiles faster again and runs no
slower than the default (W1's pool on one core: 8.8 → 6.4 s, 2.06 → 2.36 M
agent-steps/s)."""

ONCE_OPTIONS = COMPILER_OPTIONS | (
    {"xla_backend_optimization_level": 0} if "xla_backend_optimization_level" in
    COMPILER_OPTIONS else {})
"""XLA options for the pieces of a pool that run once or once in many segments (its
start, which begins every lane, its hand-out and its result): LLVM's optimisation level 0
compiles Table 6.1's 128-lane start in 0.6-1.1 s against 2.1-3.1 s, and it then runs in
7-12 ms against 2-9 ms."""

SMALL_LOOPS_FLAG = ("--xla_backend_extra_options="
                    "xla_cpu_small_while_loop_byte_threshold=1000000000000")
"""The ``XLA_FLAGS`` entry that lets XLA's CPU compiler emit a loop as one kernel (its small
while-loop hoisting, by default only for loops that move under 1 kB), where XLA otherwise
runs each operation of each iteration as a separate task: a narrow batch then steps in a
fraction of the time (a 4-lane bare step 3.5 → 1.3 µs, one lane 2.9 → 1.1 µs), which is
what a trial stuck for all its episodes waits on. XLA reads ``XLA_FLAGS`` once, when JAX
starts its backend; sweep workers set it (see :func:`with_small_loops`). A loop holding a
host callback or a library fusion (XLA's YNNPACK fusions, off in :data:`COMPILER_OPTIONS`)
stays as it is."""


def with_small_loops(xla_flags: str) -> str:
    """``xla_flags`` with :data:`SMALL_LOOPS_FLAG`, unless it sets backend options itself."""
    if "xla_backend_extra_options" in xla_flags:
        return xla_flags
    return f"{xla_flags} {SMALL_LOOPS_FLAG}".strip()


class Jobs(NamedTuple):
    """The trials of a pool, one row each: the trial's key, its parameters and its first
    map (int8[J, H, W]); optionally ``agent_state``, the learner state (its value tables,
    leaves [J, ...]) each trial starts from instead of InitAgent's fresh one (see
    :meth:`Trial.begin`; ``None``, the default, starts every trial fresh), and
    ``priority`` ([J], numbers), an estimate of each trial's length: lanes take the jobs
    of highest priority first (ties and the default ``None`` in row order), so that the
    longest trials do not start last and run alone in the pool's tail. The order changes
    no trial's result."""
    key: jax.Array
    agent_params: object
    env_params: EnvParams
    grid: jax.Array
    agent_state: object = None
    priority: jax.Array = None


class PoolResult(NamedTuple):
    """steps: int32[J, n_episodes]; agent, env: the final states of each job's trial, or
    ``None`` unless asked for; useful_steps: uint32, the steps the agents took; lane_steps:
    float32, lane-steps computed (their ratio is the lane utilisation)."""
    steps: jax.Array
    agent: object
    env: object
    useful_steps: jax.Array
    lane_steps: jax.Array


class _Pool(NamedTuple):
    lanes: Lane
    job: jax.Array          # int32[L], the job a lane runs, -1 for none
    next_job: jax.Array     # jobs handed out, in ``order``
    order: jax.Array        # int32[J], the jobs in the order lanes take them
    steps: jax.Array
    final: object
    useful_steps: jax.Array
    clock: jax.Array       # steps every lane has been through


def restart_slots(lanes: int, height: int, width: int) -> int:
    """Lanes a batch starts a new episode for in one iteration: about the episodes that end
    in an iteration's steps when an episode lasts a third of ``height + width`` steps (as
    a learnt one does, about the shortest path); a lane beyond them waits one iteration
    (its result is unchanged). W1's pool on one core: 12 slots 3.2 M agent-steps/s at
    87 % utilisation, 20 slots 3.3 M at 93 %, 28 slots 3.5 M at 93 %, 40 slots 3.2 M."""
    return min(lanes, 4 + 3 * STEPS_PER_ITERATION * lanes // (height + width))


TRIAL_SLOTS = 1
"""Lanes that may hand in a trial in one iteration (and, in a pool run as one program, take
a new job): one, as a trial lasts thousands of steps (each slot of a trial start is a
scatter of every leaf of a lane for the loop to compile: Table 6.1's 88-slot widest batch
5.3 s with 3 slots, 3.7 s with 1)."""

LANES_PER_HAND_OUT_SLOT = 4
"""A pool run in segments (:class:`_Reported`) hands out jobs between them, not in its
loop: its widest batch stops once enough lanes are free (:func:`hand_out_at`), and those
lanes, at most one in ``LANES_PER_HAND_OUT_SLOT``, take their jobs in a piece of their own,
compiled at LLVM level 0. The widest batch then compiles like a narrower one: Table 6.1's
88-slot chunks of 500 jobs on 128 lanes, start and widest batch 4.9-5.4 → 3.7-4.0 s on
one core, and run as fast."""

HAND_OUT_SECONDS = 0.003
"""A hand-out's cost, the piece and the segment's return: 3 ms for 32 slots on one core."""


def hand_out_slots(lanes: int) -> int:
    """Free lanes a pool of ``lanes`` lanes hands jobs to at once, at most (see
    :data:`LANES_PER_HAND_OUT_SLOT`)."""
    return max(1, lanes // LANES_PER_HAND_OUT_SLOT)


def hand_out_at(ended: int, steps: int, lane_step_s: float, slots: int) -> int:
    """Free lanes the widest batch waits for before a hand-out, for the least time per job:
    waiting for k lanes idles about k²/2r lane-steps (r: trials ending per step, ``ended``
    over ``steps`` so far), against one hand-out (:data:`HAND_OUT_SECONDS`), so
    k = √(2·r·HAND_OUT_SECONDS / lane_step_s), within 1 and ``slots``: 5-9 of 128 lanes
    for W1's and Table 6.1's 88-slot chunks (trials of about 20 k steps), every slot for
    trials of tens of steps."""
    if not (ended and steps and lane_step_s):
        return 1
    best = np.sqrt(2 * ended / steps * HAND_OUT_SECONDS / lane_step_s)
    return int(np.clip(np.round(best), 1, slots))


_progress_sink: list[Callable] = []


def _report(done, useful_steps):
    for sink in _progress_sink:
        sink(int(done), int(useful_steps))


class reporting:
    """``with pool.reporting(fn):`` calls ``fn(trials_done, agent_steps)`` during the pools
    run meanwhile with ``report=True``, every :data:`REPORT_EVERY` iterations."""

    def __init__(self, sink: Callable):
        self.sink = sink

    def __enter__(self):
        _progress_sink.append(self.sink)
        return self

    def __exit__(self, *exc):
        _progress_sink.remove(self.sink)


def _take(tree, index):
    return jax.tree_util.tree_map(lambda x: x[index], tree)


def _put(tree, index, values, taken=None):
    """Scatter ``values`` into ``tree`` at ``index``; an index out of range is dropped. A
    leaf of ``values`` that is the very array of ``taken`` (what was taken at ``index``)
    came back unchanged and is not written: a restart does not rewrite a lane's tables."""
    taken = jax.tree_util.tree_leaves(taken) if taken is not None else None
    leaves, treedef = jax.tree_util.tree_flatten(values)
    old = jax.tree_util.tree_leaves(tree)
    new = [x if taken is not None and y is taken[i] else x.at[index].set(y, mode="drop")
           for i, (x, y) in enumerate(zip(old, leaves))]
    return jax.tree_util.tree_unflatten(treedef, new)


class _Program:
    def __init__(self, agent: Agent, n_episodes: int, height: int, width: int, dynamic: bool,
                 generator: str, max_attempts: int, keep_final: bool, pooled: bool,
                 hands_out: bool):
        self.trial = Trial(agent, n_episodes, height, width, dynamic, generator, max_attempts)
        self.keep_final, self.pooled, self.hands_out = keep_final, pooled, hands_out

    def start(self, jobs: Jobs, job, active) -> Lane:
        """Lanes begun for ``job`` (int32[k]); those not ``active`` idle."""
        row = _take(jobs, jnp.maximum(job, 0))
        lanes = jax.vmap(self.trial.begin)(row.key, row.grid, row.agent_params,
                                           row.env_params, row.agent_state)
        return self._idle_unless(lanes, active)

    def _idle_unless(self, lanes: Lane, live) -> Lane:
        """Lanes with ``live`` false marked as done, so they neither step nor restart."""
        return lanes._replace(episode=jnp.where(live, lanes.episode, self.trial.n_episodes),
                              waiting=lanes.waiting & live)

    def _restart_episodes(self, pool: _Pool) -> _Pool:
        lanes, env = pool.job.shape[0], self.trial.env
        (chosen,) = jnp.nonzero(pool.lanes.waiting,
                                size=restart_slots(lanes, env.height, env.width),
                                fill_value=lanes)
        taken = _take(pool.lanes, chosen)
        dynamic = self.trial.env.dynamic
        redrawn = self._redraw_maps(taken, chosen < lanes) if dynamic else taken
        restarted = jax.vmap(lambda lane: self.trial.next_episode(lane, redrawn=dynamic))(
            redrawn)
        # against ``taken``, not ``redrawn``: a grid drawn apart comes back as is, and must
        # still be written
        return pool._replace(lanes=_put(pool.lanes, chosen, restarted, taken))

    def _redraw_maps(self, lanes: Lane, valid) -> Lane:
        """The maps due for ``lanes`` (those ``valid``) drawn one lane at a time: a map draw
        is loops (blobs, then a BFS) that under ``vmap`` run every lane for as long as the
        longest, so a batch of 12 lanes costs about 12 draws even when one is due."""
        def draw(carry):
            lanes, due = carry
            i = jnp.argmax(due)
            env = self.trial.redraw(_take(lanes, i)).env
            return lanes._replace(env=_put(lanes.env, i, env)), due.at[i].set(False)

        due = valid & jax.vmap(self.trial.redraw_due)(lanes)
        lanes, _ = jax.lax.while_loop(lambda carry: carry[1].any(), draw, (lanes, due))
        return lanes

    def _hand_in(self, pool: _Pool, chosen) -> _Pool:
        """Write the results of the lanes ``chosen`` (out of range: none) at their jobs."""
        width = pool.job.shape[0]
        lanes, job = _take(pool.lanes, chosen), pool.job[jnp.minimum(chosen, width - 1)]
        target = jnp.where((chosen < width) & (job >= 0), job, pool.steps.shape[0])
        pool = pool._replace(steps=pool.steps.at[target].set(lanes.steps, mode="drop"))
        if self.keep_final:
            lanes = jax.vmap(self.trial.finish)(lanes)
            pool = pool._replace(final=_put(pool.final, target, (lanes.agent, lanes.env)))
        return pool

    def _due(self, pool: _Pool):
        """The lanes whose trial ended (and is not handed in)."""
        return (pool.job >= 0) & ~jax.vmap(self.trial.running)(pool.lanes)

    def _finish_trials(self, pool: _Pool, jobs: Jobs, n_jobs, hand_out: bool) -> _Pool:
        """Hand in the lanes whose trial ended, and give them the next jobs unless not
        ``hand_out`` (static)."""
        width = pool.job.shape[0]
        (chosen,) = jnp.nonzero(self._due(pool), size=TRIAL_SLOTS, fill_value=width)
        pool = self._hand_in(pool, chosen)
        pool = pool._replace(job=pool.job.at[chosen].set(-1, mode="drop"))
        return self._give_jobs(pool, chosen, jobs, n_jobs) if hand_out else pool

    def _give_jobs(self, pool: _Pool, chosen, jobs: Jobs, n_jobs) -> _Pool:
        """The lanes ``chosen`` (free; out of range: none) begun on the next jobs, as many
        as are left."""
        width = pool.job.shape[0]
        valid = chosen < width
        rank = pool.next_job + jnp.cumsum(valid, dtype=jnp.int32) - 1
        gets_job = valid & (rank < n_jobs)
        new_job = pool.order[jnp.minimum(rank, pool.order.shape[0] - 1)]
        target = jnp.where(gets_job, chosen, width)
        return pool._replace(
            lanes=_put(pool.lanes, target, self.start(jobs, new_job, gets_job)),
            job=pool.job.at[target].set(new_job, mode="drop"),
            next_job=pool.next_job + gets_job.sum(dtype=jnp.int32))

    def hand_out(self, pool: _Pool, jobs: Jobs, n_jobs) -> _Pool:
        """The next jobs given to free lanes, at most :func:`hand_out_slots`."""
        width = pool.job.shape[0]
        (chosen,) = jnp.nonzero(pool.job < 0, size=hand_out_slots(width), fill_value=width)
        return self._give_jobs(pool, chosen, jobs, n_jobs)

    def advance(self, pool: _Pool, jobs: Jobs, n_jobs, hand_out: bool) -> _Pool:
        """:data:`STEPS_PER_ITERATION` steps of every lane, then the episode starts and trial
        hand-ins that are due, and new jobs for the lanes handed in when ``hand_out``
        (static)."""
        def step(_, pool: _Pool) -> _Pool:
            busy = ((pool.job >= 0) & jax.vmap(self.trial.running)(pool.lanes)
                    & ~pool.lanes.waiting)
            return pool._replace(lanes=jax.vmap(self.trial.step)(pool.lanes),
                                 useful_steps=pool.useful_steps + busy.sum(dtype=jnp.uint32),
                                 clock=pool.clock + 1)

        # a loop, not the steps written out: a quarter of the code to compile, as fast
        pool = jax.lax.fori_loop(0, STEPS_PER_ITERATION, step, pool)
        pool = jax.lax.cond(pool.lanes.waiting.any(), self._restart_episodes, lambda p: p,
                            pool)
        if self.pooled:
            pool = jax.lax.cond(self._due(pool).any(),
                                lambda p: self._finish_trials(p, jobs, n_jobs, hand_out),
                                lambda p: p, pool)
        return pool

    def done(self, pool: _Pool):
        """Jobs whose trial has been handed in."""
        return pool.next_job - self.busy(pool).sum(dtype=jnp.int32)

    def busy(self, pool: _Pool):
        """Lanes holding a job: a pooled lane until it hands its trial in, otherwise
        until the trial ends (it is handed in after the loop)."""
        if self.pooled:
            return pool.job >= 0
        return (pool.job >= 0) & jax.vmap(self.trial.running)(pool.lanes)

    def begin(self, jobs: Jobs, n_jobs, lanes: int) -> _Pool:
        """A pool of ``lanes`` lanes, each begun on one of the first jobs in ``order``."""
        n_rows = jobs.key.shape[0]
        order = _order(jobs.priority, n_jobs, n_rows)
        job = jnp.where(jnp.arange(lanes) < n_jobs, order[:lanes], -1)
        first = self.start(jobs, job, job >= 0)
        handed_out = jnp.minimum(n_jobs, lanes)
        final = None
        if self.keep_final:
            final = jax.tree_util.tree_map(
                lambda x: jnp.zeros((n_rows,) + x.shape[1:], x.dtype), (first.agent, first.env))
        return _Pool(first, job, handed_out, order,
                     jnp.zeros((n_rows, self.trial.n_episodes), jnp.int32), final,
                     jnp.uint32(0), jnp.int32(0))

    def going(self, pool: _Pool, n_jobs, narrower: int, wait_for=None):
        """Whether a batch goes on: jobs are left, or more lanes are busy than
        ``narrower`` (the next width; 0: none). With ``wait_for`` (traced; the host hands
        out jobs, or lanes it holds, between segments): if above 0, only until that many
        lanes are free to take them (see :func:`hand_out_at`), else while more lanes are
        busy than ``narrower``."""
        if wait_for is not None:
            free = (pool.job < 0).sum(dtype=jnp.int32)
            return jnp.where(wait_for > 0, free < wait_for, self.busy(pool).sum() > narrower)
        return (n_jobs > pool.next_job) | (self.busy(pool).sum() > narrower)

    def run_width(self, pool: _Pool, jobs: Jobs, n_jobs, widths: tuple, index: int,
                  narrower, iterations=None, wait_for=None) -> _Pool:
        """Iterations at ``widths[index]`` while :meth:`going` (towards ``narrower``
        lanes), at most ``iterations``. A narrower batch starts when no jobs are left, and a
        pool of no more jobs than lanes has begun them all: their loops hold no trial
        starts; nor does the widest batch's given ``wait_for`` (jobs are handed out between
        segments): it stops for :meth:`hand_out` instead."""
        hand_out = self.hands_out and index == 0
        going = lambda p: self.going(p, n_jobs, narrower, wait_for)
        if iterations is not None:
            end = pool.clock + iterations * STEPS_PER_ITERATION
            going = lambda p, go=going: go(p) & (p.clock < end)
        return jax.lax.while_loop(
            going, lambda p: self.advance(p, jobs, n_jobs,
                                          hand_out=hand_out and wait_for is None), pool)

    def narrow(self, pool: _Pool, narrower: int) -> _Pool:
        """The busy lanes gathered into a batch of ``narrower`` lanes."""
        (keep,) = jnp.nonzero(pool.job >= 0, size=narrower, fill_value=0)
        job = jnp.where(jnp.arange(narrower) < (pool.job >= 0).sum(), pool.job[keep], -1)
        return pool._replace(lanes=self._idle_unless(_take(pool.lanes, keep), job >= 0),
                             job=job)

    def result(self, pool: _Pool, lane_steps) -> PoolResult:
        if not self.pooled:
            pool = self._hand_in(pool, jnp.arange(pool.job.shape[0]))
        agent, env = pool.final if self.keep_final else (None, None)
        return PoolResult(pool.steps, agent, env, pool.useful_steps,
                          jnp.asarray(lane_steps, jnp.float32))

    def run(self, jobs: Jobs, n_jobs, widths: tuple) -> PoolResult:
        """The whole pool, as one program."""
        pool = self.begin(jobs, n_jobs, widths[0])
        lane_steps = jnp.float32(0)
        for index, width in enumerate(widths):
            before = pool.clock
            pool = self.run_width(pool, jobs, n_jobs, widths, index, (widths + (0,))[index + 1])
            lane_steps += (pool.clock - before).astype(jnp.float32) * width
            if index + 1 < len(widths):
                pool = self.narrow(pool, widths[index + 1])
        return self.result(pool, lane_steps)


def _order(priority, n_jobs, n_rows: int, xp=jnp) -> jax.Array:
    """The rows by decreasing ``priority`` (stable; ``None``: row order), the padding rows
    (from ``n_jobs`` on) last; computed with ``xp`` (``jax.numpy``, or ``numpy`` on the
    host)."""
    rows = xp.arange(n_rows, dtype=xp.int32)
    if priority is None:
        return rows
    rank = xp.where(rows < n_jobs, -xp.asarray(priority, xp.float32), xp.inf)
    return xp.argsort(rank, stable=True).astype(xp.int32)


def _program(n_rows: int, agent_kind: Agent, n_episodes: int, height: int, width: int,
             dynamic: bool, generator: str, max_attempts: int, widths: tuple,
             keep_final: bool) -> _Program:
    # With a lane per row no lane takes a second job: the loops then hold no trial starts
    # (Table 6.1's 100-job chunks: the widest batch compiles in 2.2 against 5.3 s); with
    # one width, no trial is handed in before the end either.
    return _Program(agent_kind, n_episodes, height, width, dynamic, generator, max_attempts,
                    keep_final, pooled=widths != (n_rows,), hands_out=widths[0] < n_rows)


def _run(jobs: Jobs, n_jobs, **static) -> PoolResult:
    return _program(jobs.key.shape[0], **static).run(jobs, n_jobs, static["widths"])


def _begin(jobs: Jobs, n_jobs, **static) -> _Pool:
    return _program(jobs.key.shape[0], **static).begin(jobs, n_jobs, static["widths"][0])


def _segment(pool: _Pool, jobs: Jobs, n_jobs, narrower, wait_for, index: int, **static):
    """At most :data:`REPORT_EVERY` iterations at ``widths[index]`` (more for a narrower
    batch, whose iterations are quicker), until at most ``narrower`` lanes are busy, or,
    if ``wait_for`` is above 0, that many lanes are free to take jobs or held lanes: the
    pool, the jobs done, and which lanes are busy."""
    program = _program(jobs.key.shape[0], **static)
    widths = static["widths"]
    iterations = REPORT_EVERY * max(1, widths[0] // widths[index])
    pool = program.run_width(pool, jobs, n_jobs, widths, index, narrower, iterations,
                             wait_for)
    return pool, program.done(pool), program.busy(pool)


def _hand_out(pool: _Pool, jobs: Jobs, n_jobs, **static) -> _Pool:
    return _program(jobs.key.shape[0], **static).hand_out(pool, jobs, n_jobs)


def _result(pool: _Pool, lane_steps, **static) -> PoolResult:
    return _program(pool.steps.shape[0], **static).result(pool, lane_steps)


_STATIC = ("agent_kind", "n_episodes", "height", "width", "dynamic", "generator",
           "max_attempts", "widths", "keep_final")
_jit = lambda f, *static, donate=(), options=COMPILER_OPTIONS: jax.jit(
    f, static_argnames=_STATIC + static, donate_argnames=donate, compiler_options=options)
_run_jit = _jit(_run)
_run_nested = jax.jit(_run, static_argnames=_STATIC)
"""The pool as called at the top level (compiled with :data:`COMPILER_OPTIONS`), and
inside another function's ``jit`` (whose options it takes)."""
_PIECES = (_jit(_begin, options=ONCE_OPTIONS), _jit(_segment, "index", donate="pool"),
           _jit(_hand_out, donate="pool", options=ONCE_OPTIONS),
           _jit(_result, options=ONCE_OPTIONS))
"""A pool run from the host in pieces (:class:`_Reported`)."""


def _zeros_on_host(shape: jax.ShapeDtypeStruct):
    """Zeros shaped like ``shape``, in NumPy (a key array through its data: the lanes'
    keys, :data:`gridjax.rng.HASH` keys)."""
    if jax.dtypes.issubdtype(shape.dtype, jax.dtypes.prng_key):
        return jax.random.wrap_key_data(np.zeros(shape.shape + (2,), np.uint32),
                                        impl=rng.HASH)
    return np.zeros(shape.shape, shape.dtype)


def _rows_on_host(x, rows):
    """``x[rows]`` computed in NumPy (a key array through its data)."""
    if jax.dtypes.issubdtype(x.dtype, jax.dtypes.prng_key):
        data = np.asarray(jax.random.key_data(x))[rows]
        return jax.random.wrap_key_data(data, impl=jax.random.key_impl(x))
    return np.asarray(x)[rows]


def _set_rows_on_host(x, rows, values):
    """``x`` with ``x[rows] = values``, in NumPy (a key array through its data)."""
    if jax.dtypes.issubdtype(x.dtype, jax.dtypes.prng_key):
        data = np.array(jax.random.key_data(x))
        data[rows] = np.asarray(jax.random.key_data(values))
        return jax.random.wrap_key_data(data, impl=jax.random.key_impl(x))
    x = np.array(x)
    x[rows] = values
    return x


class _Held(NamedTuple):
    """Busy lanes a narrower batch had no room for, held on the host (their rows) until
    lanes of the batch come free: ``job`` int32[k], ``lanes`` leaves [k, ...]."""
    lanes: Lane
    job: np.ndarray


def _narrow_on_host(pool: _Pool, narrower: int, n_episodes: int,
                    remaining) -> tuple[_Pool, _Held | None]:
    """:meth:`_Program.narrow` in NumPy, between two pieces of a :class:`_Reported` pool
    (nothing to compile; as a piece, 0.4-0.5 s each); busy lanes beyond ``narrower``, those
    with the fewest ``remaining`` steps (one per busy lane), are held (else ``None``)."""
    job = np.asarray(pool.job)
    busy = np.flatnonzero(job >= 0)
    held = None
    if busy.size > narrower:
        longest_first = busy[np.argsort(-np.asarray(remaining), kind="stable")]
        busy, rest = np.sort(longest_first[:narrower]), longest_first[narrower:]
        held = _Held(jax.tree_util.tree_map(lambda x: _rows_on_host(x, rest), pool.lanes),
                     job[rest])
    keep = np.pad(busy, (0, narrower - busy.size))
    live = np.arange(narrower) < busy.size
    lanes = jax.tree_util.tree_map(lambda x: _rows_on_host(x, keep), pool.lanes)
    lanes = lanes._replace(episode=np.where(live, lanes.episode, n_episodes),
                           waiting=lanes.waiting & live)
    return (pool._replace(lanes=lanes, job=np.where(live, job[keep], -1).astype(job.dtype)),
            held)


def _resume_on_host(pool: _Pool, held: _Held) -> tuple[_Pool, _Held | None]:
    """Held lanes put back into the pool's free lanes, as many as are free; those left
    (else ``None``)."""
    job = np.array(pool.job)
    free = np.flatnonzero(job < 0)[:held.job.size]
    n = free.size
    job[free] = held.job[:n]
    lanes = jax.tree_util.tree_map(lambda x, rows: _set_rows_on_host(x, free, rows[:n]),
                                   pool.lanes, held.lanes)
    rest = None if n == held.job.size else _Held(
        jax.tree_util.tree_map(lambda rows: rows[n:], held.lanes), held.job[n:])
    return pool._replace(lanes=lanes, job=job), rest


HELD_SHARE = 4
"""A narrower batch holds at most one busy lane in ``HELD_SHARE`` of its width on the
host (see :func:`holds`)."""


def holds(remaining, width: int) -> bool:
    """Whether a batch of ``width`` lanes can take busy lanes with ``remaining`` steps left
    (estimates), more than ``width`` of them, by holding the shortest on the host (at most
    ``width // HELD_SHARE``) until lanes come free: each held lane, the longest first,
    taking the lane that frees first, ends before the longest lane does. A batch then
    narrows as soon as it holds its busy lanes (to a width still to compile, once their
    trials have settled: :data:`SETTLED_EPISODES`), where it would otherwise step at its
    width until their trials end (Table 6.1's γ = 0.1 row: 100 lanes stepped 1.6 s with
    33-40 busy before 32 lanes took them)."""
    left = np.sort(np.asarray(remaining, float))[::-1]
    if left.size <= width:
        return True
    if left.size - width > width // HELD_SHARE:
        return False
    ends = list(left[:width])
    heapq.heapify(ends)
    for steps in left[width:]:
        end = heapq.heappop(ends) + steps
        if end > left[0]:
            return False
        heapq.heappush(ends, end)
    return True


NARROW_COMPILE_SHARE = 0.6
"""A narrower batch's compile, as a share of the pieces a pool compiles first (its widest
batch, and its hand-out or its start): for Table 6.1's Q(λ) on 32×32 on one core, lowering
included, 1.6-1.8 s against 2.6-3.0 s."""


RECENT_EPISODES = 5
"""Episodes whose mean length estimates a lane's next ones (a learning trial's episodes
shorten; a stuck one's last the cap)."""

SETTLED_EPISODES = 10
"""Episodes every busy lane's trial has finished before a batch holds lanes on the host to
narrow to a width it has still to compile (see :func:`holds`): a trial's first episodes
explore a map it does not know, and its estimate then says little. In Table 6.1, of the
182 trials whose first episode was capped, 9 % were stuck for most of their trial (their
median remaining steps 26,600); of those whose 5 episodes before the 10th, 20th or 50th
were all capped, 75 %, 100 % and 100 %. Held on such estimates, the lanes of an 88-slot
chunk's tail made it compile a 32-lane batch it ran for 0.1 s."""


def _plan(remaining, width: int, narrower: tuple, lane_step_s: float,
          compile_s: tuple) -> tuple:
    """The widths of ``narrower`` (widest first) a batch of ``width`` lanes goes on at,
    for the least time, when its busy lanes have ``remaining`` steps left (estimates):
    a batch runs until its busy lanes fit the next width of the plan, each lane-step
    costs ``lane_step_s`` seconds and each width of ``narrower`` costs ``compile_s``
    seconds to compile (0 when compiled). Of plans that take as long, the one of fewest
    widths."""
    left = np.sort(np.asarray(remaining, float))[::-1]
    until = lambda busy: left[busy] if busy < left.size else 0.0  # steps to at most busy
    best, least = (), np.inf
    for count in range(len(narrower) + 1):
        for plan in itertools.combinations(range(len(narrower)), count):
            seconds, start, current = 0.0, 0.0, width
            for i in plan:
                end = until(narrower[i])
                seconds += (end - start) * current * lane_step_s + compile_s[i]
                start, current = end, narrower[i]
            seconds += (until(0) - start) * current * lane_step_s
            if seconds < least:
                best, least = tuple(narrower[i] for i in plan), seconds
    return best


class _Reported:
    """A pool run from the host in segments, reporting progress after each to the
    :class:`reporting` sinks: the compiled loops hold no host callback, so XLA may emit
    them as one kernel (:data:`SMALL_LOOPS_FLAG`) and JAX may keep them in its persistent
    compilation cache.

    The pool's start, widest batch and hand-out (when it has more rows than lanes) are
    compiled ahead of time, for jobs shaped like ``jobs`` (or the first jobs run). While
    jobs are left, free lanes take them between segments (:func:`hand_out_at`). When no
    jobs are left, the busy lanes may go on, gathered on the host, at a narrower width
    that holds them (with a few of the shortest held on the host until lanes come free,
    see :func:`holds`), compiled when first reached: after each segment, the pool takes the
    widths that finish soonest (:func:`_plan`), from what each busy lane's trial has left
    (see :meth:`_remaining`), the seconds a lane-step took in the last segment and the
    seconds a width not compiled would take to compile. A short tail then stays wide, and
    a long one (trials stuck for all their episodes) narrows. ``compile_s`` counts every
    compile's seconds. With ``shared`` (:class:`executables.SharedExecutables`), processes
    running the same program compile each piece once between them."""

    def __init__(self, static: dict, jobs: Jobs = None,
                 shared: executables.SharedExecutables | None = None):
        self.widths, self.n_episodes = static["widths"], static["n_episodes"]
        begin, segment, hand_out, result = (functools.partial(f, **static) for f in _PIECES)
        self.begin, self.hand_out = begin, hand_out
        self.pieces = {piece: f for i in range(len(self.widths)) for piece, f in (
            (("segment", i), functools.partial(segment, index=i)), (("result", i), result))}
        self.shared = shared
        self.compile_s, self._lowering, self._narrow_compile_s = 0.0, None, 0.0
        if jobs is not None:
            self._compile(jobs)

    def _compile(self, jobs: Jobs) -> None:
        """The widest batch and the hand-out, or the start for a pool that hands out no
        jobs (see :meth:`_begun`), compiled (or loaded from ``shared``: of the pieces
        another process has claimed, this one compiles none, and waits for them only once
        it has compiled those it claimed)."""
        started = time.perf_counter()
        self._traced_begin = self.begin.func.trace(jobs, jnp.int32(0), **self.begin.keywords)
        self._lowering = (self._traced_begin.out_info, jobs)
        self._hands_out = self.widths[0] < jobs.key.shape[0]
        # the widest batch first, each claimed as the last is done: two processes
        # beginning together split the widest batch from the rest
        eager = [("segment", 0), ("hand_out", 0) if self._hands_out else ("begin", 0)]
        compile_s, claimed_elsewhere = 0.0, []
        for piece in eager:
            if self.shared is None or self.shared.claim(piece):
                compile_s += self._obtain(piece, claimed=True)
            else:
                claimed_elsewhere.append(piece)
        for piece in claimed_elsewhere:
            compile_s += self._obtain(piece, claimed=False)
        self.compile_s += time.perf_counter() - started
        self._narrow_compile_s = NARROW_COMPILE_SHARE * compile_s

    def _obtain(self, piece: tuple, claimed: bool) -> float:
        """``piece`` compiled here if ``claimed`` (then saved to ``shared``, unless JAX's
        persistent cache gave it: :func:`executables.compile_to_share`), else loaded
        from ``shared`` once the process that claimed it has saved it (compiled here if it
        gave up), and kept; returns the seconds its compile took where it was compiled."""
        loaded = None if claimed else self.shared.load(piece)
        if loaded is not None:
            compiled, seconds = loaded
        else:
            started = time.perf_counter()
            try:
                compiled, sharable = executables.compile_to_share(self._lower(piece))
            except BaseException:
                if self.shared is not None:
                    self.shared.give_up(piece)
                raise
            seconds = time.perf_counter() - started
            if self.shared is not None:  # one the persistent cache gave: the others too
                if sharable:
                    self.shared.save(piece, compiled, seconds)
                else:
                    self.shared.give_up(piece)
        if piece[0] == "begin":
            self.begin = compiled
        elif piece[0] == "hand_out":
            self.hand_out = compiled
        else:
            self.pieces[piece] = compiled
        return seconds

    def _lower(self, piece: tuple):
        """``piece`` lowered: the start, the hand-out, or a segment or the result at
        ``widths[index]``, for the pool gathered to that width."""
        pool, jobs = self._lowering
        name, index = piece
        if name == "begin":
            return self._traced_begin.lower()
        if name == "hand_out":
            return self.hand_out.func.lower(pool, jobs, jnp.int32(0), **self.hand_out.keywords)
        if index:  # as gathered on the host
            lanes, job = jax.tree_util.tree_map(
                lambda x: jax.ShapeDtypeStruct((self.widths[index],) + x.shape[1:], x.dtype),
                (pool.lanes, pool.job))
            pool = pool._replace(lanes=lanes, job=job)
        f = self.pieces[piece]
        args = ((pool, jobs, jnp.int32(0), jnp.int32(0), jnp.int32(0)) if name == "segment"
                else (pool, jnp.float32(0)))
        return f.func.lower(*args, **f.keywords)

    def _compiled(self, piece: tuple) -> bool:
        return not isinstance(self.pieces[piece], functools.partial)

    def _loadable(self, piece: tuple) -> bool:
        """Whether ``piece`` is compiled, here or in ``shared``."""
        return self._compiled(piece) or (self.shared is not None and self.shared.has(piece))

    def _piece(self, name: str, index: int):
        """A segment or the result at ``widths[index]``, compiled now (or loaded) if it
        has not been (a segment's compile seconds become the estimate for the next
        width)."""
        piece = (name, index)
        if not self._compiled(piece):
            started = time.perf_counter()
            seconds = self._obtain(piece, self.shared is None or self.shared.claim(piece))
            self.compile_s += time.perf_counter() - started
            if name == "segment":
                self._narrow_compile_s = seconds
        return self.pieces[piece]

    def _remaining(self, pool: _Pool, busy) -> np.ndarray:
        """Steps each busy lane's trial has left, estimated: for the current episode, the
        mean of its last :data:`RECENT_EPISODES` episodes or its steps so far if more, and
        that mean for each episode after it (at least one step each). A long current
        episode of a trial that has learnt is its own: counted for every episode left, it
        made Table 6.1's 88-slot chunks take the tails of learnt trials for stuck ones."""
        episode = np.asarray(pool.lanes.episode)[busy]
        steps = np.asarray(pool.lanes.steps)[busy]
        column = np.arange(steps.shape[1])
        recent = (column < episode[:, None]) & (column >= episode[:, None] - RECENT_EPISODES)
        mean = np.maximum((steps * recent).sum(1) / np.maximum(recent.sum(1), 1), 1)
        current = np.asarray(pool.lanes.env.time)[busy]
        return np.maximum(mean, current) + (self.n_episodes - episode - 1) * mean

    def _begun(self, jobs: Jobs, n_jobs: int) -> _Pool:
        """The pool begun on its first jobs: by its start, or, in a pool that hands out
        jobs, by hand-outs to lanes all free (one piece fewer to compile: Table 6.1's
        start, 0.4 s, against 3-12 ms for the hand-outs)."""
        if not self._hands_out:
            return self.begin(jobs, jnp.int32(n_jobs))
        shapes, _ = self._lowering
        width = self.widths[0]
        # idle lanes (their trials over), with the first job's parameters: they are checked
        first = lambda tree: jax.tree_util.tree_map(
            lambda x: _rows_on_host(x, np.zeros(width, int)), tree)
        pool = jax.tree_util.tree_map(_zeros_on_host, shapes._replace(
            lanes=shapes.lanes._replace(agent_params=None, env_params=None)))
        pool = pool._replace(
            lanes=pool.lanes._replace(episode=np.full(width, self.n_episodes, np.int32),
                                      agent_params=first(jobs.agent_params),
                                      env_params=first(jobs.env_params)),
            job=np.full(width, -1, np.int32),
            order=_order(jobs.priority, n_jobs, jobs.key.shape[0], xp=np))
        for _ in range(-(-min(n_jobs, width) // hand_out_slots(width))):
            pool = self.hand_out(pool, jobs, jnp.int32(n_jobs))
        return pool

    def __call__(self, jobs: Jobs, n_jobs) -> PoolResult:
        check_range("n_jobs", n_jobs, 0, jobs.key.shape[0], integer=True)
        if self._lowering is None:
            self._compile(jobs)
        n_jobs, total = jnp.asarray(n_jobs, jnp.int32), int(n_jobs)
        pool = self._begun(jobs, total)
        lane_steps, index, lane_step_s, reported, held = 0.0, 0, 0.0, 0, None
        wait_for = int(total > self.widths[0])  # jobs left
        narrower = (self.widths + (0,))[1]  # while jobs are left
        while True:
            segment, clock = self._piece("segment", index), int(pool.clock)
            started = time.perf_counter()
            pool, done, busy = segment(pool, jobs, n_jobs, jnp.int32(narrower),
                                       jnp.int32(wait_for))
            ran = int(pool.clock) - clock
            lane_steps += ran * self.widths[index]
            if ran:
                lane_step_s = (time.perf_counter() - started) / (ran * self.widths[index])
            busy, done = np.asarray(busy), int(done) - (0 if held is None else held.job.size)
            # segments that stop for a hand-out are shorter: report as often as before
            if not busy.any() or clock + ran - reported >= REPORT_EVERY * STEPS_PER_ITERATION:
                _report(done, pool.useful_steps)
                reported = clock + ran
            if not busy.any() and held is None:
                return self._piece("result", index)(pool, jnp.float32(lane_steps))
            if int(pool.next_job) < total:
                if not busy.all():
                    pool = self.hand_out(pool, jobs, n_jobs)
                left = total - int(pool.next_job)
                wait_for = left and min(left, hand_out_at(done, int(pool.clock), lane_step_s,
                                                          hand_out_slots(self.widths[0])))
                continue
            wait_for = 0
            if held is not None:
                pool, held = _resume_on_host(pool, held)
                if held is not None:
                    wait_for = 1
                    continue
                busy = np.asarray(pool.job) >= 0
            if not lane_step_s:  # a pool begun on its jobs, at most narrower busy: time one
                narrower = 0
                continue
            candidates = range(index + 1, len(self.widths))
            remaining = self._remaining(pool, busy)
            plan = _plan(remaining, self.widths[index],
                         tuple(self.widths[i] for i in candidates), lane_step_s,
                         tuple(0.0 if self._loadable(("segment", i)) else self._narrow_compile_s
                               for i in candidates))
            n_busy = int(busy.sum())
            settled = (np.asarray(pool.lanes.episode)[busy] >= SETTLED_EPISODES).all()
            holding = [width for width in plan if n_busy <= width or holds(remaining, width)
                       and (settled or self._loadable(("segment", self.widths.index(width))))]
            if holding:
                index = self.widths.index(holding[-1])
                pool, held = _narrow_on_host(pool, self.widths[index], self.n_episodes,
                                             remaining)
                wait_for = int(held is not None)
                n_busy = min(n_busy, self.widths[index])
            nxt = next((width for width in plan if width < self.widths[index]), 0)
            # stop where the next width may hold the busy lanes, else at the next trial's
            # end, to look again
            narrower = max(nxt, min(nxt + nxt // HELD_SHARE, n_busy - 1))


NARROWING = 4
"""How much narrower each width of a pool's tail is than the next wider one."""


def lane_widths(lanes: int, n_rows: int, narrowest: int | None = None) -> tuple:
    """The batch widths a pool may run at: ``lanes`` (at most one per job), then, if
    ``narrowest`` is smaller, ``narrowest`` times powers of :data:`NARROWING` below it,
    widest first, for the tail: a batch may go on at a narrower width once its busy lanes
    fit it (when, see :class:`_Reported`). Trials stuck for all their episodes (1.5 M
    steps each) are often tens in a chunk, and each steps as often as its batch does:
    Table 6.1's γ = 0.1 row, chunks of 100 jobs with 27 stuck trials on one core: 10.3 s
    at widths 100, 25, 8; 4.7 s at 100, 50, 8. Each width is a loop to compile (1-1.4 s
    for Q(λ) on 32×32)."""
    widths = [max(1, min(lanes, n_rows))]
    narrowest = widths[0] if narrowest is None else max(1, min(narrowest, widths[0]))
    tail = narrowest
    while tail < widths[0]:
        tail *= NARROWING
    while tail > narrowest:
        tail //= NARROWING
        widths.append(tail)
    return tuple(widths)


def _static(agent: Agent, n_episodes: int, height: int, width: int, n_rows: int, *,
            dynamic: bool = True, generator: str = "blob",
            max_attempts: int = maps.DEFAULT_MAX_ATTEMPTS, lanes: int = DEFAULT_LANES,
            narrowest: int | None = None, keep_final: bool = False) -> dict:
    kind = Agent(agent.name, agent.variant, None, agent.options, agent.capacities)
    return dict(agent_kind=kind, n_episodes=n_episodes, height=height, width=width,
                dynamic=dynamic, generator=generator, max_attempts=max_attempts,
                widths=lane_widths(lanes, n_rows, narrowest), keep_final=keep_final)


def run_pool(jobs: Jobs, agent: Agent, n_episodes: int, height: int, width: int, *,
             n_jobs=None, report: bool = False, **options) -> PoolResult:
    """Run the first ``n_jobs`` (traced; all by default) of ``jobs`` for ``n_episodes``
    each, on ``lanes`` lanes, narrowing to ``narrowest`` lanes for the tail (see
    :func:`lane_widths`). ``agent`` gives the kind, options and trace sizes; each job
    carries its own parameters. Compiled once per agent kind, shapes and ``options``
    (``dynamic``, ``generator``, ``max_attempts``, ``lanes``, ``narrowest``,
    ``keep_final``); rows of ``jobs`` beyond ``n_jobs`` are padding. ``report``: progress
    goes to the :class:`reporting` sinks (the pool then runs from the host in segments, so
    not inside another function's ``jit``)."""
    n_rows = jobs.key.shape[0]
    check_range("n_jobs", n_jobs, 0, n_rows, integer=True)  # a row each
    n_jobs = jnp.asarray(n_rows if n_jobs is None else n_jobs, jnp.int32)
    static = _static(agent, n_episodes, height, width, n_rows, **options)
    if isinstance(jobs.key, jax.core.Tracer):
        if report:
            raise ValueError("report: a pool inside a jit cannot report progress; "
                             "use report=False")
        return _run_nested(jobs, n_jobs, **static)
    return _Reported(static)(jobs, n_jobs) if report else _run_jit(jobs, n_jobs, **static)


def compile_pool(jobs: Jobs, agent: Agent, n_episodes: int, height: int, width: int, *,
                 report: bool = False, shared: executables.SharedExecutables | None = None,
                 **options):
    """:func:`run_pool` compiled ahead of time for jobs shaped like ``jobs``: returns
    ``(run, seconds)``, ``run(jobs, n_jobs)`` giving a :class:`PoolResult`. A reported
    pool is compiled in pieces, its narrower batches when a run first reaches them
    (``run.compile_s`` counts all; see :class:`_Reported`), shared with other processes
    through ``shared`` (for one program, these options and jobs of these shapes)."""
    start = time.perf_counter()
    static = _static(agent, n_episodes, height, width, jobs.key.shape[0], **options)
    if report:
        run = _Reported(static, jobs, shared)
    else:
        compiled = _run_jit.lower(jobs, jnp.int32(0), **static).compile()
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
               lanes: int = DEFAULT_LANES) -> TrialResult:
    """Run ``n_episodes`` episodes of ``agent`` on each map, one trial per key: the A.3
    scripts' loop of StartTrial, StepEnv, StepAgent and the goal and cap tests (a dynamic
    trial when ``env_params.dynamic_period`` > 0). ``keys``: [n]; ``grids``: [n, H, W], or
    one map [H, W] for all. Each trial gives what it would give alone, whatever the batch.
    Concrete maps are checked first (see :func:`maps.check_playable`)."""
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
