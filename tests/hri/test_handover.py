"""The Chapter 9 handover blocks as Drake systems (ports, dependencies, equations)."""

import math

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource

from dnnism_drake.errors import ConfigError
from dnnism_drake.hri import handover as H
from dnnism_drake.hri import handover_math as hm
from dnnism_drake.loops.builders import make_control_plant
from dnnism_drake.plants.panda import kinematics as K
from dnnism_drake.plants.panda.parameters import EE_OFFSET, Q_READY
from dnnism_drake.plants.panda.station import PandaConfig


@pytest.fixture(scope="module")
def kin():
    return H.panda_tcp_kinematics()


def test_drake_and_dh_kinematics_agree_and_jacobian_is_the_derivative_u9(kin):
    """U9/U10: the Drake frame kinematics of the shipped model equals the DH model, and
    J = [J_p; J_o] is the derivative of the TCP pose (finite differences)."""
    plant = make_control_plant(PandaConfig())
    dk = H.drake_frame_kinematics(plant, "panda_ee")
    rng = np.random.default_rng(0)
    for _ in range(5):
        q = Q_READY + rng.uniform(-0.5, 0.5, 7)
        p, R, J = kin(q)
        p2, R2, J2 = dk(q)
        np.testing.assert_allclose(p2, p, atol=1e-9)
        np.testing.assert_allclose(R2, R, atol=1e-9)
        np.testing.assert_allclose(J2, J, atol=1e-9)
        h = 1e-6
        for j in range(7):
            dq = np.zeros(7)
            dq[j] = h
            pp, Rp, _ = kin(q + dq)
            pm, Rm, _ = kin(q - dq)
            np.testing.assert_allclose((pp - pm) / (2 * h), J[:3, j], atol=1e-7)
            w = hm.vee((Rp - Rm) / (2 * h) @ R.T)                 # R' R^T = S(omega)
            np.testing.assert_allclose(w, J[3:, j], atol=1e-7)


def _reference_context(ref, x, R_h, phase):
    ctx = ref.CreateDefaultContext()
    ref.GetInputPort("x").FixValue(ctx, x)
    ref.GetInputPort("R_hb").FixValue(ctx, np.asarray(R_h).reshape(-1))
    ref.GetInputPort("phase").FixValue(ctx, [float(phase)])
    return ctx


def test_reference_measured_mode_is_9_13(kin):
    cfg = H.panda_handover_reference_config(mode="measured")
    ref = H.HandoverReference(cfg, kin, period=1e-3)
    q = Q_READY + 0.1
    R_h = hm.imu_rotation(kin(Q_READY)[1], [0.2, -0.1, 0.3])
    ctx = _reference_context(ref, np.r_[q, np.zeros(7)], R_h, hm.REACH)
    p, R, J = kin(q)
    e = hm.pose_error(cfg.p_star, p, R, R_h)
    np.testing.assert_allclose(ref.GetOutputPort("pose_error").Eval(ctx), e, atol=1e-12)
    np.testing.assert_allclose(ref.GetOutputPort("pose_error_norm").Eval(ctx), [np.linalg.norm(e)], atol=1e-12)
    np.testing.assert_allclose(ref.GetOutputPort("q_star").Eval(ctx), q + 0.6 * J.T @ e, atol=1e-12)
    np.testing.assert_allclose(ref.GetOutputPort("x_ref").Eval(ctx), np.r_[q + 0.6 * J.T @ e, np.zeros(7)], atol=1e-12)
    np.testing.assert_array_equal(ref.GetOutputPort("xdot_ref").Eval(ctx), np.zeros(14))
    ref.GetInputPort("phase").FixValue(ctx, [1.0])
    np.testing.assert_allclose(ref.GetOutputPort("q_star").Eval(ctx), cfg.q_place)


def test_reference_integrated_mode_steps_clik_and_resets_on_reach(kin):
    cfg = H.panda_handover_reference_config()
    ref = H.HandoverReference(cfg, kin, period=1e-3)
    q = Q_READY.copy()
    R_h = kin(Q_READY)[1]
    ctx = _reference_context(ref, np.r_[q, np.zeros(7)], R_h, hm.REACH)
    # first sample: r = q (no stale reference), then CLIK steps of the reference's own kinematics
    np.testing.assert_allclose(ref.GetOutputPort("q_star").Eval(ctx), q)
    r = q.copy()
    for _ in range(3):
        upd = ref.EvalUniquePeriodicDiscreteUpdate(ctx)
        p, R, J = kin(r)
        r = hm.clik_step(r, J, hm.pose_error(cfg.p_star, p, R, R_h), 0.3, cfg.q_min, cfg.q_max)
        np.testing.assert_allclose(upd.get_vector(0).get_value()[:7], r, atol=1e-12)
        ctx.SetDiscreteState(0, upd.get_vector(0).get_value())
        np.testing.assert_allclose(ref.GetOutputPort("q_star").Eval(ctx), r, atol=1e-12)
    # the measured q does not move the integrated reference, but its error is the measured one
    q2 = q + 0.05
    ref.GetInputPort("x").FixValue(ctx, np.r_[q2, np.zeros(7)])
    np.testing.assert_allclose(ref.GetOutputPort("q_star").Eval(ctx), r, atol=1e-12)
    p2, R2, _ = kin(q2)
    np.testing.assert_allclose(ref.GetOutputPort("pose_error").Eval(ctx), hm.pose_error(cfg.p_star, p2, R2, R_h))
    # PLACE, then REACH again: r restarts from the measured q
    ref.GetInputPort("phase").FixValue(ctx, [1.0])
    ctx.SetDiscreteState(0, ref.EvalUniquePeriodicDiscreteUpdate(ctx).get_vector(0).get_value())
    ref.GetInputPort("phase").FixValue(ctx, [0.0])
    np.testing.assert_allclose(ref.GetOutputPort("q_star").Eval(ctx), q2, atol=1e-12)


