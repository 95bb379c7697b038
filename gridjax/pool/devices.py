"""A pool's jobs spread over every local device (DESIGN §3b): each device runs lanes of its
own on its share of the jobs, all in one compiled program (``shard_map`` over a ``Mesh`` of
the devices, the job axis sharded, nothing exchanged between devices), so a host with
several GPUs, or N CPU host devices (``--xla_force_host_platform_device_count``), runs
them side by side. A trial's result depends only on its job, so the steps are those of
one device running them all.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec

from gridjax.pool import planning, program
from gridjax.pool.compiler import COMPILER_OPTIONS
from gridjax.pool.program import Jobs, PoolResult

__all__ = ["AXIS", "run_on_devices", "shares"]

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


@functools.partial(jax.jit, static_argnames=program._STATIC + ("mesh",),
                   compiler_options=COMPILER_OPTIONS)
def _run_sharded(jobs: Jobs, n_local, mesh: Mesh, **static) -> PoolResult:
    def local(jobs: Jobs, n_local) -> PoolResult:  # one device's share, its own pool
        result = program._run(jobs, n_local[0], **static)
        return result._replace(useful_steps=result.useful_steps[None],
                               lane_steps=result.lane_steps[None])

    return jax.shard_map(local, mesh=mesh, in_specs=PartitionSpec(AXIS),
                         out_specs=PartitionSpec(AXIS), check_vma=False)(jobs, n_local)


def run_on_devices(jobs: Jobs, n_jobs: int, static: dict, lanes: int,
                   narrowest: int | None, devices: list) -> PoolResult:
    """:func:`gridjax.pool.run_pool`'s first ``n_jobs`` of ``jobs`` (the options
    ``static``, for all the rows on ``lanes`` lanes) run on ``devices``, each with a share
    of the jobs (:func:`shares`) and of the lanes; rows beyond ``n_jobs`` get no steps."""
    n_rows, count = jobs.key.shape[0], len(devices)
    rows = shares(jobs.priority, n_jobs, n_rows, count)
    per_device = rows.shape[1]
    mesh = Mesh(np.array(devices), (AXIS,))
    spread = jax.tree_util.tree_map(
        lambda x: jax.device_put(x[np.maximum(rows, 0).reshape(-1)],
                                 NamedSharding(mesh, PartitionSpec(AXIS))), jobs)
    n_local = jax.device_put((rows >= 0).sum(axis=1).astype(np.int32),
                             NamedSharding(mesh, PartitionSpec(AXIS)))
    local_static = dict(static, widths=planning.lane_widths(max(1, -(-lanes // count)),
                                                            per_device, narrowest))
    result = _run_sharded(spread, n_local, mesh, **local_static)
    # each row's place in the devices' results (a row not run: the first place)
    place = np.zeros(n_rows, np.int64)
    flat = rows.reshape(-1)
    place[flat[flat >= 0]] = np.flatnonzero(flat >= 0)
    back = lambda tree: jax.tree_util.tree_map(lambda x: x[place], tree)
    run = jnp.arange(n_rows) < n_jobs
    return PoolResult(jnp.where(run[:, None], result.steps[place], 0), back(result.agent),
                      back(result.env), result.useful_steps.sum(dtype=jnp.uint32),
                      result.lane_steps.sum())
