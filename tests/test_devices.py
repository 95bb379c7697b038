"""A pool over every local device (gridjax.pool.devices): two CPU host devices give the
steps of one, a pool run as one program and one run from the host in segments (a sweep's
chunks: hand-outs, narrower widths, lanes held on the host). XLA reads its device count
when JAX starts, so each count runs in a process of its own."""

import json
import os
import subprocess
import sys

import numpy as np
import pytest

from gridjax.pool import devices

TRIALS = """
import json, jax, numpy as np
from gridjax import agents, maps, pool
from gridjax.env import EnvParams
keys = jax.random.split(jax.random.key(0), 9)
grids = jax.vmap(lambda k: maps.random_map(k, 8, 8, 0.2))(jax.random.split(jax.random.key(1), 9))
result = pool.run_trials(keys, grids, agents.make("qlambda"), EnvParams(max_steps=200), 4,
                         lanes=4)
tables = [np.asarray(x, float).sum().item() for x in jax.tree_util.tree_leaves(result.agent)
          if jax.numpy.issubdtype(x.dtype, np.number)]
# in segments: more jobs than lanes, a narrower width, the last row padding
rows = lambda tree: jax.tree_util.tree_map(
    lambda x: jax.numpy.broadcast_to(x, (9,) + jax.numpy.shape(x)), tree)
jobs = pool.Jobs(keys, rows(agents.make("qlambda").params), rows(EnvParams(max_steps=200)),
                 grids, priority=jax.vmap(maps.optimal_distance)(grids))
seen = []
run, _ = pool.compile_pool(jobs, agents.make("qlambda"), 30, 8, 8, report=True, lanes=4,
                           narrowest=1)
with pool.reporting(lambda *progress: seen.append(progress)):
    segmented = run(jobs, 8)
print(json.dumps([len(jax.devices()), np.asarray(result.steps).tolist(), tables,
                  type(run).__name__, np.asarray(segmented.steps).tolist(),
                  int(segmented.useful_steps), seen[-1]]))
"""


def _started(device_count: int) -> subprocess.Popen:
    flags = f"--xla_force_host_platform_device_count={device_count}"
    return subprocess.Popen([sys.executable, "-c", TRIALS], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True,
                            env=dict(os.environ, XLA_FLAGS=flags))


def _result(process: subprocess.Popen):
    stdout, stderr = process.communicate(timeout=300)
    assert process.returncode == 0, stderr[-3000:]
    return json.loads(stdout.splitlines()[-1])


@pytest.fixture(scope="module")
def runs():
    started = [_started(1), _started(2)]  # side by side
    try:
        return tuple(map(_result, started))
    finally:
        for process in started:
            process.kill()


def test_two_host_devices_give_the_steps_of_one(runs):
    (one, steps_one, q_one, *_), (two, steps_two, q_two, *_) = runs
    assert (one, two) == (1, 2)
    assert steps_one == steps_two
    assert q_one == q_two  # the final agents too, each back at its job's row


def test_a_pool_in_segments_on_two_host_devices_gives_the_steps_of_one(runs):
    (*_, kind_one, steps_one, useful_one, seen_one), (*_, kind_two, steps_two, useful_two,
                                                      seen_two) = runs
    assert (kind_one, kind_two) == ("Segmented", "SegmentedOnDevices")
    assert steps_one == steps_two
    assert all(sum(row) > 0 for row in steps_two[:8]) and steps_two[8] == [0] * 30
    assert useful_one == useful_two == sum(map(sum, steps_two))
    assert seen_one == seen_two == [8, useful_two]  # the last report: every trial, its steps


def test_shares_deal_the_jobs_in_the_order_lanes_take_them():
    priority = np.array([1.0, 5.0, 3.0, 4.0, 2.0, 0.0])
    rows = devices.shares(priority, 5, 6, 2)  # the sixth row is padding
    np.testing.assert_array_equal(rows, [[1, 2, 0], [3, 4, -1]])
    assert sorted(rows[rows >= 0].tolist()) == [0, 1, 2, 3, 4]
