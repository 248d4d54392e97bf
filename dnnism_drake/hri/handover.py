"""The Chapter 9 ergonomic handover as Drake blocks (Figs. 9.1-9.2; spec-ch9 §5).

Blocks (each usable alone in a user's diagram; the numerics are in
:mod:`~dnnism_drake.hri.handover_math`):

* :class:`SimulatedHumanImu`: the operator: objects presented one after another, the hand
  orientation profile (targets, quintic transitions, sway, optional noise and heading drift)
  as the IMU angles of (9.10), and the constant handover point p_h* (Assumption 9.2);
* :class:`HandOrientationFromImu`: (9.10), the hand orientation R_h^b in the base frame;
* :class:`HandoverReference`: the pose error (9.11)-(9.12) with Algorithm 4 and the joint
  reference (9.13), literal (``mode="measured"``) or integrated (CLIK, spec §2.7), q_place in
  the PLACE phase;
* :class:`HandoverSupervisor`: reach, grasp (``||e|| < eps_e`` while an object is available),
  place, release (§9.2.1);
* :class:`HandoverPayload`: the payload manager, attaching the grasped object's mass, CoM and
  inertia to the plant between simulation steps (a MultibodyPlant parameter cannot be changed
  by another block during a step, P15);
* :class:`HandoverObjectsGeometry`: the objects as SceneGraph geometry (in the hand, in the
  gripper, placed), for replays;
* kinematics providers for the reference: :func:`panda_tcp_kinematics` (the library's
  modified-DH Panda, numpy) and :func:`drake_frame_kinematics` (any MultibodyPlant frame).

The controller of Theorem 9.1 is the library's
:class:`~dnnism_drake.control.dnn_ism.DnnIsmController` configured by
:func:`~dnnism_drake.control.dnn_ism_math.panda_handover_config` (torque-level drift network,
known M(q), leaky gain (9.22)). The whole loop is :mod:`dnnism_drake.loops.handover`.
"""

# no `from __future__ import annotations`: pydrake.common.yaml needs the real field types
import dataclasses
import math
from typing import Callable, Optional

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.geometry import (Box, Cylinder, FramePoseVector, GeometryFrame, GeometryInstance,
                              MakePhongIllustrationProperties, PerceptionProperties, RenderLabel, Rgba)
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.systems.framework import BasicVector, LeafSystem

from dnnism_drake.errors import ConfigError, as_vector, check_finite, check_positive
from dnnism_drake.hri import handover_math as hm

__all__ = ["P_H_STAR", "HandOrientationFromImu", "HandoverObjectsGeometry", "OperatorArmMotion", "HandoverPayload", "HandoverReference",
           "HandoverReferenceConfig", "HandoverSupervisor", "SimulatedHumanImu", "drake_frame_kinematics",
           "panda_tcp_kinematics", "REFERENCE_MODES"]

REFERENCE_MODES = ("measured", "integrated")

#: p_h* of the experiment, §9.3 (panda_link0 frame, m).
P_H_STAR = [0.47, 0.18, 0.47]


# ----------------------------------------------------------------------------- kinematics
def panda_tcp_kinematics() -> Callable:
    """``q -> (p_e, R_e, J)`` of the Franka Hand TCP (``panda_ee``) from the library's
    modified-DH model (Table C.2; numpy, ~40 us): position, rotation and ``J = [J_p; J_o]``
    (6 x 7), all in panda_link0."""
    from dnnism_drake.plants.panda import kinematics as K
    from dnnism_drake.plants.panda.parameters import EE_OFFSET

    def kin(q):
        T = K.fk_ee(q)
        return T[:3, 3].copy(), T[:3, :3].copy(), K.geometric_jacobian(q, point_in_flange=(0.0, 0.0, EE_OFFSET))

    return kin


