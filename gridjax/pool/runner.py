"""A pool run from the host in segments (:class:`Segmented`): between two compiled
segments the host reports progress, hands jobs to free lanes and, once no jobs are left,
narrows the batch to the widths :mod:`gridjax.pool.planning` chooses, holding the few busy
lanes a narrower batch has no room for. The compiled loops hold no host callback, so XLA
may emit them as one kernel (:data:`gridjax.pool.compiler.SMALL_LOOPS_FLAG`) and JAX may
keep them in its persistent compilation cache."""

from __future__ import annotations

import functools
import math
import time
from typing import Callable, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from gridjax import rng
from gridjax.pool import executables, planning, program
from gridjax.pool.program import Jobs, PoolResult, _Pool
from gridjax.trial import Lane
from gridjax.validation import check_range

__all__ = ["Segmented", "reporting"]

_progress_sink: list[Callable] = []

def _report(done, useful_steps):
    for sink in _progress_sink:
        sink(int(done), int(useful_steps))


class reporting:
    """``with pool.reporting(fn):`` calls ``fn(trials_done, agent_steps)`` during the pools
    run meanwhile with ``report=True``, every :data:`program.REPORT_EVERY` iterations."""

    def __init__(self, sink: Callable):
        self.sink = sink

    def __enter__(self):
        _progress_sink.append(self.sink)
        return self

    def __exit__(self, *exc):
        _progress_sink.remove(self.sink)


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
    """:meth:`~gridjax.pool.program._Program.narrow` in NumPy, between two pieces of a
    :class:`Segmented` pool (nothing to compile, where a piece would be one for each width:
    RESULTS.md item 56); busy lanes beyond ``narrower``, those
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


class Segmented:
    """A pool run from the host in segments, reporting progress after each to the
    :class:`reporting` sinks.

    The pool's start, widest batch and hand-out (when it has more rows than lanes) are
    compiled ahead of time, for jobs shaped like ``jobs`` (or the first jobs run). While
    jobs are left, free lanes take them between segments (:func:`planning.hand_out_at`).
    When no jobs are left, the busy lanes may go on, gathered on the host, at a narrower
    width that holds them (with a few of the shortest held on the host until lanes come
    free, see :func:`planning.holds`), compiled when first reached: after each segment,
    the pool takes the widths that finish soonest (:func:`planning.plan`), from what each
    busy lane's trial has left (:func:`planning.remaining_steps`), the seconds a lane-step
    took in the last segment and the seconds a width not compiled would take to compile.
    A short tail then stays wide, and a long one (trials stuck for all their episodes)
    narrows. ``compile_s`` counts every compile's seconds. With ``shared``
    (:class:`executables.SharedExecutables`), processes running the same program compile
    each piece once between them."""

    lead: tuple = ()
    """The axes before a pool's lane axis (and a job's row axis, a count's none): a device
    axis in :class:`gridjax.pool.devices.SegmentedOnDevices`, one pool a device, which the
    loop runs in step, deciding on the host for each pool on its part (:meth:`_apart`)."""

    def __init__(self, static: dict, jobs: Jobs = None,
                 shared: executables.SharedExecutables | None = None,
                 pieces: tuple = program.PIECES):
        self.widths, self.n_episodes = static["widths"], static["n_episodes"]
        begin, segment, hand_out, result = (functools.partial(f, **static) for f in pieces)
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
        self._traced_begin = self.begin.func.trace(jobs, self._counts(), **self.begin.keywords)
        self._lowering = (self._traced_begin.out_info, jobs)
        self._hands_out = self.widths[0] < jobs.key.shape[len(self.lead)]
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
        self._narrow_compile_s = planning.NARROW_COMPILE_SHARE * compile_s

    def _obtain(self, piece: tuple, claimed: bool) -> float:
        """``piece`` loaded as an earlier run kept it in ``shared``, else compiled here if
        ``claimed`` (then saved to ``shared``, unless JAX's persistent cache gave it:
        :func:`executables.compile_to_share`; where ``shared`` keeps executables, it is
        compiled without that cache), else loaded from ``shared`` once the process that
        claimed it has saved it (compiled here if it gave up), and kept; returns the
        seconds its compile took where it was compiled."""
        loaded = None if self.shared is None else self.shared.kept_piece(piece)
        if loaded is None and not claimed:
            loaded = self.shared.load(piece)
        if loaded is not None:
            compiled, seconds = loaded
        else:
            started = time.perf_counter()
            fresh = self.shared is not None and self.shared.kept is not None
            try:
                compiled, sharable = executables.compile_to_share(self._lower(piece), fresh)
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
            return self.hand_out.func.lower(pool, jobs, self._counts(), **self.hand_out.keywords)
        if index:  # as gathered on the host
            lead = len(self.lead)
            lanes, job = jax.tree_util.tree_map(
                lambda x: jax.ShapeDtypeStruct(
                    self.lead + (self.widths[index],) + x.shape[lead + 1:], x.dtype),
                (pool.lanes, pool.job))
            pool = pool._replace(lanes=lanes, job=job)
        f = self.pieces[piece]
        args = ((pool, jobs, self._counts(), self._counts(), self._counts())
                if name == "segment" else (pool, self._counts(jnp.float32)))
        return f.func.lower(*args, **f.keywords)

    def _counts(self, dtype=jnp.int32):
        """A count the pieces take (jobs, lanes, lane-steps), zero, for each of
        :attr:`lead`."""
        return jnp.zeros(self.lead, dtype)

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

    def _prepared(self, jobs: Jobs, n_jobs: int) -> tuple:
        """``jobs`` as the pieces take them (the pieces compiled for them first, if they
        have not been), how many each pool runs (int32, shaped :attr:`lead`), and what
        makes the result piece's result the pool's: here one pool, on ``jobs``."""
        if self._lowering is None:
            self._compile(jobs)
        return jobs, np.int32(n_jobs), lambda result: result

    def _apart(self, tree) -> list:
        """Each pool's part of ``tree`` (leaves with :attr:`lead` first): here the one."""
        return [tree]

    def _joined(self, trees: list):
        """The pools' parts (:meth:`_apart`) as one tree again."""
        return trees[0]

    def _begun(self, jobs: Jobs, n_jobs: np.ndarray) -> _Pool:
        """The pools begun on their first ``n_jobs`` jobs: by the start, or, in a pool that
        hands out jobs, by hand-outs to lanes all free: one piece fewer to compile, where
        the start's compile costs far more than the hand-outs' run (RESULTS.md item 57)."""
        if not self._hands_out:
            return self.begin(jobs, jnp.asarray(n_jobs))
        shapes, _ = self._lowering
        width, lead = self.widths[0], len(self.lead)
        # idle lanes (their trials over), with the first job's parameters: they are checked
        first = lambda tree: jax.tree_util.tree_map(
            lambda x: _rows_on_host(x, (slice(None),) * lead + (np.zeros(width, int),)), tree)
        pool = jax.tree_util.tree_map(_zeros_on_host, shapes._replace(
            lanes=shapes.lanes._replace(agent_params=None, env_params=None)))
        orders = [program.job_order(priority, n, jobs.key.shape[lead], xp=np)
                  for priority, n in zip(self._apart(jobs.priority), self._apart(n_jobs))]
        pool = pool._replace(
            lanes=pool.lanes._replace(
                episode=np.full(self.lead + (width,), self.n_episodes, np.int32),
                agent_params=first(jobs.agent_params), env_params=first(jobs.env_params)),
            job=np.full(self.lead + (width,), -1, np.int32), order=self._joined(orders))
        for _ in range(-(-min(int(n_jobs.max()), width) // program.hand_out_slots(width))):
            pool = self.hand_out(pool, jobs, jnp.asarray(n_jobs))
        return pool

    def _narrowed(self, pool: _Pool, busy, held: list, index: int, lane_step_s: float):
        """The pools at the widest of the widths that each pool with ``busy`` lanes plans
        (:func:`planning.plan`) and can hold its busy lanes at, each holding in ``held``
        those it has no room for (else as they were), the index of that width, and the
        number of busy lanes each stops at next."""
        candidates = range(index + 1, len(self.widths))
        compile_s = tuple(0.0 if self._loadable(("segment", i)) else self._narrow_compile_s
                          for i in candidates)
        plans, choices = [], []
        for lanes, mine in zip(self._apart(pool.lanes), self._apart(busy)):
            remaining = planning.remaining_steps(lanes, mine, self.n_episodes)
            plan = planning.plan(remaining, self.widths[index],
                                 tuple(self.widths[i] for i in candidates), lane_step_s,
                                 compile_s)
            plans.append((remaining, plan))
            if not mine.any():
                continue
            settled = (np.asarray(lanes.episode)[mine] >= planning.SETTLED_EPISODES).all()
            holding = [width for width in plan
                       if mine.sum() <= width or planning.holds(remaining, width)
                       and (settled or self._loadable(("segment", self.widths.index(width))))]
            choices.append(self.widths.index(holding[-1]) if holding else index)
        new = min(choices, default=index)
        if new > index:
            pools = self._apart(pool)
            for i, (remaining, _) in enumerate(plans):
                pools[i], held[i] = _narrow_on_host(pools[i], self.widths[new],
                                                    self.n_episodes, remaining)
            pool = self._joined(pools)
        narrower = []
        for mine, (_, plan) in zip(self._apart(busy), plans):
            n_busy = min(int(mine.sum()), self.widths[new])
            nxt = next((width for width in plan if width < self.widths[new]), 0)
            # stop where the next width may hold the busy lanes, else at the next trial's
            # end, to look again
            narrower.append(n_busy and max(nxt, min(nxt + nxt // planning.HELD_SHARE,
                                                    n_busy - 1)))
        return pool, new, np.reshape(narrower, self.lead).astype(np.int32)

    def __call__(self, jobs: Jobs, n_jobs) -> PoolResult:
        check_range("n_jobs", n_jobs, 0, jobs.key.shape[0], integer=True)
        jobs, n_local, finished = self._prepared(jobs, int(n_jobs))
        counts, pool = jnp.asarray(n_local), self._begun(jobs, n_local)
        lane_steps, index, lane_step_s, reported = np.zeros(self.lead), 0, 0.0, 0
        held = [None] * math.prod(self.lead)  # each pool's lanes held on the host
        holds = lambda: np.reshape([h is not None for h in held], self.lead).astype(np.int32)
        wait_for = (n_local > self.widths[0]).astype(np.int32)  # jobs left
        narrower = np.full(self.lead, (self.widths + (0,))[1], np.int32)  # while jobs are left
        slots = program.hand_out_slots(self.widths[0])
        hand_out_at = np.vectorize(lambda left, ended, clock, lane_step_s: left and min(
            left, planning.hand_out_at(int(ended), int(clock), lane_step_s, slots)), [np.int32])
        while True:
            segment, clock = self._piece("segment", index), np.asarray(pool.clock)
            started = time.perf_counter()
            pool, ended, busy = segment(pool, jobs, counts, jnp.asarray(narrower),
                                        jnp.asarray(wait_for))
            ran = np.asarray(pool.clock) - clock
            lane_steps += ran * self.widths[index]
            if ran.any():
                lane_step_s = (time.perf_counter() - started) / (ran.max() * self.widths[index])
            busy, ended = np.asarray(busy), np.asarray(ended)
            done = int(ended.sum()) - sum(h.job.size for h in held if h is not None)
            # segments that stop for a hand-out are shorter: report as often as before
            steps_between_reports = program.REPORT_EVERY * program.STEPS_PER_ITERATION
            if not busy.any() or (clock + ran).max() - reported >= steps_between_reports:
                _report(done, np.asarray(pool.useful_steps).sum())
                reported = (clock + ran).max()
            if not busy.any() and not holds().any():
                return finished(self._piece("result", index)(
                    pool, jnp.asarray(lane_steps, jnp.float32)))
            left = n_local - np.asarray(pool.next_job)
            if left.any():
                if not busy[left > 0].all():  # a pool with jobs left has free lanes
                    pool = self.hand_out(pool, jobs, counts)
                    left = n_local - np.asarray(pool.next_job)
                wait_for = hand_out_at(left, ended, np.asarray(pool.clock), lane_step_s)
                continue
            wait_for = holds()
            if wait_for.any():
                pools = self._apart(pool)
                for i, lanes in enumerate(held):
                    if lanes is not None:
                        pools[i], held[i] = _resume_on_host(pools[i], lanes)
                pool, wait_for = self._joined(pools), holds()
                if wait_for.any():
                    continue
                busy = np.asarray(pool.job) >= 0
            if not lane_step_s:  # pools begun on their jobs, at most narrower busy: time one
                narrower = np.zeros(self.lead, np.int32)
                continue
            pool, index, narrower = self._narrowed(pool, busy, held, index, lane_step_s)
            wait_for = holds()
