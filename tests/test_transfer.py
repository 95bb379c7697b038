"""The knowledge-transfer experiment (§5.3): evaluation without learning leaves the tables
as they are, swapping is exact, the evaluation of the own tables is the trained agent's,
the summary is what the raw arrays give, and bad input is named. One tiny experiment
(3 pairs of 10x10 maps) serves every test, so each program compiles once."""

import json
import re

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from gridjax import cli, maps, pool, results
from gridjax.thesis import transfer, transfer_report
from gridjax.metrics import Z_95
from gridjax.trial import Trial

SETTINGS = transfer.Settings(pairs=3, train_episodes=10, eval_episodes=3, size=10,
                             max_steps=200)
EVAL = SETTINGS.eval_agent()
TRIAL = Trial(EVAL, 1, SETTINGS.size, SETTINGS.size, dynamic=False)
OWN, SWAPPED = transfer.OWN, transfer.SWAPPED


@jax.jit
def RUN(key, grid, state, agent_params, env_params):
    """The plain evaluation episode, one lane alone: a trial of one episode begun from
    ``state`` (a learner's state) and run to its end; returns the final lane."""
    lane = TRIAL.begin(key, grid, agent_params, env_params, agent_state=state)
    return jax.lax.while_loop(TRIAL.running, TRIAL.step, lane)


def outcome(lane):
    """(steps, capped) of a finished one-episode lane: capped if it did not end at the
    goal (block)."""
    return lane.steps[0], ~TRIAL.agent.episode_over(lane.env)


@pytest.fixture(scope="module")
def experiment(tmp_path_factory):
    """The trained agents (full states), and the experiment run into a directory."""
    root = tmp_path_factory.mktemp("transfer")
    grids, _ = transfer.draw_pairs(SETTINGS)
    # with progress reports, as transfer.run trains: the same compiled pool
    trained = transfer.train(SETTINGS, grids, on_progress=lambda *_: None)
    out = transfer.run(SETTINGS, root / SETTINGS.name)
    return dict(root=root, out=out, grids=grids, trained=trained,
                raw=results.load_arrays(out / "raw.npz"),
                saved=results.load_arrays(out / "train.npz"),
                summary=json.loads((out / "summary.json").read_text()))


def agent(trained, pair, side):
    return jax.tree_util.tree_map(lambda x: jnp.asarray(x[pair, side]), trained.agent)


def test_alpha_zero_evaluation_leaves_the_tables_unchanged(experiment):
    state = agent(experiment["trained"], 0, 1)
    assert np.abs(np.asarray(state.low.q)).max() > 0  # trained tables, not zeros
    grid = experiment["grids"][0, 1]
    key = jax.random.key(3)
    lane = RUN(key, grid, state, EVAL.params, SETTINGS.env_params())
    assert int(lane.t) > 0
    np.testing.assert_array_equal(lane.agent.high.q, state.high.q)
    np.testing.assert_array_equal(lane.agent.low.q, state.low.q)
    # The same episode with learning on does change them: the check can fail.
    learning = SETTINGS.agent().params
    lane = RUN(key, grid, state, learning, SETTINGS.env_params())
    assert not np.array_equal(lane.agent.low.q, state.low.q)


def test_swapping_twice_gives_back_the_original(experiment):
    a, b = agent(experiment["trained"], 1, 0), agent(experiment["trained"], 1, 1)
    a1, b1 = transfer.swap_low(a, b)
    np.testing.assert_array_equal(a1.low.q, b.low.q)
    np.testing.assert_array_equal(b1.low.q, a.low.q)
    np.testing.assert_array_equal(a1.high.q, a.high.q)
    chex.assert_trees_all_equal(transfer.swap_low(a1, b1), (a, b))
    # condition_tables builds the same swap, vmapped over the four conditions.
    high, low = jax.vmap(transfer.condition_tables, in_axes=(None, None, None, 0))(
        a.high.q, a.low.q, b.low.q, jnp.arange(4))
    np.testing.assert_array_equal(low[SWAPPED], a1.low.q)
    np.testing.assert_array_equal(high[SWAPPED], a.high.q)
    np.testing.assert_array_equal(low[OWN], a.low.q)
    assert not np.asarray(low[2:]).any() and not np.asarray(high[3]).any()
    np.testing.assert_array_equal(high[2], a.high.q)


