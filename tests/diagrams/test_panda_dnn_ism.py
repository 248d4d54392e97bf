"""panda-dnn-ism (§5.5.2, Figs. 5.5-5.7): short physics checks by default, A3 in full (slow)."""

import base64
import dataclasses
import json
import re

import numpy as np
import pytest

from dnnism_drake.diagrams import panda_dnn_ism as P
from dnnism_drake.experiments import Results
from dnnism_drake.loops import SimulationConfig, build_panda_dnn_ism, replay_frame_period
from dnnism_drake.plants.panda.references import panda_disturbance


def replay_commands(path) -> list[bytes]:
    """The Meshcat commands (msgpack bytes) a replay.html feeds its viewer; fails the test if
    the page would fetch anything that is not inline (``data:``) or would connect to a server."""
    text = path.read_text(encoding="utf-8")
    urls = re.findall(r'fetch\("([^"]*)"\)', text)
    assert urls and all(u.startswith("data:application/octet-binary;base64,") for u in urls)
    assert "<script src=" not in text and "viewer.connect(" not in text
    return [base64.b64decode(u.split(",", 1)[1]) for u in urls]


@pytest.fixture(scope="module")
def short_run(tmp_path_factory):
    """3 s of the experiment, adaptive and frozen (the rotor-off variant is not run); the
    learning figures on [1, 3] s, the window the short run reaches."""
    out = tmp_path_factory.mktemp("panda_dnn_ism")
    cfg = dataclasses.replace(P.PandaDnnIsmConfig(), duration=3.0, rotor_off_variant=False,
                              learning_window=[1.0, 3.0])
    metrics = P.run(cfg, Results(out), progress=False)
    return cfg, metrics, out


def test_sigma_starts_at_zero_and_the_loop_does_not_diverge(short_run):
    _, m, _ = short_run
    assert m["sigma_t0"] == 0.0                       # A6: sigma(t0) = 0 (P2)
    assert m["diverged"] is False and m["failure"] is None
    assert m["frozen_diverged"] is False


def test_practical_sliding_band_and_phase_2(short_run):
    cfg, m, out = short_run
    assert m["max_norm_sigma_after_2s"] <= 5e-3       # A3 band, on [2, 3] s
    assert m["t1"] is not None and cfg.controller.supervisor.t_arm <= m["t1"] < 2.0
    data = np.load(out / "adaptive.npz")
    # weights constant after t1 (A6), gains non-decreasing after t1
    after = data["t"] > m["t1"] + 1e-3
    key = "weight_norms" if "weight_norms" in data.files else "block_norms2"
    wn = data[key][after]
    assert np.ptp(wn, axis=0).max() == 0.0
    assert np.all(np.diff(data["rho_hat"][after], axis=0) >= 0)


def test_learning_item_on_the_window_the_short_run_reaches(short_run):
    """A3's learning item (issue 7) on [1, 3] s: mean ρ adaptive <= 0.9x frozen, RMS ||r*||
    adaptive <= 0.95x frozen, max |τ| over the run <= 2x frozen."""
    _, m, out = short_run
    a, f = np.load(out / "adaptive.npz"), np.load(out / "frozen.npz")
    mean = lambda d: float(np.mean(d["rho"][(d["t"] >= 1.0) & (d["t"] <= 3.0)]))  # noqa: E731
    assert mean(a) <= 0.9 * mean(f), (mean(a), mean(f))
    assert m["rms_model_err"] <= 0.95 * m["frozen_rms_model_err"], (m["rms_model_err"], m["frozen_rms_model_err"])
    assert m["model_err_ratio_adaptive_over_frozen"] == pytest.approx(m["rms_model_err"] / m["frozen_rms_model_err"])
    assert m["max_abs_tau"] <= 2.0 * m["frozen_max_abs_tau"]
    assert m["a3"]["model_err_le_0.95x_frozen"] is True and m["a3"]["max_tau_le_2x_frozen"] is True


