"""panda-model-mismatch: the IDC wiring (exact model = exact tracking) and a short run."""

import dataclasses

import numpy as np
import pytest

from dnnism_drake.diagrams import panda_model_mismatch as MM
from dnnism_drake.experiments import Results
from dnnism_drake.loops import SimulationConfig, build_panda_idc, simulate_loop
from dnnism_drake.plants.panda.references import panda_sim_reference


def _idc_error(model_cfg, plant_cfg, duration=1.0):
    traj = panda_sim_reference()
    loop = build_panda_idc(model_cfg, plant_cfg, traj, kp=5.0, kd=5.0, period=1e-4, disturbance=None)
    run = simulate_loop(loop, duration, SimulationConfig(), v0=traj.derivative(0.0))
    assert run.failure is None
    return float(np.max(run.q_err_norm))


def test_idc_with_the_exact_model_tracks_exactly_and_with_a_wrong_one_does_not():
    """Computed torque with the plant's own model, started on the reference with no
    disturbance, leaves only the sampling error; the mismatched plant of the experiment
    (2 kg payload, link masses x1.3) is visibly off."""
    cfg = MM.PandaModelMismatchConfig()
    exact = _idc_error(cfg.nominal, cfg.nominal)
    wrong = _idc_error(cfg.nominal, cfg.mismatched())
    assert exact < 1e-4, exact
    assert wrong > 20 * exact and wrong > 1e-3, (exact, wrong)


def test_mismatched_plant_has_the_payload_and_the_scaled_masses():
    cfg = MM.PandaModelMismatchConfig()
    wrong = cfg.mismatched()
    assert wrong.payload_mass == 2.0 and cfg.nominal.payload_mass == 0.0
    assert wrong.mass_scale == [1.3] * 7 and cfg.nominal.mass_scale == [1.0] * 7


def test_short_run_reports_the_four_rms(tmp_path):
    cfg = dataclasses.replace(MM.PandaModelMismatchConfig(), duration=1.0, stiff_variant=False,
                              rms_window_start=0.5)
    m = MM.run(cfg, Results(tmp_path), progress=False)
    assert MM.MAIN_RUNS == ("idc_exact", "idc_mismatch", "s0_mismatch", "dnn_ism_mismatch")
    for k in MM.MAIN_RUNS:
        assert m[f"diverged_{k}"] is False
    # In 1 s the error is the start-up transient (q̇(0) = 0 != q̇*(0)). Both integral sliding modes
    # impose the same nominal error dynamics e'' + Kd e' + Kp e = 0 from t0, whatever the model
    # (wrong for S0, none for the DNN-ISM): the same RMS error to 0.1 %. Computed torque with the
    # wrong model leaves the model error in the loop: >= 10 % more.
    ism = m["rms_q_err_dnn_ism_mismatch"]
    assert ism == pytest.approx(m["rms_q_err_s0_mismatch"], rel=1e-3), (ism, m["rms_q_err_s0_mismatch"])
    assert m["rms_q_err_idc_mismatch"] > 1.1 * ism, (m["rms_q_err_idc_mismatch"], ism)
    assert m["ratio_dnn_ism_mismatch_over_s0_mismatch"] == pytest.approx(
        m["rms_q_err_dnn_ism_mismatch"] / m["rms_q_err_s0_mismatch"])
    # the wrong model S0 uses is wrong by a fixed amount; the DNN's model is worse at t0
    for k in ("s0_mismatch", "dnn_ism_mismatch"):
        assert m[f"rms_model_err_{k}"] > 0.1 and m[f"rel_err_B_{k}"] > 0.01
    assert m["rel_err_B_s0_mismatch"] < m["rel_err_B_dnn_ism_mismatch"]
    assert (tmp_path / "model_mismatch.png").is_file()
    # replays: the main run (DNN-ISM) as replay.html, the two IDC runs beside it
    assert cfg.replay is True
    assert {p.name for p in tmp_path.glob("replay*.html")} == set(MM.REPLAY_FILES.values())
    for name in MM.REPLAY_FILES.values():
        text = (tmp_path / name).read_text(encoding="utf-8")
        assert "MeshCat.Viewer" in text and "<script src=" not in text and len(text) > 1_000_000


