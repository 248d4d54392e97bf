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


def check_ch8_fault_diagnosis(r: dict) -> None:
    """Chapter 8 (test mode: 2 s of the hand-built loop, FE3, FE4 and the YAML scenario, 4 s of FE5,
    3000 TD3 steps; the committed actor in every run)."""
    import math

    T, a = r["hand_duration"], math.radians(0.2)
    # ---- section 1: the loop of Fig. 8.2 built by hand is the packaged one (same seeds, same
    # integrator), sample for sample, and so is the panda-fd-fe4 experiment
    assert r["lib_failure"] is None and r["hand_steps"] == r["lib_steps"] == round(T / 1e-3)
    assert r["hand_max_dt_vs_lib"] == 0.0
    assert r["hand_max_diff_vs_lib_all"] <= 1e-12, r["hand_max_diff_vs_lib"]
    assert r["fe4_failure"] is None and r["fe4_module_max_diff_vs_hand"] <= 1e-12
    # the sensor (8.5a): the logged delta_q is FE4's, the rest of q_meas - q is the noise U(+-0.2 deg):
    # it fills the band and has the uniform law's std a / sqrt(3) (a Gaussian of the same bound
    # would exceed it; one of std a, 1.73x)
    assert r["fe4_max_delta_q_vs_entries"] == 0.0 and r["noise_amplitude"] == a
    assert 0.99 * a < r["fe4_max_abs_noise"] <= a, r["fe4_max_abs_noise"]
    assert abs(r["fe4_noise_std_over_uniform_std"] - 1.0) < 0.03, r["fe4_noise_std_over_uniform_std"]
    # p_e is the fault-free TCP of the true q (Ass. 8.5); the estimator block is the numpy actor
    # (8.15) on [p_e; q_meas] (8.14), the threshold flags (8.18) and the correction (8.19)
    assert r["fe4_max_p_e_vs_fk_true_q"] <= 1e-12
    assert r["fe4_max_dq_hat_vs_actor_forward"] <= 1e-12 and r["fe4_flags_equal_threshold_law"]
    assert r["fe4_max_q_c_vs_correction_law"] <= 1e-15
    # q_meas - q carries the fault (RMS sqrt(delta^2 + a^2/3) on the faulty joints, the noise a/sqrt(3)
    # on the others) ...
    rq = r["fe4_rms_q_meas_err"]
    faults = {2: -0.0309, 6: 0.1149}
    for j in range(1, 8):
        want = math.sqrt(faults.get(j, 0.0) ** 2 + a * a / 3.0)
        assert rq[j - 1] == pytest.approx(want, rel=0.05), (j, rq)
    # ... and while the robot is on the motion the actor was trained on (within 0.01 rad of the
    # fault-free run with the same noise; the start of the run), the correction (8.19) removes
    # joint 6's fault (measured: 0.003 of 0.115 rad) and no healthy joint is flagged. Later the loop
    # leaves that motion (the notebook's section 1; not asserted: a property of the committed actor)
    assert r["fe4_on_motion_bound"] == 0.01
    assert r["fe4_t_leaves_motion"] is None or r["fe4_t_leaves_motion"] >= 0.1, r["fe4_t_leaves_motion"]
    rc_on, f_on = r["fe4_rms_q_c_err_on_motion"], r["fe4_sensor_flag_rate_on_motion"]
    assert rc_on[5] < 0.1 * rq[5] and r["fe4_rms_dq_hat_err_on_motion"][5] < 0.1 * 0.1149, (rc_on, rq)
    assert f_on[5] >= 0.99 and max(f_on[j] for j in (0, 2, 3, 4, 6)) <= 0.05, f_on
    # ---- FE3 (Fig. 8.4, Table 8.2), no sensor fault, no estimator: q_c = q_meas = q + noise
    assert r["fe3_failure"] is None and r["fe3_max_abs_q_c_minus_q"] <= a
    # (8.13) the injected torque is M(q) delta_y with the true q; (8.30) delta_tau_hat = M(q_c) delta_y_hat
    assert r["fe3_max_abs_delta_tau"] > 1.0
    assert r["fe3_max_delta_tau_vs_M_q_delta_y"] <= 1e-9 * r["fe3_max_abs_delta_tau"]
    assert r["fe3_max_delta_tau_hat_vs_M_qc_dy_hat"] <= 1e-9 * r["fe3_max_abs_delta_tau"]
    # A8-2: on [0.5, T] the healthy joints 2, 5, 7 never flag (<= 1 %), the faulty 1, 3, 4, 6 do (>= 50 %)
    for sfx in ("", "_pi_alpha100", "_no_pi"):
        f = r[f"fe3_flag_rate{sfx}"]
        assert max(f[j - 1] for j in (2, 5, 7)) <= 0.01 and min(f[j - 1] for j in (1, 3, 4, 6)) >= 0.5, (sfx, f)
    # A8-1: the slew-feasible joints 1, 4 within 2x Table 8.2; P8-1: with alpha = 100 the injection
    # cannot follow joint 3's 7 sin(10 pi t) (slope 220 > alpha), with alpha raised to 240 it can
    e, e100 = r["fe3_rms_accel_fault_err"], r["fe3_rms_accel_fault_err_pi_alpha100"]
    table = {1: 0.2107, 3: 0.2698, 4: 0.5392, 6: 0.2234}
    assert all(e[j - 1] <= 2.0 * table[j] for j in (1, 4)), e
    assert r["fe3_alpha"][2] == pytest.approx(20.0 + r["fe3_slew_rate_bound"][2])       # alpha_r + max|d delta_y/dt|
    assert r["fe3_alpha_pi_alpha100"][2] == 100
    assert e[2] <= 1.5 and e[5] <= 1.5, e                                              # A8-1a
    assert e100[2] > 2.0 and e100[2] > 5 * e[2], (e100, e)
    assert all(v <= 2.0 * table[j] for j, v in zip((1, 3, 4, 6), (r["fe3_rms_accel_fault_err_no_pi"][j - 1]
                                                                     for j in (1, 3, 4, 6))))    # A8-1b
    # ---- FE4 through panda-fd-fe4: joint 6's fault (4.4x the threshold) is flagged on every sample
    assert r["fe4_sensor_flag_rate_expected"][5] == 1.0
    assert r["fe4_sensor_flag_rate"][5] >= 0.99, r["fe4_sensor_flag_rate"]
    # ---- FE5 (Table 8.4): joint 1's acceleration fault is tracked with alpha = 100 (A8-1), joint 7's
    # 5 sin(12 pi t) (slope 188) only with alpha raised (P8-1), measured from 3.5 s
    assert r["fe5_failure"] is None and r["fe5_duration"] >= 4.0
    e5, e5_100 = r["fe5_rms_accel_fault_err"], r["fe5_rms_accel_fault_err_pi_alpha100"]
    assert r["fe5_accel_window_start"][6] == 3.5 and r["fe5_alpha"][6] > 200 and r["fe5_alpha_pi_alpha100"][6] == 100
    assert e5[6] <= 1.5 and e5_100[6] > 2 * e5[6], (e5, e5_100)
    assert min(r["fe5_accel_flag_rate_faulty"]) >= 0.5, r["fe5_accel_flag_rate_faulty"]
    assert e5[0] <= 2.0 * 0.3226, e5                                                     # A8-1, joint 1
    # P8-9: the memoryless actor removes the -0.247 rad sensor step of joint 1 in the same sample
    # (uncorrected, q_c,1 - q_1 would jump by -0.247)
    assert abs(r["fe5_p8_9_q_c_jump"][0]) < 0.25 * 0.247, r["fe5_p8_9_q_c_jump"]
    # ---- section 3: the YAML scenario; the logged faults are the entries, the torque M(q) delta_y
    assert r["own_failure"] is None and r["own_entries"] == 3
    assert r["own_max_delta_q_vs_entries"] == 0.0 and r["own_max_delta_y_vs_entries"] == 0.0
    assert r["own_max_abs_delta_q"] == 0.08 and r["own_max_abs_noise"] <= a
    assert r["own_max_delta_tau_vs_M_q_delta_y"] <= 1e-12
    assert r["own_accel_flag_rate_j2_after"] >= 0.5, r["own_accel_flag_rate_j2_after"]
    # the 0.08 rad sensor step on joint 4 is estimated and flagged at once (its first 0.5 s; later
    # the loop drifts off the training motion as in FE4, not asserted)
    assert r["own_rms_dq_hat_err_j4_first_0p5s"] < 0.25 * 0.08, r["own_rms_dq_hat_err_j4_first_0p5s"]
    assert r["own_sensor_flag_rate_j4_first_0p5s"] >= 0.99, r["own_sensor_flag_rate_j4_first_0p5s"]
    # one ConfigError naming the entry, the field, its value and what is allowed
    err = r["own_bad_entry_error"]
    assert err is not None and "[1].joint=8" in err and "1..7" in err, err
    # ---- section 4: the committed actor (10 -> 64 -> 64 -> 7, bounds +-0.35 rad, its metadata)
    assert r["actor_is_default"], r["actor_file"]
    assert r["actor_file"].endswith("dnnism_drake/observers/data/drl_sensor_fault_actor.npz")
    assert r["actor_sizes"] == [10, 64, 64, 7] and r["actor_num_parameters"] == 5319
    assert r["actor_bounds"] == [-0.35, 0.35]
    meta = r["actor_metadata"]
    assert meta["trained_by"] == "TD3" and meta["seed"] == "0" and meta["steps"] == "800000", meta
    assert "train-sensor-fault-agent" in meta["command"] and "800000" in meta["command"], meta
    # P8-5: the memoryless estimator works on the motion it was trained on, not on other motions
    p85 = r["p8_5_mean_rms_err"]
    assert p85["test motion"] < 0.03 and p85["other regulations"] > 3 * p85["test motion"], p85
    # A8-4 (tiny training, test mode): the random policy's return is -890 +- 150 (spec §2.6); 3000
    # steps of TD3 (1000 of them random warm-up) beat it (deterministic actor, the same evaluation
    # episodes), and the second training episode's return is above the first's
    if "train_steps" not in r:
        return
    rnd = r["train_random_policy_return"]
    assert r["train_steps"] == 3000 and abs(rnd + 890.0) <= 150.0, rnd
    assert r["train_td3_return"] > rnd + 0.1 * abs(rnd), (r["train_td3_return"], rnd)
    rets = r["train_episode_returns"]
    assert len(rets) == 2 and rets[-1] > rets[0] and rets[0] == r["train_first_episode_return"], rets


