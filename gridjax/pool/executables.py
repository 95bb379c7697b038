"""Compiled programs shared between the processes of one machine as serialized executables
(sweep workers running chunks of one pool program, see
:class:`gridjax.pool.runner.Segmented`), and kept between runs.

The first process to need a piece claims it and compiles it; the others wait until it is
saved and load it, which is much quicker than lowering it again to find it in JAX's
persistent compilation cache (RESULTS.md item 60); and two processes that begin the same
program together compile its pieces between them. A directory of claims lives as long as
its processes (see :class:`gridjax.workers.Workers`). Where JAX's persistent compilation
cache is on, each executable is also kept under it (:func:`kept_directory`), in a folder
named by everything an executable is valid for besides its program: the machine, the JAX
and XLA flags that made it, and gridjax's own source. A later run loads its pieces from
there without lowering or compiling them (a program's start is still traced, for the
shapes of its pool). Nothing prunes the folders of older sources.
"""

from __future__ import annotations

import contextlib
import functools
import hashlib
import math
import os
import pickle
import platform
import time
from pathlib import Path

import jax
from jax.experimental import serialize_executable

__all__ = ["ABANDONED_EVERY", "CACHE_HIT", "compile_to_share", "kept_directory", "KEPT_FOLDER",
           "POLL_S", "SharedExecutables", "WAIT_S"]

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


def compile_to_share(lowered, fresh: bool = False) -> tuple:
    """``lowered`` compiled, and whether its executable may be shared (see
    :meth:`SharedExecutables.save`): not when JAX's persistent compilation cache gave it.
    Such an executable, serialized again, loads in another process without its kernels,
    and fails when it runs ("Function ... not found", jax 0.10): a sweep's workers run a
    second time with the CLI's cache failed so. The others then compile it too, from that
    cache. ``fresh``: compiled with that cache off, so always shared."""
    hits = _cache_hits
    with _persistent_cache_off() if fresh else contextlib.nullcontext():
        compiled = lowered.compile()
    return compiled, _cache_hits == hits


@contextlib.contextmanager
def _persistent_cache_off():
    """JAX's persistent cache neither read nor written. JAX decides once per process
    whether it uses the cache, so turning it off later only changes the key compiles are
    looked up under (a key no compile with the cache on writes); writing nothing under it
    keeps it a miss."""
    settings = {"jax_enable_compilation_cache": False,
                "jax_persistent_cache_min_compile_time_secs": math.inf}
    was = {name: getattr(jax.config, name) for name in settings}
    for name, value in settings.items():
        jax.config.update(name, value)
    try:
        yield
    finally:
        for name, value in was.items():
            jax.config.update(name, value)


KEPT_FOLDER = "gridjax-executables"
"""The folder of kept executables in JAX's persistent compilation cache directory."""


def kept_directory() -> Path | None:
    """Where this process keeps executables between runs: a folder of
    :data:`KEPT_FOLDER` in JAX's persistent compilation cache directory, named by a digest
    of what an executable is valid for besides its program; ``None`` where that cache is
    off."""
    cache = jax.config.jax_compilation_cache_dir
    if not cache or not jax.config.jax_enable_compilation_cache:
        return None
    return Path(cache) / KEPT_FOLDER / _validity()


@functools.cache
def _validity() -> str:
    """A digest of gridjax's source, jax and jaxlib, the backend, its devices, JAX's
    settings (but its caches'), ``XLA_FLAGS`` (with the source, what the pool's XLA
    options follow from; a worker's, which makes the kept pieces, hold the small-loop
    flag, with which its threefry is always rolled: :mod:`gridjax.rng`) and the processor
    (its model and features)."""
    import jaxlib

    digest = hashlib.sha256()
    package = Path(__file__).resolve().parents[1]
    for path in sorted(package.rglob("*.py")):
        digest.update(str(path.relative_to(package)).encode() + path.read_bytes())
    devices = [(d.platform, d.device_kind) for d in jax.local_devices()]
    flags = sorted((name, repr(value)) for name, value in jax.config.values.items()
                   if "cache" not in name)  # x64, the PRNG, promotion, precision, ...
    settings = (jax.__version__, jaxlib.__version__, jax.default_backend(), devices, flags,
                os.environ.get("XLA_FLAGS", ""), platform.machine(), _processor())
    digest.update(repr(settings).encode())
    return digest.hexdigest()[:24]


def _processor() -> str:
    """The processor's model and features (Linux's ``/proc/cpuinfo``), else its name."""
    try:
        lines = Path("/proc/cpuinfo").read_text().splitlines()
    except OSError:
        return platform.processor()
    wanted = ("model name", "flags", "Features", "CPU part")
    return repr(sorted({line for line in lines if line.split(":")[0].strip() in wanted}))


def _write(target: Path, payload: bytes) -> None:
    """``payload`` written to ``target`` whole or not at all."""
    partial = target.with_suffix(f".{os.getpid()}.partial")
    partial.write_bytes(payload)
    os.replace(partial, target)


class SharedExecutables:
    """The pieces of one program, as files in ``directory``: ``<piece>.claim`` (a process
    compiles it), ``<piece>.exe`` (the executable and its compile seconds) or
    ``<piece>.failed``. A piece is a (name, index) pair. With ``kept`` (this program's
    folder under :func:`kept_directory`), each executable saved is kept there too, for
    :meth:`kept_piece` in later runs."""

    def __init__(self, directory, kept=None):
        self.directory = Path(directory)
        self.directory.mkdir(parents=True, exist_ok=True)
        self.kept = None if kept is None else Path(kept)
        if self.kept is not None:
            try:
                self.kept.mkdir(parents=True, exist_ok=True)
            except OSError:  # keeping is for later runs: none is kept where it cannot be
                self.kept = None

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

    def _kept_path(self, piece: tuple) -> Path:
        name, index = piece
        return self.kept / f"{name}-{index}.exe"

    def has(self, piece: tuple) -> bool:
        """Whether ``piece`` is saved or kept, to load at once."""
        return self._path(piece, ".exe").exists() or (
            self.kept is not None and self._kept_path(piece).exists())

    def save(self, piece: tuple, compiled, seconds: float) -> None:
        """``compiled`` (a ``jax.stages.Compiled``) and the seconds its compile took."""
        payload = pickle.dumps((serialize_executable.serialize(compiled), seconds))
        _write(self._path(piece, ".exe"), payload)
        if self.kept is not None:
            try:
                _write(self._kept_path(piece), payload)
            except OSError:  # a full or read-only disk: this run goes on without keeping it
                pass

    def kept_piece(self, piece: tuple):
        """``(compiled, seconds)`` of ``piece`` as an earlier run kept it (saved for this
        run's other processes too, who may wait on this one's claim), or ``None`` (none
        kept, or one that no longer loads: it is then removed)."""
        if self.kept is None:
            return None
        path = self._kept_path(piece)
        try:
            payload = path.read_bytes()
            serialized, seconds = pickle.loads(payload)
            loaded = serialize_executable.deserialize_and_load(*serialized), seconds
        except FileNotFoundError:
            return None
        except MemoryError:
            raise
        except Exception:  # written by another JAX, or damaged: compiled again
            path.unlink(missing_ok=True)
            return None
        if not self._path(piece, ".exe").exists():
            _write(self._path(piece, ".exe"), payload)
        return loaded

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
