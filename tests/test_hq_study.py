"""The hierarchical agent's readings study (gridjax.thesis.hq_study), at a tiny scale."""

import math

import pytest

from gridjax import cli
from gridjax.thesis import hq_study

SCALE = hq_study.Scale(table_size=8, table_episodes=3, sizes=(8,), size_episodes=3)
"""One map side and episode count: every sweep of the study is then one program per agent
kind and options (compiled once, then loaded from the session's cache)."""
FACTORS = (("redirect_after", {"never": {}, "10": {"redirect_after": 10}}),)


def test_the_distance_to_the_thesis_is_zero_at_its_numbers_and_grows_in_log_ratio():
    row = dict(average_time=67.9, best_performance=42.0, optimal_distance=29.0,
               sizes={"16": dict(ratio=1.0), "64": dict(ratio=10.0)})
    assert hq_study.distance(row) == pytest.approx(0.0)
    twice = dict(row, average_time=2 * 67.9, sizes={"64": dict(ratio=5.0)})
    assert hq_study.distance(twice) == pytest.approx(2 * math.log(2) / 3)


def test_the_study_runs_one_factor_at_a_time_resumes_and_tabulates(tmp_path):
    steps = []
    summary = hq_study.run(tmp_path, trials=2, workers=0, scale=SCALE, factors=FACTORS,
                           on_step=lambda *step: steps.append(step))
    assert steps == [(0, "base", "described"), (1, "redirect_after", "described")]
    labels = [row["label"] for row in summary["readings"]]
    assert labels == ["described", "redirect_after=10"]
    assert summary["best"] in labels
    for row in summary["readings"]:
        size = row["sizes"]["8"]
        assert size["ratio"] == pytest.approx(size["qlambda_average_time"]
                                              / size["average_time"])
        assert size["ratio_ci"][0] <= size["ratio"] <= size["ratio_ci"][1]
        assert row["trials"] == 2 and row["episodes"] == 3
    table = (tmp_path / "summary.md").read_text()
    assert "`redirect_after=10`" in table and "thesis" in table
    assert (tmp_path / "summary.csv").read_text().count("\n") == 3
    again = hq_study.run(tmp_path, trials=2, workers=0, scale=SCALE, factors=FACTORS)
    assert again["readings"] == summary["readings"]


def test_the_command_line_names_the_study():
    args = cli.build_parser().parse_args(["hq-study", "--trials", "3", "--quiet"])
    assert args.trials == 3 and args.out == "reproduction/results/hq_study"
    assert not args.confirm and cli.build_parser().parse_args(["hq-study", "--confirm"]).confirm


def test_readings_are_confirmed_with_the_goals_verdicts(tmp_path):
    summary = hq_study.confirm([{}, {"redirect_after": "10"}], tmp_path, trials=2, workers=0,
                               scale=SCALE)
    for row in summary["readings"]:
        goal = row["goal"]
        assert goal["average_time"] == (row["average_time"] <= 100)
        assert goal["met"] == all(v for k, v in goal.items() if k != "met")
    assert "the goal (average ≤ 100" in (tmp_path / "summary.md").read_text()