def check_ch9_handover(r: dict) -> None:
    """Chapter 9 (test mode: one handover of the 1.5 kg tool, 7.8 s; otherwise the 90 s scenario
    of §9.3 and 20 s of the YAML scenario)."""
    import math

    # ---- section 1: the equations on the Panda's DH kinematics, no simulator
    # the ready pose is 0.243 m from p_h* (spec §3.2); the calibration R_h(t0) := R_e(q_ready) gives e_or = 0
    assert r["ready_norm_e_pos"] == pytest.approx(0.2435, abs=5e-4), r["ready_norm_e_pos"]
    assert r["ready_norm_e_or_calibration"] == 0.0
    # (9.10) and (9.12): with the tool's IMU target ||e_or|| is the angle of Rx(10 deg) Ry(20 deg) Rz(30 deg)
    assert r["tool_imu_rotation_vs_elementary"] <= 1e-12
    assert 0.6 < r["tool_rotation_angle_closed_form"] < 0.7
    assert r["ready_norm_e_or_tool"] == pytest.approx(r["tool_rotation_angle_closed_form"], abs=1e-9)
    # Algorithm 4 inverts Rodrigues (4.1) (to O(pi - alpha) on the alpha = pi branch); U2: e_or = alpha R_e omega
    assert r["alg4_roundtrip_max_R_err"] <= 1e-10 and r["alg4_max_angle_err"] <= 1e-9, r
    assert r["alg4_roundtrip_max_R_err_pi_branch"] <= 1e-6
    assert r["e_or_vs_angle_axis_max_err"] <= 1e-12
    # J = [J_p; J_o] is the derivative of the TCP pose (linear rows first, P2)
    assert r["jacobian_max_err_vs_fd"] <= 1e-8
    # U3 (desired - current signs): d||e||^2/ds = -2 ||J^T e||^2 along J^T e, also with a 0.67 rad e_or,
    # so one step of (9.13) reduces ||e||
    for label in ("calibration", "tool"):
        assert r["descent_rel_err"][label] <= 1e-6, r["descent_rel_err"]
        for key in ("step_0p6_norm_e", "step_0p05_norm_e"):
            before, after = r[key][label]
            assert after < before, (key, label, before, after)
    # the integrated reading (spec §2.7): kappa_int = 0.3 reaches eps_e in 50-300 steps, monotonically, at the
    # linear rate max_i |1 - kappa_int lambda_i(J J^T)|; 0.6 puts kappa lambda_max near 2: transient growth
    c3, c6 = r["clik"]["0.3"], r["clik"]["0.6"]
    assert c3["monotone"] and c3["steps_below_eps_e"] is not None and 50 <= c3["steps_below_eps_e"] <= 300, c3
    assert c3["kappa_lambda_max"] < 2.0 and c3["r_within_limits"] and c3["final_norm_e"] < 1e-5
    for c in (c3, c6):
        assert c["measured_rate"] is not None and c["predicted_rate"] < 1.0, c
        assert abs(c["measured_rate"] - c["predicted_rate"]) < 1e-5, c
    assert 1.5 < c6["kappa_lambda_max"] < 2.0 and not c6["monotone"] and c6["max_norm_e"] > 1.2 * c6["norm_e_0"], c6
    assert c6["steps_below_eps_e"] is not None and c6["steps_below_eps_e"] > 2 * c3["steps_below_eps_e"]

    # ---- section 2: panda-handover (test mode: the tool alone, 7.8 s)
    short = r["test_mode"]
    n = r["run_objects"]
    assert r["run_failure"] is None and r["run_reference_mode"] == "integrated"
    assert r["run_handovers_completed"] == n == (1 if short else 4), (r["run_handovers_completed"], n)
    assert len(r["run_grasp_times"]) == len(r["run_release_times"]) == n
    assert all(a < g < rel for a, g, rel in zip(r["run_available_times"], r["run_grasp_times"], r["run_release_times"]))
    assert all(0.0 < v <= 10.0 for v in r["run_time_to_reach_after_available"])           # A2
    # A3: sigma(t0) = 0 exactly (no reaching phase), practical sliding outside the events; C3/A4: the grasp knocks
    # sigma out of Omega_eps (the largest spike starts right after an event) and it returns within 3 s
    assert r["run_sigma_t0"] == 0.0 and r["run_eps_sigma"] == 0.3
    assert r["run_fraction_sigma_below_eps_outside_events"] >= 0.95, r["run_fraction_sigma_below_eps_outside_events"]
    assert r["run_max_sigma"] > r["run_eps_sigma"] and r["run_max_sigma_return_time_s"] <= 3.0
    assert 0.0 <= r["largest_spike_start_after_event_s"] <= 1.0, r["largest_spike"]
    # A5, A6, A7
    assert r["run_rho_hat_t0"] == 0.0 and r["run_min_rho_hat"] >= 0.0 and 0.0 < r["run_max_rho_hat"] <= 20.0
    assert r["run_max_abs_tau"] <= 40.0 and r["run_max_weight_norm_ratio"] <= 1.0
    assert r["run_joint_limit_violations"] == 0
    if short:
        assert r["run_final_pos_err_m"] is None and r["run_final_or_err_rad"] is None       # needs 5 s after the 4th release
    else:
        assert r["run_final_pos_err_m"] <= 0.005 and r["run_final_or_err_rad"] <= 0.06, r   # A2
    # the payload in the plant: exactly the object's mass while held, nothing otherwise (P15)
    assert r["payload_mass_held"] == [[mass] for mass in r["object_masses"]], r["payload_mass_held"]
    assert r["payload_mass_max_when_free"] == 0.0
    # still at q_place before the tool's release: the average command supplies the tool's weight, computed by Drake
    # and as J_p(q)^T m g at its CoM (the gravity compensation is robot-only, App. C.2; the ISM rejects tau_h)
    assert r["still_object"] == "tool" and r["still_max_abs_qdot"] < 0.1
    assert r["payload_gravity_drake_vs_dh_max_diff"] <= 1e-9
    assert r["still_norm_tau_payload"] > 5.0
    assert r["still_rel_err_u_vs_payload_weight"] < 0.1, r["still_rel_err_u_vs_payload_weight"]
    # §9.2.1: each grasp starts when the MEASURED pose is within eps_e of (p_h*, R_h (9.10)) and each release when
    # ||q - q_place|| < eps_p; the EE has taken the hand's orientation (IMU target + the +-2.6 deg sway)
    assert all(v < 0.03 + 2e-3 for v in r["grasp_norm_e"]), r["grasp_norm_e"]
    assert all(v < 0.05 + 1e-3 for v in r["release_place_dist"]), r["release_place_dist"]
    assert all(v < 0.03 + 2e-3 for v in r["grasp_ee_vs_hand_rad"]), r["grasp_ee_vs_hand_rad"]
    for target, hand in zip(r["grasp_target_turn_rad"], r["grasp_hand_turn_rad"]):
        assert abs(hand - target) <= math.radians(2.0) * math.hypot(1.0, 0.5, 0.7) + 1e-9, (target, hand)
    assert max(r["grasp_ee_turn_rad"]) > 0.6                      # the tool's (10, 20, 30) deg = 0.674 rad
    # the gain law (9.22), 'proof' norm: the sign (and the clamp at 0) on every logged sample, the magnitude
    # T_s mu ||sigma|| ||M^-1|| on up to 3000 of them; rho_hat grows with the grasp, not before it
    assert r["gain_sign_law_fraction"] == 1.0
    assert r["gain_law_samples"] > 1000 and r["gain_law_max_rel_err"] <= 1e-8, r["gain_law_max_rel_err"]
    assert r["rho_hat_before_first_grasp_max"] < 0.1 * r["run_max_rho_hat"]

    # ---- section 3: the YAML object list
    assert r["yaml_objects"] == [["tool", 1.5, [10.0, 20.0, 30.0]], ["mug", 0.35, [-15.0, 0.0, 40.0]]]
    assert r["yaml_sway_amplitude_deg"] == 1.0 and r["yaml_defaults_kept"]
    err = r["yaml_errors"]
    assert all(v is not None for v in err.values()), err
    assert "objects[1].mass=-0.35" in err["negative mass"] and "(0, 3]" in err["negative mass"], err
    assert "objects[1].imu_target_deg=[-15.0, 0.0, 60.0]" in err["orientation outside +-45 deg"], err
    assert "45 deg" in err["orientation outside +-45 deg"]
    assert "objects[1].shape='sphere'" in err["unknown shape"] and err["misspelt field"] is not None, err
    # the operator reads the first YAML object's target plus the 1 deg sway, and presents it from 2 s
    op = r["yaml_operator"]
    assert all(v["max_err_vs_profile"] <= 1e-12 for v in op.values()), op
    assert op["0"]["imu_deg"] == pytest.approx([10.0, 20.0, 30.0], abs=1e-9)
    assert op["1.9"]["available"] == 0.0 and op["2.1"]["available"] == 1.0
    if not short:
        y = r["yaml_run"]
        assert y["failure"] is None and y["handovers_completed"] == 2 and y["payload_mass_held"] == [[1.5], [0.35]], y

    # ---- section 4: the rendered frames (operator's hand at p_h*; six non-blank images in time order)
    assert r["operator_hand_err_m"] < 1e-3
    frames = list(r["frames"].values())
    assert len(frames) == 6 and all(a["t"] < b["t"] for a, b in zip(frames, frames[1:])), frames
    assert all(f["std"] > 10.0 and 20.0 < min(f["mean_rgb"]) and max(f["mean_rgb"]) < 240.0 for f in frames), frames

    # ---- section 5: no target missed
    assert all(v["met"] in ("yes", "–") for v in r["summary"].values()), r["summary"]