def drake_frame_kinematics(plant, frame, model_instance=None) -> Callable:
    """``q -> (p, R, J)`` of ``frame`` (a Frame or its name) of a finalized MultibodyPlant, in
    the world frame, with ``J = [J_p; J_o]`` over the model instance's velocities (Drake's
    ``[J_w; J_v]`` swapped, P2). The plant context is private scratch (no simulation state)."""
    from pydrake.multibody.tree import JacobianWrtVariable

    from dnnism_drake.plants.panda.dynamics import position_indices, velocity_indices

    if isinstance(frame, str):
        frame = plant.GetFrameByName(frame) if model_instance is None else plant.GetFrameByName(frame, model_instance)
    ctx = plant.CreateDefaultContext()
    qi = position_indices(plant, model_instance)
    vi = velocity_indices(plant, model_instance)
    q_full = plant.GetPositions(ctx).copy()
    world = plant.world_frame()

    def kin(q):
        q_full[qi] = q
        plant.SetPositions(ctx, q_full)
        X = plant.CalcRelativeTransform(ctx, world, frame)
        J = plant.CalcJacobianSpatialVelocity(ctx, JacobianWrtVariable.kV, frame, np.zeros(3), world, world)
        return X.translation().copy(), X.rotation().matrix().copy(), hm.geometric_from_spatial(J[:, vi])

    return kin


# ----------------------------------------------------------------------------- the operator
class SimulatedHumanImu(LeafSystem):
    """The operator of spec-ch9 §3.2: presents the objects one after another and wears the IMU.

    .. pydrake_system::

        name: SimulatedHumanImu
        input_ports:
        - delta_g
        output_ports:
        - imu_angles
        - object_available
        - object_index
        - hand_position

    * ``delta_g`` (1): the grasp flag of the supervisor (a grasp takes the object; a release
      moves to the next one, available ``delay_after_release`` later, and starts the hand's
      quintic transition to the next orientation).
    * ``imu_angles`` (3): ``[a_x, a_y, a_z]`` of (9.10) (rad): target blend + sway + drift + noise.
    * ``object_available`` (1), ``object_index`` (1, 0-based; n when all are handed over),
      ``hand_position`` (3, the constant p_h*: the hand position is not measured, Ass. 9.2).

    All outputs are functions of the discrete state and time (no feedthrough from
    ``delta_g``). Periodic update every ``period`` s; the noise of sample k depends only on
    ``(profile.seed, k)``.
    """

    def __init__(self, objects, *, period: float, hand_position, presentation: Optional[hm.PresentationConfig] = None,
                 profile: Optional[hm.ImuProfileConfig] = None):
        super().__init__()
        self._objects = hm.check_objects(objects, "SimulatedHumanImu.objects", allow_empty=True)
        self._presentation = presentation if presentation is not None else hm.PresentationConfig()
        self._profile = profile if profile is not None else hm.ImuProfileConfig()
        self._presentation.validate("SimulatedHumanImu.presentation")
        self._profile.validate("SimulatedHumanImu.profile")
        self._period = check_positive("SimulatedHumanImu", "period", period)
        self._p = as_vector("SimulatedHumanImu", "hand_position", hand_position, size=3)
        self._n = len(self._objects)
        self._dg = self.DeclareVectorInputPort("delta_g", 1)
        self._xd = self.DeclareDiscreteState(hm.initial_human_state(self._objects, self._presentation))
        deps = {self.time_ticket(), self.xd_ticket()}
        self.DeclareVectorOutputPort("imu_angles", 3, self._calc_angles, prerequisites_of_calc=deps)
        self.DeclareVectorOutputPort("object_available", 1, self._calc_available, prerequisites_of_calc=deps)
        self.DeclareVectorOutputPort("object_index", 1, self._calc_index, prerequisites_of_calc={self.xd_ticket()})
        self.DeclareVectorOutputPort("hand_position", 3, self._calc_hand,
                                     prerequisites_of_calc={self.nothing_ticket()})
        self.DeclarePeriodicDiscreteUpdateEvent(self._period, 0.0, self._update)

    @property
    def objects(self) -> list:
        return list(self._objects)

    def _update(self, context, discrete_state):
        t = context.get_time()
        dg = float(self._dg.Eval(context)[0]) if self._dg.HasValue(context) else 0.0
        s = context.get_discrete_state(self._xd).get_value()
        discrete_state.get_mutable_vector(self._xd).SetFromVector(
            hm.human_step(s, t, dg, self._objects, self._presentation, self._profile,
                          sample=int(round(t / self._period))))

    def _state(self, context):
        return context.get_discrete_state(self._xd).get_value()

    def _calc_angles(self, context, output):
        output.SetFromVector(hm.imu_angles_at(self._state(context), context.get_time(), self._profile))

    def _calc_available(self, context, output):
        output.SetAtIndex(0, float(hm.object_available(self._state(context), context.get_time(), self._n)))

    def _calc_index(self, context, output):
        output.SetAtIndex(0, float(self._state(context)[hm.HumanState.INDEX]))

    def _calc_hand(self, context, output):
        output.SetFromVector(self._p)


