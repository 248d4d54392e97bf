"""The notebooks: each ``notebooks/NAME.py`` (jupytext percent script, the reviewed source) is in
sync with its paired ``notebooks/NAME.ipynb``, and the notebook runs and computes the physics
it shows.

Execution: nbclient runs the ``.ipynb`` top to bottom in a python3 kernel of this interpreter,
with ``DNNISM_TEST_MODE=1`` (notebooks read it to pick short runs) and the notebook's folder
as the working directory; each cell may take up to CELL_TIMEOUT seconds. A notebook collects
its figures in a dict (``RESULTS[name]`` names it); the test reads that dict back from the
kernel and checks it with ``CHECKS[name]``. A notebook without a check fails.

Editing a notebook: edit the ``.py`` (or the ``.ipynb`` in Jupyter), then
``jupytext --sync notebooks/NAME.py`` (CONTRIBUTING.md, "Notebooks").
"""

import json
from pathlib import Path

import pytest

nbformat = pytest.importorskip("nbformat")
nbclient = pytest.importorskip("nbclient")
jupytext = pytest.importorskip("jupytext")
pytest.importorskip("ipykernel")

REPO = Path(__file__).resolve().parents[1]
NOTEBOOK_DIR = REPO / "notebooks"
NOTEBOOKS = sorted(NOTEBOOK_DIR.glob("*.ipynb"))
SCRIPTS = sorted(NOTEBOOK_DIR.glob("*.py"))
CELL_TIMEOUT = 600
PAIRING = "ipynb,py:percent"


def execute_notebook(path: Path, monkeypatch, extra_cells=()) -> "nbformat.NotebookNode":
    """Runs the notebook (plus ``extra_cells``, code appended at the end) in a fresh kernel;
    raises nbclient's CellExecutionError on failure."""
    monkeypatch.setenv("DNNISM_TEST_MODE", "1")
    monkeypatch.setenv("MPLBACKEND", "Agg")
    nb = nbformat.read(path, as_version=4)
    nb.cells.extend(nbformat.v4.new_code_cell(src) for src in extra_cells)
    client = nbclient.NotebookClient(nb, timeout=CELL_TIMEOUT, kernel_name="python3",
                                     resources={"metadata": {"path": str(path.parent)}})
    client.execute()
    return nb


def _cells(nb) -> list[tuple[str, str]]:
    return [(c.cell_type, c.source.strip()) for c in nb.cells]


# ---------------------------------------------------------------- pairing
def test_every_notebook_has_its_percent_script_and_back():
    assert NOTEBOOKS, "no notebooks/*.ipynb"
    assert {p.stem for p in NOTEBOOKS} == {p.stem for p in SCRIPTS}, "pair each .ipynb with a .py (jupytext)"


@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.name for p in NOTEBOOKS])
def test_notebook_and_script_are_in_sync(path):
    """Same cells (type and source) in the .ipynb and the .py; both declare the pairing; the
    committed .ipynb carries no outputs (reviewable diffs)."""
    script = path.with_suffix(".py")
    nb_ipynb = nbformat.read(path, as_version=4)
    nb_py = jupytext.read(script)
    assert nb_ipynb.metadata.get("jupytext", {}).get("formats") == PAIRING, path.name
    assert nb_py.metadata.get("jupytext", {}).get("formats") == PAIRING, script.name
    assert _cells(nb_ipynb) == _cells(nb_py), (
        f"{path.name} and {script.name} differ: run `jupytext --sync notebooks/{script.name}`")
    assert len(nb_py.cells) >= 2
    for c in nb_ipynb.cells:
        if c.cell_type == "code":
            assert not c.outputs and c.execution_count is None, f"{path.name}: clear the outputs before committing"


def test_the_sync_check_sees_an_edited_cell(tmp_path):
    """Negative control: a .py edited without re-syncing differs from its .ipynb."""
    script = SCRIPTS[0]
    edited = script.read_text().replace("# %%\n", "# %%\nx_edited = 1\n", 1)
    assert edited != script.read_text()
    (tmp_path / script.name).write_text(edited)
    assert _cells(jupytext.read(tmp_path / script.name)) != _cells(nbformat.read(script.with_suffix(".ipynb"),
                                                                                  as_version=4))