def check_ch10_collision_avoidance(r: dict) -> None:
    """Chapter 10, part 1 (test mode: scenario (a) at 0.3 m/s, dwell 1 s, retreat 0.4 m/s, 8 s at 160 x 120;
    otherwise the 40 s E2 of spec-ch10 §3.2 at 320 x 240 and 12 s of the edited YAML script)."""
    # ---- section 1: (10.10)-(10.14) and the Kinect model, no simulator
    # |v| = eta (1/L - 1/l0) / L^2 (eta = 0.025, l0 = 0.3): the table of spec §2.5 to its 3 digits; v = -grad V_o,
    # along (p_r - p_o)/L, growing as L shrinks, and 0 from l0 on
    assert r["v_table_max_rel_err_vs_closed_form"] <= 1e-12 and r["v_table_max_rel_err_vs_spec"] <= 0.01, r
    assert r["v_direction_err"] <= 1e-12 and r["v_minus_grad_rel_err"] <= 1e-6, r
    norms = [row["norm_v"] for row in r["v_table"]]
    assert all(a < b for a, b in zip(norms, norms[1:])) and norms[-1] > 100.0, norms
    assert max(r["v_outside_lambda0"]) <= 1e-12, r["v_outside_lambda0"]
    # (10.12)-(10.13): J_k against finite differences on every link, columns after k zero, rank min(k, 6)
    jac = r["jacobian"]
    assert len(jac) == 11
    for i, (name, j) in enumerate(jac.items()):
        assert j["k"] == min(i, 7) and j["rank"] == min(j["k"], 6) and j["zero_columns_after_k"], (name, j)
        assert j["max_err_vs_fd"] <= 1e-8, (name, j)
    # (10.14): on link 7 (rank 6) the pinv step induces exactly [v; 0]; on link 4 (rank 4) [v; 0_3] cannot be
    # followed (least squares, part of v), J_p alone can (uncapped) but needs more than the 1 rad cap
    s7, s4 = r["step"]["panda_link7"], r["step"]["panda_link4"]
    assert s7["twist_err"] <= 1e-10 and abs(s7["realised_fraction_of_v"] - 1.0) <= 1e-10 and s7["max_abs_dq"] < 1.0
    assert s4["twist_err"] > 0.01 and s4["realised_fraction_of_v"] < 0.9 and s4["max_abs_dq"] < 1.0, s4
    assert s4["position_rows_only_err"] <= 1e-10 and s4["position_rows_only_max_abs_dq"] > 1.0, s4
    # the cap scales the whole step to ||dq||_inf = dq_max = 1 rad and keeps its direction
    assert r["cap_uncapped_max_abs_dq"] > 100.0 and r["cap_capped_max_abs_dq"] == pytest.approx(1.0, abs=1e-12)
    assert r["cap_direction_err"] <= 1e-12
    # the Kinect model: s(z) = 1.5 mm (z/0.5)^1.523 (1.5 mm at 0.5 m, 50 mm at 5 m, §10.4); the output levels are
    # s(z) apart; the error's std is sqrt(sigma^2 + s^2/12); a frame depends only on (seed, k)
    kin = r["kinect"]
    assert kin[0]["step_mm"] == pytest.approx(1.5, rel=1e-9) and kin[-1]["step_mm"] == pytest.approx(50.0, rel=5e-3)
    for k in kin:
        assert k["step_mm"] == pytest.approx(k["spec_step_mm"], rel=0.02), k
        assert k["level_spacing_mm"] == pytest.approx(k["step_mm"], rel=0.03), k
        assert k["std_mm"] == pytest.approx(k["predicted_std_mm"], rel=0.1), k
        assert k["dropped"] == 0
    assert r["kinect_frame_reproducible"]

    # ---- section 2: one 320 x 240 frame, the hand 0.30 m in front of the TCP
    c = r["frame_counts"]
    assert c["input"] > c["cropped"] > c["voxels"] >= c["filtered"] >= c["output"] == r["frame_oc_points"] > 1000, c
    assert r["frame_hand_to_tcp_m"] == pytest.approx(0.30, abs=1e-9)
    # only the person is in O^c (label image), on the body's surface, and most of the person is in it
    assert r["frame_oc_inside_image"] and r["frame_oc_human_fraction"] >= 0.99 and r["frame_oc_robot_points"] == 0, r
    assert r["frame_oc_surface_dist_p99_m"] < 0.03 and r["frame_human_recall_1p5cm"] >= 0.9, r
    # Lambda (10.9) against the true twin <-> body distance (one camera: never much below it), inside lambda0
    lam, d_gt = r["frame_Lambda_m"], r["frame_d_gt_m"]
    assert d_gt - 0.01 < lam < d_gt + 0.03 and lam < 0.3 and r["frame_flag"], (lam, d_gt)
    # the frame's reference: p_r^L reproduces p_r through the DH kinematics, v has the closed-form size and points
    # away from the obstacle, the uncapped step induces [v; 0] (p_r on a link moved by all 7 joints)
    assert r["frame_p_r_local_roundtrip_m"] <= 1e-12
    assert r["frame_norm_v"] == pytest.approx(0.025 * (1 / lam - 1 / 0.3) / lam**2, rel=1e-9)
    assert r["frame_v_points_away"] >= 1.0 - 1e-12
    assert r["frame_link"] in ("panda_link7", "panda_link8") and r["frame_dq_max_abs"] < 1.0
    assert r["frame_induced_twist_err"] <= 1e-9
    assert r["frame_perception_ms_median"] < 150.0          # timing: reported; bounded only loosely (shared CPU)
    # P3: with no person O^c is empty (2 poses x 3 noise frames; the robot in view); P2: not without the crop
    es = r["empty_scene"]
    assert len(es) == 6 and all(e["oc_points"] == 0 and e["robot_pixels"] > 1000 and e["cropped"] > 1000 for e in es), es
    assert r["empty_no_crop_oc_points"] > 1000

    # ---- section 3: panda-collision-avoidance
    short = r["test_mode"]
    assert r["run_duration"] == (8.0 if short else 40.0) and r["run_resolution"] == ([160, 120] if short else [320, 240])
    assert r["run_failure"] is None and r["run_t_end"] == pytest.approx(r["run_duration"])
    assert r["run_targets"] and all(r["run_targets"].values()), r["run_targets"]
    assert r["run_min_distance_gt_m"] >= 0.12 and r["run_min_distance_perceived_m"] >= 0.12, r
    assert r["run_flag_matches_threshold"] and r["run_flag_mismatches"] == 0 and r["log_flag_recomputed_equal"]
    assert r["run_flag_on_fraction"] > 0.1 and len(r["run_intrusions"]) >= 1       # the hand came within lambda0
    errs = r["run_ee_err_after_intrusions_m"]
    assert errs and max(errs) <= 0.01 and r["run_ee_err_final_m"] <= 1e-3, (errs, r["run_ee_err_final_m"])
    # the robot gave way (EE off its target by > 5 cm) only while avoiding, and held q_d before
    assert r["log_max_ee_err_in_avoidance_m"] > 0.05 and r["log_max_ee_err_before_first_intrusion_m"] <= 1e-4, r
    # q* = q_d exactly with delta = 0, q* != q_d at every delta = 1 sample; sigma re-anchored at every jump
    assert r["log_qref_is_qd_when_flag_off_max_dev"] == 0.0 and r["log_qref_moved_when_flag_on"]
    assert r["run_reference_jumps"] > 10 and r["run_max_norm_sigma_between_jumps"] <= 0.05
    assert r["run_max_qdot_ratio"] <= 1.0 and r["log_qdot_within_limits"]
    # the perceived distance is never far below the truth, and above it inside lambda0 (occlusion, voxels)
    assert r["log_min_Lambda_minus_d_gt_m"] > -0.05 and 0.0 <= r["log_median_Lambda_minus_d_gt_in_lambda0_m"] <= 0.05, r
    # the snapshots' O^c is the person; without avoidance the same script comes well below 0.12 m
    assert r["run_oc_human_fraction"] >= 0.99 and len(r["run_snapshot_times"]) == 4
    assert r["counterfactual_min_distance_m"] < 0.12 and r["counterfactual_time_below_0p12_s"] > 0.5, r
    assert r["run_min_distance_gt_m"] > r["counterfactual_min_distance_m"] + 0.1
    assert 0.0 < r["run_perception_ms_median"] < 150.0 and r["run_timed_frames"] == (5 if short else 30)

    # ---- section 4: the script as YAML, edited as text
    assert r["yaml_labels"] == ["a:start", "a:approach", "a:side", "a:retreat"]
    assert r["yaml_speeds"] == [0.0, 0.4, 0.1, 0.2]
    assert r["yaml_orig_arrival_times"][1] == pytest.approx(1.0 + 0.66 / 0.2, abs=1e-9)
    assert r["yaml_arrival_times"][1] == pytest.approx(r["yaml_approach_time_expected"], abs=1e-9)
    assert r["yaml_side_move_time"] == pytest.approx(0.2 / 0.1, abs=1e-9)             # a pure base translation
    assert r["yaml_side_hand_displacement"] == pytest.approx([0.0, 0.2, 0.0], abs=1e-9)
    assert r["yaml_hand_at_approach_to_tcp_m"] == pytest.approx(0.04, abs=1e-9) and r["yaml_nested_equal"]
    err = r["yaml_errors"]
    assert all(v is not None for v in err.values()), err
    assert "waypoints[1] ('a:approach').speed=-0.4" in err["negative speed"] and ">= 0" in err["negative speed"]
    assert "waypoints[1] ('a:approach')" in err["base with 3 numbers"] and "size 3" in err["base with 3 numbers"]
    assert "waypoints[2] ('a:side')" in err["misspelt field"] and "sped" in err["misspelt field"]
    assert "waypoints[2] ('a:side').track='knee'" in err["unknown track"]
    assert "waypoints[2] ('a:side')" in err["no speed nor duration"]
    if not short:
        y = r["yaml_run"]
        assert y["failure"] is None and y["flag_matches_threshold"], y

    # ---- section 5: no target missed (the timing rows are reported: a shared CPU)
    assert all(v["met"] in ("yes", "–") for k, v in r["summary"].items() if "perception" not in k), r["summary"]