def test_learning_figures_are_of_the_same_sample_and_against_the_truth(short_run):
    """r* computed from f̂, B̂ and the truth equals B̂(u_n − u*) to round-off: f̂, B̂, u_n
    and x are of the same sample t_k (the library re-times the logs). The relative errors
    are those of nets that are far from the truth, and learning moves them only a little."""
    _, m, out = short_run
    assert m["learning_identity_residual"] < 1e-12
    assert m["frozen_learning_identity_residual"] < 1e-12
    for k in ("rel_err_f", "rel_err_B"):
        assert m[k] > 0.05 and m[k] < m[f"frozen_{k}"], (k, m[k], m[f"frozen_{k}"])
    s = np.load(out / "adaptive_learning.npz")
    w = (s["t"] >= 1.0) & (s["t"] <= 3.0)
    assert float(np.sqrt(np.mean(s["model_err"][w] ** 2))) == pytest.approx(m["rms_model_err"], rel=1e-12)
    assert (out / "fig_learning.png").is_file()


def test_summary_rows_carry_the_a3_verdicts(short_run):
    """The end-of-run table: each A3 figure beside its target; a window the run does not
    reach is n.a.; a learning ratio above its bound FAILs."""
    _, m, _ = short_run
    rows = {r["figure"]: r for r in P.summarize(m)}
    assert rows["max ||σ|| for t >= 2 s"]["pass"] is True
    assert rows["max ||σ|| for t >= 2 s"]["value"] == m["max_norm_sigma_after_2s"]
    assert rows["mean ρ on [5, 15] s"]["pass"] is None                 # not reached in 3 s
    assert rows["learning: RMS ||r*||, adaptive / frozen"]["pass"] is True
    bad = dict(m, tau_ratio_adaptive_over_frozen=2.5, model_err_ratio_adaptive_over_frozen=0.97,
               diverged=True)
    rows = {r["figure"]: r for r in P.summarize(bad)}
    assert rows["learning: max |τ|, adaptive / frozen"]["pass"] is False
    assert rows["learning: RMS ||r*||, adaptive / frozen"]["pass"] is False
    assert rows["diverged (NaN, or ||q − q*|| > π)"]["pass"] is False
    assert P.a3_checks(bad, 3.0)["learning"] is False
    assert P.EXPERIMENT.summarize is P.summarize


def test_windows_the_short_run_does_not_reach_are_null(short_run, tmp_path):
    _, m, out = short_run
    for key in ("max_norm_q_err_after_5s", "mean_rho_5_15", "mean_rho_5_15_frozen"):
        assert m[key] is None
    Results(tmp_path).save_metrics(m)
    saved = json.loads((tmp_path / "metrics.json").read_text())
    assert saved["mean_rho_5_15"] is None and saved["a3"]["q_err_le_1e-2_after_5s"] is None
    assert saved["a3"]["rho_le_0.9x_frozen"] is None and saved["a3"]["learning"] is None
    for fig in ("fig5_5_tracking", "fig5_6_control", "fig5_7_rho"):
        assert (out / f"{fig}.png").is_file()


def test_replay_of_the_adaptive_run_is_self_contained(short_run):
    cfg, _, out = short_run
    assert cfg.replay is True
    cmds = replay_commands(out / "replay.html")
    anims = [c for c in cmds if b"set_animation" in c[:32]]
    assert len(anims) == 1 and b"/drake/visualizer/panda" in anims[0]
    assert sum(b"set_object" in c[:32] for c in cmds) >= 8      # the link meshes (link0..link7)
    assert not list(out.glob("replay_*.html"))                   # frozen run not recorded


def test_replay_loads_in_headless_chromium(short_run):
    from dnnism_drake.analysis.replay import find_chromium, verify_replay_html

    if find_chromium() is None:
        pytest.skip("chromium is not installed (Debian: apt-get install chromium; CI installs it)")
    cfg, _, out = short_run
    report = verify_replay_html(out / "replay.html")
    assert report["errors"] == [], report["errors"]
    assert report["viewer"] and report["webgl"] and report["meshes"] >= 8
    assert "panda" in report["paths"]
    assert report["tracks"] >= 8                                  # the moving links
    frame = replay_frame_period(cfg.simulation.replay_period, cfg.controller.period)
    assert report["duration"] == pytest.approx(cfg.duration, abs=frame + 1e-9)


