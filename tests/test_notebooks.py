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


def check_ch6_constraints(r: dict) -> None:
    """Chapter 6 (test mode: the 1.5 s tank runs at full length, 1.5 s of the Duffing MPC/ISM, the
    1.3 s window [14.8, 16.1] s of the planar Panda)."""
    import math

    import numpy as np

    # ---- scheme C built by hand (alternative xi/alpha reading, P17(c)), §6.3.4
    eps = r["tank_eps_sigma"]
    assert eps == 0.05
    assert r["tank_input_radius"] == pytest.approx(0.45 / 1.05, abs=1e-15)            # R9: 0.428571...
    for s in ("", "_literal"):
        assert r["tank_max_norm_u" + s] <= 0.5 + 1e-12, r["tank_max_norm_u" + s]           # R7, every sample
        assert r["tank_max_norm_u_qp" + s] <= 0.45 / 1.05 + 1e-12, r["tank_max_norm_u_qp" + s]
        assert r["tank_max_norm_sigma" + s] < eps, r["tank_max_norm_sigma" + s]             # R8, during learning
        assert r["tank_qp_fallbacks" + s] == 0                                               # QP feasible throughout
        assert r["tank_max_u_n_minus_u_qp" + s] == 0.0                                       # u_n,k = u_qp(t_k)
        assert r["tank_max_box_violation" + s] == 0.0 and r["tank_min_barrier_X_a" + s] > 0  # Thm 6.4: x in X_a
    # the barrier is evaluated at x (literal (6.58c)): x itself stays in X^_a on the samples
    assert r["tank_min_robust_barrier"] >= 0.0, r["tank_min_robust_barrier"]
    # the input constraint is active (the loop is not trivially inside the balls)
    assert r["tank_max_norm_u_qp"] > 0.99 * 0.45 / 1.05 and r["tank_max_norm_u"] > 0.45
    # R6 within 5 % of the barrier radius 0.275: phase 1 stops at the point of the robust boundary
    # nearest x* = [0.8, 0.4], phase 2 at the bottom of X^_a (x2 = 0.375 - 0.275), phase 3 at x*
    tol = 0.05 * 0.275
    b1 = np.array(r["tank_boundary_point_nearest_ref1"])
    assert np.linalg.norm(b1 - [0.65, 0.40]) < 0.005, b1
    assert np.linalg.norm(np.array(r["tank_x_end_phase1"]) - b1) < tol, r["tank_x_end_phase1"]
    assert abs(r["tank_x2_end_phase2"] - 0.10) < tol, r["tank_x2_end_phase2"]
    assert np.linalg.norm(np.array(r["tank_x_end_phase3"]) - [0.185, 0.185]) < tol, r["tank_x_end_phase3"]
    # P17(c): the literal xi(V) = 0.01 V leaves the tanks far from the boundary in phase 1
    assert np.linalg.norm(np.array(r["tank_x_end_phase1_literal"]) - b1) > 0.1, r["tank_x_end_phase1_literal"]
    # the packaged experiment (tank_cbf_qp) given the same controller is the hand-built loop
    for s in ("", "_literal"):
        assert r["tank_module_steps" + s] == 3000                                          # 1.5 s at 5e-4 s
        assert r["tank_module_max_dx_vs_hand" + s] <= 1e-12 and r["tank_module_max_du_vs_hand" + s] <= 1e-12
        assert r["tank_module_max_norm_sigma" + s] == pytest.approx(r["tank_max_norm_sigma" + s], rel=1e-9)
        assert r["tank_module_qp_failures" + s] == 0

    # ---- scheme B, duffing-mpc-ism (§6.2.3)
    # R10: the tightening (N - 1) T_s varsigma = 0.00475 in x1, varsigma = 0.005 in x2, (10 - 0.15)/1.05
    np.testing.assert_allclose(r["duffing_tightened_x_hi"], [1.8 - 0.00475, 1.57 - 0.005], rtol=0, atol=1e-12)
    np.testing.assert_allclose(r["duffing_tightened_u_hi"], [9.85 / 1.05], rtol=0, atol=1e-12)
    # R5: |u| <= 10 at every sample, x in X (on the whole run, not only after t_MPC), no failed solve
    assert r["duffing_u_hi"] == 10.0 and r["duffing_max_abs_u"] <= 10.0, r["duffing_max_abs_u"]
    assert r["duffing_max_state_violation"] == 0.0, r["duffing_max_state_violation"]
    assert r["duffing_mpc_failures"] == 0
    if r["duffing_duration"] >= 30.0:                     # full length: the plateaus of spec-ch6 §7
        assert abs(r["duffing_x1_end_0_10"] - 0.5) < 0.05, r["duffing_x1_end_0_10"]
        assert r["duffing_max_x1_10_20"] <= 1.8, r["duffing_max_x1_10_20"]
        assert abs(r["duffing_x1_end_20_30"] - 0.35) < 0.05, r["duffing_x1_end_20_30"]
    else:                                                 # short: x1 moves from 0 toward 0.5, no overshoot
        assert 0.1 < r["duffing_x1_end_0_10"] < 0.5, r["duffing_x1_end_0_10"]
    assert 0.0 < r["duffing_fraction_delta_1"] <= 1.0      # the MPC is used (R4 itself: reported, see the report)

    # ---- scheme A, panda-planar-constrained (§6.1.4)
    assert r["panda_failure"] is None
    assert r["panda_threshold_reading"] == "euclidean" and r["panda_d_star"] == pytest.approx(math.sqrt(0.05))
    # the reference leaves the box in the run (spec §7: on [15.47, 15.94] s, by up to 0.021 rad) ...
    assert r["panda_max_ref_violation_rad"] > 0.01, r["panda_max_ref_violation_rad"]
    # ... but the robot does not (R1), avoidance covers the reference's violation and starts near
    # the 14.88 s the threshold d* = sqrt(0.05) predicts on the reference
    assert r["panda_max_violation_rad"] == 0.0, r["panda_max_violation_rad"]
    assert r["panda_min_slack_rad"] > 0.0
    aw = r["panda_avoidance_windows"]
    for a, b in r["panda_ref_violation_windows"]:
        cover = [w for w in aw if w[0] <= a and w[1] >= b - 1e-3]
        assert cover, (aw, r["panda_ref_violation_windows"])
        assert abs(cover[0][0] - 14.88) < 0.05, cover
    # sigma is re-anchored at every mode change (6.7); tracking is tight before the avoidance (R1)
    assert r["panda_mode_switches"] >= 2 and r["panda_sigma_resets"] == r["panda_mode_switches"], r
    # (the test window starts on q*(14.8) with sigma = 0: measured 7e-6 rad; the full run from t = 0,
    # whose sigma reaches 0.12 early, measured 4.0e-3 rad)
    small = 1e-3 if r["panda_t_start"] > 0 else 1e-2
    assert r["panda_rms_q_err_before_avoidance"] < small, r["panda_rms_q_err_before_avoidance"]


