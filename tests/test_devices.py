"""A pool over every local device (gridjax.pool.devices): two CPU host devices give the
steps of one. XLA reads its device count when JAX starts, so each count runs in a
process of its own."""

import json
import os
import subprocess
import sys

import numpy as np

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
print(json.dumps([len(jax.devices()), np.asarray(result.steps).tolist(), tables]))
"""


def _run(device_count: int):
    flags = f"--xla_force_host_platform_device_count={device_count}"
    done = subprocess.run([sys.executable, "-c", TRIALS], capture_output=True, text=True,
                          timeout=300, env=dict(os.environ, XLA_FLAGS=flags))
    assert done.returncode == 0, done.stderr[-3000:]
    return json.loads(done.stdout.splitlines()[-1])


def test_two_host_devices_give_the_steps_of_one():
    (one, steps_one, q_one), (two, steps_two, q_two) = _run(1), _run(2)
    assert (one, two) == (1, 2)
    assert steps_one == steps_two
    assert q_one == q_two  # the final agents too, each back at its job's row


def test_shares_deal_the_jobs_in_the_order_lanes_take_them():
    priority = np.array([1.0, 5.0, 3.0, 4.0, 2.0, 0.0])
    rows = devices.shares(priority, 5, 6, 2)  # the sixth row is padding
    np.testing.assert_array_equal(rows, [[1, 2, 0], [3, 4, -1]])
    assert sorted(rows[rows >= 0].tolist()) == [0, 1, 2, 3, 4]
