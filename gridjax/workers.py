"""Worker processes, one core each, that live and die with the process that starts them
(the driver): a driver killed by SIGKILL, the out-of-memory killer or a closed terminal
takes its workers with it, where they would otherwise go on computing for nobody, and a
driver stopped by an interrupt stops them at once."""

from __future__ import annotations

import concurrent.futures
import multiprocessing
import os
import resource
import shutil
import signal
import tempfile
import threading
from pathlib import Path
from typing import Callable

import jax

from gridjax import pool, rng

__all__ = ["START_METHOD", "Workers", "become", "default_workers", "jax_settings", "local",
           "peak_rss_mb"]

START_METHOD = ("forkserver" if "forkserver" in multiprocessing.get_all_start_methods()
                else "spawn")
"""How worker processes start: forked from a server that has imported the modules their
work needs (and so JAX, whose backend it never starts), where the platform has one; a
spawned worker imports them itself (RESULTS.md item 65)."""

_JAX_SETTINGS = ("jax_enable_x64", "jax_compilation_cache_dir",
                 "jax_persistent_cache_min_compile_time_secs",
                 "jax_persistent_cache_min_entry_size_bytes")
_worker: dict = {}
_lifeline: list = []  # (reader, writer): the driver holds the writer until it ends


def local() -> dict:
    """In a worker: its ``messages`` queue to the driver, its ``cache`` of what it
    compiled and the ``shared`` directory of the workers' executables."""
    return _worker


def peak_rss_mb() -> float:
    """This process's peak resident memory."""
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def default_workers() -> int:
    """One worker process per core this process may run on, on XLA's CPU backend; one on
    another, whose device each worker would claim (its memory, by default) for itself."""
    return len(os.sched_getaffinity(0)) if jax.default_backend() == "cpu" else 1


def _lifeline_reader(context):
    """The read end of a pipe whose write end only this process holds, and never closes:
    the kernel closes it when the process ends, however it ends, and the reader sees the
    pipe's end."""
    if not _lifeline:
        _lifeline.extend(context.Pipe(duplex=False))
    return _lifeline[0]


def _die_with_driver(lifeline, shared: str) -> None:
    """End this process (SIGKILL) once the driver's end of ``lifeline`` closes, the
    executables under ``shared`` removed first (the driver cannot). A thread waits on the
    pipe: the worker's parent is the fork server, not the driver, so the kernel's parent
    death signal (Linux's PR_SET_PDEATHSIG) would wait for the fork server, which ends
    only after its workers; and a pipe serves every platform."""
    def watch():
        try:
            lifeline.recv_bytes()
        except (EOFError, OSError):
            pass
        shutil.rmtree(shared, ignore_errors=True)
        os.kill(os.getpid(), signal.SIGKILL)

    threading.Thread(target=watch, name="driver-watch", daemon=True).start()


def _start_worker(cpus, messages, settings: dict, xla_flags: str, shared: str,
                  lifeline) -> None:
    """A worker process's start: it ends with its driver (:func:`_die_with_driver`); it
    is pinned to one core before JAX starts its backend, so XLA splits no operation across
    threads (on a batch of small per-lane operations that costs more than it gains:
    RESULTS.md, "Worker processes, one core each"), and is set up as :func:`become` says;
    the workers share compiled pieces under ``shared``."""
    _die_with_driver(lifeline, shared)
    os.sched_setaffinity(0, {cpus.get()})
    become(messages, settings, xla_flags, Path(shared))


def become(messages, settings: dict, xla_flags: str, shared: Path | None) -> None:
    """Make this process a worker, before JAX starts its backend: it runs with
    ``xla_flags`` (the ``XLA_FLAGS`` of the process that made the workers, not those of a
    fork server started before) and XLA's small loops emitted as one kernel
    (:data:`pool.SMALL_LOOPS_FLAG`), takes the driver's JAX ``settings``, and sends
    progress to ``messages`` (see :func:`local`). Its threefry is lowered rolled, as JAX
    lowers it, whatever the driver chose: in one kernel, unrolled buys nothing and compiles
    longer (:mod:`gridjax.rng`)."""
    os.environ["XLA_FLAGS"] = pool.with_small_loops(xla_flags)
    rng.lower_threefry(unrolled=False)
    for name, value in settings.items():
        jax.config.update(name, value)
    _worker.update(messages=messages, cache={}, shared=shared)


