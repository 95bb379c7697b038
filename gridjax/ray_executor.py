"""A sweep's chunks as tasks of a Ray cluster (DESIGN §3b): the executor
:func:`gridjax.sweep.run` takes in place of its local worker processes.

Each chunk is one task, its jobs in and its steps out; the driver writes the results
directory as it does for local workers, so resuming and a chunk run again work the same
whichever executor ran what. A Ray worker process is set up as a local worker is (its XLA
flags, the driver's JAX settings, one core: :func:`_call`), keeps what it compiles for
the chunks it runs after and shares it with the executor's other workers on its node
(:class:`gridjax.pool.executables.SharedExecutables`). Ray is imported only when an
executor is made: the library runs without it (``pip install 'gridjax[ray]'``).
"""

from __future__ import annotations

import concurrent.futures
import fcntl
import importlib.metadata
import logging
import os
import pickle
import shutil
import socket
import sys
import tempfile
import time
import uuid
from pathlib import Path
from typing import Callable

from gridjax import workers as processes
from gridjax.version import __version__

__all__ = ["CHECK_TIMEOUT_S", "CONNECT_TIMEOUT_S", "DISTRIBUTION", "MAX_RETRIES",
           "PROGRESS_EVERY_S", "RayExecutor", "gpus_per_task"]

MAX_RETRIES = 3
"""Times Ray runs a chunk again whose worker died (killed, out of memory, its node gone)
before the sweep stops: a chunk's result depends only on its jobs, so a chunk run again
gives the same steps."""
CONNECT_TIMEOUT_S = 5.0
"""Seconds to wait for a cluster's address to answer before saying it does not."""
CHECK_TIMEOUT_S = 120.0
"""Seconds to wait for the cluster's first task (which starts a worker process)."""
PROGRESS_EVERY_S = 1.0
"""Seconds between two progress messages of a Ray worker, at least (see :class:`_Posted`)."""
DISTRIBUTION = "gridjax"
"""The package the cluster's workers must have installed, at this version."""
_CORES = Path(tempfile.gettempdir()) / "gridjax-cores"
_process: dict = {}  # in a Ray worker: the executor it is set up for, the core it holds


def _ray():
    try:
        import ray
    except ImportError:
        raise ValueError("executor ray: Ray is not installed here; install it with "
                         "pip install 'gridjax[ray]'") from None
    return ray


def _check_reachable(address: str | None) -> None:
    """A clear error, at once, where ``address`` (``host:port`` or ``ray://host:port``;
    ``None`` and ``auto`` are Ray's to find) does not answer: Ray itself retries for
    minutes."""
    if address in (None, "auto", "local"):
        return
    host, _, port = address.split("://", 1)[-1].rpartition(":")
    if not host or not port.isdigit():
        raise ValueError(f"--address {address}: give the cluster's head as host:port")
    try:
        socket.create_connection((host, int(port)), timeout=CONNECT_TIMEOUT_S).close()
    except OSError as error:
        raise ValueError(f"--address {address}: no Ray cluster answers there "
                         f"({error.strerror or error}); start one with `ray start --head`, "
                         f"or give the address it printed") from None


def gpus_per_task(given: float | None, resources: dict) -> float:
    """The GPUs a chunk's task asks for: ``given``, or, where not given, one where the
    cluster has GPUs (``resources``: ``ray.cluster_resources()``), else none. Ray gives a
    task that asks for GPUs its own (``CUDA_VISIBLE_DEVICES``), so that its pool runs on
    them (:mod:`gridjax.pool.devices`, where it has several)."""
    if given is None:
        return 1.0 if resources.get("GPU", 0) >= 1 else 0.0
    if not given >= 0:
        raise ValueError(f"--gpus-per-task: {given:g}; give a number of GPUs, 0 or more "
                         f"(a fraction shares a GPU between tasks)")
    if given > resources.get("GPU", 0):
        raise ValueError(f"--gpus-per-task: {given:g}, but the cluster has "
                         f"{resources.get('GPU', 0):g} GPUs; give at most that, or 0")
    return float(given)


