"""The Ray executor: a sweep's chunks as tasks of a local Ray instance give the local
executor's results, also with a Ray worker killed in the middle of a chunk, with a node
of a two-node cluster gone while it runs a chunk, from the command line, and with the
command killed and run again; and its bad input (Ray missing, an address that does not answer, a cluster
without gridjax) is one clear error before any work.

The Ray instance and the cluster run in a network namespace of their own, where loopback
is all there is (``unshare -n``), started and stopped by tests/ray_scenarios.py, once for
the module."""

import json
import os
import shutil
import signal
import subprocess
import sys
import uuid
from pathlib import Path

import numpy as np
import pytest

from gridjax import cli, results, sweep

ROOT = Path(__file__).parents[1]
QUICK = ROOT / "sweeps/quick.toml"
TIMEOUT_S = 600


def _isolated() -> bool:
    """Whether this process may run a command in a network namespace of its own."""
    if shutil.which("unshare") is None or shutil.which("ip") is None:
        return False
    try:
        return subprocess.run(["unshare", "-n", "true"], capture_output=True,
                              timeout=30).returncode == 0
    except (OSError, subprocess.TimeoutExpired):
        return False


def _left(marker: bytes, namespace: str | None) -> list[int]:
    """The live processes whose environment holds ``marker`` or that are in the network
    namespace ``namespace`` (Ray's agents take no environment to mark them by)."""
    found = []
    for proc in Path("/proc").iterdir():
        try:
            if proc.name.isdigit() and (marker in (proc / "environ").read_bytes() or
                                        os.readlink(proc / "ns" / "net") == namespace):
                found.append(int(proc.name))
        except OSError:
            pass
    return found


@pytest.fixture(scope="module")
def scenarios(tmp_path_factory):
    """The scenarios' outcomes and results directories; any process they leave (their
    environment marked) is killed."""
    pytest.importorskip("ray")
    if not _isolated() or not Path("/proc/self/environ").exists():
        pytest.skip("needs unshare -n (a network namespace of its own) and /proc")
    out = tmp_path_factory.mktemp("ray")
    marker = f"GRIDJAX_RAY_TEST={uuid.uuid4().hex}"
    env = dict(os.environ, RAY_AUTH_MODE="disabled", GRIDJAX_CACHE=str(out / "cache"),
               **dict([marker.split("=")]))
    script = (f"ip link set lo up && exec {sys.executable} "
              f"{ROOT / 'tests' / 'ray_scenarios.py'} {out}")
    try:
        done = subprocess.run(["unshare", "-n", "bash", "-c", script], env=env, cwd=ROOT,
                              capture_output=True, text=True, timeout=TIMEOUT_S)
    finally:
        namespace = out / "namespace"
        for pid in _left(marker.encode(), namespace.read_text() if namespace.exists() else None):
            os.kill(pid, signal.SIGKILL)
    assert done.returncode == 0, done.stderr[-4000:]
    return json.loads((out / "outcomes.json").read_text()), out


def _local(tmp_path_factory, name: str, **sizes):
    cfg = sweep.load_config(QUICK).replace(**sizes)
    return results.load(sweep.run(cfg, tmp_path_factory.mktemp(name) / "quick", lanes=4,
                                  workers=0))


def _same(reference, directory: Path) -> None:
    other = results.load(directory)
    np.testing.assert_array_equal(reference.steps, other.steps)
    np.testing.assert_array_equal(reference.optimal, other.optimal)
    assert reference.summary == other.summary
    assert sorted(p.name for p in (reference.directory / "chunks").iterdir()) == sorted(
        p.name for p in (directory / "chunks").iterdir())


@pytest.fixture(scope="module")
def small(tmp_path_factory):
    """The local executor's run of the scenarios' small sweep."""
    return _local(tmp_path_factory, "small", trials=4, episodes=5)


def test_ray_tasks_give_the_local_executors_results(scenarios, small):
    outcomes, out = scenarios
    _same(small, out / "small")
    assert outcomes["workers"] == 2
    assert outcomes["last_progress"] == [16, 16, small.manifest["agent_steps"]]
    assert results.load(out / "small").manifest["workers"] == 2


@pytest.fixture(scope="module")
def longer(tmp_path_factory):
    """The local executor's run of the scenarios' longer sweep."""
    return _local(tmp_path_factory, "longer", trials=4, episodes=40)


def test_a_ray_worker_killed_midway_is_run_again_to_the_same_results(scenarios, longer):
    outcomes, out = scenarios
    assert len(outcomes["killed"]) == 1
    _same(longer, out / "killed")


