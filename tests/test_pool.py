"""The pool of lanes: a trial's result depends only on its job, never on the lane count,
the pool's size or the narrowing of the batch; lanes take new jobs; progress is reported
as the pool runs; a narrower batch is compiled only when reached."""

import functools
import types

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from gridjax import agents, maps, pool
from gridjax.pool import executables, planning, program, runner
from gridjax.env import EnvParams
from gridjax.trial import Trial

AGENT = agents.make("qlambda", epsilon=0.1)
EPISODES = 3
PARAMS = EnvParams(max_steps=60)


def jobs(n: int, seed: int = 0) -> pool.Jobs:
    """n jobs on 8x8 maps, with parameters that differ from job to job."""
    keys = jax.random.split(jax.random.key(seed), n)
    grids = jax.jit(jax.vmap(lambda k: maps.random_map(k, 8, 8, 0.2)))(keys)
    per_job = lambda tree: jax.tree_util.tree_map(lambda x: jnp.broadcast_to(x, (n,)), tree)
    agent_params = per_job(AGENT.params.replace(lam=0.5, gamma=0.9, epsilon=0.1, mu=1.0))
    agent_params = agent_params.replace(alpha=jnp.linspace(0.1, 0.9, n))
    env_params = per_job(PARAMS)
    return pool.Jobs(jax.random.split(jax.random.key(seed + 1), n), agent_params,
                     env_params, grids)


def take(jobs_, index):
    return jax.tree_util.tree_map(lambda x: x[index], jobs_)


def test_a_trial_gives_the_same_steps_alone_in_a_pool_of_ten_thousand_and_on_other_lanes():
    """Also: padding rows are not run, and lanes are counted."""
    many = jobs(10_000)
    reports = []
    with pool.reporting(lambda done, steps: reports.append((done, steps))):
        big = pool.run_pool(many, AGENT, EPISODES, 8, 8, dynamic=False, lanes=64,
                            narrowest=1, report=True)
    steps = np.asarray(big.steps)
    assert (steps >= 1).all() and (steps <= 61).all()
    assert int(big.useful_steps) == steps.sum()
    chosen = np.array([4321, 0, 17, 9999])
    few = take(many, chosen)
    run_few = lambda n_jobs: pool.run_pool(few, AGENT, EPISODES, 8, 8, n_jobs=n_jobs,
                                          dynamic=False, lanes=3, narrowest=2)
    four = run_few(4)  # 3 lanes over 4 jobs: a lane takes a second job, then narrows
    np.testing.assert_array_equal(np.asarray(four.steps), steps[chosen])
    alone = run_few(1)  # the other rows are padding, never run
    np.testing.assert_array_equal(np.asarray(alone.steps)[0], steps[4321])
    assert (np.asarray(alone.steps)[1:] == 0).all()
    assert int(alone.useful_steps) == steps[4321].sum()
    # Lane-steps computed: at least the useful ones, at most 3 per step of the longest job.
    assert steps[chosen].sum() <= float(four.lane_steps) <= 3 * steps[chosen].sum()
    # Progress came during the run, in order, and counts finished trials.
    assert len(reports) >= 2
    done = [d for d, _ in reports]
    assert done == sorted(done) and 0 < done[-1] <= 10_000
    assert [s for _, s in reports] == sorted(s for _, s in reports)


def by_hand(trial: Trial, jobs_: pool.Jobs):
    """Each job's trial run alone, step by step, with :meth:`Trial.next_episode` doing the
    whole of every episode start (the pool does a dynamic map's redraw apart)."""
    def alone(job):
        lane = trial.begin(job.key, job.grid, job.agent_params, job.env_params,
                           agent_state=job.agent_state)
        step = lambda lane: jax.lax.cond(lane.waiting, trial.next_episode, lambda x: x,
                                         trial.step(lane))
        return trial.finish(jax.lax.while_loop(trial.running, step, lane))

    return jax.jit(jax.vmap(alone))(jobs_)