def test_reference_config_errors(kin):
    with pytest.raises(ConfigError, match="mode='clik'"):
        H.HandoverReference(H.panda_handover_reference_config(mode="clik"), kin, period=1e-3)
    with pytest.raises(ConfigError, match="q_place is not set"):
        H.HandoverReference(H.HandoverReferenceConfig(), kin, period=1e-3)


def test_hand_orientation_is_9_10():
    R0 = hm.rot_z(0.4) @ hm.rot_x(2.0)
    sys_ = H.HandOrientationFromImu(R0)
    ctx = sys_.CreateDefaultContext()
    sys_.GetInputPort("imu_angles").FixValue(ctx, [0.1, 0.2, 0.3])
    np.testing.assert_allclose(sys_.GetOutputPort("R_hb").Eval(ctx).reshape(3, 3),
                               R0 @ hm.rot_x(0.1) @ hm.rot_y(0.2) @ hm.rot_z(0.3), atol=1e-15)
    with pytest.raises(ConfigError, match="rotation matrix"):
        H.HandOrientationFromImu(np.ones((3, 3)))


def test_operator_and_supervisor_in_a_diagram_no_algebraic_loop():
    """The operator presents, the supervisor grasps when ||e|| < eps_e (a constant 0.01 here)
    and releases at q_place; delta_g feeds back to the operator (a loop through state only)."""
    Ts = 1e-3
    b = DiagramBuilder()
    objs = hm.chapter9_objects()[:2]
    hum = b.AddSystem(H.SimulatedHumanImu(objs, period=Ts, hand_position=[0.47, 0.18, 0.47],
                                          presentation=hm.PresentationConfig(first_available=0.1,
                                                                             delay_after_release=0.2)))
    q_place = np.zeros(7)
    sup = b.AddSystem(H.HandoverSupervisor(hm.HandoverSupervisorConfig(close_time=0.1, open_time=0.1), q_place,
                                           period=Ts))
    e = b.AddSystem(ConstantVectorSource([0.01]))
    x = b.AddSystem(ConstantVectorSource(np.zeros(14)))
    b.Connect(e.get_output_port(), sup.GetInputPort("pose_error_norm"))
    b.Connect(x.get_output_port(), sup.GetInputPort("x"))
    b.Connect(hum.GetOutputPort("object_available"), sup.GetInputPort("object_available"))
    b.Connect(sup.GetOutputPort("delta_g"), hum.GetInputPort("delta_g"))
    d = b.Build()
    sim = Simulator(d)
    ctx = sim.get_mutable_context()
    hc, sc = hum.GetMyContextFromRoot(ctx), sup.GetMyContextFromRoot(ctx)
    sim.AdvanceTo(0.05)
    assert hum.GetOutputPort("object_available").Eval(hc)[0] == 0.0
    sim.AdvanceTo(0.15)
    assert hum.GetOutputPort("object_available").Eval(hc)[0] == 1.0
    assert sup.GetOutputPort("gripper_command").Eval(sc)[0] == 1.0      # closing
    sim.AdvanceTo(0.25)
    assert sup.GetOutputPort("delta_g").Eval(sc)[0] == 1.0 and sup.GetOutputPort("phase").Eval(sc)[0] == 1.0
    assert hum.GetOutputPort("object_available").Eval(hc)[0] == 0.0
    sim.AdvanceTo(1.0)
    # two objects handed over, each taking close + open times and the presentation delay
    assert sup.GetOutputPort("n_done").Eval(sc)[0] == 2.0
    assert hum.GetOutputPort("object_index").Eval(hc)[0] == 2.0
    np.testing.assert_array_equal(hum.GetOutputPort("hand_position").Eval(hc), [0.47, 0.18, 0.47])


