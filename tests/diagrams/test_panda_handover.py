"""``panda-handover`` and ``panda-handover-literal`` (§9.3, Fig. 9.4; spec-ch9 §4.3)."""

import base64
import dataclasses
import json
import re

import numpy as np
import pytest

from dnnism_drake.diagrams import panda_handover as D
from dnnism_drake.diagrams import panda_handover_literal as L
from dnnism_drake.errors import ConfigError
from dnnism_drake.experiments import Results, dump_config, load_config

KEYS = ("handovers_completed", "grasp_times", "release_times", "max_time_to_reach_after_available", "final_pos_err_m",
        "final_or_err_rad", "fraction_sigma_below_eps_outside_events", "max_sigma_return_time_s", "rho_hat_t0",
        "max_rho_hat", "max_abs_tau", "max_weight_norm_ratio", "joint_limit_violations")


@pytest.fixture(scope="module")
def short(tmp_path_factory):
    out = tmp_path_factory.mktemp("panda_handover")
    cfg = dataclasses.replace(D.PandaHandoverConfig(), duration=1.0, replay_period=0.1, save_every=1)
    m = D.run(cfg, Results(out), progress=False)
    return cfg, m, out


def test_files_and_keys(short):
    cfg, m, out = short
    for key in KEYS:
        assert key in m, key
    assert set(m["targets"]) >= {"A1_all_handed_over", "A3_sigma_fraction_95", "A5_rho_hat", "A7_no_joint_limit_violation"}
    json.dumps(m)
    for f in ("fig9_4.png", "imu.png", "timeseries.npz", "replay.html"):
        assert (out / f).exists(), f
    ts = np.load(out / "timeseries.npz")
    assert ts["t"].size == 1000 and ts["sigma"].shape == (1000, 7) and ts["e"].shape[1] == 6
    assert m["rho_hat_t0"] == 0.0 and m["handovers_completed"] == 0 and m["failure"] is None
    # the reach is under way: ||e|| fell from 0.243 (the ready pose) in 1 s
    e = np.linalg.norm(ts["e"], axis=1)
    assert e[0] == pytest.approx(0.2435, abs=1e-3) and e[-1] < 0.7 * e[0]


def test_replay_has_the_operator_and_objects_and_loads(short):
    from dnnism_drake.analysis.replay import find_chromium, verify_replay_html

    cfg, m, out = short
    text = (out / "replay.html").read_text(encoding="utf-8")
    urls = re.findall(r'fetch\("([^"]*)"\)', text)
    assert urls and all(u.startswith("data:application/octet-binary;base64,") for u in urls)   # offline
    blob = b"".join(base64.b64decode(u.split(",", 1)[1]) for u in urls)
    assert b"operator_body" in blob and b"handover_objects" in blob and b"panda" in blob
    if find_chromium() is None:
        pytest.skip("chromium is not installed (Debian: apt-get install chromium; CI installs it)")
    report = verify_replay_html(out / "replay.html")
    assert report["errors"] == [], report["errors"]
    assert report["viewer"] and report["meshes"] >= 8 and report["tracks"] >= 8


def test_yaml_objects_are_editable_and_bad_entries_fail(tmp_path):
    text = dump_config(D.PandaHandoverConfig())
    assert "imu_target_deg" in text and "mass: 1.5" in text
    cfg = load_config(D.PandaHandoverConfig, data="objects:\n  - {name: cup, mass: 0.3, com_offset: 0.05, "
                                                  "shape: cylinder, size: [0.04, 0.1], imu_target_deg: [5, 0, 10]}\n")
    assert len(cfg.objects) == 1 and cfg.objects[0].mass == 0.3
    with pytest.raises(ConfigError, match=r"objects\[0\]\.mass=-0.3"):
        load_config(D.PandaHandoverConfig, data="objects:\n  - {mass: -0.3}\n")
    with pytest.raises(ConfigError, match=r"objects\[1\]\.imu_target_deg"):
        load_config(D.PandaHandoverConfig, data="objects:\n  - {mass: 0.3}\n  - {imu_target_deg: [0, 0, 90]}\n")
    with pytest.raises(ConfigError, match="variants"):
        dataclasses.replace(D.PandaHandoverConfig(), variants=["windy"]).validate()


def test_variant_configs():
    cfg = D.PandaHandoverConfig()
    heavy = D.variant_config(cfg, "heavy")
    assert [o.mass for o in heavy.objects] == pytest.approx([1.5 * o.mass for o in cfg.objects])
    assert [o.mass for o in cfg.objects] == [0.02, 0.4, 0.9, 1.5]          # the base is not changed
    noisy = D.variant_config(cfg, "noisy")
    assert noisy.imu.noise_std_deg == [0.5, 0.5, 1.0] and noisy.imu.heading_drift_deg_per_s == 0.05
    assert not heavy.replay and not noisy.replay


def test_check_targets_can_fail():
    base = {"handovers_completed": 4, "objects": 4, "max_time_to_reach_after_available": 2.0,
            "final_pos_err_m": 0.004, "final_or_err_rad": 0.05, "fraction_sigma_below_eps_outside_events": 0.99,
            "sigma_t0": 0.0, "max_sigma_return_time_s": 1.0, "rho_hat_t0": 0.0, "min_rho_hat": 0.0,
            "max_rho_hat": 6.0, "max_abs_tau": 20.0, "max_weight_norm_ratio": 0.1, "joint_limit_violations": 0}
    assert all(D.check_targets(base).values())
    for key, bad in (("handovers_completed", 3), ("final_pos_err_m", 0.006), ("max_rho_hat", 21.0),
                     ("min_rho_hat", -1e-3), ("fraction_sigma_below_eps_outside_events", 0.94),
                     ("max_sigma_return_time_s", float("inf")), ("joint_limit_violations", 1)):
        assert not all(D.check_targets({**base, key: bad}).values()), key


def test_literal_short(tmp_path):
    cfg = dataclasses.replace(L.PandaHandoverLiteralConfig(), duration=2.0, window=1.0, check_time=2.0)
    m = L.run(cfg, Results(tmp_path), progress=False)
    assert m["reference_mode"] == "measured"
    assert m["err_t0"] == pytest.approx(0.2435, abs=1e-3)
    assert m["windowed_err_nonincreasing"] and m["err_windows"][1] < m["err_windows"][0]
    assert 0.6 < m["err_ratio_30s"] < 1.0               # slow: far from halved after 2 s (P4)
    assert (tmp_path / "fig9_4_literal.png").exists() and (tmp_path / "pose_error.png").exists()


@pytest.mark.slow
def test_full_length_scenario(tmp_path):
    """A1-A7 at full length (90 s, 4 objects)."""
    m = D.run(D.PandaHandoverConfig(replay=False), Results(tmp_path), progress=False)
    assert m["targets"] and all(m["targets"].values()), m["targets"]


@pytest.mark.slow
def test_full_length_literal(tmp_path):
    """A8: the literal mode halves ||e|| within 30 s and the 10-s means do not increase."""
    m = L.run(L.PandaHandoverLiteralConfig(), Results(tmp_path), progress=False)
    assert all(m["targets"].values()), m
