"""panda-tracking (the cell), panda-robustness and duffing-robustness (the maps), analysis.sweep_maps."""

import math

import numpy as np
import pytest

from dnnism_drake.analysis.sweep_maps import fail_map, failure_frontier, grid_map
from dnnism_drake.cli import run_experiment
from dnnism_drake.diagrams import duffing_robustness as DR
from dnnism_drake.diagrams import panda_robustness as PR
from dnnism_drake.diagrams import panda_tracking as PT
from dnnism_drake.errors import ConfigError
from dnnism_drake.experiments import Results
from dnnism_drake.experiments.config import apply_overrides


def _run_tracking(tmp_path, **kw):
    import dataclasses

    cfg = dataclasses.replace(PT.PandaTrackingConfig(), **kw)
    return PT.run(cfg, Results(tmp_path / "r"), progress=False)


def test_computed_torque_exact_model_follows_the_nominal_error_dynamics_and_the_payload_spoils_it(tmp_path):
    """Computed torque on its own model, no disturbance, started at rest on q*(0): the error obeys
    ë + Kd ė + Kp e = 0 with e(0) = 0, ė(0) = q̇*(0), so ||e(t)|| = ||q̇*(0)|| |(e^{r1 t} − e^{r2 t})/(r1 − r2)|
    (the same scalar law on every joint). 3 kg at the flange, which the model does not carry,
    breaks it: the payload reaches the simulated plant and not the model."""
    exact = _run_tracking(tmp_path / "a", controller_kind="computed_torque", duration=1.0, window_start=0.5,
                          disturbance=PT.PandaDisturbanceConfig(scale=0.0))
    heavy = _run_tracking(tmp_path / "b", controller_kind="computed_torque", duration=1.0, window_start=0.5,
                          payload_mass=3.0, disturbance=PT.PandaDisturbanceConfig(scale=0.0))
    ts = np.load(tmp_path / "a" / "r" / "timeseries.npz")
    want = _nominal_error_norm(ts["t"])
    np.testing.assert_allclose(ts["q_err_norm"], want, rtol=2e-3, atol=1e-6)
    dev = np.max(np.abs(np.load(tmp_path / "b" / "r" / "timeseries.npz")["q_err_norm"] - want))
    assert dev > 1e-2, dev
    assert exact["max_norm_sigma"] is None and not heavy["diverged"]


def _nominal_error_norm(t):
    from dnnism_drake.plants.panda.references import panda_sim_reference

    r1, r2 = (-5 + math.sqrt(5)) / 2, (-5 - math.sqrt(5)) / 2
    v0 = np.linalg.norm(panda_sim_reference().derivative(0.0))
    return v0 * np.abs(np.exp(r1 * t) - np.exp(r2 * t)) / (r1 - r2)


def test_model_based_ism_keeps_the_nominal_dynamics_under_the_payload_and_the_disturbance(tmp_path):
    """Integral sliding mode: with σ ≈ 0 from t0 the closed loop is the nominal one, so the ISM fed
    the nominal model follows ||e(t)|| of ë + 5ė + 5e = 0 despite 3 kg it does not know and the
    §5.5.2 disturbance, where computed torque with the same model does not."""
    kw = dict(duration=1.5, window_start=0.5, payload_mass=3.0)
    ism = _run_tracking(tmp_path / "a", controller_kind="ism_nominal", **kw)
    ct = _run_tracking(tmp_path / "b", controller_kind="computed_torque", **kw)
    dev = {}
    for name, d in (("ism", "a"), ("ct", "b")):
        ts = np.load(tmp_path / d / "r" / "timeseries.npz")
        dev[name] = float(np.max(np.abs(ts["q_err_norm"] - _nominal_error_norm(ts["t"]))))
    assert ism["max_norm_sigma"] < 5e-3, ism
    assert dev["ism"] < 2e-3 and dev["ct"] > 10 * dev["ism"], dev


def test_the_baselines_models_are_the_nominal_panda_without_the_payload():
    """ism_nominal's oracle and computed torque's internal plant: M(q) of the nominal Panda, not of
    the simulated one (which carries the payload)."""
    import dataclasses

    from dnnism_drake.loops import make_control_plant
    from dnnism_drake.plants.panda import Q_READY

    cfg = dataclasses.replace(PT.PandaTrackingConfig(), payload_mass=3.0)

    def mass_matrix(plant):
        ctx = plant.CreateDefaultContext()
        plant.SetPositions(ctx, Q_READY)
        return plant.CalcMassMatrix(ctx)

    M_nominal = mass_matrix(make_control_plant(cfg.panda))
    M_true = mass_matrix(make_control_plant(cfg.simulated_plant()))
    assert np.abs(M_true - M_nominal).max() > 0.05
    for kind, name in (("ism_nominal", "oracle"), ("computed_torque", "idc")):
        loop = PT.build_loop(dataclasses.replace(cfg, controller_kind=kind))
        model = next(s for s in loop.diagram.GetSystems() if s.get_name() == name)._dnnism_model_plant
        np.testing.assert_allclose(mass_matrix(model), M_nominal, atol=1e-12, err_msg=kind)