def check_ch10_calibration(r: dict) -> None:
    """Chapter 10 part 2, the markerless HE calibration (test mode: a 5 x 2 orientation grid
    around E1 pose 0's azimuth for sections 2-4; E1 on 2 poses with the CI grid in section 5).
    T2 must run on the committed weights (``dnnism_drake/vision/data/``)."""
    import math

    import numpy as np

    short = r["test_mode"]
    # ---- section 1: one true T_b^c (the base is fixed), a rigid transform; the robot in view
    T = np.array(r["T_true"])
    assert r["T_true_same_in_every_frame"] == 0.0 and r["T_true_is_rigid"] < 1e-12
    assert np.allclose(T[3], [0, 0, 0, 1]) and 1.5 < T[2, 3] < 3.5, T          # E1: 1.8-2.8 m horizontal
    assert len(r["frame_robot_pixels"]) == 3 and min(r["frame_robot_pixels"]) > 5000, r["frame_robot_pixels"]
    for b in r["frame_oracle_boxes"]:                                            # inside the 640x480 image
        assert 0 < b[0] < b[2] < 639 and 0 < b[1] < b[3] < 479, b
    assert r["intrinsics"] == [525.0, 525.0, 319.0, 239.0]                      # Drake's render intrinsics

    # ---- section 2: (10.5) is the exact pinhole inverse; the scale law z h = const of LT_z
    assert r["backproj_residual_m"] < 1e-12 and r["backproj_written_out_residual_m"] < 1e-12
    u, v = r["base_origin_pixel"]
    b0 = r["frame_oracle_boxes"][0]
    assert b0[0] <= u <= b0[2] and b0[1] <= v <= b0[3]                          # O_b projects inside the box,
    du, dv = r["base_origin_offset_from_box_bottom_px"]
    assert -30.0 < dv < 0.0, dv                                                  # a little above its bottom
    sl = r["scale_law"]
    assert [s["distance_m"] for s in sl] == [1.9, 2.3, 2.7]
    assert r["scale_law_box_heights_decrease"]
    assert all(a["z_true_m"] < b["z_true_m"] for a, b in zip(sl, sl[1:]))
    assert r["scale_law_zh_rel_spread"] < 0.03, r["scale_law_zh_rel_spread"]    # h ~ f H / z
    assert r["scale_law_max_z_rel_err"] <= 0.05, sl
    # the heights really change (not a constant box): 1.9 m vs 2.7 m is a ratio of ~1.35
    assert sl[0]["box_height_px"] / sl[-1]["box_height_px"] > 1.25, sl

    # ---- section 3: the lookups and the vote
    assert r["t2_source"] == "committed", r["t2_source"]
    assert not r["t2_errors"], r["t2_errors"]
    for tier, o in r["orientation"].items():
        fr = o["frames"]
        assert all(f is not None for f in fr), (tier, fr)
        # the vote's rotation is the chordal mean of its members, p^ the mean of their p^_i
        assert o["vote_mean_residual"] < 1e-12 and o["first_guess_position_is_member_mean"] < 1e-12, o
        if tier == "T0":                                  # the oracle's three estimates agree
            assert len(o["vote_members"]) >= 2 and o["vote_majority"], o
        # members agree within eps = 10 deg of one of them (the threshold of the vote)
        pw = o["pairwise_deg"]
        for i in o["vote_members"]:
            for j in o["vote_members"]:
                if i < j:
                    assert pw[f"{i + 1}-{j + 1}"] <= 20.0, (tier, pw)
        # the mean of rotations inside a geodesic ball stays in it: not worse than the worst member
        assert o["vote_err_deg"] <= o["vote_members_max_err_deg"] + 1e-9, o
        assert o["vote_err_deg"] <= 10.0 and o["first_guess_err_cm"] <= 5.0, (tier, o)
    o0 = r["orientation"]["T0"]
    for f in o0["frames"]:       # T0's matched cell is a neighbour of the true view (10 deg / 8 deg grid)
        assert abs(f["cell_azimuth_deg"] - r["view_azimuth_deg"]) <= 10.0 + 1e-9, f
        assert abs(f["cell_elevation_deg"] - r["view_elevation_deg"]) <= 8.0 + 1e-9, f
    if "cda_recon_mse_vs_target" in r:   # the trained CDA denoises: closer to the robot-only crop than its input
        assert r["cda_recon_mse_vs_target"] < r["cda_input_mse_vs_target"], r
    # T2's detector box overlaps the oracle's (PASCAL VOC criterion)
    assert len(r["det_iou_T2"]) == 3 and min(r["det_iou_T2"]) >= 0.5, r["det_iou_T2"]

    # ---- section 4: ICP (§10.2.3): within 1 cm / 1 deg, better than the first guess
    assert set(r["icp"]) == {"T0", "T2"}
    for tier, c in r["icp"].items():
        assert c["in_basin"], (tier, c)
        assert c["icp_err_cm"] <= 1.0 and c["icp_err_deg"] <= 1.0, (tier, c)
        assert c["icp_err_cm"] < c["first_guess_err_cm"] and c["icp_err_deg"] < c["first_guess_err_deg"], (tier, c)
        assert c["X_BC_inverse_residual"] < 1e-12
        assert 0.2 < c["fitness"] <= 1.0 and 0.0 < c["inlier_rmse_m"] < 0.01, (tier, c)
        st = c["stages"]
        assert [s["max_correspondence_m"] for s in st] == [0.05, 0.02, 0.01]
        for s in st:                                      # inliers lie within the stage's distance
            assert 0.0 < s["inlier_rmse_m"] < s["max_correspondence_m"], st
        assert all(a["inlier_rmse_m"] > b["inlier_rmse_m"] for a, b in zip(st, st[1:])), st
        assert c["runtime_s"] <= 10.0, c                  # the "<= 10 s" per calibration
    # the basin: the truth is (nearly) a fixed point; 3 cm / 5 deg and 5 cm / 10 deg come back
    bs = r["basin"]
    assert bs[0]["init_cm"] == 0.0 and bs[0]["final_cm"] < 0.5 and bs[0]["final_deg"] < 0.5, bs[0]
    for b in bs[1:3]:
        assert b["final_cm"] <= 1.0 and b["final_deg"] <= 1.0, b
    assert bs[1]["init_cm"] == pytest.approx(3.0) and bs[2]["init_deg"] == pytest.approx(10.0)
    # ... and ICP is local: from 30 cm / 45 deg it does not come back
    assert bs[-1]["init_deg"] == pytest.approx(45.0) and (bs[-1]["final_cm"] > 1.0 or bs[-1]["final_deg"] > 1.0), bs[-1]

    # ---- section 5: E1 (test mode: 2 poses)
    n = 2 if short else 10
    for tier in ("T0", "T2"):
        e = r["e1"][tier]
        need = math.ceil(0.9 * n)
        assert e["num_poses"] == n
        assert e["poses_within_1cm_1deg"] >= need, (tier, e)
        assert e["poses_in_icp_basin"] >= need, (tier, e)
        assert e["first_guess_worse"] == n, (tier, e)
        assert e["runtime_s"]["max"] <= 10.0, (tier, e)
        assert e["icp_fitness"] > 0.2
    assert "T1" in r["e1"] and not any(r["e1_errors"].values()), r["e1_errors"]
    # no target missed (the timing rows are reported on a shared CPU but also met here)
    assert all(v["met"] in ("yes", "–") for v in r["summary"].values()), r["summary"]


