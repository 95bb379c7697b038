"""The order a sweep's chunks run in (see :func:`gridjax.sweep.run`): which chunk a worker
takes first and which one a free worker takes next, and the workers' progress passed on.
Pure functions of what the driver knows: a chunk's program, the seconds its program's
first chunk ran, the programs each worker holds compiled."""

from __future__ import annotations

import queue
from typing import Callable

import numpy as np

__all__ = ["dealt", "drain", "longest"]


def dealt(tasks: list, keys: list) -> list:
    """``tasks`` with the first chunk of each compiled program (``keys``) first, then the
    second of each, and so on: workers starting side by side then compile different
    programs, and load the others' compiled pieces (see :class:`gridjax.sweep.Workers`)."""
    count: dict = {}
    rank = []
    for key in keys:
        rank.append(count.get(key, 0))
        count[key] = rank[-1] + 1
    return [tasks[i] for i in sorted(range(len(tasks)), key=lambda i: (rank[i], i))]


def longest(waiting: list, seconds: dict, held: set, compiling: set) -> int:
    """The index in ``waiting`` of the task a free worker runs next, the longest first (so
    that no long chunk starts last while the other workers idle): of a program none of
    whose chunks has ended (its length unknown), else of the most ``seconds`` its first
    chunk ran; ties to a program ``held`` (compiled by this worker), then in the order
    dealt. A program another worker is ``compiling`` comes last: started now, it would
    wait for the pieces the other has claimed."""
    return min(range(len(waiting)), key=lambda i: (
        waiting[i].program in compiling, -seconds.get(waiting[i].program, np.inf),
        waiting[i].program not in held, i))


def drain(messages, report: Callable, reported: set, ended: set) -> None:
    """The workers' progress ``messages`` passed to ``report``, but those of chunks that
    have ``ended``: a chunk's last message can come after its result, and would count the
    chunk twice."""
    while True:
        try:
            message = messages.get_nowait()
        except queue.Empty:
            return
        if message[0] not in ended:
            reported.add(message[0])
            report(*message)
