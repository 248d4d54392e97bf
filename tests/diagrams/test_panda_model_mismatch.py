"""panda-model-mismatch: the IDC wiring (exact model = exact tracking) and a short run."""

import dataclasses

import numpy as np
import pytest

from diagrams import _ch5_panda as C
from diagrams import panda_model_mismatch as MM
from dnnism_drake.experiments import Results


def _idc_error(model_cfg, plant_cfg, duration=1.0):
    traj = C.panda_sim_reference()
    loop = C.build_panda_idc(model_cfg, plant_cfg, traj, kp=5.0, kd=5.0, period=1e-4, disturbance=None)
    run = C.simulate_loop(loop, duration, C.SimulationConfig(), v0=traj.derivative(0.0))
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


def test_short_run_reports_the_three_rms(tmp_path):
    cfg = dataclasses.replace(MM.PandaModelMismatchConfig(), duration=1.0, stiff_variant=False,
                              rms_window_start=0.5)
    m = MM.run(cfg, Results(tmp_path), progress=False)
    for k in ("idc_exact", "idc_mismatch", "dnn_ism_mismatch"):
        assert m[f"rms_q_err_{k}"] > 0 and m[f"diverged_{k}"] is False
    assert (tmp_path / "model_mismatch.png").is_file()
    # replays: the main run (DNN-ISM) as replay.html, the two IDC runs beside it
    assert cfg.replay is True
    assert {p.name for p in tmp_path.glob("replay*.html")} == set(MM.REPLAY_FILES.values())
    for name in MM.REPLAY_FILES.values():
        text = (tmp_path / name).read_text(encoding="utf-8")
        assert "MeshCat.Viewer" in text and "<script src=" not in text and len(text) > 1_000_000


def test_validation():
    from dnnism_drake.errors import ConfigError

    with pytest.raises(ConfigError, match="mass_scale"):
        dataclasses.replace(MM.PandaModelMismatchConfig(), mass_scale=0.0).validate()


@pytest.mark.slow
def test_full_length_ordering(tmp_path):
    """Measured finding (not a dissertation target): the wrong model costs the IDC accuracy,
    and the model-free DNN-ISM on the wrong plant tracks better than every IDC run."""
    m = MM.run(MM.PandaModelMismatchConfig(), Results(tmp_path), progress=False)
    assert m["rms_q_err_idc_mismatch"] > m["rms_q_err_idc_exact"]
    assert m["rms_q_err_idc_mismatch_stiff"] > m["rms_q_err_idc_exact_stiff"]
    best_idc = min(m[f"rms_q_err_{k}"] for k in ("idc_exact", "idc_mismatch", "idc_exact_stiff", "idc_mismatch_stiff"))
    assert m["rms_q_err_dnn_ism_mismatch"] < best_idc