def test_own_evaluation_is_the_trained_agent_evaluated_directly(experiment):
    """Each 'own' episode of the pooled evaluation (from the tables saved after training,
    traces fresh) is the episode of the trained agent's own state, trace included."""
    raw, trained = experiment["raw"], experiment["trained"]
    np.testing.assert_array_equal(experiment["saved"]["low_q"], trained.agent.low.q)
    keys = transfer.eval_keys(SETTINGS)
    for pair in range(SETTINGS.pairs):
        for side in range(2):
            state = agent(trained, pair, side)
            for episode in range(SETTINGS.eval_episodes):
                lane = RUN(keys[pair, side, episode], experiment["grids"][pair, side],
                           state, EVAL.params, SETTINGS.env_params())
                steps, capped = outcome(lane)
                assert int(steps) == raw["steps"][pair, side, OWN, episode]
                assert bool(capped) == raw["capped"][pair, side, OWN, episode]


def test_a_low_level_swapped_with_an_identical_copy_changes_nothing(experiment):
    saved, raw = experiment["saved"], experiment["raw"]
    low = np.repeat(saved["low_q"][:, :1], 2, axis=1)  # both agents of a pair get a's low
    steps, capped, _, _ = transfer.evaluate_pairs(SETTINGS, experiment["grids"],
                                                  saved["high_q"], low)
    np.testing.assert_array_equal(steps[:, :, SWAPPED], steps[:, :, OWN])
    np.testing.assert_array_equal(capped[:, :, SWAPPED], capped[:, :, OWN])
    # a's own tables are as before; b's own is b's high level with a's low: b's old swap.
    np.testing.assert_array_equal(steps[:, 0, OWN], raw["steps"][:, 0, OWN])
    np.testing.assert_array_equal(steps[:, 1, OWN], raw["steps"][:, 1, SWAPPED])
    np.testing.assert_array_equal(steps[:, :, 2:], raw["steps"][:, :, 2:])


def test_a_learning_evaluation_starts_each_episode_from_the_given_tables(experiment):
    learn = transfer.Settings(**dict(SETTINGS.to_dict(), learn=True))
    assert learn.name == "described-goal_block-learn"
    params = learn.eval_agent().params
    assert params.high.alpha == params.low.alpha == 0.7 and params.low.epsilon == 0.05
    saved, trained = experiment["saved"], experiment["trained"]
    steps, _, _, _ = transfer.evaluate_pairs(learn, experiment["grids"], saved["high_q"],
                                             saved["low_q"])
    keys = transfer.eval_keys(SETTINGS)
    for episode in range(SETTINGS.eval_episodes):
        lane = RUN(keys[1, 0, episode], experiment["grids"][1, 0],
                   agent(trained, 1, 0), params, SETTINGS.env_params())
        assert int(lane.steps[0]) == steps[1, 0, OWN, episode]


def test_evaluation_compiles_once_for_a_batch_and_lanes_do_not_matter(experiment):
    """The pool's program compiles once for every batch of the same shape (the tables are
    data), and its results do not depend on the lane count."""
    saved, raw = experiment["saved"], experiment["raw"]
    run = lambda low: transfer.evaluate_pairs(SETTINGS, experiment["grids"],
                                              saved["high_q"], low, lanes=7)
    run(saved["low_q"])  # 7 lanes take the 72 jobs in turn
    compiled = pool.program.run_jit._cache_size()
    for low in (saved["low_q"], saved["low_q"][:, ::-1]):  # own tables, then swapped
        steps, capped, useful_steps, lane_steps = run(low)
        assert pool.program.run_jit._cache_size() == compiled
        order = [0, 1, 2, 3] if low is saved["low_q"] else [1, 0, 2, 3]
        np.testing.assert_array_equal(steps, raw["steps"][:, :, order])
        np.testing.assert_array_equal(capped, raw["capped"][:, :, order])
        assert useful_steps == steps.sum() <= lane_steps


