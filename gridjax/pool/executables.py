"""Compiled programs shared between the processes of one machine as serialized executables
(sweep workers running chunks of one pool program, see
:class:`gridjax.pool.runner.Segmented`).

The first process to need a piece claims it and compiles it; the others wait until it is
saved and load it, which is much quicker than lowering it again to find it in JAX's
persistent compilation cache (RESULTS.md item 60); and two processes that begin the same
program together compile its pieces between them. An executable is valid only for the
machine and the JAX that made it: a directory of them lives as long as its processes (see
:class:`gridjax.workers.Workers`).
"""

from __future__ import annotations

import os
import pickle
import time
from pathlib import Path

import jax
from jax.experimental import serialize_executable

__all__ = ["ABANDONED_EVERY", "CACHE_HIT", "compile_to_share", "POLL_S", "SharedExecutables",
           "WAIT_S"]

WAIT_S = 600.0
"""Seconds a process waits for a piece another claimed before compiling it itself (a
process that fails to compile a piece says so at once)."""
POLL_S = 0.005
ABANDONED_EVERY = 100
"""Polls between two looks at whether the process that claimed a piece has ended."""
CACHE_HIT = "/jax/compilation_cache/cache_hits"
"""The event JAX records when its persistent compilation cache gives an executable."""
_cache_hits = 0


def _count_cache_hits(event: str, **_) -> None:
    global _cache_hits
    if event == CACHE_HIT:
        _cache_hits += 1


jax.monitoring.register_event_listener(_count_cache_hits)


def compile_to_share(lowered) -> tuple:
    """``lowered`` compiled, and whether its executable may be shared (see
    :meth:`SharedExecutables.save`): not when JAX's persistent compilation cache gave it.
    Such an executable, serialized again, loads in another process without its kernels,
    and fails when it runs ("Function ... not found", jax 0.10): a sweep's workers run a
    second time with the CLI's cache failed so. The others then compile it too, from that
    cache."""
    hits = _cache_hits
    compiled = lowered.compile()
    return compiled, _cache_hits == hits


class SharedExecutables:
    """The pieces of one program, as files in ``directory``: ``<piece>.claim`` (a process
    compiles it), ``<piece>.exe`` (the executable and its compile seconds) or
    ``<piece>.failed``. A piece is a (name, index) pair."""

    def __init__(self, directory):
        self.directory = Path(directory)
        self.directory.mkdir(parents=True, exist_ok=True)

    def _path(self, piece: tuple, suffix: str) -> Path:
        name, index = piece
        return self.directory / f"{name}-{index}{suffix}"

    def claim(self, piece: tuple) -> bool:
        """Whether this process is the first to claim ``piece`` (it must then :meth:`save`
        it or :meth:`give_up`); the claim names this process."""
        try:
            handle = os.open(self._path(piece, ".claim"), os.O_CREAT | os.O_EXCL | os.O_WRONLY)
        except FileExistsError:
            return False
        with os.fdopen(handle, "w") as file:
            file.write(str(os.getpid()))
        return True

    def _abandoned(self, piece: tuple) -> bool:
        """Whether the process that claimed ``piece`` has ended (killed while compiling
        it: a Ray task then runs again, where a local worker's death ends the sweep)."""
        try:
            os.kill(int(self._path(piece, ".claim").read_text()), 0)
        except ProcessLookupError:
            return True
        except (ValueError, OSError):  # not yet written; or alive, another user's
            pass
        return False

    def has(self, piece: tuple) -> bool:
        """Whether ``piece`` is saved, to load at once."""
        return self._path(piece, ".exe").exists()

    def save(self, piece: tuple, compiled, seconds: float) -> None:
        """``compiled`` (a ``jax.stages.Compiled``) and the seconds its compile took."""
        payload = pickle.dumps((serialize_executable.serialize(compiled), seconds))
        partial = self._path(piece, f".{os.getpid()}.partial")
        partial.write_bytes(payload)
        os.replace(partial, self._path(piece, ".exe"))  # whole or not at all

    def give_up(self, piece: tuple) -> None:
        """Say that this process, which claimed ``piece``, will not save it."""
        self._path(piece, ".failed").touch()

    def load(self, piece: tuple, wait_s: float = WAIT_S):
        """``(compiled, seconds)`` once ``piece`` is saved, or ``None`` if the process that
        claimed it gave up or ended, or ``wait_s`` passed first."""
        path, deadline = self._path(piece, ".exe"), time.monotonic() + wait_s
        polls = 0
        while not path.exists():
            if (self._path(piece, ".failed").exists() or time.monotonic() > deadline
                    or polls % ABANDONED_EVERY == 0 and self._abandoned(piece)):
                return None
            polls += 1
            time.sleep(POLL_S)
        serialized, seconds = pickle.loads(path.read_bytes())
        return serialize_executable.deserialize_and_load(*serialized), seconds
