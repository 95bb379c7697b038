"""How a pool run from the host (:mod:`gridjax.pool.runner`) spends its lanes, decided in
NumPy between segments from what each busy lane's trial has left: when free lanes take new
jobs, which narrower widths the tail goes on at, and which busy lanes wait on the host."""

from __future__ import annotations

import heapq
import itertools

import numpy as np

__all__ = ["HAND_OUT_SECONDS", "HELD_SHARE", "NARROWING", "NARROW_COMPILE_SHARE",
           "RECENT_EPISODES", "SETTLED_EPISODES", "hand_out_at", "holds", "lane_widths",
           "plan", "remaining_steps"]

HAND_OUT_SECONDS = 0.003
"""A hand-out's cost in seconds, the piece and the segment's return. RESULTS.md item 51."""


def hand_out_at(ended: int, steps: int, lane_step_s: float, slots: int) -> int:
    """Free lanes the widest batch waits for before a hand-out, for the least time per job:
    waiting for k lanes idles about k²/2r lane-steps (r: trials ending per step, ``ended``
    over ``steps`` so far), against one hand-out (:data:`HAND_OUT_SECONDS`), so
    k = √(2·r·HAND_OUT_SECONDS / lane_step_s), within 1 and ``slots``: a few of a wide
    batch for trials of thousands of steps, every slot for trials of tens of steps."""
    if not (ended and steps and lane_step_s):
        return 1
    best = np.sqrt(2 * ended / steps * HAND_OUT_SECONDS / lane_step_s)
    return int(np.clip(np.round(best), 1, slots))


NARROWING = 4
"""How much narrower each width of a pool's tail is than the next wider one."""


def lane_widths(lanes: int, n_rows: int, narrowest: int | None = None) -> tuple:
    """The batch widths a pool may run at: ``lanes`` (at most one per job), then, if
    ``narrowest`` is smaller, ``narrowest`` times powers of :data:`NARROWING` below it,
    widest first, for the tail: a batch may go on at a narrower width once its busy lanes
    fit it (when: :func:`plan`). Trials stuck for all their episodes are often tens in a
    chunk, and each steps as often as its batch does; but each width is a loop to compile.
    RESULTS.md item 55."""
    widths = [max(1, min(lanes, n_rows))]
    narrowest = widths[0] if narrowest is None else max(1, min(narrowest, widths[0]))
    tail = narrowest
    while tail < widths[0]:
        tail *= NARROWING
    while tail > narrowest:
        tail //= NARROWING
        widths.append(tail)
    return tuple(widths)


RECENT_EPISODES = 5
"""Episodes whose mean length estimates a lane's next ones (a learning trial's episodes
shorten; a stuck one's last the cap)."""


def remaining_steps(lanes, busy, n_episodes: int) -> np.ndarray:
    """Steps each ``busy`` lane's trial has left, estimated from ``lanes`` (a pool's, on the
    host): for the current episode, the mean of its last :data:`RECENT_EPISODES` episodes
    or its steps so far if more, and that mean for each episode after it (at least one step
    each). A long current episode of a trial that has learnt is its own: counted for every
    episode left, it would make the tails of learnt trials look like stuck ones."""
    episode = np.asarray(lanes.episode)[busy]
    steps = np.asarray(lanes.steps)[busy]
    column = np.arange(steps.shape[1])
    recent = (column < episode[:, None]) & (column >= episode[:, None] - RECENT_EPISODES)
    mean = np.maximum((steps * recent).sum(1) / np.maximum(recent.sum(1), 1), 1)
    current = np.asarray(lanes.env.time)[busy]
    return np.maximum(mean, current) + (n_episodes - episode - 1) * mean


NARROW_COMPILE_SHARE = 0.6
"""A narrower batch's compile, as a share of the pieces a pool compiles first (its widest
batch, and its hand-out or its start): the estimate :func:`plan` weighs a width not yet
compiled by. RESULTS.md item 53."""


def plan(remaining, width: int, narrower: tuple, lane_step_s: float,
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
        for chosen in itertools.combinations(range(len(narrower)), count):
            seconds, start, current = 0.0, 0.0, width
            for i in chosen:
                end = until(narrower[i])
                seconds += (end - start) * current * lane_step_s + compile_s[i]
                start, current = end, narrower[i]
            seconds += (until(0) - start) * current * lane_step_s
            if seconds < least:
                best, least = tuple(narrower[i] for i in chosen), seconds
    return best


HELD_SHARE = 4
"""A narrower batch holds at most one busy lane in ``HELD_SHARE`` of its width on the
host (see :func:`holds`)."""

SETTLED_EPISODES = 10
"""Episodes every busy lane's trial has finished before a batch holds lanes on the host to
narrow to a width it has still to compile (see :func:`holds`): a trial's first episodes
explore a map it does not know, and its estimate then says little. RESULTS.md item 54."""


def holds(remaining, width: int) -> bool:
    """Whether a batch of ``width`` lanes can take busy lanes with ``remaining`` steps left
    (estimates), more than ``width`` of them, by holding the shortest on the host (at most
    ``width // HELD_SHARE``) until lanes come free: each held lane, the longest first,
    taking the lane that frees first, ends before the longest lane does. A batch then
    narrows as soon as it holds its busy lanes (to a width still to compile, once their
    trials have settled: :data:`SETTLED_EPISODES`), where it would otherwise step at its
    width until their trials end. RESULTS.md item 52."""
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