#: notebook stem -> (the name of the dict of figures it fills, the check of that dict)
def check_ch7_observers(r: dict) -> None:
    """Chapter 7 (test mode: 3 s of the §7.4 observers, 0.3 s of the packaged experiment, 6.5 s of the
    SMC family)."""
    import math

    T = r["uio_duration"]
    # ---- §7.4 by hand: the fault reaching the plant is Delta u of §7.4; every observer starts on
    # its surface, sigma(t0) = 0 and x_hat(t0) = x(t0) (P7-4): no reaching phase
    assert r["uio_steps"] == round(T / 1e-4) and r["uio_max_fault_vs_profile"] == 0.0
    assert r["uio_u_t0"] == pytest.approx(4.5, abs=1e-12)                  # u = -3 (x1 - 1.5) at x(0) = 0
    assert set(r["uio_sigma_t0"]) == {"model", "A"}
    assert all(v == 0.0 for v in r["uio_sigma_t0"].values()) and all(v == 0.0 for v in r["uio_xhat_t0_err"].values())
    # model-based (S7a): the sampled sliding band. sigma_{k+1} = sigma_k + Ts (Delta u - rho sign sigma_k)
    # with |Delta u| <= delta_bar < rho keeps |sigma| <= Ts (rho + delta_bar) = 3.25e-5 from sigma(t0) = 0,
    # up to the O(Ts^2) mismatch between the plant's RK2 step and the observer's prediction
    band = r["uio_sigma_band_Ts_rho_dbar"]
    assert band == pytest.approx(1e-4 * (0.175 + 0.15), rel=1e-12)
    assert r["uio_max_abs_sigma_model"] <= band + 1e-7, (r["uio_max_abs_sigma_model"], band)
    assert r["uio_max_abs_sigma_model"] > 0.5 * band                                      # a real relay band
    # T7-1 on [1, T]; v_eq_hat - Delta u is the lag of the filter (7.7) on the two sinusoids plus at
    # most the filtered relay ripple rho Ts / mu
    lag, ripple = r["uio_fault_err_lag_prediction"], r["uio_relay_ripple_bound"]
    e = r["uio_rms_fault_err_model_1_T"]
    assert e <= 0.015 and 0.98 * lag <= e <= math.hypot(lag, ripple), (e, lag, ripple)
    assert r["uio_rms_state_err_model_1_T"] < 1e-3
    # DNN-ISM (S7b, reading A): the untrained network pushes sigma out of the band (a learning
    # transient well above varsigma), the weight law brings it back: |sigma| < varsigma = 1e-3 from t1 on
    vs = r["uio_varsigma"]
    assert vs == 1e-3 and r["uio_max_abs_sigma_A"] > 10 * vs, r["uio_max_abs_sigma_A"]
    assert r["uio_t1_A"] is not None and r["uio_t1_A"] <= T - 0.5, r["uio_t1_A"]
    assert r["uio_max_abs_sigma_A_last_0p5s"] < vs and r["uio_max_abs_sigma_A_last_1s"] <= 1e-2   # T7-2 level
    # x_hat -> x (T7-5 level on the last second, and closer than on [1, T])
    assert r["uio_rms_state_err_A_last_1s"] <= 1e-2
    assert r["uio_rms_state_err_A_last_1s"] < r["uio_rms_state_err_A_1_T"]
    if T < 5.0:
        # short run: the network has not learned f2 yet, so v_eq_hat estimates the lumped unknown input
        # Delta u + f2(x) - Phi_hat(x), not Delta u (B = 1): in the sliding mode the two differ only by
        # the filter lag
        assert r["uio_rms_dnn_drift_err_last_1s"] > 0.05, r["uio_rms_dnn_drift_err_last_1s"]
        assert r["uio_rms_lumped_err_A_last_1s"] <= 0.03, r["uio_rms_lumped_err_A_last_1s"]
        assert r["uio_rms_lumped_err_A_last_1s"] < 0.25 * r["uio_rms_fault_err_A_last_1s"], r
    else:
        # full length: T7-2..T7-5 on [5, 20] s (spec-ch7-8 §4.1)
        assert r["uio_max_abs_sigma_A_5_T"] <= 1e-2 and r["uio_corr_fault_A_5_T"] >= 0.9
        assert r["uio_rms_fault_err_A_5_T"] <= 0.10 and r["uio_rms_state_err_A_5_T"] <= 1e-2
    # ---- the packaged experiment is the hand-built diagram, sample for sample; readings A and B
    # give the same sigma, v_eq_hat and weights (T7-6) during the learning transient, not the same x_hat
    assert r["module_failure"] is None
    assert r["module_max_dx_vs_hand"] <= 1e-12 and r["module_max_dsigma_vs_hand"] <= 1e-12
    assert r["module_max_dveq_vs_hand"] <= 1e-12
    assert r["module_max_abs_sigma_A"] > 10 * vs
    assert r["module_max_diff_sigma_AB"] <= 1e-10 and r["module_max_diff_veq_AB"] <= 1e-10
    assert r["module_max_diff_weights_AB"] <= 1e-10
    assert r["module_max_diff_xhat_AB"] > 1e-6, r["module_max_diff_xhat_AB"]
    # ---- the SMC family on the Duffing (sigma = C (x - x*), the same for all four)
    smc, u = r["smc_max_abs_sigma_last_1s"], r["smc_max_abs_u_last_1s"]
    assert r["smc_sigma0_t0"] == {c: -1.25 for c in ("smc", "boundary_layer", "super_twisting", "dnn_ism")}
    # rho = 0.25 is below |x1*(1 - x1*^2)| + |h| = 0.803 that a first-order sliding mode needs: the relay
    # and the boundary layer stay bounded by rho and do not slide
    assert r["smc_rho"] == 0.25 and r["smc_sliding_gain_bound"] == pytest.approx(0.803125)
    assert r["smc_max_abs_u"]["smc"] == 0.25 and r["smc_max_abs_u"]["boundary_layer"] <= 0.25
    assert smc["smc"] > 0.05 and smc["boundary_layer"] > 0.05, smc
    if r["smc_duration"] >= 6.5:
        # the STA (same L = 0.25) has reached sigma = 0 (near 5.1 s) and holds the sampled 2-sliding
        # band O(Ts^2) = O(1e-8); its integral term supplies |u| ~ |d| >= 0.6 > rho
        assert smc["super_twisting"] <= 1e-6, smc
        assert smc["smc"] > 1e4 * smc["super_twisting"] and smc["boundary_layer"] > 1e4 * smc["super_twisting"]
        assert u["super_twisting"] > 2 * r["smc_rho"], u
    # the DNN-ISM: its integral sliding variable is 0 at t0 and practical sliding (< varsigma = 1e-3) at
    # the end; C (x - x*) converges along the nominal dynamics, far below the relay's
    assert r["smc_dnn_ism_sigma_ism_t0"] == 0.0
    assert r["smc_dnn_ism_max_abs_sigma_ism_last_1s"] < 1e-3, r["smc_dnn_ism_max_abs_sigma_ism_last_1s"]
    assert smc["dnn_ism"] < 0.1 * smc["smc"], smc


CHECKS = {"ch5_dnn_ism": ("ch5", check_ch5_dnn_ism), "ch6_constraints": ("ch6", check_ch6_constraints),
          "ch7_observers": ("ch7", check_ch7_observers)}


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
