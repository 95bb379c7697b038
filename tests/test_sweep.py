"""The sweep engine end to end: the README's main job, its results directory, show, plot,
validate, resume after SIGKILL, atomic writes and bad input."""

import csv
import json
import os
import queue
import shutil
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import jax
import numpy as np
import pytest

from gridjax import cli, metrics, pool, results, scheduling, sweep
from gridjax.thesis import published

ROOT = Path(__file__).parents[1]
TINY = """
name = "tiny"
seed = 3
trials = 12
episodes = 4
thesis = "Table 6.1"

[env]
size = 8
max_steps = 60
maps = "per_trial"

[agent]
name = "qlambda"

[[vary]]
param = "agent.alpha"
values = [0.1, 0.7]
keep = "best"

[[vary]]
param = "agent.epsilon"
values = [0.05, 0.3]
keep = 0.05
"""


@pytest.fixture(scope="module")
def quick(tmp_path_factory):
    """The README's main job, ``gridjax sweep sweeps/quick.toml``, into a temporary
    directory, with its progress output."""
    out = tmp_path_factory.mktemp("quick") / "quick"
    log = tmp_path_factory.mktemp("log") / "stderr.txt"
    with open(log, "w") as stream:
        progress = cli._Progress(quiet=False, stream=stream)
        sweep.run(sweep.load_config(ROOT / "sweeps/quick.toml"), out, on_progress=progress,
                  workers=0)
    return out, log.read_text()


def test_quick_sweep_writes_every_file(quick):
    out, log = quick
    for name in ("config.json", "steps.npz", "summary.csv", "manifest.json"):
        assert (out / name).stat().st_size > 0
    assert sorted(p.name for p in (out / "plots").glob("*.png")) == [
        "curves_group0.png", "curves_group1.png", "group0_agent_alpha.png",
        "group1_agent_epsilon.png"]
    res = results.load(out)
    assert res.steps.shape == (4, 16, 40) and res.optimal.shape == (4, 16)
    assert (res.steps >= 1).all() and (res.optimal >= 1).all()
    manifest = res.manifest
    assert manifest["agent_steps"] == res.steps.sum() and manifest["useful_steps_per_s"] > 0
    assert 0 < manifest["lane_utilisation"] <= 1 and manifest["compile_s"] > 0
    assert manifest["jax"] and manifest["gridjax"]
    assert "64/64 trials" in log.splitlines()[-1]  # not a terminal: log lines


def test_summary_holds_the_metrics_of_the_steps(quick):
    out, _ = quick
    res = results.load(out)
    for row, steps, optimal in zip(res.summary, res.steps, res.optimal):
        expected = metrics.summarise(steps, optimal, cap=501)
        assert float(row["average_time"]) == pytest.approx(expected["average_time"], 1e-5)
        assert float(row["best_performance"]) == pytest.approx(expected["best_performance"],
                                                                1e-5)
        assert int(row["episodes_to_best"]) == expected["episodes_to_best"]
        assert float(row["average_time_ci_low"]) == pytest.approx(
            expected["average_time_ci"][0], 1e-5)
        assert float(row["capped_share"]) == pytest.approx(expected["capped_share"], 1e-5)


def test_the_best_alpha_is_kept_for_the_next_group(quick):
    res = results.load(quick[0])
    first = res.summary[:2]
    best = min(first, key=lambda row: float(row["average_time"]))["agent.alpha"]
    assert {row["agent.alpha"] for row in res.summary[2:]} == {best}
    # Trials of a group share their maps (per_trial), each group its own set.
    assert (res.optimal[0] == res.optimal[1]).all() and (res.optimal[2] == res.optimal[3]).all()


def test_show_plot_and_validate(quick, capsys):
    out, _ = quick
    assert cli.main(["show", str(out)]) == 0
    table = capsys.readouterr().out
    assert "avg time [95% CI]" in table and len(table.splitlines()) == 2 + 4
    for png in (out / "plots").glob("*.png"):
        png.unlink()
    assert cli.main(["plot", str(out)]) == 0
    assert len(list((out / "plots").glob("*.png"))) == 4
    assert cli.main(["validate", str(ROOT / "sweeps/quick.toml"), "--trials", "3"]) == 0
    assert "4 points x 3 trials x 40 episodes" in capsys.readouterr().out