def test_the_driver_killed_continues_from_its_chunks_when_run_again(scenarios, longer):
    outcomes, out = scenarios
    saved, code, stderr = outcomes["driver_killed"]
    assert 1 <= saved < len(list((longer.directory / "chunks").iterdir()))
    assert code == 0, stderr
    _same(longer, out / "driver-killed")


def test_a_cluster_with_gpus_gives_each_chunks_task_one_of_its_own(scenarios):
    outcomes, _ = scenarios
    gpus, visible = outcomes["gpus"]
    assert gpus == 1.0
    assert len(visible) == 2 and set(visible) <= {"0", "1"}  # one of the two, each


def test_gpus_per_task_by_default_one_where_the_cluster_has_gpus():
    from gridjax import ray_executor

    assert ray_executor.gpus_per_task(None, {"CPU": 8.0, "GPU": 2.0}) == 1.0
    assert ray_executor.gpus_per_task(None, {"CPU": 8.0}) == 0.0
    assert ray_executor.gpus_per_task(0.5, {"CPU": 8.0, "GPU": 1.0}) == 0.5
    with pytest.raises(ValueError, match="--gpus-per-task: -1; give a number of GPUs"):
        ray_executor.gpus_per_task(-1, {"GPU": 1.0})
    with pytest.raises(ValueError, match="--gpus-per-task: 1, but the cluster has 0 GPUs"):
        ray_executor.gpus_per_task(1, {"CPU": 2.0})


def test_gpus_per_task_needs_the_ray_executor(capsys, tmp_path):
    assert cli.main(["sweep", str(QUICK), "--gpus-per-task", "1", "--out",
                     str(tmp_path / "out")]) == 2
    assert "--gpus-per-task: the GPUs of a Ray cluster's tasks; give it with --executor ray" in (
        capsys.readouterr().err)
    assert not (tmp_path / "out").exists()


def test_a_node_that_leaves_the_cluster_has_its_chunks_run_on_the_others(scenarios, small):
    outcomes, out = scenarios
    left = outcomes["node_left"]
    assert left["chunk"] in left["killed"]  # a chunk of the sweep ran on the second node
    assert left["code"] == 0, left["stderr"]
    _same(small, out / "node-left")


def test_the_command_runs_on_a_cluster_at_an_address(scenarios):
    outcomes, out = scenarios
    code, stderr = outcomes["command"]
    assert code == 0, stderr
    np.testing.assert_array_equal(results.load(out / "command").steps,
                                  results.load(out / "small").steps)


def test_the_reproduction_runs_on_a_cluster(scenarios):
    outcomes, out = scenarios
    code, stderr = outcomes["reproduce"]
    assert code == 0, stderr
    assert results.load(out / "reproduce" / "table_6_2").steps.shape[1] == 1
    assert "## Table 6.2" in (out / "R.md").read_text()


def test_bad_input_is_one_clear_error_before_any_work(scenarios):
    outcomes, _ = scenarios
    assert outcomes["unreachable"].startswith(
        "--address 127.0.0.1:9: no Ray cluster answers there (Connection refused); start "
        "one with `ray start --head`")
    assert outcomes["no_gridjax"].startswith(
        "executor ray: the cluster's workers cannot import gridjax (")
    assert "on every node (pip install 'gridjax[ray]')" in outcomes["no_gridjax"]


def test_ray_missing_is_named_with_what_to_install(tmp_path):
    code = ("import sys; sys.modules['ray'] = None; from gridjax import cli; "
            f"sys.exit(cli.main(['sweep', {str(QUICK)!r}, '--executor', 'ray', '--out', "
            f"{str(tmp_path / 'out')!r}]))")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=120)
    assert done.returncode == 2
    assert done.stderr.strip() == ("gridjax: error: executor ray: Ray is not installed here; "
                                   "install it with pip install 'gridjax[ray]'")
    assert not (tmp_path / "out").exists()


def test_an_address_needs_the_ray_executor(capsys):
    assert cli.main(["sweep", str(QUICK), "--address", "127.0.0.1:6379"]) == 2
    assert "--address: a Ray cluster's address; give it with --executor ray" in (
        capsys.readouterr().err)


def test_a_chunk_whose_worker_ends_every_time_is_named_and_other_errors_are_not():
    ray = pytest.importorskip("ray")
    from gridjax import ray_executor

    executor = object.__new__(ray_executor.RayExecutor)  # what it says needs no cluster
    assert executor.lost(ray.exceptions.WorkerCrashedError()).startswith(
        "a chunk's Ray worker ended 4 times (WorkerCrashedError")
    assert executor.lost(ValueError("a map with no path")) is None
    with pytest.raises(ValueError, match="give the cluster's head as host:port"):
        ray_executor._check_reachable("head-without-a-port")
