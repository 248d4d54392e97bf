"""Executes every ``notebooks/*.ipynb`` top to bottom with nbclient (a python3 kernel of this
interpreter) and ``DNNISM_TEST_MODE=1``, so that notebooks pick short runs.

Notebooks read ``os.environ.get("DNNISM_TEST_MODE") == "1"`` to shorten their simulations. Each
cell may take up to CELL_TIMEOUT seconds. The notebooks run with their own folder as the
working directory.
"""

import os
from pathlib import Path

import pytest

nbformat = pytest.importorskip("nbformat")
nbclient = pytest.importorskip("nbclient")
pytest.importorskip("ipykernel")

REPO = Path(__file__).resolve().parents[1]
NOTEBOOKS = sorted((REPO / "notebooks").glob("*.ipynb"))
CELL_TIMEOUT = 600


def execute_notebook(path: Path, monkeypatch) -> "nbformat.NotebookNode":
    """Runs the notebook in a fresh kernel; raises nbclient's CellExecutionError on failure."""
    monkeypatch.setenv("DNNISM_TEST_MODE", "1")
    monkeypatch.setenv("MPLBACKEND", "Agg")
    # the kernel must import this checkout's `diagrams` package whatever the working directory
    monkeypatch.setenv("PYTHONPATH", os.pathsep.join(filter(None, [str(REPO), os.environ.get("PYTHONPATH")])))
    nb = nbformat.read(path, as_version=4)
    client = nbclient.NotebookClient(nb, timeout=CELL_TIMEOUT, kernel_name="python3",
                                     resources={"metadata": {"path": str(path.parent)}})
    client.execute()
    return nb


@pytest.mark.skipif(not NOTEBOOKS, reason="no notebooks/*.ipynb yet")
@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.name for p in NOTEBOOKS])
def test_notebook_runs(path, monkeypatch):
    nb = execute_notebook(path, monkeypatch)
    errors = [o for c in nb.cells if c.cell_type == "code" for o in c.get("outputs", [])
              if o.get("output_type") == "error"]
    assert not errors


def test_the_harness_runs_a_notebook_in_test_mode(tmp_path, monkeypatch):
    """Self-check of the harness on a two-cell notebook (kernel start, env, working directory)."""
    nb = nbformat.v4.new_notebook()
    nb.cells = [
        nbformat.v4.new_code_cell("import os, pathlib\nmode = os.environ.get('DNNISM_TEST_MODE')\n"
                                  "here = pathlib.Path.cwd().name"),
        nbformat.v4.new_code_cell("import diagrams, dnnism_drake\nprint(mode, here, 'duffing-smc' in diagrams.EXPERIMENTS)"),
    ]
    path = tmp_path / "probe" / "probe.ipynb"
    path.parent.mkdir()
    nbformat.write(nb, path)
    out = execute_notebook(path, monkeypatch)
    text = "".join(o.get("text", "") for o in out.cells[1].outputs)
    assert text.strip() == "1 probe True"