def test_a_dynamic_trial_draws_the_maps_its_environment_would_in_a_pool():
    """The pool draws the maps due one lane at a time, before the vmapped episode starts;
    short capped episodes make several lanes wait at once."""
    n, episodes = 5, 4
    params = EnvParams(max_steps=12, dynamic_period=1, density=0.2)
    dynamic = jobs(n, seed=5)._replace(
        env_params=jax.tree_util.tree_map(lambda x: jnp.broadcast_to(x, (n,)), params))
    out = pool.run_pool(dynamic, AGENT, episodes, 8, 8, dynamic=True, lanes=3,
                        keep_final=True)
    expected = by_hand(Trial(AGENT, episodes, 8, 8, dynamic=True), dynamic)
    np.testing.assert_array_equal(np.asarray(out.env.grid), np.asarray(expected.env.grid))
    np.testing.assert_array_equal(np.asarray(out.steps), np.asarray(expected.steps))
    assert (np.asarray(out.env.episode) == episodes).all()
    changed = (np.asarray(out.env.grid) != np.asarray(dynamic.grid)).any(axis=(1, 2))
    assert changed.all()  # every trial ended on a map of its own drawing


def test_lanes_take_the_jobs_of_highest_priority_first_and_no_result_changes():
    for xp in (jnp, np):  # in a program, and on the host
        order = program.job_order(xp.array([3, 9, 3, 7, 9, 1]), 5, 6, xp=xp)  # the last: padding
        np.testing.assert_array_equal(np.asarray(order), [1, 4, 3, 0, 2, 5])
        np.testing.assert_array_equal(np.asarray(program.job_order(None, 2, 4, xp=xp)),
                                      [0, 1, 2, 3])
    some = jobs(7, seed=8)
    plain = pool.run_pool(some, AGENT, EPISODES, 8, 8, dynamic=False, lanes=2, narrowest=1)
    for priority in (jnp.arange(7), -jnp.arange(7), jnp.array([2, 0, 5, 5, 1, 9, 0])):
        ordered = pool.run_pool(some._replace(priority=priority), AGENT, EPISODES, 8, 8,
                                dynamic=False, lanes=2, narrowest=1)
        np.testing.assert_array_equal(np.asarray(ordered.steps), np.asarray(plain.steps))
        assert int(ordered.useful_steps) == int(plain.useful_steps)


def test_a_pool_inside_a_jit_cannot_report_progress():
    some = jobs(2)
    inside = jax.jit(lambda key: pool.run_pool(some._replace(key=key), AGENT, EPISODES, 8, 8,
                                               dynamic=False, report=True).steps)
    with pytest.raises(ValueError, match="report"):
        inside(some.key)


def test_small_loops_are_added_to_the_xla_flags_unless_backend_options_are_set():
    assert pool.with_small_loops("") == pool.SMALL_LOOPS_FLAG
    assert pool.with_small_loops("--xla_dump_to=x") == "--xla_dump_to=x " + pool.SMALL_LOOPS_FLAG
    mine = "--xla_backend_extra_options=xla_cpu_small_while_loop_byte_threshold=0"
    assert pool.with_small_loops(mine) == mine


def test_a_reported_pool_goes_to_the_narrowest_width_that_holds_its_busy_lanes(monkeypatch):
    """One job (the other rows padding) on widths 8, 4, 1, with narrower batches taken as
    free to compile: the pool, once a short first segment is timed, goes from 8 lanes to
    1, and the 4-lane batch, never reached, is never compiled."""
    monkeypatch.setattr(planning, "NARROW_COMPILE_SHARE", 0.0)
    monkeypatch.setattr(program, "REPORT_EVERY", 4)  # segments of 16 steps: the job outlasts one
    rows = jobs(16)
    run, seconds = pool.compile_pool(rows, AGENT, EPISODES, 8, 8, dynamic=False, lanes=8,
                                     narrowest=1, report=True)
    assert run.widths == (8, 4, 1) and 0 < run.compile_s <= seconds
    result = run(rows, 1)
    alone = pool.run_pool(take(rows, np.array([0])), AGENT, EPISODES, 8, 8, dynamic=False)
    np.testing.assert_array_equal(np.asarray(result.steps)[:1], np.asarray(alone.steps))
    assert int(result.useful_steps) == int(alone.useful_steps)
    compiled = {piece for piece, f in run.pieces.items()
                if not isinstance(f, functools.partial)}
    assert compiled == {("segment", 0), ("segment", 2), ("result", 2)}
    assert run.compile_s > seconds