def check_robustness(r: dict) -> None:
    """The sweep notebook: a 2 x 2 (payload x disturbance scale) map of the DNN-ISM and of computed
    torque through the sweep API, read back with pandas, resumed."""
    assert r["n_cells"] == 8 and r["status"] == ["ok"], r
    assert r["numeric_columns"]                                   # the CSV loads straight into pandas
    dnn, ct = r["rms"]["dnn_ism"], r["rms"]["computed_torque"]
    # the integral sliding mode keeps the nominal closed loop: the DNN-ISM's error is the nominal
    # error dynamics' at every point, whatever the payload and the disturbance
    for k, v in dnn.items():
        assert v == pytest.approx(r["nominal_rms"], rel=0.03), (k, v, r["nominal_rms"])
    # computed torque on the nominal model: worse everywhere, and worse with payload and disturbance
    assert all(ct[k] > 1.5 * dnn[k] for k in dnn), (ct, dnn)
    assert ct["3kg_x1"] > 1.5 * ct["0kg_x1"] and ct["0kg_x3"] > 1.5 * ct["0kg_x1"], ct
    assert ct["3kg_x3"] == max(ct.values()), ct
    assert r["resumed_computed"] == 0 and r["resumed_same_table"]


CHECKS = {"ch5_dnn_ism": ("ch5", check_ch5_dnn_ism), "ch6_constraints": ("ch6", check_ch6_constraints),
          "ch7_observers": ("ch7", check_ch7_observers),
          "ch8_fault_diagnosis": ("ch8", check_ch8_fault_diagnosis),
          "ch9_handover": ("ch9", check_ch9_handover),
          "ch10_collision_avoidance": ("ch10", check_ch10_collision_avoidance),
          "ch10_calibration": ("ch10c", check_ch10_calibration),
          "robustness": ("rob", check_robustness)}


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
