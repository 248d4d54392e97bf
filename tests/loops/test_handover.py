"""The Chapter 9 handover loop on the Panda: one short handover of a heavy object, checked
against the true dynamics (payload gravity), the task logic and the ISM invariants."""

import dataclasses

import numpy as np
import pytest

from dnnism_drake.hri import handover_math as hm
from dnnism_drake.loops.handover import HandoverLoopConfig, build_handover_loop, handover_metrics, simulate_handover
from dnnism_drake.plants.panda.parameters import EE_OFFSET

TOOL = hm.HandoverObject("tool", 1.5, 0.10, "box", [0.05, 0.05, 0.20], [10.0, 20.0, 30.0])


@pytest.fixture(scope="module")
def heavy_run():
    """One handover of the 1.5 kg tool (its orientation target 10/20/30 deg), the gripper
    opening slowly (1 s) so that the robot holds it still at q_place before the release."""
    cfg = HandoverLoopConfig(duration=8.2, objects=[TOOL],
                             supervisor=hm.HandoverSupervisorConfig(open_time=1.0),
                             imu=hm.ImuProfileConfig(sway_amplitude_deg=0.0))
    loop = build_handover_loop(cfg)
    run = simulate_handover(cfg, loop=loop)
    return cfg, loop, run


def test_one_handover_of_a_heavy_object(heavy_run):
    cfg, loop, run = heavy_run
    m = handover_metrics(run, cfg)
    assert run.failure is None
    assert m["handovers_completed"] == 1 and len(m["grasp_times"]) == 1 and len(m["release_times"]) == 1
    assert m["sigma_t0"] == 0.0 and m["rho_hat_t0"] == 0.0 and m["min_rho_hat"] >= 0.0
    assert m["max_rho_hat"] <= 20.0 and m["max_abs_tau"] <= 40.0
    assert m["max_weight_norm_ratio"] <= 1.0 and m["joint_limit_violations"] == 0
    assert m["max_time_to_reach_after_available"] <= 10.0


def test_grasp_only_when_reached_and_available(heavy_run):
    """The grasp starts (close_time before delta_g) at a sample where the MEASURED pose error
    is below eps_e and the object is available; the pose error there is recomputed here from
    the logged joint positions with the DH kinematics."""
    cfg, loop, run = heavy_run
    tg = run.grasp_times[0] - cfg.supervisor.close_time
    k = int(np.argmin(np.abs(run.t - tg)))
    assert run.available[k] == 1.0
    q = run.x[k - 1, :7]                    # the supervisor's update at t_k reads x(t_k); the log holds x at t_k
    p, R, _ = loop.kinematics(q)
    R_h = hm.imu_rotation(loop.calibration, np.deg2rad(TOOL.imu_target_deg))
    e_now = np.linalg.norm(hm.pose_error(cfg.reference.p_star, p, R, R_h))
    assert e_now < cfg.supervisor.eps_e + 2e-3
    # and the end effector did take the hand's orientation (10/20/30 deg from the calibration)
    assert np.linalg.norm(hm.pose_error(cfg.reference.p_star, p, R, loop.calibration)[3:]) > 0.5


def test_payload_is_attached_in_the_plant_and_unknown_to_the_compensation(heavy_run):
    """Between grasp and release the plant carries the 1.5 kg; while the robot holds still at
    q_place the commanded torque supplies exactly the payload's weight (-tau_g,payload(q) of the
    plant, the true tau_h): the station's gravity compensation is robot-only (App. C.2), and the
    ISM rejects the unknown load."""
    cfg, loop, run = heavy_run
    g0, r0 = run.grasp_times[0], run.release_times[0]
    held = (run.t > g0 + 0.002) & (run.t < r0 - 0.002)
    free = (run.t < g0 - 0.002) | (run.t > r0 + 0.002)
    assert np.all(run.payload_mass[held] == pytest.approx(1.5))
    assert np.all(run.payload_mass[free] == 0.0)
    # the still window: the last 0.5 s before the release
    win = (run.t > r0 - 0.5) & (run.t < r0 - 0.01)
    assert np.max(np.abs(run.x[win, 7:])) < 0.05          # nearly still: inertial torques are negligible
    plant = loop.panda.plant
    ctx = plant.CreateDefaultContext()
    taus = []
    for k in np.flatnonzero(win):
        plant.SetPositions(ctx, run.x[k, :7])
        loop.payload.attach(ctx, TOOL, 0)
        g_with = plant.CalcGravityGeneralizedForces(ctx)
        loop.payload.detach(ctx)
        taus.append(g_with - plant.CalcGravityGeneralizedForces(ctx))    # the payload's weight, joint space
    tau_h = np.mean(taus, axis=0)
    # The unit-vector term chatters with norm rho_hat at 1 ms (P18); its average is the
    # equivalent control, so the AVERAGE command is compared with the load.
    u_mean = np.mean(run.u[win], axis=0)
    assert np.linalg.norm(tau_h) > 5.0                         # the load is not negligible
    assert np.linalg.norm(u_mean + tau_h) < 0.1 * np.linalg.norm(tau_h)


def test_runs_are_reproducible_with_noise():
    """All state lives in the Context: two runs of the same loop (and a fresh loop) with IMU
    noise give identical logs."""
    cfg = HandoverLoopConfig(duration=0.3, imu=hm.ImuProfileConfig(noise_std_deg=[0.5, 0.5, 1.0],
                                                                  heading_drift_deg_per_s=0.05, seed=3))
    loop = build_handover_loop(cfg)
    a = simulate_handover(cfg, loop=loop)
    b = simulate_handover(cfg, loop=loop)
    c = simulate_handover(cfg)
    for r in (b, c):
        np.testing.assert_array_equal(r.u, a.u)
        np.testing.assert_array_equal(r.imu, a.imu)
    other = simulate_handover(dataclasses.replace(cfg, imu=dataclasses.replace(cfg.imu, seed=4)))
    assert not np.array_equal(other.imu, a.imu)


def test_loop_config_errors():
    from dnnism_drake.errors import ConfigError

    with pytest.raises(ConfigError, match=r"objects\[0\]\.mass"):
        HandoverLoopConfig(objects=[hm.HandoverObject(mass=-1.0)]).validate()
    with pytest.raises(ConfigError, match="q0"):
        HandoverLoopConfig(q0=[0.0] * 7).validate()
    assert EE_OFFSET == pytest.approx(0.1034)


def test_ergonomic_optimizer_sets_the_handover_point():
    """[EXTENSION] With the optimizer enabled the loop's p_h* is its solution (and the initial
    position error is measured against it); off by default, p_h* = [0.47, 0.18, 0.47]."""
    from dnnism_drake.hri.ergonomics import handover_point

    cfg = HandoverLoopConfig(duration=0.01)
    assert not cfg.ergonomic_optimizer.enabled
    assert build_handover_loop(cfg).config.reference.p_star == [0.47, 0.18, 0.47]
    on = dataclasses.replace(cfg, ergonomic_optimizer=dataclasses.replace(cfg.ergonomic_optimizer, enabled=True))
    loop = build_handover_loop(on)
    p = handover_point(on.ergonomic_optimizer)
    np.testing.assert_allclose(loop.config.reference.p_star, p)
    assert np.linalg.norm(p - np.array([0.47, 0.18, 0.47])) > 0.05
    run = simulate_handover(loop.config, loop=loop)
    p0 = loop.kinematics(np.asarray(on.q0))[0]
    np.testing.assert_allclose(run.e[0, :3], p - p0, atol=1e-12)