def test_a_sweep_killed_mid_run_resumes_to_the_same_results(quick, tmp_path):
    """Killed with SIGKILL after its first chunk, run again, on 4 lanes rather than the
    fixture's 128: the same results as the uninterrupted run."""
    broken = tmp_path / "broken"
    # Four lanes: chunks of 8 jobs, four per group of 2 points x 16 trials, run one after
    # another in the command's own process.
    args = [sys.executable, "-m", "gridjax.cli", "sweep", str(ROOT / "sweeps/quick.toml"),
            "--lanes", "4", "--workers", "0", "--quiet", "--out", str(broken)]
    victim = subprocess.Popen(args, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 600
    while not list((broken / "chunks").glob("*.npz")) and time.monotonic() < deadline:
        time.sleep(0.02)
    victim.send_signal(signal.SIGKILL)
    victim.wait()
    assert 1 <= len(list((broken / "chunks").glob("*.npz"))) < 8
    assert not (broken / "manifest.json").exists()
    with pytest.raises(ValueError, match="unfinished"):
        results.load(broken)
    again = subprocess.run(args, capture_output=True, text=True, timeout=600)
    assert again.returncode == 0, again.stderr
    whole, resumed = results.load(quick[0]), results.load(broken)
    np.testing.assert_array_equal(whole.steps, resumed.steps)
    np.testing.assert_array_equal(whole.optimal, resumed.optimal)
    assert whole.summary == resumed.summary


def test_worker_processes_give_the_same_results(quick, tmp_path):
    """Chunks run in two worker processes (one core each), on 8 lanes: the same results as
    the fixture's run in this process on 128 lanes, and the progress reaches every trial.
    A second sweep on the same workers compiles nothing, and the plots they draw are the
    same."""
    seen = []
    cfg = sweep.load_config(ROOT / "sweeps/quick.toml")
    with sweep.Workers(2) as workers:
        out = sweep.run(cfg, tmp_path / "workers", lanes=8, workers=workers,
                        on_progress=lambda *args: seen.append(args))
        again = sweep.run(cfg.replace(seed=1), tmp_path / "again", lanes=8, workers=workers)
    whole, split = results.load(quick[0]), results.load(out)
    np.testing.assert_array_equal(whole.steps, split.steps)
    assert whole.summary == split.summary
    assert split.manifest["workers"] == 2
    assert 0 < split.manifest["worker_peak_rss_mb"] < 4096  # each worker's, not this one's
    assert seen[-1] == (64, 64, whole.manifest["agent_steps"])
    assert len(list((out / "chunks").glob("*.npz"))) == 4
    plots = lambda root: {p.name: p.read_bytes() for p in (root / "plots").glob("*.png")}
    assert plots(out) == plots(quick[0])  # drawn in the workers
    assert results.load(again).manifest["compile_s"] == 0
    with pytest.raises(ValueError, match="workers: -1"):
        sweep.Workers(-1)


def test_the_command_run_again_on_two_workers_takes_what_it_compiled_from_its_cache(
        quick, tmp_path):
    """The CLI keeps compiled programs in JAX's persistent cache: run again, a worker
    finds a piece there, and the other compiles it from the cache too (an executable the
    cache gave, handed over, ran without its kernels and failed). Both runs give the
    fixture's results."""
    env = dict(os.environ, GRIDJAX_CACHE=str(tmp_path / "cache"))
    for run in ("first", "again"):
        args = [sys.executable, "-m", "gridjax.cli", "sweep", str(ROOT / "sweeps/quick.toml"),
                "--lanes", "8", "--workers", "2", "--quiet", "--out", str(tmp_path / run)]
        done = subprocess.run(args, capture_output=True, text=True, timeout=600, env=env)
        assert done.returncode == 0, done.stderr
        np.testing.assert_array_equal(results.load(tmp_path / run).steps,
                                      results.load(quick[0]).steps)


def test_a_chunk_file_of_other_jobs_is_refused_on_resume(quick, tmp_path):
    """A chunk file holding other trials of the same points (a sweep cut into chunks
    another way) is refused, not merged into the results."""
    out = tmp_path / "copy"
    shutil.copytree(quick[0], out)
    path = sorted((out / "chunks").glob("*.npz"))[0]
    saved = results.load_arrays(path)
    results.save_arrays(path, **dict(saved, trial=saved["trial"][::-1]))
    with pytest.raises(ValueError, match="belongs to another sweep"):
        sweep.run(sweep.load_config(ROOT / "sweeps/quick.toml"), out, workers=0)


def test_a_truncated_or_damaged_chunk_file_is_run_again_on_resume(quick, tmp_path):
    """A chunk file cut short, one of noise and one with a field missing are run again,
    never trusted, to the results of the uninterrupted run."""
    out = tmp_path / "damaged"
    shutil.copytree(quick[0], out)
    (out / "manifest.json").unlink()
    cut, noise, partial = sorted((out / "chunks").glob("*.npz"))[:3]
    cut.write_bytes(cut.read_bytes()[:len(cut.read_bytes()) // 2])
    noise.write_bytes(b"\x00" * 64)
    results.save_arrays(partial, **{key: value for key, value in
                                    results.load_arrays(partial).items() if key != "steps"})
    sweep.run(sweep.load_config(ROOT / "sweeps/quick.toml"), out, workers=0)
    whole, redone = results.load(quick[0]), results.load(out)
    np.testing.assert_array_equal(whole.steps, redone.steps)
    assert whole.summary == redone.summary
    for path in (cut, noise, partial):
        assert set(results.load_arrays(path)) == set(results.CHUNK_FIELDS)


def test_a_second_sweep_into_a_directory_being_written_is_refused(tmp_path, capsys):
    """While one process holds a results directory's lock, a sweep into it refuses at
    once, naming the holder; a lock file whose holder has ended (a killed driver's) holds
    nothing."""
    config = tmp_path / "tiny.toml"
    config.write_text(TINY)
    out = tmp_path / "out"
    args = ["sweep", str(config), "--out", str(out), "--workers", "0", "--quiet"]
    sweep._claim(out, sweep.load_config(config))
    with results.Lock(out):
        assert cli.main(args) == 2
        holder = f"pid {os.getpid()} on {socket.gethostname()}"
        assert capsys.readouterr().err == (
            f"gridjax: error: results: {out} is being written by another sweep ({holder}); "
            f"wait for it to end, or choose another --out\n")
        assert not (out / "chunks").exists()
    (out / results.LOCK).write_text("pid 1 on a host long gone\n")
    assert cli.main(args) == 0
    assert not (out / results.LOCK).exists()


def test_a_results_directory_of_another_config_is_refused(tmp_path):
    config = tmp_path / "tiny.toml"
    config.write_text(TINY)
    out = tmp_path / "out"
    sweep._claim(out, sweep.load_config(config))
    other = sweep.load_config(config).replace(trials=5)
    with pytest.raises(ValueError, match="holds a sweep with another config"):
        sweep.run(other, out)
    (tmp_path / "stuff").mkdir()
    (tmp_path / "stuff" / "notes.txt").write_text("mine")
    with pytest.raises(ValueError, match="exists and is not a results directory"):
        sweep.run(other, tmp_path / "stuff")


def test_a_density_that_leaves_no_path_is_named_before_running(tmp_path, capsys):
    config = tmp_path / "dense.toml"
    config.write_text(TINY.replace("size = 8", "size = 8\ndensity = 0.9\nmax_attempts = 3"))
    assert cli.main(["sweep", str(config), "--out", str(tmp_path / "o"), "--quiet"]) == 2
    assert "env.density: 0.9 leaves no path from start to goal in 3 attempts" in (
        capsys.readouterr().err)


def test_bad_config_on_the_command_line(tmp_path, capsys):
    config = tmp_path / "bad.toml"
    config.write_text(TINY.replace("values = [0.1, 0.7]", "values = [0.1, 1.7]"))
    assert cli.main(["validate", str(config)]) == 2
    assert "vary[0].values: 1.7 is outside [0, 1]" in capsys.readouterr().err
    assert cli.main(["sweep", str(config), "--quiet"]) == 2


def test_writes_are_atomic(tmp_path, monkeypatch):
    target = tmp_path / "summary.csv"
    results.write_atomic(target, "old\n")

    def crash(source, destination):
        raise OSError("disk full")

    monkeypatch.setattr(os, "replace", crash)
    with pytest.raises(OSError):
        results.write_atomic(target, "new\n")
    assert target.read_text() == "old\n" and os.listdir(tmp_path) == ["summary.csv"]


def test_thesis_rows_go_beside_points_with_the_same_parameters():
    table = published.TABLES["Table 6.1"]
    getter = lambda row: (lambda path: row[path])
    # All fifteen points: row by row (the α group's best row reappears in the λ group).
    assert published.beside("Table 6.1", [getter(r) for r in table]) == table
    # Fewer points: the first row that agrees; none for parameters the thesis never ran.
    other = dict(table[9], lam=0.6)
    assert published.beside("Table 6.1", [getter(table[9]), getter(other)]) == [table[3], None]
    assert published.TABLES["Table 6.2"][0]["average_time"] == table[0]["average_time"]


def test_summary_rows_of_hand_made_steps(tmp_path):
    points = [{"index": 0, "group": 0, "label": "a", "values": {"agent.alpha": 0.5}},
              {"index": 1, "group": 0, "label": "a", "values": {"agent.alpha": 0.9}}]
    steps = np.array([[[10, 6, 4, 4], [20, 8, 6, 2]], [[5, 5, 5, 5], [5, 5, 5, 20]]])
    rows = results.summary_rows(points, steps, np.array([[3, 2], [4, 4]]), [20, 20])
    results.write_summary(tmp_path / "s.csv", rows)
    with open(tmp_path / "s.csv") as file:
        read = list(csv.DictReader(file))
    assert read[0]["average_time"] == "7.5" and read[0]["best_performance"] == "3"
    assert read[0]["episodes_to_best"] == "4" and read[1]["capped_share"] == "0.125"
    assert read[1]["agent.alpha"] == "0.9" and read[1]["trials"] == "2"
    assert json.loads(json.dumps(rows))  # plain values


def test_workers_starting_together_take_chunks_of_different_programs():
    assert scheduling.dealt(list("abcdef"), ["x", "x", "x", "y", "y", "z"]) == list("adfbec")


def test_a_free_worker_takes_the_longest_chunk_unless_another_is_compiling_it():
    """Table 6.1's second chunks of programs 0, 1, 2 waiting, as in one of its runs."""
    waiting = [sweep._Task({}, {}, (0,), program, 1, False, {}, f"p{program}c1")
               for program in (0, 1, 2)]
    choose = lambda seconds, held=(), compiling=(): waiting[scheduling.longest(
        waiting, seconds, set(held), set(compiling))].program
    assert choose({0: 7.9, 1: 5.5}) == 2  # no chunk of program 2 has ended: unknown
    assert choose({0: 7.9, 1: 5.5}, compiling={2}) == 0  # it would compile twice
    assert choose({0: 7.9, 1: 5.5, 2: 7.0}) == 0
    assert choose({0: 5.0, 1: 5.0, 2: 5.0}, held={1}) == 1  # ties: its own program
    assert choose({}, compiling={0, 1, 2}) == 0


def test_progress_that_comes_after_its_chunks_result_is_dropped():
    """A chunk's last progress message can come after its result: counted, it would count
    the chunk twice."""
    messages = queue.Queue()
    for message in [("ended.npz", 30, 9000), ("running.npz", 10, 2500)]:
        messages.put(message)
    seen, reported = [], set()
    scheduling.drain(messages, lambda *message: seen.append(message), reported,
                 ended={"ended.npz"})
    assert seen == [("running.npz", 10, 2500)] and reported == {"running.npz"}


def test_workers_take_the_xla_flags_of_the_process_that_makes_them(monkeypatch):
    """Not those of the fork server they start from, which may have started before."""
    sweep.Workers(1).close()  # the fork server runs, with the flags of before
    monkeypatch.setenv("XLA_FLAGS", "--xla_cpu_enable_fast_math=false")
    with sweep.Workers(1) as workers:
        (flags,) = workers.map(os.getenv, ["XLA_FLAGS"])
    assert flags.split() == ["--xla_cpu_enable_fast_math=false", pool.SMALL_LOOPS_FLAG]


def test_workers_share_executables_in_a_temporary_directory_and_take_the_cache_configured():
    """What workers compile they share in a temporary directory, removed when they close;
    JAX's persistent cache, where configured, is theirs too."""
    with sweep.Workers(1) as workers:  # the tests' session cache
        assert workers.settings["jax_compilation_cache_dir"] == jax.config.jax_compilation_cache_dir
        shared = Path(workers.shared)
        assert shared.is_dir()
    assert not shared.exists()


def test_points_share_a_program_by_kind_and_trace_class_across_the_groups_of_a_batch():
    """Short traces (γλ = 0.05, 0.09: 7 and 8 slots; 0.15: 10) get 8 or 16 slots; longer
    ones share the batch's longest (γλ = 0.81: 85 slots, rounded up to 88)."""
    cfg = sweep.config_from_dict({
        "name": "classes", "trials": 2, "episodes": 2, "env": {"size": 8},
        "agent": {"name": "qlambda", "lam": 0.5, "gamma": 0.9},
        "vary": [{"param": "agent.gamma", "values": [0.1, 0.3, 0.9], "keep": 0.9},
                 {"param": "agent.lam", "values": [0.1, 0.9], "keep": 0.9}]})
    points = cfg.points()
    assert sweep._batches(cfg.groups) == [[0, 1]]
    options = dict(lanes=4, narrowest=1, chunk_jobs=8)
    programs = sweep._programs(points, cfg, options)
    classes = {p.agent.capacities: [q.values for q in p.points] for p in programs}
    assert classes == {
        (8,): [{"agent.gamma": 0.1}, {"agent.gamma": 0.9, "agent.lam": 0.1}],
        (16,): [{"agent.gamma": 0.3}],
        (88,): [{"agent.gamma": 0.9}, {"agent.gamma": 0.9, "agent.lam": 0.9}]}
    # each program's agents keep their own parameters
    assert [float(g) for g in programs[0].agent_params.gamma] == [0.1, 0.9]


def test_groups_run_together_until_one_keeps_its_best_value():
    fixed, best = {"keep": 0.5}, {"keep": "best"}
    assert sweep._batches([fixed, best, fixed, fixed]) == [[0, 1], [2, 3]]
    assert sweep._batches([best, best]) == [[0], [1]]
    assert sweep._batches([fixed, fixed, best]) == [[0, 1, 2]]