def test_pools_sharing_executables_compile_each_piece_once(tmp_path, monkeypatch):
    """Two runs of one program sharing its pieces, as sweep workers do: the second lowers
    none of the pieces the first compiled (its widest batch, hand-out, narrower batches:
    no start, as it hands out jobs) and gives the same steps; a piece whose claimer gave
    up is compiled by the one that waited for it."""
    monkeypatch.setattr(planning, "NARROW_COMPILE_SHARE", 0.0)
    monkeypatch.setattr(program, "REPORT_EVERY", 4)
    rows = jobs(16)
    compile_ = lambda shared: pool.compile_pool(
        rows, AGENT, EPISODES, 8, 8, dynamic=False, lanes=8, narrowest=1, report=True,
        shared=executables.SharedExecutables(shared))[0]
    lowered = []
    lower = runner.Segmented._lower
    monkeypatch.setattr(runner.Segmented, "_lower",
                        lambda self, piece: lowered.append(piece) or lower(self, piece))
    first = compile_(tmp_path / "program")
    expected = first(rows, 9)
    compiled_first = set(lowered)
    assert {("segment", 0), ("hand_out", 0)} <= compiled_first
    assert ("begin", 0) not in compiled_first
    assert any(name == "segment" and index for name, index in compiled_first)  # narrowed
    lowered.clear()
    second = compile_(tmp_path / "program")
    result = second(rows, 9)
    assert compiled_first.isdisjoint(lowered) and second.compile_s < first.compile_s
    np.testing.assert_array_equal(np.asarray(result.steps), np.asarray(expected.steps))
    assert int(result.useful_steps) == int(expected.useful_steps)
    lowered.clear()
    given_up = executables.SharedExecutables(tmp_path / "given up")
    assert given_up.claim(("hand_out", 0))
    given_up.give_up(("hand_out", 0))
    third = compile_(tmp_path / "given up")
    assert ("hand_out", 0) in lowered
    np.testing.assert_array_equal(np.asarray(third(rows, 9).steps), np.asarray(expected.steps))


def test_pieces_kept_by_an_earlier_run_are_loaded_not_lowered(tmp_path, monkeypatch):
    """A run whose pieces are kept (as under JAX's persistent cache, see
    :func:`executables.kept_directory`) leaves them for a later run of the program, with
    claims of its own: that run lowers none of them and gives the same steps; a kept piece
    that no longer loads is compiled again (and kept again)."""
    monkeypatch.setattr(planning, "NARROW_COMPILE_SHARE", 0.0)
    monkeypatch.setattr(program, "REPORT_EVERY", 4)
    rows = jobs(16)
    compile_ = lambda run: pool.compile_pool(
        rows, AGENT, EPISODES, 8, 8, dynamic=False, lanes=8, narrowest=1, report=True,
        shared=executables.SharedExecutables(tmp_path / run, kept=tmp_path / "kept"))[0]
    lowered = []
    lower = runner.Segmented._lower
    monkeypatch.setattr(runner.Segmented, "_lower",
                        lambda self, piece: lowered.append(piece) or lower(self, piece))
    expected = compile_("first")(rows, 9)
    compiled_first = set(lowered)
    kept = {path.name for path in (tmp_path / "kept").iterdir()}
    assert kept == {f"{name}-{index}.exe" for name, index in compiled_first}
    lowered.clear()
    result = compile_("second")(rows, 9)
    assert lowered == []
    np.testing.assert_array_equal(np.asarray(result.steps), np.asarray(expected.steps))
    (tmp_path / "kept" / "segment-0.exe").write_bytes(b"damaged")
    result = compile_("third")(rows, 9)
    assert lowered == [("segment", 0)]
    np.testing.assert_array_equal(np.asarray(result.steps), np.asarray(expected.steps))
    assert (tmp_path / "kept" / "segment-0.exe").stat().st_size > len(b"damaged")


