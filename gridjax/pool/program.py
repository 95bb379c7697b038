"""A pool's compiled program (DESIGN §3): lanes that each run one trial at a time, begun on
jobs, stepped in iterations, their episodes restarted and their trials handed in; and the
pieces that the host runs it in (:mod:`gridjax.pool.runner`).

Each lane runs one trial at a time; a lane whose trial ends hands its steps in and takes
the next job, those expected to last longest first. Episode and trial starts, the rare
work, run only for the few lanes that need them. A trial's result depends only on its job
(key, map, parameters), never on the lane that ran it, the lane count or the pool's size.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from gridjax.agents import Agent
from gridjax.env import EnvParams
from gridjax.pool.compiler import COMPILER_OPTIONS, ONCE_OPTIONS, BackendJit
from gridjax.trial import Lane, Trial

__all__ = ["Jobs", "LANES_PER_HAND_OUT_SLOT", "PoolResult", "REPORT_EVERY",
           "STEPS_PER_ITERATION", "TRIAL_SLOTS",
           "PIECES", "hand_out_slots", "job_order", "restart_slots",
           "run_jit", "run_nested"]

STEPS_PER_ITERATION = 4
"""Steps every lane takes in one pool iteration, before the episode starts and trial
hand-ins that came due: they cost more than a step, and a lane whose episode ended in an
iteration's first steps waits out the rest (an episode lasts tens of steps). RESULTS.md
item 44."""
REPORT_EVERY = 1024
"""Iterations of a pool's widest batch between two progress reports."""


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
    """Lanes a batch starts a new episode for at once: about a third of the episodes that
    end in an iteration's steps when an episode lasts a third of ``height + width`` steps
    (as a learnt one does, about the shortest path). An iteration starts batches of them
    until no lane waits, so most iterations start one batch; the lanes and their results
    are the same whatever the width. RESULTS.md items 48 and 86."""
    return min(lanes, -(-(4 + 3 * STEPS_PER_ITERATION * lanes // (height + width)) // 3))


TRIAL_SLOTS = 1
"""Lanes that may hand in a trial in one iteration (and, in a pool run as one program, take
a new job): one, as a trial lasts thousands of steps, and each slot of a trial start is a
scatter of every leaf of a lane for the loop to compile. RESULTS.md item 49."""

LANES_PER_HAND_OUT_SLOT = 4
"""A pool run in segments (:class:`gridjax.pool.runner.Segmented`) hands out jobs between
them, not in its loop: its widest batch stops once enough lanes are free
(:func:`gridjax.pool.planning.hand_out_at`), and those lanes, at most one in
``LANES_PER_HAND_OUT_SLOT``, take their jobs in a piece of their own, compiled at LLVM
level 0. The widest batch then compiles like a narrower one, and runs as fast. RESULTS.md
item 50."""


def hand_out_slots(lanes: int) -> int:
    """Free lanes a pool of ``lanes`` lanes hands jobs to at once, at most (see
    :data:`LANES_PER_HAND_OUT_SLOT`)."""
    return max(1, lanes // LANES_PER_HAND_OUT_SLOT)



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
        """The waiting lanes' next episodes, :func:`restart_slots` lanes at a time."""
        env = self.trial.env
        slots = restart_slots(pool.job.shape[0], env.height, env.width)
        return jax.lax.while_loop(lambda p: p.lanes.waiting.any(),
                                  lambda p: self._restart_batch(p, slots), pool)

    def _restart_batch(self, pool: _Pool, slots: int) -> _Pool:
        lanes = pool.job.shape[0]
        (chosen,) = jnp.nonzero(pool.lanes.waiting, size=slots, fill_value=lanes)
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
        pool = self._restart_episodes(pool)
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
        order = job_order(jobs.priority, n_jobs, n_rows)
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
        lanes are free to take them (see :func:`gridjax.pool.planning.hand_out_at`), else
        while more lanes are busy than ``narrower``."""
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


def job_order(priority, n_jobs, n_rows: int, xp=jnp) -> jax.Array:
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
    # With a lane per row no lane takes a second job: the loops then hold no trial starts,
    # and compile in less than half the time (RESULTS.md item 58); with one width, no trial
    # is handed in before the end either.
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
_jit = lambda f, *static, donate=(), options=COMPILER_OPTIONS: BackendJit(
    f, options, static_argnames=_STATIC + static, donate_argnames=donate)
run_jit = _jit(_run)
run_nested = jax.jit(_run, static_argnames=_STATIC)
"""The pool as called at the top level (compiled with :data:`COMPILER_OPTIONS` on the
CPU), and inside another function's ``jit`` (whose options it takes)."""
PIECES = (_jit(_begin, options=ONCE_OPTIONS), _jit(_segment, "index", donate="pool"),
           _jit(_hand_out, donate="pool", options=ONCE_OPTIONS),
           _jit(_result, options=ONCE_OPTIONS))
"""A pool run from the host in pieces (:class:`gridjax.pool.runner.Segmented`)."""