class HandOrientationFromImu(LeafSystem):
    """(9.10): ``R_h^b = R_h^b(t0) Rx(a_x) Ry(a_y) Rz(a_z)`` from the IMU angles.

    .. pydrake_system::

        name: HandOrientationFromImu
        input_ports:
        - imu_angles
        output_ports:
        - R_hb

    ``R_hb`` (9) is the matrix flattened row-major. ``calibration`` is R_h^b(t0) (3x3): not
    given in the dissertation [ASSUMPTION, spec §2.4]; :func:`~dnnism_drake.loops.handover`
    uses the end effector's initial orientation R_e^b(q0) (zero initial orientation error).
    """

    def __init__(self, calibration):
        super().__init__()
        R0 = np.asarray(calibration, dtype=float)
        if R0.shape != (3, 3) or not np.allclose(R0 @ R0.T, np.eye(3), atol=1e-6) or np.linalg.det(R0) < 0:
            raise ConfigError(f"HandOrientationFromImu: calibration must be a 3x3 rotation matrix; got {R0.tolist()!r}")
        self._R0 = R0
        self._a = self.DeclareVectorInputPort("imu_angles", 3)
        self.DeclareVectorOutputPort("R_hb", 9, self._calc, prerequisites_of_calc={self._a.ticket()})

    def _calc(self, context, output):
        output.SetFromVector(hm.imu_rotation(self._R0, self._a.Eval(context)).reshape(-1))


@dataclasses.dataclass
class HandoverReferenceConfig:
    """The hand-reaching reference of Fig. 9.1 (spec-ch9 §2.6-§2.8).

    Attributes:
        p_star: the handover point p_h* in the base frame [m] (Assumption 9.2; [0.47, 0.18,
            0.47] in §9.3).
        kappa: the gain of (9.13) in ``measured`` mode; 0.6 (§9.3).
        mode: ``"measured"``: the literal (9.13) at the measured q (with Kp = Kd = 5 it needs
            tens of seconds to reach the hand, spec P4); ``"integrated"`` [ASSUMPTION, spec
            §2.7]: a CLIK reference state r, ``r+ = clip(r + kappa_int J(r)^T e(r), q_min,
            q_max)``, reset to the measured q whenever REACH is (re)entered.
        kappa_int: the CLIK step of ``integrated`` mode; 0.3 (stable iff kappa_int
            lambda_max(J J^T) < 2; lambda_max ~ 3.3-3.8 on the Panda, so 0.6 is marginal).
        q_place: the PLACE configuration [rad] [ASSUMPTION; within Table C.1]; empty = not set
            (the Panda preset :func:`panda_handover_reference_config` sets it).
        q_min, q_max: the clip of r (joint limits); empty = no clip.
    """

    p_star: list[float] = dataclasses.field(default_factory=lambda: list(P_H_STAR))
    kappa: float = 0.6
    mode: str = "integrated"
    kappa_int: float = 0.3
    q_place: list[float] = dataclasses.field(default_factory=list)
    q_min: list[float] = dataclasses.field(default_factory=list)
    q_max: list[float] = dataclasses.field(default_factory=list)

    def validate(self, where: str = "HandoverReferenceConfig", nq: Optional[int] = None) -> None:
        as_vector(where, "p_star", self.p_star, size=3)
        check_positive(where, "kappa", self.kappa)
        check_positive(where, "kappa_int", self.kappa_int)
        if self.mode not in REFERENCE_MODES:
            raise ConfigError(f"{where}.mode={self.mode!r}; allowed: {REFERENCE_MODES}")
        if not self.q_place:
            raise ConfigError(f"{where}.q_place is not set: it is robot-specific (e.g. "
                              "panda_handover_reference_config())")
        n = len(self.q_place) if nq is None else nq
        as_vector(where, "q_place", self.q_place, size=n)
        for name in ("q_min", "q_max"):
            v = getattr(self, name)
            if v:
                as_vector(where, name, v, size=n)
        if self.q_min and self.q_max and np.any(np.asarray(self.q_min) >= np.asarray(self.q_max)):
            raise ConfigError(f"{where}: q_min must be < q_max entry by entry")