def _claim_core() -> None:
    """Pin this process to a core no other Ray worker of gridjax on this machine holds
    (a ``flock`` per core, let go when the process ends), as a local worker is pinned
    (see :func:`gridjax.workers._start_worker`); where every core is held it stays as it
    is."""
    _CORES.mkdir(exist_ok=True)
    for cpu in sorted(os.sched_getaffinity(0)):
        handle = os.open(_CORES / f"{cpu}.lock", os.O_RDWR | os.O_CREAT, 0o666)
        try:
            fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            os.close(handle)
            continue
        os.sched_setaffinity(0, {cpu})
        _process["core"] = handle  # held for this process's life
        return


class _Posted:
    """A worker's end of the driver's progress queue (a Ray actor): at most one message
    every :data:`PROGRESS_EVERY_S`, sent without waiting for the queue to take it. Each
    message is a task of the actor, dear beside a pool's segment: a chunk's every report
    sent, even unawaited, cost more than its run (RESULTS.md item 70). A message holds a
    chunk's totals so far, so one dropped loses nothing but its moment; those of one
    worker arrive in the order sent."""

    def __init__(self, queue):
        self.queue, self.sent = queue, -PROGRESS_EVERY_S

    def put(self, message) -> None:
        now = time.monotonic()
        if now - self.sent >= PROGRESS_EVERY_S:
            self.sent = now
            self.queue.actor.put_nowait.remote(message)


def _call(setup: dict, payload: bytes):
    """In a Ray worker: ``function(*args)`` of ``payload`` (pickled, so that its arrays
    are not made before JAX is set up), the process set up as a local worker first
    (:func:`gridjax.workers.become`, with ``setup``'s progress queue and settings, and the
    directory in which the driver's workers on this node share what they compile)."""
    if _process.get("executor") != setup["shared"]:  # this executor's first task here
        if "core" not in _process:
            _claim_core()
        shared = Path(tempfile.gettempdir()) / setup["shared"]
        shared.mkdir(exist_ok=True)
        processes.become(_Posted(setup["messages"]), setup["settings"], setup["xla_flags"],
                         shared)
        _process["executor"] = setup["shared"]
    function, args = pickle.loads(payload)
    return function(*args)


