"""The README's examples run as printed."""

import pathlib
import re


def test_readme_examples_run(capsys):
    readme = (pathlib.Path(__file__).parents[1] / "README.md").read_text()
    examples = re.findall(r"```python\n(.*?)```", readme, re.S)
    assert len(examples) == 2
    for example in examples:
        exec(compile(example, "README.md", "exec"), {})
    out = capsys.readouterr().out
    assert "optimal distance:" in out and "average_time" in out