def panda_handover_reference_config(**overrides) -> HandoverReferenceConfig:
    """The Panda reference of spec-ch9 §2.15: p_h* = [0.47, 0.18, 0.47] m, kappa = 0.6,
    integrated mode with kappa_int = 0.3, q_place = [-1.2, 0.3, 0, -2, 0, 2.3, 0.785]
    [ASSUMPTION, TCP ~ [0.22, -0.56, 0.21] m] and r clipped to Table C.1."""
    from dnnism_drake.plants.panda.parameters import Q_MAX, Q_MIN

    cfg = HandoverReferenceConfig(q_place=[-1.2, 0.3, 0.0, -2.0, 0.0, 2.3, 0.785], q_min=Q_MIN.tolist(),
                                  q_max=Q_MAX.tolist())
    return dataclasses.replace(cfg, **overrides)


class HandoverReference(LeafSystem):
    """The reference of Fig. 9.1: pose error (9.11)-(9.12) and joint reference (9.13).

    .. pydrake_system::

        name: HandoverReference
        input_ports:
        - x
        - R_hb
        - phase
        output_ports:
        - q_star
        - x_ref
        - xdot_ref
        - pose_error
        - pose_error_norm

    * ``x`` (2n): the measured [q; q_dot]; ``R_hb`` (9, row-major): the hand orientation
      (:class:`HandOrientationFromImu`); ``phase`` (1): 0 = REACH, 1 = PLACE, from the
      supervisor's STATE (unconnected = REACH).
    * ``q_star`` (n): REACH: ``q + kappa J(q)^T e(q)`` (measured) or r (integrated); PLACE:
      q_place. ``x_ref`` = [q*; 0] and ``xdot_ref`` = 0 (2n each) for the controller: q̇* =
      q̈* = 0 [ASSUMPTION, spec §2.7: differentiating (9.13) would need q̈].
    * ``pose_error`` (6) = ``e(q)`` of the MEASURED pose, ``pose_error_norm`` (1): the grasp
      test always uses the measured pose.

    State (integrated mode): r (n), the previous phase, an initialised flag; a periodic update
    every ``period`` s does one CLIK step. At a sample where REACH is (re)entered the output
    already uses r = q (no stale reference for one sample).

    Args:
        config: :class:`HandoverReferenceConfig`.
        kinematics: ``q -> (p_e, R_e, J)`` with ``J = [J_p; J_o]`` (6 x n), e.g.
            :func:`panda_tcp_kinematics` or :func:`drake_frame_kinematics`.
        period: the update period [s] (the controller's).
        nq: the number of joints (default: the size of ``q_place``).
    """

    def __init__(self, config: HandoverReferenceConfig, kinematics: Callable, *, period: float,
                 nq: Optional[int] = None):
        super().__init__()
        config.validate("HandoverReferenceConfig", nq)
        self._config = config
        self._kin = kinematics
        n = len(config.q_place)
        self._n = n
        self._period = check_positive("HandoverReference", "period", period)
        self._p_star = np.asarray(config.p_star, dtype=float)
        self._q_place = np.asarray(config.q_place, dtype=float)
        self._q_min = np.asarray(config.q_min, dtype=float) if config.q_min else np.full(n, -np.inf)
        self._q_max = np.asarray(config.q_max, dtype=float) if config.q_max else np.full(n, np.inf)
        self._integrated = config.mode == "integrated"
        self._x = self.DeclareVectorInputPort("x", 2 * n)
        self._R = self.DeclareVectorInputPort("R_hb", 9)
        self._phase = self.DeclareVectorInputPort("phase", 1)
        self._xd = self.DeclareDiscreteState(np.r_[np.zeros(n), hm.REACH, 0.0])   # [r, prev_phase, initialised]
        deps = {self._x.ticket(), self._R.ticket(), self._phase.ticket(), self.xd_ticket()}
        edeps = {self._x.ticket(), self._R.ticket()}
        self.DeclareVectorOutputPort("q_star", n, self._calc_q_star, prerequisites_of_calc=deps)
        self.DeclareVectorOutputPort("x_ref", 2 * n, self._calc_x_ref, prerequisites_of_calc=deps)
        self.DeclareVectorOutputPort("xdot_ref", 2 * n, lambda c, o: o.SetFromVector(np.zeros(2 * n)),
                                     prerequisites_of_calc={self.nothing_ticket()})
        self.DeclareVectorOutputPort("pose_error", 6, self._calc_e, prerequisites_of_calc=edeps)
        self.DeclareVectorOutputPort("pose_error_norm", 1, self._calc_e_norm, prerequisites_of_calc=edeps)
        if self._integrated:
            self.DeclarePeriodicDiscreteUpdateEvent(self._period, 0.0, self._update)
        self._memo = (None, None)

    @property
    def config(self) -> HandoverReferenceConfig:
        return self._config

    def pose_error_at(self, q, R_h) -> np.ndarray:
        """e(q) of (9.11)-(9.12) for the hand orientation R_h (3x3)."""
        p, R, _ = self._kin(q)
        return hm.pose_error(self._p_star, p, R, R_h)

    def _inputs(self, context):
        x = self._x.Eval(context)
        R_h = self._R.Eval(context).reshape(3, 3)
        return x, R_h

    def _error_and_jacobian(self, q, R_h):
        key = (q.tobytes(), R_h.tobytes())
        if self._memo[0] == key:
            return self._memo[1]
        p, R, J = self._kin(q)
        out = (hm.pose_error(self._p_star, p, R, R_h), J)
        self._memo = (key, out)
        return out

    def _phase_of(self, context) -> int:
        return int(round(float(self._phase.Eval(context)[0]))) if self._phase.HasValue(context) else hm.REACH

    def _r_effective(self, context, q) -> np.ndarray:
        s = context.get_discrete_state(self._xd).get_value()
        entering = s[self._n + 1] < 0.5 or int(s[self._n]) != hm.REACH
        return q.copy() if entering else s[:self._n].copy()

    def _q_star(self, context) -> np.ndarray:
        x, R_h = self._inputs(context)
        q = np.asarray(x[:self._n], dtype=float)
        if self._phase_of(context) != hm.REACH:
            return self._q_place.copy()
        if self._integrated:
            return self._r_effective(context, q)
        e, J = self._error_and_jacobian(q, R_h)
        return hm.jacobian_transpose_reference(q, J, e, self._config.kappa)

    def _calc_q_star(self, context, output):
        output.SetFromVector(self._q_star(context))

    def _calc_x_ref(self, context, output):
        output.SetFromVector(np.r_[self._q_star(context), np.zeros(self._n)])

    def _calc_e(self, context, output):
        x, R_h = self._inputs(context)
        output.SetFromVector(self._error_and_jacobian(np.asarray(x[:self._n], dtype=float), R_h)[0])

    def _calc_e_norm(self, context, output):
        x, R_h = self._inputs(context)
        output.SetAtIndex(0, float(np.linalg.norm(self._error_and_jacobian(np.asarray(x[:self._n], float), R_h)[0])))

    def _update(self, context, discrete_state):
        x, R_h = self._inputs(context)
        q = np.asarray(x[:self._n], dtype=float)
        phase = self._phase_of(context)
        s = context.get_discrete_state(self._xd).get_value().copy()
        if phase == hm.REACH:
            r = self._r_effective(context, q)
            p, R, J = self._kin(r)
            s[:self._n] = hm.clik_step(r, J, hm.pose_error(self._p_star, p, R, R_h), self._config.kappa_int,
                                       self._q_min, self._q_max)
        check_finite(self.get_name() or "HandoverReference", context.get_time(), r=s[:self._n])
        s[self._n], s[self._n + 1] = phase, 1.0
        discrete_state.get_mutable_vector(self._xd).SetFromVector(s)