def test_an_episode_that_reaches_the_goal_on_the_caps_step_is_not_capped(experiment):
    """With the cap set to an episode's length, that episode still ends at the goal; the
    longer ones are cut off there (their steps up to the cap are the same)."""
    saved, raw = experiment["saved"], experiment["raw"]
    ended = np.where(raw["capped"], 0, raw["steps"])
    cap = int(ended.max())
    assert 1 < cap < SETTINGS.cap and (raw["steps"] > cap).any()
    tight = transfer.Settings(**dict(SETTINGS.to_dict(), max_steps=cap))
    steps, capped, useful_steps, _ = transfer.evaluate_pairs(
        tight, experiment["grids"], saved["high_q"], saved["low_q"])
    np.testing.assert_array_equal(steps, np.minimum(raw["steps"], cap))
    np.testing.assert_array_equal(capped, raw["capped"] | (raw["steps"] > cap))
    assert not capped[ended == cap].any() and useful_steps == steps.sum()


def test_a_greedy_agent_that_loops_for_ever_is_cut_off_at_the_cap():
    """Fresh tables, ε = 0: every tie goes to North, the high level never changes its
    direction, and the agent stands against the top edge, far from the goal's block."""
    grid = maps.parse("\n".join(["." * 10] * 9 + ["G" + "." * 8 + "S"]))
    greedy = transfer.Settings(**dict(SETTINGS.to_dict(), greedy=True)).eval_agent()
    state = transfer.agent_state(TRIAL.learner, jnp.zeros(4 * 4), jnp.zeros(512 * 4))
    params = SETTINGS.env_params().replace(max_steps=60)
    lane = RUN(jax.random.key(0), grid, state, greedy.params, params)
    steps, capped = outcome(lane)
    assert int(steps) == 60 and bool(capped)
    np.testing.assert_array_equal(lane.env.position, [0, 9])
    assert transfer.Settings(variant="thesis").cap == 5001 and SETTINGS.cap == 200


def test_the_summary_is_what_the_raw_arrays_give(experiment):
    raw, summary = experiment["raw"], experiment["summary"]
    assert list(raw["conditions"]) == list(transfer.CONDITIONS)
    per_pair = raw["steps"].astype(float).mean(axis=(1, 3))

    def check(entry, samples):
        n = len(samples)
        half = Z_95 * samples.std(ddof=1) / np.sqrt(n)
        np.testing.assert_allclose(entry["mean"], samples.mean())
        np.testing.assert_allclose(entry["ci"], [samples.mean() - half,
                                                 samples.mean() + half])
        assert entry["n_pairs"] == n == SETTINGS.pairs

    for c, name in enumerate(transfer.CONDITIONS):
        entry = summary["conditions"][name]
        check(entry, per_pair[:, c])
        np.testing.assert_allclose(entry["capped_share"], raw["capped"][:, :, c].mean())
    assert (raw["steps"][raw["capped"]] == SETTINGS.cap).all()
    for a, b in transfer.DIFFERENCES:
        i, j = transfer.CONDITIONS.index(a), transfer.CONDITIONS.index(b)
        check(summary["differences"][f"{a}-{b}"], per_pair[:, i] - per_pair[:, j])
    check(summary["training"]["first_episode"], raw["train_steps"][:, :, 0].mean(axis=1))
    assert summary["settings"] == SETTINGS.to_dict()
    assert summary["verdict"]["label"] in (
        "no verdict", "completely transferable", "mostly successful", "inconclusive",
        "unsuccessful (no knowledge transferred)", "unsuccessful (large drop)")


def _summary(own, d_ci, gain_own_lo, gain_swapped_lo):
    d_mean = sum(d_ci) / 2
    return {"conditions": {"own": {"mean": own}},
            "differences": {"swapped-own": {"mean": d_mean, "ci": list(d_ci)}},
            "gain_over_untrained": {"own": {"ci": [gain_own_lo, 0]},
                                    "swapped": {"ci": [gain_swapped_lo, 0]}}}


