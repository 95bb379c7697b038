"""The gridjax command line."""

import subprocess
import sys

from gridjax import cli, maps


def test_map_prints_a_parseable_map_with_its_distance(capsys):
    assert cli.main(["map", "--height", "6", "--width", "9", "--seed", "2"]) == 0
    text, distance = capsys.readouterr().out.rsplit("\n", 2)[:2]
    grid = maps.parse(text)
    assert grid.shape == (6, 9)
    assert distance == f"optimal distance: {int(maps.optimal_distance(grid))} moves"

def test_bad_density_is_an_error_not_a_traceback(capsys):
    assert cli.main(["map", "--density", "1.5"]) == 2
    assert "density: 1.5 is outside [0, 1]" in capsys.readouterr().err

def test_console_script_help():
    out = subprocess.run([sys.executable, "-m", "gridjax.cli", "map", "--help"],
                         capture_output=True, text=True, check=True).stdout
    assert "--density" in out