class HandoverSupervisor(LeafSystem):
    """The task logic of §9.2.1: reach, grasp, place, release (:func:`handover_math.supervisor_step`).

    .. pydrake_system::

        name: HandoverSupervisor
        input_ports:
        - pose_error_norm
        - x
        - object_available
        output_ports:
        - phase
        - delta_g
        - n_done
        - gripper_command

    * ``pose_error_norm`` (1): ||e|| of the measured pose; ``x`` (2n): for ``||q − q_place||``;
      ``object_available`` (1).
    * ``phase`` (0 REACH / 1 PLACE), ``delta_g`` (1 while an object is held), ``n_done``
      (handovers completed), ``gripper_command`` (1 while closing or holding): all from state
      (no feedthrough, so ``phase`` may feed the reference without an algebraic loop).

    The supervisor reacts one sample late (its update at t_k reads the state of t_k and
    changes its outputs from t_k+); harmless at 1 ms.
    """

    def __init__(self, config: hm.HandoverSupervisorConfig, q_place, *, period: float):
        super().__init__()
        config.validate("HandoverSupervisorConfig")
        self._config = config
        self._q_place = as_vector("HandoverSupervisor", "q_place", q_place)
        n = self._q_place.size
        self._n = n
        self._period = check_positive("HandoverSupervisor", "period", period)
        self._e = self.DeclareVectorInputPort("pose_error_norm", 1)
        self._x = self.DeclareVectorInputPort("x", 2 * n)
        self._avail = self.DeclareVectorInputPort("object_available", 1)
        self._xd = self.DeclareDiscreteState(hm.supervisor_initial_state())
        deps = {self.xd_ticket()}
        s = lambda i: (lambda c, o: o.SetAtIndex(0, c.get_discrete_state(self._xd).get_value()[i]))  # noqa: E731
        self.DeclareVectorOutputPort("phase", 1, s(hm.PHASE), prerequisites_of_calc=deps)
        self.DeclareVectorOutputPort("delta_g", 1, s(hm.DELTA_G), prerequisites_of_calc=deps)
        self.DeclareVectorOutputPort("n_done", 1, s(hm.N_DONE), prerequisites_of_calc=deps)
        self.DeclareVectorOutputPort("gripper_command", 1, self._calc_gripper, prerequisites_of_calc=deps)
        self.DeclarePeriodicDiscreteUpdateEvent(self._period, 0.0, self._update)

    @property
    def config(self) -> hm.HandoverSupervisorConfig:
        return self._config

    def _calc_gripper(self, context, output):
        s = context.get_discrete_state(self._xd).get_value()
        closing = not math.isnan(s[hm.T_CLOSE])
        holding = s[hm.DELTA_G] > 0.5 and math.isnan(s[hm.T_OPEN])
        output.SetAtIndex(0, 1.0 if (closing or holding) else 0.0)

    def _update(self, context, discrete_state):
        x = self._x.Eval(context)
        e = float(self._e.Eval(context)[0])
        avail = bool(self._avail.Eval(context)[0] > 0.5) if self._avail.HasValue(context) else False
        dq = float(np.linalg.norm(np.asarray(x[:self._n]) - self._q_place))
        s = context.get_discrete_state(self._xd).get_value()
        discrete_state.get_mutable_vector(self._xd).SetFromVector(
            hm.supervisor_step(s, context.get_time(), e, dq, avail, self._config))