@pytest.mark.parametrize("d_ci, gain_own, gain_swapped, label", [
    ((-10, 10), 50, 40, "completely transferable"),      # no significant drop
    ((2, 4), 50, 40, "completely transferable"),         # within 5 % of own (100)
    ((-10, 40), 50, 40, "inconclusive"),                 # too wide to call complete
    ((10, 30), 50, 40, "mostly successful"),             # a drop of 20 %
    ((40, 60), 50, 10, "unsuccessful (large drop)"),     # a drop of 50 %
    ((40, 60), 50, -5, "unsuccessful (no knowledge transferred)"),
    ((-10, 10), -5, -5, "no verdict"),                   # own no better than untrained
])
def test_verdict_thresholds(d_ci, gain_own, gain_swapped, label):
    assert transfer.verdict(_summary(100.0, d_ci, gain_own, gain_swapped))["label"] == label


def test_report_section_renders_every_condition(experiment, tmp_path):
    for path in (experiment["root"], experiment["out"]):
        text = transfer_report.report_section(path)
        assert text.startswith("## Knowledge transfer (§5.3)")
        for name in transfer.CONDITIONS:
            assert f"| {name} | {transfer.CONDITION_TEXT[name]} |" in text
        own = experiment["summary"]["conditions"]["own"]
        assert f"| {own['mean']:,.1f} |" in text and "swapped − own" in text
        assert f"**Verdict: {experiment['summary']['verdict']['label']}**" in text
        assert "3 pairs of 10×10 maps" in text
    with pytest.raises(ValueError, match="holds no finished transfer experiment"):
        transfer_report.report_section(tmp_path)


def test_a_finished_experiment_is_kept_and_a_stopped_one_resumes_after_training(
        experiment, tmp_path, monkeypatch):
    out = experiment["out"]
    before = (out / "summary.json").stat().st_mtime_ns
    assert transfer.run(SETTINGS, out) == out
    assert (out / "summary.json").stat().st_mtime_ns == before
    # A run stopped after training: the evaluation runs from train.npz, training does not.
    copy = tmp_path / "stopped"
    copy.mkdir()
    for name in ("config.json", "train.npz"):
        (copy / name).write_bytes((out / name).read_bytes())
    monkeypatch.setattr(transfer, "train", lambda *a, **k: pytest.fail("trained again"))
    transfer.run(SETTINGS, copy)
    assert json.loads((copy / "summary.json").read_text()) == experiment["summary"]
    other = transfer.Settings(**dict(SETTINGS.to_dict(), pairs=4))
    with pytest.raises(ValueError, match=r"other settings \(pairs\)"):
        transfer.run(other, out)


def test_the_command_line_runs_an_experiment(experiment, tmp_path, capsys):
    args = ["transfer", "--out", str(tmp_path), "--pairs", "3", "--train-episodes", "10",
            "--eval-episodes", "3", "--size", "10", "--max-steps", "200", "--quiet"]
    assert cli.main(args) == 0
    out = capsys.readouterr().out
    assert "swapped - own:" in out and str(tmp_path / SETTINGS.name) in out
    summary = json.loads((tmp_path / SETTINGS.name / "summary.json").read_text())
    assert summary == experiment["summary"]


@pytest.mark.parametrize("args, message", [
    (["--pairs", "0"], r"pairs: 0 is not an integer in \[1, inf\]"),
    (["--eval-episodes", "0"], r"eval_episodes: 0 is not an integer in \[1, inf\]"),
    (["--density", "1"], r"density: 1.0 is outside \[0, 1\)"),
    (["--density", "-0.1"], r"density: -0.1 is outside \[0, 1\)"),
    (["--variant", "fancy"],
     r"variant: 'fancy' is not one of \('thesis', 'described', 'reported'\)"),
    (["--termination", "goal"], r"termination: 'goal' is not one of"),
    (["--size", "1"], r"size: 1 is not an integer in \[2, inf\]"),
])
def test_bad_command_line_input_names_the_field(args, message, capsys):
    assert cli.main(["transfer", "--quiet"] + args) == 2
    err = capsys.readouterr().err
    assert err.startswith("gridjax: error: ")
    assert re.search(message, err), err
