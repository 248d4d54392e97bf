"""Pieces of the Chapter 10 loop that need no simulation: the camera-pose perturbation and the
ground-truth distance."""

import math

import numpy as np
import pytest

from dnnism_drake.errors import ConfigError
from dnnism_drake.hri import human_math
from dnnism_drake.hri.distance import robot_human_distance
from dnnism_drake.loops.collision_avoidance import CollisionAvoidanceConfig, perturbed_pose


def test_perturbed_pose_has_the_asked_error():
    rng = np.random.default_rng(0)
    from dnnism_drake.hri.handover_math import axis_angle, rodrigues

    X = np.eye(4)
    X[:3, :3] = rodrigues(0.7, [0.3, -0.2, 0.9])
    X[:3, 3] = [1.2, -1.9, 1.1]
    for seed in range(5):
        Y = perturbed_pose(X, 0.02, 2.0, seed)
        assert np.linalg.norm(Y[:3, 3] - X[:3, 3]) == pytest.approx(0.02, rel=1e-12)
        alpha, _ = axis_angle(Y[:3, :3] @ X[:3, :3].T)
        assert math.degrees(alpha) == pytest.approx(2.0, rel=1e-9)
        np.testing.assert_allclose(Y[:3, :3] @ Y[:3, :3].T, np.eye(3), atol=1e-12)
    assert not np.allclose(perturbed_pose(X, 0.02, 2.0, 0), perturbed_pose(X, 0.02, 2.0, 1))
    del rng


def test_ground_truth_distance_is_the_body_distance():
    prims = human_math.primitives_in_world(human_math.body_primitives(1.75),
                                           human_math.frame_poses(1.75, [1.0, 0.0, -0.75, math.pi], np.zeros(6)))
    pts = np.random.default_rng(1).uniform([-0.2, -0.5, 0.0], [0.6, 0.5, 1.0], size=(400, 3))
    labels = np.arange(400) % 9
    d, p, link = robot_human_distance(pts, prims, labels)
    direct = human_math.distance_to_body(pts, prims)
    assert d == pytest.approx(np.min(direct))
    i = int(np.argmin(direct))
    np.testing.assert_array_equal(p, pts[i])
    assert link == labels[i]
    assert robot_human_distance(np.zeros((0, 3)), prims) == (math.inf, pytest.approx(np.full(3, np.nan), nan_ok=True), -1)


def test_config_errors():
    with pytest.raises(ConfigError, match="camera_pose_given"):
        CollisionAvoidanceConfig(camera_pose_source="given", camera_pose_given=[1.0] * 16).validate()
    with pytest.raises(ConfigError, match="floor_z"):
        CollisionAvoidanceConfig(floor_z=0.5).validate()
    with pytest.raises(ConfigError, match="snapshots"):
        CollisionAvoidanceConfig(duration=5.0, snapshots=[6.0]).validate()


def test_the_dnn_ism_option_builds_and_runs():
    """The issue's option: the core's DNN-ISM in place of the model-based ISM (no twin dynamics)."""
    import dataclasses

    from dnnism_drake.control.dnn_ism_math import panda_avoidance_config, panda_sim_config
    from dnnism_drake.loops.collision_avoidance import simulate_collision_avoidance

    sim = panda_sim_config()
    ctrl = panda_avoidance_config(model="dnn", phi=sim.phi, psi=sim.psi, psi_output_bias=1.0)
    base = CollisionAvoidanceConfig()
    cfg = dataclasses.replace(base, duration=0.2, controller=ctrl, timing_frames=0, snapshots=[],
                              camera=dataclasses.replace(base.camera, width=80, height=60))
    run = simulate_collision_avoidance(cfg)
    assert run.failure is None and run.t.size == 200
    assert np.linalg.norm(run.sigma[0]) == 0.0 and np.max(np.abs(run.x[:, :7] - np.asarray(base.avoidance.q_d))) < 0.05