# ----------------------------------------------------------------------------- payload
class HandoverPayload:
    """The payload manager (spec-ch9 §5.8): the grasped object's mass, CoM and inertia on the
    plant's payload body, changed between ``Simulator.AdvanceTo`` calls.

    The payload body (``panda_payload`` of the library's Panda) is welded to the flange; the
    object's CoM is ``tcp_offset + com_offset`` along the flange z axis and its inertia is
    the solid shape's about the CoM. Only the PLANT changes: a model-based block with its own
    copy of the payload (the station's gravity compensation) keeps the robot-only model, so
    the object's weight stays unknown to the controller (App. C.2, P13).

    Args:
        plant: the finalized plant; ``body``: its payload body (e.g. ``PandaHandles.payload_body``).
        tcp_offset: flange -> TCP along z [m] (the Franka Hand's 0.1034).
    """

    def __init__(self, plant, body, *, tcp_offset: float):
        if body is None:
            raise ConfigError("HandoverPayload: the plant has no payload body")
        self._plant = plant
        self._body = body
        self._tcp = float(tcp_offset)
        self.held: Optional[int] = None

    def spatial_inertia(self, obj: hm.HandoverObject):
        """The object's spatial inertia about the payload body's origin (the flange)."""
        from pydrake.multibody.tree import RotationalInertia, SpatialInertia

        com = np.array([0.0, 0.0, self._tcp + float(obj.com_offset)])
        I = obj.unit_inertia_about_com() * float(obj.mass)
        return SpatialInertia.MakeFromCentralInertia(float(obj.mass), com,
                                                     RotationalInertia(I[0, 0], I[1, 1], I[2, 2]))

    def attach(self, plant_context, obj: hm.HandoverObject, index: int) -> None:
        """Puts ``obj`` (the ``index``-th object) in the gripper."""
        self._body.SetSpatialInertiaInBodyFrame(plant_context, self.spatial_inertia(obj))
        self.held = int(index)

    def detach(self, plant_context) -> None:
        """Empties the gripper (mass 0)."""
        from pydrake.multibody.tree import SpatialInertia, UnitInertia

        self._body.SetSpatialInertiaInBodyFrame(plant_context, SpatialInertia(0.0, np.zeros(3), UnitInertia(0, 0, 0)))
        self.held = None

    def mass(self, plant_context) -> float:
        return float(self._body.CalcSpatialInertiaInBodyFrame(plant_context).get_mass())


