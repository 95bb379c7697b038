"""The README's examples run as printed."""

import pathlib
import re

import matplotlib

from gridjax import sweep

matplotlib.use("Agg")


def test_readme_examples_run(capsys, monkeypatch, tmp_path):
    root = pathlib.Path(__file__).parents[1]
    examples = re.findall(r"```python\n(.*?)```", (root / "README.md").read_text(), re.S)
    assert len(examples) == 8
    monkeypatch.chdir(root)  # the examples read sweeps/ from the checkout
    monkeypatch.setattr(sweep, "RESULTS_ROOT", tmp_path)  # and write results elsewhere
    for example in examples:
        exec(compile(example, "README.md", "exec"), {})
    out = capsys.readouterr().out
    assert "optimal distance:" in out and "average_time" in out
    assert (tmp_path / "quick-small" / "summary.csv").exists()
    assert "episodes ended per update, first and last:" in out
    assert "frame: (128, 128, 3)" in out and "batch: (16, 2) (16,)" in out
    assert "value map: max Q and the greedy action" in out
    assert "True 10" in out  # the reported hierarchical agent's redirections
    assert "16 corridor N-S" in out  # the MLP feature detector's states and a class
