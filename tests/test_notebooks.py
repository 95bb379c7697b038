"""The notebooks run top to bottom, with small sizes set in their "parameters" cell."""

import os
import pathlib

import pytest

nbformat = pytest.importorskip("nbformat")
nbclient = pytest.importorskip("nbclient")

ROOT = pathlib.Path(__file__).parents[1]


def execute(name: str, parameters: str, tmp_path) -> list[str]:
    """Run ``notebooks/<name>`` in a fresh kernel of this interpreter, its parameters cell
    replaced by ``parameters`` and its working directory ``tmp_path``; return the text and
    HTML of every cell's outputs."""
    notebook = nbformat.read(ROOT / "notebooks" / name, as_version=4)
    cell = next(c for c in notebook.cells if "parameters" in c.metadata.get("tags", []))
    cell.source = parameters
    # Headless figures; this checkout's gridjax; XLA's quickest compiles, since a notebook
    # at these sizes spends its time compiling, not running.
    env = dict(os.environ, MPLBACKEND="Agg",
               PYTHONPATH=os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]),
               XLA_FLAGS=(os.environ.get("XLA_FLAGS", "")
                          + " --xla_backend_optimization_level=0").strip())
    client = nbclient.NotebookClient(notebook, timeout=300, kernel_name="python3",
                                     resources={"metadata": {"path": str(tmp_path)}})
    client.execute(env=env)
    texts = []
    for cell in notebook.cells:
        for output in cell.get("outputs", []):
            texts.append(output.get("text", "") + str(output.get("data", {}).get(
                "text/html", "")) + str(output.get("data", {}).get("text/plain", "")))
    return texts


def test_explore_notebook_runs(tmp_path):
    out = "\n".join(execute("explore.ipynb", "SIZE = 8\nEPISODES = 20\nTRIALS = 3\nSEED = 0",
                            tmp_path))
    assert "average time" in out and "now at" in out
    assert "<script" in out  # the animation, as HTML
    assert "Error" not in out


def test_sweeps_notebook_runs(tmp_path):
    out = "\n".join(execute("sweeps.ipynb", "TRIALS = 3\nEPISODES = 10\nSIZE = 8\n"
                            f"OUT_DIR = {str(tmp_path / 'sweep')!r}", tmp_path))
    assert "Error" not in out