class OperatorArmMotion(LeafSystem):
    """The operator's right arm for the replay (visual only; the hand position is not measured,
    Ass. 9.2): raised so that the hand is at p_h* while an object is presented, lowered to a rest
    posture otherwise, with a quintic blend of ``move_time`` s.

    .. pydrake_system::

        name: OperatorArmMotion
        input_ports:
        - object_available
        output_ports:
        - arm_angles
        - hand_position

    ``arm_angles`` (6) drives :class:`~dnnism_drake.hri.human.HumanBody`; ``hand_position`` (3)
    is the centre of its right hand (for :class:`HandoverObjectsGeometry`). Both from state.

    Args:
        height, base_pose: the body (``HumanBody``'s config).
        present_angles, rest_angles: the 6 arm angles presenting and at rest.
        period: the update period [s]; ``move_time``: raise/lower time [s].
    """

    def __init__(self, *, height: float, base_pose, present_angles, rest_angles, period: float,
                 move_time: float = 1.0):
        super().__init__()
        from dnnism_drake.hri import human_math

        self._hm = human_math
        self._height = float(height)
        self._base = as_vector("OperatorArmMotion", "base_pose", base_pose, size=4)
        self._present = as_vector("OperatorArmMotion", "present_angles", present_angles, size=6)
        self._rest = as_vector("OperatorArmMotion", "rest_angles", rest_angles, size=6)
        self._period = check_positive("OperatorArmMotion", "period", period)
        self._rate = self._period / check_positive("OperatorArmMotion", "move_time", move_time)
        self._avail = self.DeclareVectorInputPort("object_available", 1)
        self._xd = self.DeclareDiscreteState(np.zeros(1))          # the blend level b in [0, 1]
        deps = {self.xd_ticket()}
        self.DeclareVectorOutputPort("arm_angles", 6, self._calc_angles, prerequisites_of_calc=deps)
        self.DeclareVectorOutputPort("hand_position", 3, self._calc_hand, prerequisites_of_calc=deps)
        self.DeclarePeriodicDiscreteUpdateEvent(self._period, 0.0, self._update)

    def angles(self, b: float) -> np.ndarray:
        return self._rest + (self._present - self._rest) * hm.quintic(b)

    def _b(self, context) -> float:
        return float(context.get_discrete_state(self._xd).get_value()[0])

    def _calc_angles(self, context, output):
        output.SetFromVector(self.angles(self._b(context)))

    def _calc_hand(self, context, output):
        output.SetFromVector(self._hm.hand_position(self._height, self._base, self.angles(self._b(context)), "r"))

    def _update(self, context, discrete_state):
        up = bool(self._avail.Eval(context)[0] > 0.5) if self._avail.HasValue(context) else False
        b = self._b(context) + (self._rate if up else -self._rate)
        discrete_state.get_mutable_vector(self._xd).SetAtIndex(0, min(1.0, max(0.0, b)))