def test_a_reported_pool_with_a_short_tail_stays_wide():
    """Narrower batches as dear to compile as the widest, and a tail of a few short
    trials (16 jobs on 16 lanes: every lane begun on its job): the pool never narrows, nor
    compiles a narrower batch."""
    rows = jobs(16)
    run, _ = pool.compile_pool(rows, AGENT, EPISODES, 8, 8, dynamic=False, lanes=16,
                               narrowest=1, report=True)
    run._narrow_compile_s = 10 * run.compile_s
    result = run(rows, 5)
    alone = pool.run_pool(take(rows, np.arange(5)), AGENT, EPISODES, 8, 8, dynamic=False)
    np.testing.assert_array_equal(np.asarray(result.steps)[:5], np.asarray(alone.steps))
    # begun on its one job, fewer busy lanes than the next width: timed at 16 lanes first
    one = run(rows, 1)
    np.testing.assert_array_equal(np.asarray(one.steps)[0], np.asarray(alone.steps)[0])
    compiled = {piece for piece, f in run.pieces.items()
                if not isinstance(f, functools.partial)}
    assert compiled == {("segment", 0), ("result", 0)}


def test_a_reported_pool_hands_out_jobs_between_its_segments():
    """20 jobs on 16 lanes: the pool begins by hand-outs to lanes all free (four of four
    lanes each, no start compiled), the widest batch stops as lanes' trials end, the
    hand-out gives them the next jobs, and every trial's steps are those of the pool run
    as one program, which hands out in its loop."""
    rows = jobs(20)
    run, _ = pool.compile_pool(rows, AGENT, EPISODES, 8, 8, dynamic=False, lanes=16,
                               report=True)
    assert not isinstance(run.hand_out, functools.partial)  # compiled with the widest batch
    assert isinstance(run.begin, functools.partial)  # begun by hand-outs: no start
    hand_out, calls = run.hand_out, []
    run.hand_out = lambda *args: calls.append(args) or hand_out(*args)
    result = run(rows, 20)
    whole = pool.run_pool(rows, AGENT, EPISODES, 8, 8, dynamic=False, lanes=16)
    np.testing.assert_array_equal(np.asarray(result.steps), np.asarray(whole.steps))
    assert int(result.useful_steps) == int(whole.useful_steps)
    # four to begin, and four jobs beyond the lanes, at most four to a hand-out
    assert 5 <= len(calls) <= 8
    for n_jobs in (21, -1, 2.5):  # a job is a row
        with pytest.raises(ValueError, match=r"n_jobs: .* \[0, 20\]"):
            run(rows, n_jobs)
    with pytest.raises(ValueError, match="n_jobs"):
        pool.run_pool(rows, AGENT, EPISODES, 8, 8, n_jobs=21, dynamic=False)


def test_a_hand_out_waits_for_the_free_lanes_that_cost_least():
    """k = √(2·r·HAND_OUT_SECONDS / lane-step seconds), hand-computed, within 1 and the
    slots: r = 64 trials in 20,000 steps, and a lane-step of 2r·HAND_OUT_SECONDS/32
    seconds, gives √32 ≈ 5.7."""
    lane_step_s = 2 * (64 / 20_000) * planning.HAND_OUT_SECONDS / 32
    assert planning.hand_out_at(64, 20_000, lane_step_s, 32) == 6
    assert planning.hand_out_at(64, 20_000, lane_step_s, 4) == 4
    assert planning.hand_out_at(1000, 1000, 3e-8, 16) == 16  # trials of a step: every slot
    assert planning.hand_out_at(1, 10**6, 1e-6, 8) == 1
    assert planning.hand_out_at(0, 100, 1e-6, 8) == 1  # no trial has ended yet
    assert program.hand_out_slots(16) == 4 and program.hand_out_slots(2) == 1


