"""The README's examples run as printed."""

import pathlib
import re

import matplotlib

matplotlib.use("Agg")


def test_readme_examples_run(capsys):
    readme = (pathlib.Path(__file__).parents[1] / "README.md").read_text()
    examples = re.findall(r"```python\n(.*?)```", readme, re.S)
    assert len(examples) == 5
    for example in examples:
        exec(compile(example, "README.md", "exec"), {})
    out = capsys.readouterr().out
    assert "optimal distance:" in out and "average_time" in out
    assert "episodes ended per update, first and last:" in out
    assert "frame: (128, 128, 3)" in out and "batch: (16, 2) (16,)" in out
    assert "value map: max Q and the greedy action" in out
