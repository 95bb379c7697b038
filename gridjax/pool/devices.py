"""A pool's jobs spread over every local device (DESIGN §3b): each device runs lanes of its
own on its share of the jobs, all in one compiled program (``shard_map`` over a ``Mesh`` of
the devices, the job axis sharded, nothing exchanged between devices), so a host with
several GPUs, or N CPU host devices (``--xla_force_host_platform_device_count``), runs
them side by side: a pool run as one program (:func:`run_on_devices`) or from the host in
segments (:class:`SegmentedOnDevices`, a sweep's chunks). A trial's result depends only on
its job, so the steps are those of one device running them all.
"""

from __future__ import annotations


import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec

from gridjax.pool import planning, program, runner
from gridjax.pool.compiler import COMPILER_OPTIONS, ONCE_OPTIONS, BackendJit
from gridjax.pool.program import Jobs, PoolResult

__all__ = ["AXIS", "SegmentedOnDevices", "local_static", "run_on_devices", "shares"]

AXIS = "devices"


def shares(priority, n_jobs: int, n_rows: int, devices: int) -> np.ndarray:
    """Each device's rows, int32[devices, ceil(n_rows / devices)]: the first ``n_jobs``
    rows in the order lanes take them (:func:`program.job_order`) dealt out in turn, so
    that every device has a like mix of long and short trials; -1 pads a share."""
    order = program.job_order(priority, n_jobs, n_rows, xp=np)[:n_jobs]
    rows = np.full((devices, max(1, -(-n_rows // devices))), -1, np.int32)
    for device in range(devices):
        mine = order[device::devices]
        rows[device, :mine.size] = mine
    return rows


def local_static(static: dict, lanes: int, narrowest: int | None, n_rows: int,
                 devices: int) -> dict:
    """A pool's options ``static`` for one of ``devices`` devices: its share of the
    ``lanes`` and of the ``n_rows`` rows (see :func:`shares`)."""
    return dict(static, widths=planning.lane_widths(
        max(1, -(-lanes // devices)), max(1, -(-n_rows // devices)), narrowest))


def _gathered(result: PoolResult, rows: np.ndarray, n_rows: int, n_jobs: int) -> PoolResult:
    """The devices' results (their rows flattened, device after device) back at the
    ``n_rows`` rows of the jobs (``rows``: :func:`shares`); rows beyond ``n_jobs`` get no
    steps."""
    place = np.zeros(n_rows, np.int64)  # each row's place (a row not run: the first)
    flat = rows.reshape(-1)
    place[flat[flat >= 0]] = np.flatnonzero(flat >= 0)
    back = lambda tree: jax.tree_util.tree_map(lambda x: x[place], tree)
    run = jnp.arange(n_rows) < n_jobs
    return PoolResult(jnp.where(run[:, None], result.steps[place], 0), back(result.agent),
                      back(result.env), result.useful_steps.sum(dtype=jnp.uint32),
                      result.lane_steps.sum())


def _sharded(jobs: Jobs, n_local, mesh: Mesh, **static) -> PoolResult:
    def local(jobs: Jobs, n_local) -> PoolResult:  # one device's share, its own pool
        result = program._run(jobs, n_local[0], **static)
        return result._replace(useful_steps=result.useful_steps[None],
                               lane_steps=result.lane_steps[None])

    return jax.shard_map(local, mesh=mesh, in_specs=PartitionSpec(AXIS),
                         out_specs=PartitionSpec(AXIS), check_vma=False)(jobs, n_local)


_run_sharded = BackendJit(_sharded, COMPILER_OPTIONS,
                          static_argnames=program._STATIC + ("mesh",))


def run_on_devices(jobs: Jobs, n_jobs: int, static: dict, lanes: int,
                   narrowest: int | None, devices: list) -> PoolResult:
    """:func:`gridjax.pool.run_pool`'s first ``n_jobs`` of ``jobs`` (the options
    ``static``, for all the rows on ``lanes`` lanes) run on ``devices``, each with a share
    of the jobs (:func:`shares`) and of the lanes; rows beyond ``n_jobs`` get no steps."""
    n_rows, count = jobs.key.shape[0], len(devices)
    rows = shares(jobs.priority, n_jobs, n_rows, count)
    mesh = Mesh(np.array(devices), (AXIS,))
    spread = jax.tree_util.tree_map(
        lambda x: jax.device_put(x[np.maximum(rows, 0).reshape(-1)],
                                 NamedSharding(mesh, PartitionSpec(AXIS))), jobs)
    n_local = jax.device_put((rows >= 0).sum(axis=1).astype(np.int32),
                             NamedSharding(mesh, PartitionSpec(AXIS)))
    result = _run_sharded(spread, n_local, mesh,
                          **local_static(static, lanes, narrowest, n_rows, count))
    return _gathered(result, rows, n_rows, n_jobs)


def _each_device(piece, options: dict, donate: tuple = ()):
    """``piece`` (one of :data:`program.PIECES`' functions) for every device at once: its
    every argument and result with a leading device axis, each device's slice its own."""
    def on_devices(*args, mesh: Mesh, **static):
        def local(*args):
            alone = jax.tree_util.tree_map(lambda x: x[0], args)
            return jax.tree_util.tree_map(lambda x: x[None], piece(*alone, **static))

        return jax.shard_map(local, mesh=mesh, in_specs=PartitionSpec(AXIS),
                             out_specs=PartitionSpec(AXIS), check_vma=False)(*args)

    statics = program._STATIC + ("mesh",) + (("index",) if piece is program._segment else ())
    return BackendJit(on_devices, options, static_argnames=statics, donate_argnums=donate)


_PIECES = (_each_device(program._begin, ONCE_OPTIONS),
           _each_device(program._segment, COMPILER_OPTIONS, donate=(0,)),
           _each_device(program._hand_out, ONCE_OPTIONS, donate=(0,)),
           _each_device(program._result, ONCE_OPTIONS))
""":data:`program.PIECES` for every device at once (:class:`SegmentedOnDevices`)."""


def _stacked(trees: list):
    """Trees of like leaves, one a device, stacked on a leading device axis on the host."""
    def stack(*leaves):
        if jax.dtypes.issubdtype(leaves[0].dtype, jax.dtypes.prng_key):
            return jax.random.wrap_key_data(np.stack([np.asarray(jax.random.key_data(x))
                                                      for x in leaves]),
                                            impl=jax.random.key_impl(leaves[0]))
        return np.stack([np.asarray(x) for x in leaves])

    return jax.tree_util.tree_map(stack, *trees)


class SegmentedOnDevices(runner.Segmented):
    """:class:`~gridjax.pool.runner.Segmented` on every device of ``devices`` (all local
    ones by default): each device a pool of its own, its share of the jobs
    (:func:`shares`) on its share of the lanes (``static`` as :func:`local_static` makes
    it), and every piece one program for all devices (a leading device axis on the pool,
    the jobs and the counts, sharded over a ``Mesh``; nothing exchanged). The host runs
    the devices' pools in step, each piece for all at once, each device's loop stopping
    where its own pool should: it hands out jobs wherever lanes are free, and narrows all
    the devices' batches to one width, the widest that any device with busy lanes plans
    (:func:`planning.plan`), each device holding its own lanes on the host."""

    def __init__(self, static: dict, jobs: Jobs = None, shared=None, devices=None):
        devices = list(jax.local_devices() if devices is None else devices)
        self.lead, self.mesh = (len(devices),), Mesh(np.array(devices), (AXIS,))
        super().__init__(dict(static, mesh=self.mesh), None, shared, _PIECES)
        if jobs is not None:
            self._compile(self._split(jobs, jobs.key.shape[0])[1])

    def _split(self, jobs: Jobs, n_jobs: int) -> tuple:
        """``jobs``' rows each device takes (:func:`shares`), its jobs and their count."""
        rows = shares(jobs.priority, n_jobs, jobs.key.shape[0], self.lead[0])
        mine = jax.tree_util.tree_map(
            lambda x: runner._rows_on_host(x, np.maximum(rows, 0)), jobs)
        return rows, mine, (rows >= 0).sum(axis=1).astype(np.int32)

    def _prepared(self, jobs: Jobs, n_jobs: int) -> tuple:
        """Each device's jobs (:meth:`_split`), on it, their count, and what puts the
        devices' results back at the rows of ``jobs`` (see :meth:`Segmented._prepared`)."""
        rows, mine, n_local = self._split(jobs, n_jobs)
        if self._lowering is None:
            self._compile(mine)
        flat = lambda tree: jax.tree_util.tree_map(lambda x: x.reshape((-1,) + x.shape[2:]),
                                                   tree)
        finished = lambda result: _gathered(
            result._replace(steps=flat(result.steps), agent=flat(result.agent),
                            env=flat(result.env)), rows, jobs.key.shape[0], n_jobs)
        return (jax.device_put(mine, NamedSharding(self.mesh, PartitionSpec(AXIS))), n_local,
                finished)

    def _apart(self, tree) -> list:
        """Each device's slice of ``tree``, on the host."""
        rows = lambda device: jax.tree_util.tree_map(
            lambda x: runner._rows_on_host(x, device), tree)
        return [rows(device) for device in range(self.lead[0])]

    _joined = staticmethod(_stacked)