def test_a_narrower_batch_holds_the_busy_lanes_it_has_no_room_for_until_lanes_free(
        monkeypatch):
    """16 jobs on widths 16 and 4: five long trials (exploring at every step, episodes of
    up to 100-400 steps) and eleven short ones (episodes of at most 5 steps), ``holds``
    taken as true wherever the count allows. Their trials unsettled (3 episodes), the
    first run waits for four busy lanes to narrow, compiling the 4-lane batch; the second,
    with that batch compiled, narrows once five are busy, holding one on the host, and
    puts it back when a lane is free. Every trial's steps are those of the pool run as
    one program."""
    monkeypatch.setattr(planning, "NARROW_COMPILE_SHARE", 0.0)
    monkeypatch.setattr(program, "REPORT_EVERY", 4)
    monkeypatch.setattr(planning, "holds", lambda remaining, width: len(remaining) <= width + 1)
    rows = jobs(16)
    caps = jnp.array([400, 300, 200, 100, 60] + [5] * 11, jnp.int32)
    rows = rows._replace(
        env_params=rows.env_params.replace(max_steps=caps),
        agent_params=rows.agent_params.replace(epsilon=jnp.where(caps > 5, 1.0, 0.1)))
    resumed = []
    resume = runner._resume_on_host
    monkeypatch.setattr(runner, "_resume_on_host",
                        lambda p, held: resumed.append(held.job.size) or resume(p, held))
    run, _ = pool.compile_pool(rows, AGENT, EPISODES, 8, 8, dynamic=False, lanes=16,
                               narrowest=4, report=True)
    assert run.widths == (16, 4)
    whole = pool.run_pool(rows, AGENT, EPISODES, 8, 8, dynamic=False, lanes=16)
    for held in (False, True):
        result = run(rows, 16)
        np.testing.assert_array_equal(np.asarray(result.steps), np.asarray(whole.steps))
        assert int(result.useful_steps) == int(whole.useful_steps)
        assert bool(resumed and resumed[-1] == 1) == held  # one lane held, put back


def test_a_batch_holds_busy_lanes_beyond_its_width_that_end_before_its_longest():
    """Hand-computed, on 4 lanes (one lane held at most): the held lane, 5 steps, takes
    the lane that frees first (10 steps) and ends at 15, before the longest (100); one of
    50 steps would end at 106 after a lane of 56."""
    assert planning.holds([100, 50, 40, 10, 5], 4)
    assert planning.holds([100, 95, 30, 20, 10], 4)
    assert planning.holds([100, 60, 58, 50, 45], 4)
    assert not planning.holds([100, 60, 58, 56, 50], 4)
    assert not planning.holds([100] * 5, 4)
    assert not planning.holds([100, 50, 40, 10, 5, 1], 4)  # two lanes to hold: at most one
    assert planning.holds([100, 50, 40], 4)  # room for all
    assert planning.holds([1000] + [10] * 9, 8)  # two held, each after a lane of 10


