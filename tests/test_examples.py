"""The documented examples run (at a tiny size)."""

import pathlib
import subprocess
import sys

EXAMPLES = pathlib.Path(__file__).parents[1] / "examples"


def test_table_6_1_example_prints_its_three_measures():
    out = subprocess.run([sys.executable, str(EXAMPLES / "qlambda_table_6_1.py"), "--trials",
                          "3", "--episodes", "4", "--size", "8"],
                         capture_output=True, text=True, check=True, timeout=300).stdout
    for measure in ("average time to completion:", "best performance:",
                    "episodes to reach best:", "useful agent-steps/s"):
        assert measure in out
