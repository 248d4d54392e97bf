"""``panda-station`` end to end (short run, low-resolution camera).

(Named ``test_panda_station_experiment.py``: ``tests/plants/test_panda_station.py`` exists and
the test folders are not packages, so two ``test_panda_station.py`` would clash in pytest.)
"""

import json
import math

import numpy as np
import pytest

from dnnism_drake.errors import ConfigError
from dnnism_drake.experiments import Results, apply_overrides, dump_config, find_experiment, load_config

from dnnism_drake.diagrams.panda_station import EXPERIMENT, PandaStationConfig, run


def short_config(**kw):
    cfg = PandaStationConfig(duration=0.3, render_repeats=2)
    cfg.camera.width, cfg.camera.height = 160, 120
    for k, v in kw.items():
        setattr(cfg, k, v)
    return cfg


@pytest.fixture(scope="module")
def station_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("panda-station")
    results = Results(out)
    metrics = run(short_config(), results, progress=False)
    return metrics, out


def test_registered():
    exp = find_experiment("panda-station")
    assert exp is EXPERIMENT and exp.config_type is PandaStationConfig
    assert "App. C" in exp.summary and "Ch. 10" in exp.summary


def test_metrics(station_run):
    m, _ = station_run
    assert m["fk_max_error_m"] <= 1e-9
    assert m["fk_max_rotation_error"] <= 1e-9
    assert m["fk_configurations"] >= 20
    assert 0 < m["mass_matrix_min_eig"] < m["mass_matrix_max_eig"]
    assert m["inv_mass_matrix_max_eig"] == pytest.approx(1.0 / m["mass_matrix_min_eig"], rel=1e-9)
    # render times are reported, not asserted (performance: benchmarks/); all three were measured
    assert all(math.isfinite(m[k]) for k in ("render_ms_color", "render_ms_depth", "render_ms_label"))
    # The IDC runs on the same model: the hold at q_ready is exact up to integration error.
    assert m["max_abs_q_err_rad"] < 1e-6
    assert m["max_abs_tau_nm"] > 1.0   # it does cancel gravity (on, not compensated by the station)
    # The person and the robot are in view.
    assert m["camera_human_pixels"] > 200 and m["camera_robot_pixels"] > 50
    assert json.dumps(m, allow_nan=True)


def test_files(station_run):
    from PIL import Image

    _, out = station_run
    for name in ("camera_color.png", "camera_depth.png", "camera_label.png", "camera_depth_colormap.png"):
        assert np.asarray(Image.open(out / name)).shape[:2] == (120, 160), name   # the camera's frame
    assert (out / "q_error.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "MeshCat.Viewer" in (out / "replay.html").read_text(encoding="utf-8")
    color = np.asarray(Image.open(out / "camera_color.png"))
    assert color.shape == (120, 160, 3) and color.std() > 10
    depth = np.asarray(Image.open(out / "camera_depth.png"))
    assert depth.dtype == np.uint16 and 500 <= depth[depth > 0].min() and depth.max() <= 4500
    ts = np.load(out / "timeseries.npz")
    assert ts["q"].shape[1] == 7 and ts["t"][-1] == pytest.approx(0.3)
    np.testing.assert_allclose(ts["q_ready"], [0, -math.pi / 4, 0, -3 * math.pi / 4, 0, math.pi / 2, math.pi / 4])


def test_replay_loads_in_chromium(station_run):
    from dnnism_drake.analysis.replay import find_chromium, verify_replay_html

    if find_chromium() is None:
        pytest.skip("chromium is not installed (Debian: apt-get install chromium chromium-driver; CI installs it)")
    _, out = station_run
    report = verify_replay_html(out / "replay.html")
    assert report["errors"] == [] and report["webgl"]
    assert {"panda", "human", "floor"} <= set(report["paths"])
    assert report["meshes"] > 20 and report["tracks"] > 5


def test_config_yaml_overrides_and_validation():
    cfg = PandaStationConfig()
    cfg.validate()
    assert cfg.camera.enabled and cfg.replay and not cfg.meshcat_live and cfg.duration == 2.0
    assert load_config(PandaStationConfig, data=dump_config(cfg)) == cfg
    cfg2 = apply_overrides(cfg, ["camera.width=160", "camera.height=120", "kp=[50, 50, 50, 50, 50, 50, 50]"])
    assert cfg2.camera.width == 160 and cfg2.kp[0] == 50
    for kw, match in [(dict(kp=[1.0] * 6), "kp"), (dict(kd=[0.0] * 7), "kd"), (dict(ki=[1e4] * 7), "ki"),
                      (dict(fk_samples=5), "fk_samples"), (dict(render_repeats=0), "render_repeats")]:
        with pytest.raises(ConfigError, match=match):
            short_config(**kw).validate()


def test_idc_pulls_a_perturbed_start_back_to_q_ready(tmp_path):
    cfg = short_config(replay=False)
    cfg.camera.enabled = False
    q_ready = np.array([0, -math.pi / 4, 0, -3 * math.pi / 4, 0, math.pi / 2, math.pi / 4])
    cfg.panda.q0 = (q_ready + 0.05).tolist()
    m = run(cfg, Results(tmp_path), progress=False)
    assert m["max_abs_q_err_rad"] == pytest.approx(0.05, abs=1e-9)
    # Exact model: e(t) = e0 (1 + w t) exp(-w t) with w = 10 rad/s; at 0.3 s that is 0.2 e0
    # (the slow integral term adds a little).
    assert m["final_abs_q_err_rad"] == pytest.approx(0.05 * 4 * math.exp(-3), rel=0.05)


def test_runs_without_camera_and_replay(tmp_path):
    cfg = short_config(replay=False, duration=0.05)
    cfg.camera.enabled = False
    m = run(cfg, Results(tmp_path), progress=False)
    assert math.isnan(m["render_ms_color"]) and m["fk_max_error_m"] <= 1e-9
    assert not (tmp_path / "replay.html").exists() and not (tmp_path / "camera_color.png").exists()