class RayExecutor:
    """Chunks run as Ray tasks, one CPU each, on the cluster at ``address`` (``None``:
    what ``ray.init()`` finds, ``RAY_ADDRESS`` or a cluster started on this machine, else
    a new local instance of ``num_cpus`` CPUs), as many at once as it has CPUs (and GPUs
    for them, each task asking for ``gpus`` of them: :func:`gpus_per_task`). Its
    workers keep JAX's persistent compilation cache in ``cache_dir`` where given (storage
    every node shares, so that a program compiles once for the cluster), else where this
    process keeps it. Before any work: an error naming what to do where Ray is not
    installed, the address does not answer or the cluster's workers lack this gridjax.
    Usable as :class:`gridjax.sweep.Workers` is (``with RayExecutor() as ray: run(...,
    executor=ray)``); :meth:`close` disconnects, and stops an instance it started."""

    plots_in_workers = False

    def __init__(self, address: str | None = None, cache_dir=None,
                 num_cpus: int | None = None, gpus: float | None = None):
        ray = _ray()
        _check_reachable(address)
        self._running: dict = {}  # future: its task
        self.messages = self._shared = None
        self._connected = not ray.is_initialized()
        if self._connected:
            try:
                ray.init(address=address, num_cpus=num_cpus, include_dashboard=False,
                         log_to_driver=False, logging_level=logging.WARNING)
            except ConnectionError as error:  # it answers, but is not a Ray cluster's head
                raise ValueError(f"--address {address}: no Ray cluster there ({error}); "
                                 f"give the address `ray start --head` printed") from None
        try:
            self._check_cluster(ray)
            resources = ray.cluster_resources()
            self.gpus = gpus_per_task(gpus, resources)
            from ray.util.queue import Queue
            from ray.util.scheduling_strategies import NodeAffinitySchedulingStrategy

            # on the driver's node: a node that leaves the cluster takes its actors with
            # it, and every chunk reporting to a queue gone would fail
            self.messages = Queue(actor_options=dict(
                scheduling_strategy=NodeAffinitySchedulingStrategy(
                    ray.get_runtime_context().get_node_id(), soft=False)))
        except BaseException:
            self.close()
            raise
        settings = processes.jax_settings()
        if cache_dir is not None:
            settings["jax_compilation_cache_dir"] = str(cache_dir)
        self._shared = f"gridjax-executables-ray-{uuid.uuid4().hex}"
        self._setup = ray.put(dict(messages=self.messages, settings=settings,
                                   xla_flags=os.environ.get("XLA_FLAGS", ""),
                                   shared=self._shared))
        self._remote = ray.remote(num_cpus=1, num_gpus=self.gpus,
                                  max_retries=MAX_RETRIES)(_call)
        at_once = [resources.get("CPU", 1)] + ([resources["GPU"] / self.gpus] if self.gpus
                                               else [])
        self.workers = max(1, int(min(at_once)))
        self.cache: dict = {}  # what this process compiles (the jobs' maps)

    @staticmethod
    def _check_cluster(ray) -> None:
        """A worker of the cluster finds this gridjax installed, or a clear error."""
        probe = ray.remote(num_cpus=0)(importlib.metadata.version)
        try:
            theirs = ray.get(probe.remote(DISTRIBUTION), timeout=CHECK_TIMEOUT_S)
        except ray.exceptions.GetTimeoutError:
            raise ValueError(f"executor ray: no worker of the cluster started within "
                             f"{CHECK_TIMEOUT_S:.0f} s; see `ray status`") from None
        except Exception as error:
            cause = str(error).strip().splitlines()[-1]
            raise ValueError(f"executor ray: the cluster's workers cannot import gridjax "
                             f"({cause}); install gridjax {__version__} on every node "
                             f"(pip install 'gridjax[ray]')") from None
        if theirs != __version__:
            raise ValueError(f"executor ray: the cluster's workers have gridjax {theirs}, "
                             f"this process {__version__}; install the same on every node")

    def __enter__(self) -> RayExecutor:
        return self

    def __exit__(self, kind, *rest) -> None:
        self.close(failed=kind is not None)

    def submit(self, function: Callable, *args) -> concurrent.futures.Future:
        """``function(*args)`` (``function`` at a module's top level) as a Ray task."""
        ref = self._remote.remote(self._setup, pickle.dumps((function, args)))
        future = ref.future()
        self._running[future] = ref
        future.add_done_callback(lambda done: self._running.pop(done, None))
        return future

    def map(self, function: Callable, items):
        """``map(function, items)`` in this process (a sweep's plots: they are drawn
        where its results are)."""
        return map(function, items)

    def lost(self, error: BaseException) -> str | None:
        """What ``error`` says of the cluster, where a task of it failed for want of a
        worker (killed, out of memory, its node gone) every time it ran, else ``None``."""
        ray = sys.modules.get("ray")
        if ray is None or not isinstance(error, ray.exceptions.RayError) or isinstance(
                error, ray.exceptions.RayTaskError):
            return None
        detail = str(error).strip().splitlines()[0] if str(error).strip() else ""
        return (f"a chunk's Ray worker ended {MAX_RETRIES + 1} times "
                f"({type(error).__name__}{f': {detail}' if detail else ''})")

    def _remove_shared(self, ray) -> None:
        """The directory of shared executables removed on every node (a driver killed
        leaves it in the nodes' temporary directories)."""
        from ray.util.scheduling_strategies import NodeAffinitySchedulingStrategy

        remove = ray.remote(num_cpus=0)(shutil.rmtree)
        path = str(Path(tempfile.gettempdir()) / self._shared)
        done = [remove.options(scheduling_strategy=NodeAffinitySchedulingStrategy(
                    node["NodeID"], soft=False)).remote(path, ignore_errors=True)
                for node in ray.nodes() if node["Alive"]]
        ray.wait(done, num_returns=len(done), timeout=CHECK_TIMEOUT_S)
        self._shared = None

    def close(self, failed: bool = False) -> None:
        """Disconnect from the cluster (stopping the instance ``ray.init`` started, if it
        started one); ``failed``: the tasks still running cancelled first."""
        ray = sys.modules["ray"]
        if failed:
            for ref in list(self._running.values()):
                ray.cancel(ref, force=True)
        if self._shared is not None:
            self._remove_shared(ray)
        if self.messages is not None and not self._connected:
            self.messages.shutdown()
            self.messages = None
        if self._connected and ray.is_initialized():
            ray.shutdown()
            self._connected = False