# ----------------------------------------------------------------------------- geometry
class HandoverObjectsGeometry(LeafSystem):
    """The objects as illustration geometry (replays only; no proximity, no perception).

    .. pydrake_system::

        name: HandoverObjectsGeometry
        input_ports:
        - x
        - object_index
        - delta_g
        - R_hb
        - hand_position (optional)
        output_ports:
        - geometry_pose

    The operator's glove (a dark flat box carrying the IMU) is at the hand (the
    ``hand_position`` input, e.g. :class:`OperatorArmMotion`'s, or the constant p_h*) with the hand
    orientation R_h^b. Object i is in the operator's hand while it is the current object and not held, in the gripper (at the TCP) while held, and on a row next
    to the place pose once released; later objects wait on a table beside the operator.
    The objects and the glove also have the perception role (object i renders with label
    ``label + i``, the glove with ``label + len(objects)``), so a camera sees them.
    """

    def __init__(self, scene_graph, objects, kinematics: Callable, *, nq: int, hand_position, place_position,
                 name: str = "handover_objects", label: int = 200):
        super().__init__()
        self._objects = hm.check_objects(objects, "HandoverObjectsGeometry.objects", allow_empty=True)
        self._kin = kinematics
        self._n = int(nq)
        self._hand = as_vector("HandoverObjectsGeometry", "hand_position", hand_position, size=3)
        self._place = as_vector("HandoverObjectsGeometry", "place_position", place_position, size=3)
        self.source_id = scene_graph.RegisterSource(name)
        self._frames = []
        colours = ([0.9, 0.2, 0.2, 1.0], [0.95, 0.75, 0.1, 1.0], [0.2, 0.6, 0.9, 1.0], [0.3, 0.75, 0.3, 1.0])
        for i, obj in enumerate(self._objects):
            fid = scene_graph.RegisterFrame(self.source_id, GeometryFrame(f"{name}::{i}_{obj.name}"))
            shape = Cylinder(obj.size[0], obj.size[1]) if obj.shape == "cylinder" else Box(*obj.size)
            inst = GeometryInstance(RigidTransform(), shape, f"{name}::{i}_{obj.name}")
            inst.set_illustration_properties(MakePhongIllustrationProperties(np.asarray(colours[i % 4])))
            perception = PerceptionProperties()
            perception.AddProperty("phong", "diffuse", Rgba(*colours[i % 4]))
            perception.AddProperty("label", "id", RenderLabel(int(label) + i))
            inst.set_perception_properties(perception)
            scene_graph.RegisterGeometry(self.source_id, fid, inst)
            self._frames.append(fid)
        # The glove with the IMU on the back of the operator's hand: a flat box posed by (R_h^b, p_h*),
        # so the hand orientation the robot follows is visible.
        self._glove = scene_graph.RegisterFrame(self.source_id, GeometryFrame(f"{name}::imu_glove"))
        glove = GeometryInstance(RigidTransform([0.0, 0.0, -0.03]), Box(0.09, 0.05, 0.02), f"{name}::imu_glove")
        glove.set_illustration_properties(MakePhongIllustrationProperties(np.array([0.1, 0.1, 0.1, 1.0])))
        perception = PerceptionProperties()
        perception.AddProperty("phong", "diffuse", Rgba(0.1, 0.1, 0.1, 1.0))
        perception.AddProperty("label", "id", RenderLabel(int(label) + len(self._objects)))
        glove.set_perception_properties(perception)
        scene_graph.RegisterGeometry(self.source_id, self._glove, glove)
        self._x = self.DeclareVectorInputPort("x", 2 * self._n)
        self._idx = self.DeclareVectorInputPort("object_index", 1)
        self._dg = self.DeclareVectorInputPort("delta_g", 1)
        self._R = self.DeclareVectorInputPort("R_hb", 9)
        self._hand_in = self.DeclareVectorInputPort("hand_position", 3)
        self.DeclareAbstractOutputPort("geometry_pose", lambda: AbstractValue.Make(FramePoseVector()), self._calc)

    def _calc(self, context, output):
        q = self._x.Eval(context)[:self._n]
        current = int(round(self._idx.Eval(context)[0]))
        held = self._dg.Eval(context)[0] > 0.5
        R_h = RotationMatrix(self._R.Eval(context).reshape(3, 3))
        p_e, R_e, _ = self._kin(np.asarray(q, dtype=float))
        hand = self._hand_in.Eval(context) if self._hand_in.HasValue(context) else self._hand
        fpv = output.get_mutable_value()
        fpv.clear()
        fpv.set_value(self._glove, RigidTransform(R_h, hand))
        for i, (obj, fid) in enumerate(zip(self._objects, self._frames)):
            off = np.array([0.0, 0.0, float(obj.com_offset)])
            if i < current:
                X = RigidTransform(self._place + np.array([0.0, -0.12 * (i + 1), 0.0]))
            elif i == current and held:
                X = RigidTransform(RotationMatrix(R_e), p_e + R_e @ off)
            elif i == current:
                X = RigidTransform(R_h, hand + R_h.matrix() @ off)
            else:
                X = RigidTransform(self._hand + np.array([0.25, 0.35 + 0.12 * (i - current), -0.2]))
            fpv.set_value(fid, X)