def test_replay_false_skips_the_file_and_the_recording_does_not_change_the_run(short_run, tmp_path):
    """The frames are on controller sample times, so the recorder ends no extra integrator
    step: the first 0.5 s of the recorded run and of an unrecorded one are bit-for-bit equal."""
    cfg, _, out = short_run
    short = dataclasses.replace(cfg, duration=0.5, compare_frozen=False, replay=False)
    P.run(short, Results(tmp_path), progress=False)
    assert not (tmp_path / "replay.html").exists()
    a, b = np.load(out / "adaptive.npz"), np.load(tmp_path / "adaptive.npz")
    n = int(np.searchsorted(b["t_x"], 0.5 - 1e-3))
    assert n > 400 and np.array_equal(a["t_x"][:n], b["t_x"][:n])
    assert np.array_equal(a["x"][:n], b["x"][:n])


def test_replay_frames_fall_on_controller_samples():
    assert replay_frame_period(0.04, 1e-4) == 400 * 1e-4
    assert replay_frame_period(1 / 32, 1e-4) == 313 * 1e-4      # 1/32 s is off the 1e-4 grid
    assert replay_frame_period(0.04, 1 / 800) == 32 / 800
    assert replay_frame_period(1e-6, 1e-4) == 1e-4              # at least one period
    from dnnism_drake.errors import ConfigError

    with pytest.raises(ConfigError, match="replay_period"):
        SimulationConfig(replay_period=0.0).validate()


def test_frozen_controller_is_the_same_seed_without_adaptation():
    cfg = P.PandaDnnIsmConfig()
    fr = P.frozen_controller(cfg.controller)
    assert fr.adapt_weights is False and fr.seed == cfg.controller.seed
    assert fr.supervisor.t_arm == 0.0 and fr.supervisor.t_dwell == 0.0
    assert cfg.controller.adapt_weights is True


def test_controller_output_has_no_feedthrough_in_the_loop():
    from dnnism_drake.plants.panda.station import PandaConfig

    cfg = P.PandaDnnIsmConfig()
    loop = build_panda_dnn_ism(cfg.controller, PandaConfig(collision_geometry=False),
                               cfg.reference.trajectory(), disturbance=panda_disturbance())
    ctrl = loop.controller
    assert not ctrl.HasDirectFeedthrough(ctrl.GetInputPort("x").get_index(), ctrl.GetOutputPort("u").get_index())


def test_config_validation_names_the_field():
    from dnnism_drake.errors import ConfigError

    cfg = P.PandaDnnIsmConfig()
    with pytest.raises(ConfigError, match="plot_torque_limit"):
        dataclasses.replace(cfg, plot_torque_limit=0.0).validate()
    with pytest.raises(ConfigError, match="learning_window"):
        dataclasses.replace(cfg, learning_window=[5.0, 2.0]).validate()
    with pytest.raises(ConfigError, match="integrator"):
        SimulationConfig(integrator="rk45").validate()


@pytest.mark.slow
def test_a3_full_length(tmp_path):
    """A3 (spec-ch5 §4.2 as amended in §7) on the default model, 15 s, 150,000 samples."""
    cfg = dataclasses.replace(P.PandaDnnIsmConfig(), rotor_off_variant=False)
    m = P.run(cfg, Results(tmp_path), progress=False)
    assert m["diverged"] is False
    assert m["max_norm_sigma_after_2s"] <= 5e-3, m["max_norm_sigma_after_2s"]
    assert m["max_norm_q_err_after_5s"] <= 1e-2, m["max_norm_q_err_after_5s"]
    assert 2.0 <= m["mean_rho_5_15"] <= 8.0, m["mean_rho_5_15"]
    assert m["max_abs_tau_after_1s"] < m["max_abs_tau"]   # the spikes are in the first second
    # the learning item (issue 7): all three of
    assert m["mean_rho_5_15"] <= 0.9 * m["mean_rho_5_15_frozen"], (m["mean_rho_5_15"], m["mean_rho_5_15_frozen"])
    assert m["rms_model_err"] <= 0.95 * m["frozen_rms_model_err"], (m["rms_model_err"], m["frozen_rms_model_err"])
    assert m["max_abs_tau"] <= 2.0 * m["frozen_max_abs_tau"], (m["max_abs_tau"], m["frozen_max_abs_tau"])
    assert m["learning_identity_residual"] < 1e-12
    assert all(v is True for v in m["a3"].values()), m["a3"]
