"""``panda-collision-avoidance`` (§10.3-§10.4, Figs. 10.9-10.10; spec-ch10 §3.2 E2): the CI
variant (scenario (a) alone, 12 s, 160 x 120) with the issue's assertions, and the full run (slow)."""

import dataclasses
import json

import numpy as np
import pytest

from dnnism_drake.diagrams import panda_collision_avoidance as D
from dnnism_drake.errors import ConfigError
from dnnism_drake.experiments import Results, dump_config, load_config
from dnnism_drake.hri.script import scenario_a

KEYS = ("min_distance_gt_m", "min_distance_perceived_m", "flag_matches_threshold", "ee_err_after_intrusion_m",
        "max_abs_qdot", "max_norm_sigma_between_jumps", "perception_ms_median", "perception_ms_p95",
        "render_ms_median", "camera_pose_source")


@pytest.fixture(scope="module")
def ci_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("panda_collision_avoidance")
    base = D.PandaCollisionAvoidanceConfig()
    cfg = dataclasses.replace(base, duration=12.0, script=scenario_a(), perturbed_run=False, timing_frames=5,
                              camera=dataclasses.replace(base.camera, width=160, height=120), save_every=1)
    m = D.run(cfg, Results(out), progress=False)
    return cfg, m, out


def test_ci_variant_meets_the_targets(ci_run):
    """Scenario (a): the hand comes head-on to 4 cm of where the TCP should be and dwells 3 s."""
    cfg, m, out = ci_run
    for key in KEYS:
        assert key in m, key
    assert m["failure"] is None
    assert m["targets"] and all(m["targets"].values()), m["targets"]
    assert m["flag_on_fraction"] > 0.1                       # the hand did come within λ0 = 0.3 m
    assert len(m["intrusions"]) >= 1 and m["ee_err_after_intrusions_m"]
    assert m["reference_jumps"] > 10                          # q* moved with every avoidance frame
    assert m["camera_pose_source"] == "true" and m["resolution"] == [160, 120]
    json.dumps(m)


def test_files_and_the_logged_physics(ci_run):
    cfg, m, out = ci_run
    for f in ("fig10_10.png", "fig10_9.png", "timeseries.npz", "replay.html"):
        assert (out / f).exists(), f
    ts = np.load(out / "timeseries.npz")
    # δ is exactly [Λ < λ0] (valid pairs), recomputed here from the logs
    lam, flag, valid = ts["Lambda"], ts["flag"], ts["valid"] > 0.5
    np.testing.assert_array_equal(flag > 0.5, valid & (lam < cfg.avoidance.lambda0))
    # the perceived distance cannot be far below the true one (r_f and the noise), and it is
    # never below the ground truth by more than a few cm where both are defined
    both = valid & np.isfinite(ts["d_gt"])
    assert np.min(lam[both] - ts["d_gt"][both]) > -0.05
    # q* = q_d whenever the flag is 0
    q_d = np.asarray(cfg.avoidance.q_d)
    off = flag < 0.5
    np.testing.assert_allclose(ts["q_ref"][off], np.broadcast_to(q_d, ts["q_ref"][off].shape), atol=0)
    # |q̇| from the state log stays within Table C.1
    from dnnism_drake.plants.panda.parameters import V_MAX
    assert np.all(np.abs(ts["x"][:, 7:]) <= V_MAX)


def test_yaml_script_is_editable_and_bad_entries_fail():
    text = dump_config(D.PandaCollisionAvoidanceConfig())
    assert "a:approach" in text and "speed" in text
    with pytest.raises(ConfigError):
        dataclasses.replace(D.PandaCollisionAvoidanceConfig(), speed_sweep=[5.0]).validate()
    with pytest.raises(ConfigError, match="camera_pose_source"):
        dataclasses.replace(D.PandaCollisionAvoidanceConfig(), camera_pose_source="guess").validate()
    cfg = load_config(D.PandaCollisionAvoidanceConfig, data="perturbed_run: false\nspeed_sweep: [0.3]\n")
    assert cfg.speed_sweep == [0.3] and not cfg.perturbed_run


def test_check_targets_can_fail():
    base = {"min_distance_gt_m": 0.2, "min_distance_perceived_m": 0.2, "flag_matches_threshold": True,
            "ee_err_after_intrusion_m": 0.001, "max_qdot_ratio": 0.5, "max_norm_sigma_between_jumps": 0.01,
            "oc_human_fraction": 1.0}
    assert all(D.check_targets(base).values())
    for key, bad in (("min_distance_gt_m", 0.11), ("min_distance_perceived_m", 0.1), ("flag_matches_threshold", False),
                     ("ee_err_after_intrusion_m", 0.02), ("max_qdot_ratio", 1.01),
                     ("max_norm_sigma_between_jumps", 0.06), ("oc_human_fraction", 0.9)):
        assert not all(D.check_targets({**base, key: bad}).values()), key


@pytest.mark.slow
def test_full_length(tmp_path):
    """E2 at full length: the four scenarios, 40 s, 320 x 240, and the 2 cm / 2 deg pose error run."""
    m = D.run(dataclasses.replace(D.PandaCollisionAvoidanceConfig(), replay=False), Results(tmp_path), progress=False)
    assert all(m["targets"].values()), m["targets"]