def test_s0_fed_the_exact_model_has_no_model_error_and_fed_the_nominal_one_has_the_mismatch():
    """build_panda_dnn_ism(..., oracle_model=...) wires the true-model inputs of S0: with the
    simulated plant itself r* = 0 (f̂ = f2, B̂ = B to round-off); with the nominal model on
    the mismatched plant B̂ = M_nom⁻¹ and so B̂ − B is the mass mismatch."""
    from dnnism_drake.loops import build_panda_dnn_ism, simulate_loop
    from dnnism_drake.plants.panda.references import panda_disturbance, panda_sim_reference
    from dnnism_drake.plants.panda.truth import learning_series_of_run, station_true_dynamics_at

    cfg = MM.PandaModelMismatchConfig()
    ctrl = MM.s0_controller(cfg.controller)
    assert ctrl.model == "oracle" and cfg.controller.model == "dnn"
    out = {}
    for name, plant, model in (("exact", cfg.nominal, None), ("wrong", cfg.mismatched(), cfg.nominal)):
        loop = build_panda_dnn_ism(ctrl, plant, panda_sim_reference(), disturbance=panda_disturbance(),
                                   oracle_model=model)
        run = simulate_loop(loop, 0.2)
        assert run.failure is None
        out[name] = (loop, run, learning_series_of_run(loop, run).errors())
    exact, wrong = out["exact"][2], out["wrong"][2]
    assert exact.rms_model_err < 1e-12 and exact.rel_err_f < 1e-12 and exact.rel_err_B < 1e-12
    assert wrong.rms_model_err > 0.1 and wrong.identity_residual < 1e-12
    # B_hat logged by S0 on the wrong plant is the NOMINAL model's M^-1 at the same state
    loop, run, _ = out["wrong"]
    nominal_loop = out["exact"][0]
    k = 50
    j = int(np.argmin(np.abs(run.t - run.t_log[k])))
    B_nom = station_true_dynamics_at(nominal_loop.plant, run.x[j]).B[0]
    np.testing.assert_allclose(run.log["B_hat"][k].reshape(7, 7, order="F"), B_nom, rtol=1e-10, atol=1e-12)


def test_validation():
    from dnnism_drake.errors import ConfigError

    with pytest.raises(ConfigError, match="mass_scale"):
        dataclasses.replace(MM.PandaModelMismatchConfig(), mass_scale=0.0).validate()


@pytest.mark.slow
def test_full_length_ordering(tmp_path):
    """Measured finding (not a dissertation target): the wrong model costs the IDC accuracy,
    and the model-free DNN-ISM on the wrong plant tracks better than every IDC run; the
    model-based ISM with the same wrong model rejects the disturbance as well (it beats
    every IDC run too)."""
    m = MM.run(MM.PandaModelMismatchConfig(), Results(tmp_path), progress=False)
    assert m["rms_q_err_idc_mismatch"] > m["rms_q_err_idc_exact"]
    assert m["rms_q_err_idc_mismatch_stiff"] > m["rms_q_err_idc_exact_stiff"]
    best_idc = min(m[f"rms_q_err_{k}"] for k in ("idc_exact", "idc_mismatch", "idc_exact_stiff", "idc_mismatch_stiff"))
    assert m["rms_q_err_dnn_ism_mismatch"] < best_idc
    assert m["rms_q_err_s0_mismatch"] < best_idc
    assert m["diverged_s0_mismatch"] is False
    # what the DNN's model is worth against the fixed wrong model, measured against the truth
    assert m["rms_model_err_s0_mismatch"] < m["rms_model_err_dnn_ism_mismatch"]