def test_tracking_config_errors():
    cfg = PT.PandaTrackingConfig()
    with pytest.raises(ConfigError, match=r"controller_kind='pid'; allowed: dnn_ism, ism_nominal, computed_torque"):
        apply_overrides(cfg, ["controller_kind=pid"])
    with pytest.raises(ConfigError, match=r"payload_mass=-1.0 must be >= 0 kg"):
        apply_overrides(cfg, ["payload_mass=-1"])


ROWS = [  # two payloads x two scales, two seeds; the 3-kg/2x point fails on one seed, 3-kg/3x on both
    {"payload_mass": p, "disturbance.scale": s, "seed": k, "status": st, "diverged": dv,
     "rms_q_err": r, "max_q_err": mq, "max_norm_sigma": sg}
    for (p, s, k, st, dv, r, mq, sg) in [
        (0.0, 2.0, 0, "ok", False, 1e-4, 2e-4, 1e-3), (0.0, 2.0, 1, "ok", False, 3e-4, 4e-4, 3e-3),
        (3.0, 2.0, 0, "ok", False, 2e-3, 2e-2, 1e-2), (3.0, 2.0, 1, "ok", False, 1e-4, 5e-3, 1e-3),
        (0.0, 3.0, 0, "ok", False, 1e-4, 1e-4, 1e-3), (0.0, 3.0, 1, "ok", False, 1e-4, 1e-4, 1e-3),
        (3.0, 3.0, 0, "diverged", True, None, None, None), (3.0, 3.0, 1, "failed", None, None, None, None)]]


def test_grid_and_fail_maps():
    xs, ys, Z = grid_map(ROWS, "payload_mass", "disturbance.scale", "rms_q_err")
    assert xs == [0.0, 3.0] and ys == [2.0, 3.0]
    assert Z[0, 0] == pytest.approx(2e-4) and Z[0, 1] == pytest.approx(1.05e-3)   # medians over seeds
    assert math.isnan(Z[1, 1])                                                 # no finite value there
    _, _, Zmax = grid_map(ROWS, "payload_mass", "disturbance.scale", "rms_q_err", reduce="max")
    assert Zmax[0, 1] == pytest.approx(2e-3)
    _, _, F = fail_map(ROWS, "payload_mass", "disturbance.scale", lambda r: PR.cell_failed(r, 1e-2))
    np.testing.assert_array_equal(F, [[0.0, 0.5], [0.0, 1.0]])
    assert failure_frontier(xs, ys, F) == {2.0: 3.0, 3.0: 3.0}


def test_panda_failure_criterion_and_summary():
    assert PR.cell_failed({"status": "ok", "diverged": False, "max_q_err": 9e-3}, 1e-2) is False
    assert PR.cell_failed({"status": "ok", "diverged": False, "max_q_err": 1.1e-2}, 1e-2) is True
    assert PR.cell_failed({"status": "ok", "diverged": True, "max_q_err": 1e-3}, 1e-2) is True
    assert PR.cell_failed({"status": "ok", "diverged": False, "max_q_err": None}, 1e-2) is True
    s = PR.summarize_sweep(ROWS, 1e-2)
    assert (s["n_cells"], s["n_failed"]) == (8, 3)
    assert s["failed_points"] == ["payload 3 kg x scale 2 (50%)", "payload 3 kg x scale 3 (100%)"]
    assert s["first_failing_payload"] == {"2": 3.0, "3": 3.0}
    assert s["max_rms_q_err"] == pytest.approx(2e-3)
    # sigma above 5e-3 at one seed of 3 kg / 2x (1e-2); 3e-3 and 1e-3 elsewhere; missing is not above
    assert s["n_sigma_above_bound"] == 1 and s["sigma_above_bound_points"] == ["payload 3 kg x scale 2 (50%)"]


def test_duffing_failure_criterion():
    ok = {"status": "ok", "diverged": False, DR.E1: 5e-3, DR.SIG: 1e-3}
    assert DR.cell_failed(ok, 1e-2) is False
    assert DR.cell_failed({**ok, DR.SIG: 2e-2}, 1e-2) is True
    assert DR.cell_failed({**ok, DR.E1: None}, 1e-2) is True
    with pytest.raises(ConfigError, match=r"duration=10.0 must be >= 20 s"):
        apply_overrides(DR.DuffingRobustnessConfig(), ["duration=10"])


def test_panda_robustness_small_map_and_rerun(tmp_path):
    """A 2 x 1 map of computed torque (fast, C++): the unknown 3 kg fails, 0 kg under the
    §5.5.2 disturbance too (computed torque has no disturbance rejection); the folder with its
    sweeps/ is replaced by --overwrite."""
    over = ["payload_masses=[0.0, 3.0]", "disturbance_scales=[1.0]", "controllers=[computed_torque]",
            "window_start=1.0", "sweep.workers=1"]
    m, res = run_experiment("panda-robustness", out=tmp_path / "r", duration=1.5, overrides=over, progress=False)
    s = m["computed_torque"]
    assert s["n_cells"] == 2 and (res.dir / "robustness_maps.png").is_file()
    assert (res.dir / "sweeps" / "computed_torque" / "results.csv").is_file()
    heavy, light = s["map_rms_q_err_median"][0][1], s["map_rms_q_err_median"][0][0]
    assert heavy > light > 0
    m2, _ = run_experiment("panda-robustness", out=tmp_path / "r", duration=1.5, overrides=over, progress=False,
                           overwrite=True)
    assert m2["computed_torque"]["map_rms_q_err_median"] == s["map_rms_q_err_median"]