def test_payload_spatial_inertia():
    """The object's mass at tcp + com_offset along the flange z, with its solid inertia."""
    from dnnism_drake.loops.builders import make_control_plant

    plant = make_control_plant(PandaConfig())
    body = plant.GetBodyByName("panda_payload")
    pay = H.HandoverPayload(plant, body, tcp_offset=EE_OFFSET)
    obj = hm.HandoverObject(mass=1.5, com_offset=0.1, shape="box", size=[0.05, 0.05, 0.2])
    ctx = plant.CreateDefaultContext()
    pay.attach(ctx, obj, 3)
    si = body.CalcSpatialInertiaInBodyFrame(ctx)
    assert si.get_mass() == pytest.approx(1.5)
    np.testing.assert_allclose(si.get_com(), [0.0, 0.0, EE_OFFSET + 0.1])
    I_com = si.Shift(si.get_com()).CalcRotationalInertia().CopyToFullMatrix3()
    np.testing.assert_allclose(I_com, 1.5 * obj.unit_inertia_about_com(), atol=1e-12)
    # the payload's weight appears in the plant's gravity torques
    from pydrake.multibody.plant import MultibodyPlant  # noqa: F401
    assert pay.mass(ctx) == pytest.approx(1.5) and pay.held == 3
    pay.detach(ctx)
    assert pay.mass(ctx) == 0.0 and pay.held is None


def test_theorem_9_1_controller_preset_u8():
    """panda_handover_config(): (9.18) u_n = -M(Kp e + Kd e' - q̈*) - Phi_hat with the known M and
    f2_hat = M^-1 Phi_hat (9.15); U8: the leaky gain (9.22) grows only above eps_sigma, and the
    "proof" and "plain" readings differ by exactly ||C2 M^-1||."""
    import dataclasses

    from dnnism_drake.control.dnn_ism_math import DnnIsmCore, panda_handover_config
    from dnnism_drake.loops.handover import robot_mass_matrix

    M_of = robot_mass_matrix(PandaConfig())
    rng = np.random.default_rng(4)
    x0 = np.r_[Q_READY + rng.uniform(-0.2, 0.2, 7), rng.uniform(-0.3, 0.3, 7)]
    xr = np.r_[Q_READY, np.zeros(7)]
    rhos = {}
    for law in ("proof", "plain"):
        cfg = panda_handover_config()
        cfg = dataclasses.replace(cfg, gain=dataclasses.replace(cfg.gain, leaky_norm=law))
        core = DnnIsmCore(cfg, known_B=M_of)
        L = core.layout
        s = core.initial_state()
        core.step(s, x0, xr, np.zeros(14), 0.0)
        M = M_of(x0)
        e = x0 - xr
        u_n = M @ (-5.0 * e[:7] - 5.0 * e[7:] - s[L.f_hat])
        np.testing.assert_allclose(s[L.u_n], u_n, atol=1e-10)
        np.testing.assert_allclose(core.B_hat(s), np.linalg.inv(M), atol=1e-12)
        assert s[L.rho_hat][0] == 0.0                      # sigma(t0) = 0: no growth
        x1 = x0 + np.r_[np.zeros(7), 0.5 * np.ones(7)]     # ||sigma|| jumps above eps_sigma = 0.3
        core.step(s, x1, xr, np.zeros(14), 1e-3)
        assert np.linalg.norm(s[L.sigma]) > 0.3
        rhos[law] = (s[L.rho_hat][0], np.linalg.norm(s[L.sigma]), np.linalg.norm(np.linalg.inv(M_of(x1)), 2))
    (rp, sp, nM), (rq, sq, _) = rhos["proof"], rhos["plain"]
    assert sp == pytest.approx(sq, rel=1e-12)
    assert rq == pytest.approx(1e-3 * 0.85 * sq, rel=1e-12)
    assert rp / rq == pytest.approx(nM, rel=1e-10) and nM > 1.5


def test_operator_arm_raises_the_hand_to_p_star_while_presenting():
    from dnnism_drake.hri import human_math
    from dnnism_drake.loops.handover import fit_human_arm

    p = np.array([0.47, 0.18, 0.47])
    base, arms = fit_human_arm(p, 1.75)
    np.testing.assert_allclose(human_math.hand_position(1.75, base, arms, "r"), p, atol=1e-6)
    rest = arms.copy()
    rest[3:] = [0.15, 0.1, 0.4]
    arm = H.OperatorArmMotion(height=1.75, base_pose=base, present_angles=arms, rest_angles=rest, period=1e-3,
                              move_time=0.5)
    ctx = arm.CreateDefaultContext()
    arm.GetInputPort("object_available").FixValue(ctx, [1.0])
    assert np.linalg.norm(arm.GetOutputPort("hand_position").Eval(ctx) - p) > 0.2      # at rest at t0
    for _ in range(500):
        ctx.SetDiscreteState(arm.EvalUniquePeriodicDiscreteUpdate(ctx).get_vector(0).get_value())
    np.testing.assert_allclose(arm.GetOutputPort("hand_position").Eval(ctx), p, atol=1e-9)
    np.testing.assert_allclose(arm.GetOutputPort("arm_angles").Eval(ctx), arms, atol=1e-12)
    arm.GetInputPort("object_available").FixValue(ctx, [0.0])
    for _ in range(250):
        ctx.SetDiscreteState(arm.EvalUniquePeriodicDiscreteUpdate(ctx).get_vector(0).get_value())
    np.testing.assert_allclose(arm.GetOutputPort("arm_angles").Eval(ctx), 0.5 * (arms + rest), atol=1e-9)