def test_a_busy_lanes_steps_left_are_its_current_episode_then_its_recent_mean():
    """Hand-computed, 20 episodes: a lane in its 17th episode, 25 steps in, whose last
    five took 10 steps each: 25 + 3·10; one whose last five were capped at 100, 40 steps
    in: 100 + 3·100; one of 30 steps an episode, at its start: 30 + 3·30; one in its 3rd
    episode, 7 steps in, whose two were capped: 100 + 17·100; one in its first, 1 step
    in: 1 + 19·1 (alone); a lane not busy: none."""
    steps = np.zeros((5, 20), np.int32)
    steps[0, :16] = [50] * 11 + [10] * 5
    steps[1, :16] = 100
    steps[2, :16] = 30
    steps[3, :2] = 100
    lanes = types.SimpleNamespace(episode=np.array([16, 16, 16, 2, 0]), steps=steps,
                                  env=types.SimpleNamespace(time=np.array([25, 40, 0, 7, 1])))
    remaining = lambda busy: planning.remaining_steps(lanes, np.array(busy), 20)
    np.testing.assert_array_equal(remaining([True, True, True, True, False]),
                                  [55, 400, 120, 100 + 17 * 100])
    np.testing.assert_array_equal(remaining([False, False, False, False, True]),
                                  [1 + 19 * 1])


def test_the_plan_of_widths_is_the_quickest_with_compiling():
    """Hand-computed: a lane-step costs 1 µs, widths 32 and 8 below 128."""
    plan = lambda remaining, compile_s: planning.plan(remaining, 128, (32, 8), 1e-6, compile_s)
    # one long trial, two short: 128 lanes for 1000 steps take 0.128 s, 8 lanes 0.008 s
    assert plan([1000, 10, 10], (0.01, 0.01)) == (8,)
    assert plan([1000, 10, 10], (1.0, 1.0)) == ()
    assert plan([1000, 10, 10], (0.0, 0.0)) == (8,)  # (32, 8) takes as long
    # three trials of 100000 steps and 20 of 1000: 32 lanes until 8 are busy, then 8
    # (0.032 + 0.792 s and two compiles), or 128 lanes until 8 are busy (0.128 + 0.792 s)
    stuck = [100_000] * 3 + [1000] * 20
    assert plan(stuck, (0.01, 0.01)) == (32, 8)
    assert plan(stuck, (0.2, 0.2)) == (8,)
    assert plan(stuck, (0.0, 10.0)) == (32,)


def test_lane_widths():
    assert pool.lane_widths(128, 1000, 64) == (128, 64)
    assert pool.lane_widths(128, 1000, 8) == (128, 32, 8)
    assert pool.lane_widths(128, 100, 8) == (100, 32, 8)
    assert pool.lane_widths(128, 1000, 1) == (128, 64, 16, 4, 1)
    assert pool.lane_widths(128, 40, 16) == (40, 16)
    assert pool.lane_widths(128, 40) == (40,)
    assert pool.lane_widths(128, 10, 16) == (10,)


def test_a_job_with_an_agent_state_runs_as_a_trial_begun_from_it():
    """A job's ``agent_state`` (here each job's tables after a first trial) is where its
    trial starts: the pool gives what ``Trial.begin(..., agent_state=...)`` followed by
    the trial alone gives, and not what a fresh start gives (jobs without an agent state,
    as in the tests above)."""
    first = jobs(5, seed=3)
    trained = pool.run_pool(first, AGENT, EPISODES, 8, 8, dynamic=False, keep_final=True)
    again = first._replace(key=jax.random.split(jax.random.key(9), 5),
                           agent_state=trained.agent)
    out = pool.run_pool(again, AGENT, EPISODES, 8, 8, dynamic=False, lanes=3, narrowest=2,
                        keep_final=True)
    expected = by_hand(Trial(AGENT, EPISODES, 8, 8, dynamic=False), again)
    np.testing.assert_array_equal(np.asarray(out.steps), np.asarray(expected.steps))
    # The tables agree to rounding: the two programs are compiled differently.
    np.testing.assert_allclose(np.asarray(out.agent.q), np.asarray(expected.agent.q),
                               rtol=1e-5, atol=1e-6)
    fresh = pool.run_pool(again._replace(agent_state=None), AGENT, EPISODES, 8, 8,
                          dynamic=False, lanes=3, narrowest=2)
    assert not np.array_equal(np.asarray(fresh.steps), np.asarray(out.steps))