def jax_settings() -> dict:
    """This process's JAX settings that workers take (JAX's persistent compilation cache
    among them, where one is configured)."""
    return {name: getattr(jax.config, name) for name in _JAX_SETTINGS}


class Workers:
    """Where work runs: in this process (``count=0``) or in ``count`` worker processes,
    one core each, which end when this process ends or :meth:`close` fails them. Each
    keeps what it compiled (:func:`local`), so work run one piece after another on the
    same workers compiles each program once; they share what they compile as executables
    in a temporary directory, ``shared``, removed at :meth:`close` (see
    :class:`executables.SharedExecutables`), and take this process's JAX settings, JAX's
    persistent compilation cache among them where one is configured
    (``jax_compilation_cache_dir``). ``preload`` names the modules the fork server
    imports (the workers' code). The workers draw a sweep's plots (:meth:`map`)."""

    preload: tuple[str, ...] = ()
    plots_in_workers = True

    def __init__(self, count: int | None = None):
        count = default_workers() if count is None else count
        if isinstance(count, bool) or not isinstance(count, int) or count < 0:
            raise ValueError(f"workers: {count!r} is not 0 (this process) or a count >= 1")
        self.workers, self.executor, self.cache, self.shared = count, None, {}, None
        self._starting = None
        if count:
            context = multiprocessing.get_context(START_METHOD)
            if START_METHOD == "forkserver":
                context.set_forkserver_preload(list(self.preload))
            cpus = sorted(os.sched_getaffinity(0))
            self.cpus, self.messages = context.Queue(), context.Queue()
            for i in range(count):
                self.cpus.put(cpus[i % len(cpus)])
            self.settings = jax_settings()
            self.shared = tempfile.mkdtemp(prefix="gridjax-executables-")
            self.executor = concurrent.futures.ProcessPoolExecutor(
                count, mp_context=context, initializer=_start_worker,
                initargs=(self.cpus, self.messages, self.settings,
                          os.environ.get("XLA_FLAGS", ""),  # now, not the fork server's
                          self.shared, _lifeline_reader(context)))
            # workers start now, while the driver prepares their first work (the first
            # waits for the fork server to import its modules)
            self._starting = threading.Thread(target=lambda: [
                self.executor.submit(os.getpid) for _ in range(count)], daemon=True)
            self._starting.start()

    def __enter__(self) -> Workers:
        return self

    def __exit__(self, kind, *rest) -> None:
        self.close(failed=kind is not None)

    def close(self, failed: bool = False) -> None:
        """Let the workers end, after the work given them, or, ``failed``, kill them now
        (what they were running is not wanted)."""
        if self._starting is not None:
            self._starting.join()
            self._starting = None
        if self.executor is not None:
            if failed:
                for process in self._processes():
                    process.kill()
            self.executor.shutdown(wait=not failed, cancel_futures=True)
            self.executor = None
        if self.shared is not None:
            shutil.rmtree(self.shared, ignore_errors=True)
            self.shared = None

    def submit(self, function: Callable, *args) -> concurrent.futures.Future:
        """``function(*args)`` (``function`` at a module's top level) in a worker."""
        return self.executor.submit(function, *args)

    def map(self, function: Callable, items):
        """``map(function, items)`` run in the workers (``function`` at a module's top
        level), or in this process."""
        return self.executor.map(function, items) if self.workers else map(function, items)

    def lost(self, error: BaseException) -> str | None:
        """What ended the workers, where ``error`` says some ended abruptly (a
        ``BrokenProcessPool``), else ``None``."""
        if not isinstance(error, concurrent.futures.BrokenExecutor):
            return None
        for process in self._processes():  # their exit statuses, from the fork server
            process.join(timeout=1)
        codes = {process.exitcode for process in self._processes()} - {None, 0}
        names = {s.value: s.name for s in signal.Signals}
        killed = sorted(names.get(-code, f"signal {-code}") for code in codes
                        if code < 0 and code != -signal.SIGTERM)  # the executor's own
        if killed:
            return f"a worker process was killed ({', '.join(killed)})" + (
                ", as the kernel kills one when memory runs out"
                if "SIGKILL" in killed else "")
        return f"a worker process ended abruptly (exit status {sorted(codes) or 'unknown'})"

    def _processes(self) -> list:
        # ProcessPoolExecutor's own record (Python 3.14 adds kill_workers())
        return list((getattr(self.executor, "_processes", None) or {}).values())