# ---------------------------------------------------------------- execution and physics
def check_ch5_dnn_ism(r: dict) -> None:
    """Chapter 5 (test mode: 2 s Duffing, 1 s Panda, 0.5 s emulation and mismatch runs)."""
    # §5.5.1: the integral sliding variable starts at 0 although x(t0) = 0 is off x* = [1.25, 0]
    # (the conventional sigma0 = C(x - x*) is -1.25): no reaching phase.
    assert r["duffing_sigma0_t0"] == -1.25
    assert r["duffing_sigma_t0"] == 0.0
    # from t0 the error follows the nominal dynamics e1'' + 2 e1' + e1 = 0 of (5.71), and sigma
    # stays a small fraction of |sigma0(t0)|
    assert r["duffing_max_dev_from_nominal"] < 0.02 * 1.25, r["duffing_max_dev_from_nominal"]
    assert r["duffing_max_abs_sigma"] < 0.05 * 1.25, r["duffing_max_abs_sigma"]
    # Fig. 5.4: the conventional SMC starts off the surface and, below rho = 0.803, does not
    # slide (spec-ch5 A2: >= 0.05 for rho <= 0.5, >= 0.01 for 0.75); more gain, smaller sigma
    assert r["smc_sigma_t0"] == [-1.25] * 4
    smc = r["smc_max_abs_sigma_last_1s"]
    assert min(smc[:3]) >= 0.05 and smc[3] >= 0.01, smc
    assert all(a > b for a, b in zip(smc, smc[1:])), smc
    assert min(smc) > 10 * r["duffing_max_abs_sigma_last_1s"], (smc, r["duffing_max_abs_sigma_last_1s"])
    # §5.5.2 Panda: sigma(t0) = 0 and e = q - q* follows e'' + Kd e' + Kp e = 0 from t0 (the
    # run starts at rest, e'(0) = -q*'(0) != 0) to within 1 % of that transient
    assert r["panda_failure"] is None
    assert r["panda_norm_sigma_t0"] == 0.0
    assert r["panda_max_norm_e_nominal"] > 0.05
    assert r["panda_max_dev_from_nominal"] < 0.01 * r["panda_max_norm_e_nominal"], r["panda_max_dev_from_nominal"]
    # §5.6: the average-control filter (5.67)-(5.68) smooths the torque
    assert r["hw_failure_filtered"] is None and r["hw_failure_unfiltered"] is None
    assert r["hw_max_abs_du_dt_filtered"] < 0.5 * r["hw_max_abs_du_dt_unfiltered"], r
    # model mismatch: both integral sliding modes (the wrong model S0, and no model) follow the
    # nominal dynamics; computed torque does not (wrong model: its error; exact model: h)
    dev = r["mismatch_max_dev_from_nominal"]
    e_scale = r["panda_max_norm_e_nominal"]
    assert dev["ISM, wrong model (S0)"] < 0.01 * e_scale and dev["DNN-ISM, no model"] < 0.01 * e_scale, dev
    assert dev["IDC, wrong model"] > 10 * dev["DNN-ISM, no model"], dev
    assert dev["IDC, exact model"] > 10 * dev["DNN-ISM, no model"], dev
    assert dev["IDC, wrong model"] > dev["IDC, exact model"], dev


#: notebook stem -> (the name of the dict of figures it fills, the check of that dict)
CHECKS = {"ch5_dnn_ism": ("ch5", check_ch5_dnn_ism)}


@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.name for p in NOTEBOOKS])
def test_notebook_runs_and_its_physics_holds(path, monkeypatch):
    assert path.stem in CHECKS, f"{path.name}: add its physics check to CHECKS (a notebook must claim something)"
    var, check = CHECKS[path.stem]
    probe = f"import json\nprint('NB-RESULTS ' + json.dumps({var}, default=str))"
    nb = execute_notebook(path, monkeypatch, extra_cells=[probe])
    errors = [o for c in nb.cells if c.cell_type == "code" for o in c.get("outputs", [])
              if o.get("output_type") == "error"]
    assert not errors
    text = "".join(o.get("text", "") for o in nb.cells[-1].outputs)
    (line,) = [ln for ln in text.splitlines() if ln.startswith("NB-RESULTS ")]
    check(json.loads(line[len("NB-RESULTS "):]))


def test_the_harness_runs_a_notebook_in_test_mode(tmp_path, monkeypatch):
    """Self-check of the harness on a two-cell notebook (kernel start, env, working directory,
    the installed package)."""
    nb = nbformat.v4.new_notebook()
    nb.cells = [
        nbformat.v4.new_code_cell("import os, pathlib\nmode = os.environ.get('DNNISM_TEST_MODE')\n"
                                  "here = pathlib.Path.cwd().name"),
        nbformat.v4.new_code_cell("import dnnism_drake; from dnnism_drake import diagrams\nprint(mode, here, 'duffing-smc' in diagrams.EXPERIMENTS)"),
    ]
    path = tmp_path / "probe" / "probe.ipynb"
    path.parent.mkdir()
    nbformat.write(nb, path)
    out = execute_notebook(path, monkeypatch, extra_cells=["print(2 + 2)"])
    text = "".join(o.get("text", "") for o in out.cells[1].outputs)
    assert text.strip() == "1 probe True"
    assert "".join(o.get("text", "") for o in out.cells[2].outputs).strip() == "4"
