"""Beyond the thesis (gridjax.thesis.beyond): paired comparisons computed by hand, every
question's config holds its agents, and a tiny run reaches REPRODUCTION.md."""

from pathlib import Path

import numpy as np
import pytest

from gridjax import results
from gridjax.thesis import beyond, report
from test_reproduce import ROOT, tiny


def _results(steps: dict) -> results.Results:
    """A finished sweep of labels × dynamic periods with the given steps[trial, episode]."""
    points, arrays = [], []
    for (label, period), per_trial in steps.items():
        points.append(dict(index=len(points), group=0, label=label,
                           values={"env.dynamic_period": period}))
        arrays.append(per_trial)
    return results.Results(Path("x"), np.asarray(arrays, float), np.zeros((len(points), 2)),
                           points, [], {}, {})


def test_comparisons_are_paired_by_trial_and_computed_as_stated():
    base = np.array([[100, 300], [20, 40], [50, 70]])  # trial means 200, 30, 60
    res = _results({("a", 1): base, ("b", 1): base // 2, ("a", 5): base, ("b", 5): base,
                    ("c", 1): base[::-1] * 1.0})
    halved, same = beyond.compare(res, "a", "b")
    assert halved["values"] == {"env.dynamic_period": 1} and halved["trials"] == 3
    assert halved["improvement"] == pytest.approx((0.5, 0.5, 0.5))
    assert halved["baseline"][0] == pytest.approx(290 / 3) and halved["verdict"] == "faster"
    assert same["improvement"] == (0.0, 0.0, 0.0)
    assert same["verdict"] == "no significant difference"
    # the same trial means in another order: equal on average, but not paired trial by trial
    (shuffled,) = beyond.compare(res, "a", "c")
    assert shuffled["improvement"][0] == pytest.approx(0.0)
    assert shuffled["improvement"][1] < -0.5 and shuffled["improvement"][2] > 0.5
    (slower,) = beyond.compare(_results({("a", 1): base // 2, ("b", 1): base}), "a", "b")
    assert slower["improvement"][0] == pytest.approx(-1.0) and slower["verdict"] == "slower"


def test_every_question_names_agents_of_its_config():
    for question in beyond.QUESTIONS:
        cfg = beyond.configs((question,))[question.experiment]
        labels = {table["label"] for table in cfg.agent_tables}
        assert {question.baseline, *question.candidates} <= labels, question.experiment
        assert not cfg.thesis  # not one of the thesis's results, which reproduce runs


def test_a_tiny_run_is_summarised_into_the_report(tmp_path):
    question = next(q for q in beyond.QUESTIONS if q.experiment == "forgetting")
    cfg = tiny(beyond.configs((question,))["forgetting"])
    out = tmp_path / "results" / "beyond"
    beyond.run(out, questions=(question,), experiments={"forgetting": cfg}, workers=0)
    summary = (out / "summary.md").read_text()
    assert question.text in summary and summary.count("| fq-episode |") == 2 * 2
    text = report.render(tmp_path / "results", ROOT)
    assert "## Beyond the thesis" in text and question.text in text
    empty = report.render(tmp_path / "nothing", ROOT)
    assert "## Beyond the thesis\n\nNot run" in empty
