"""The avoidance reference calculator of Fig. 10.6 as a Drake block (spec-ch10 §5.3 item 11).

:class:`PotentialFieldReference` turns the closest robot-obstacle pair of a vision frame into
the joint reference of the ISM controller, (10.10)-(10.14); the numerics are in
:mod:`~dnnism_drake.control.avoidance_math`.
"""

import math
from typing import Optional

import numpy as np
from pydrake.systems.framework import LeafSystem

from dnnism_drake.control import avoidance_math as am
from dnnism_drake.control.avoidance_math import PotentialFieldConfig
from dnnism_drake.errors import ConfigError, SimulationError, check_finite, check_positive
from dnnism_drake.plants.panda.parameters import NUM_JOINTS

__all__ = ["PotentialFieldReference", "PotentialFieldConfig", "CAMERA_PERIOD"]

#: The Kinect frame period, 30 fps (§10.4).
CAMERA_PERIOD = 1.0 / 30.0


class PotentialFieldReference(LeafSystem):
    """The joint reference q* of (10.14), recomputed at every vision frame and held in between.

    .. pydrake_system::

        name: PotentialFieldReference
        input_ports:
        - x
        - Lambda
        - p_r
        - p_o
        - link_index
        - p_r_local
        - valid
        output_ports:
        - q_ref
        - x_ref
        - xdot_ref
        - flag
        - ref_counter

    Inputs (from the closest-pair block of (10.3), e.g. a ``NearestRobotObstacle``):

    * ``x`` (14) = [q; q̇], the measured state (only q is used: q(t_k) of (10.14)), or ``q``
      (7) with ``state_input="q"``; must be connected. The state of the image instant (a
      zero-order hold with the camera's period and phase, e.g. the distance block's
      ``x_image``) keeps q, p_r and p_r^L of one instant;
    * ``Lambda`` (1): Λ of (10.9) [m] (``inf`` = no obstacle point);
    * ``p_r``, ``p_o`` (3 each): the robot and obstacle points in panda_link0 [m];
    * ``link_index`` (1): the link carrying p_r, an index of
      :data:`~dnnism_drake.control.avoidance_math.LINK_NAMES` (0 = panda_link0 ... 8 =
      panda_link8, 9 = panda_hand, 10 = panda_ee), rounded to the nearest integer;
    * ``p_r_local`` (3): p_r in that link's frame [m];
    * ``valid`` (1): > 0.5 when the pair is a measurement (unconnected = valid). With
      ``Lambda`` unconnected the block sees no obstacle and holds q_d.

    Discrete state ``[q* (7), δ (1), counter (1)]``, initially ``[q_d, 0, 0]``; a periodic
    update every ``period`` s (offset 0, the camera's phase) does (spec-ch10 §2.6):

    * ``δ = 1`` exactly while ``Λ < λ0`` (and ``valid``), the flag of Fig. 10.10;
    * ``δ = 1``: ``q* = q_av = q + γ J_k^†(q, p_r) [v(p_r); 0_3]`` (10.14), with v of (10.11)
      (guard Λ ≥ ``lambda_min``, optional ``|v| ≤ v_max``), J_k of (10.12)-(10.13) at the
      link point ``p_r_local`` and the measured q, the step scaled to ``||q_av - q||_∞ ≤
      Δq_max`` and clamped to the joint limits;
    * ``δ = 0``: ``q* = q_d``;
    * ``counter += 1`` whenever q* changes (every frame in avoidance, and at each switch), so
      the ISM controller can re-anchor its integral sliding variable (``z := σ0``, §2.7).

    Outputs, all from the state (no direct feedthrough): ``q_ref`` (7) = q*, ``x_ref`` (14) =
    [q*; 0], ``xdot_ref`` (14) = 0 (q̇* = q̈* = 0: a piecewise-constant reference), ``flag`` (1)
    = δ, ``ref_counter`` (1).

    Args:
        config: :class:`~dnnism_drake.control.avoidance_math.PotentialFieldConfig` (default:
            the §10.4 experiment, η = 0.025, λ0 = 0.3).
        period: the update period [s]; [UNSURE] the camera rate, 1/30 s (spec-ch10 §2.8).
        offset: the phase of the updates [s]. With 0 (the camera's phase) an update at t_k
            reads the pair the distance block stored at its own update of t_k's previous
            frame (simultaneous discrete updates see the pre-update state): one frame of
            latency. An offset after the distance block's (e.g. 2e-4 s after a
            ``NearestRobotObstacle`` updated at t_k + 1e-4 s) uses the pair of the same frame.
        state_input: ``"x"`` (14) or ``"q"`` (7), the name and size of the first input.

    Notes:
        [UNSURE] the pseudoinverse reading of (10.14), the 30 Hz rate and the reference
        switching q* = q_d when δ = 0 (spec-ch10 §2.6); [NOT GIVEN] γ, Δq_max, the guards
        (:class:`~dnnism_drake.control.avoidance_math.PotentialFieldConfig`). A closest point
        on link 0 has a zero Jacobian: q* = q (the robot holds where it is).
    """

    def __init__(self, config: Optional[PotentialFieldConfig] = None, *, period: float = CAMERA_PERIOD,
                 offset: float = 0.0, state_input: str = "x"):
        super().__init__()
        config = config if config is not None else PotentialFieldConfig()
        config.validate()
        if state_input not in ("x", "q"):
            raise ConfigError(f"PotentialFieldReference: state_input={state_input!r}; allowed: 'x' (14), 'q' (7)")
        self._config = config
        self._period = check_positive("PotentialFieldReference", "period", period)
        self._offset = check_positive("PotentialFieldReference", "offset", offset, allow_zero=True)
        n = NUM_JOINTS
        self._n = n
        self._q_d = np.asarray(config.q_d, dtype=float)
        self._x = self.DeclareVectorInputPort(state_input, 2 * n if state_input == "x" else n)
        self._Lambda = self.DeclareVectorInputPort("Lambda", 1)
        self._p_r = self.DeclareVectorInputPort("p_r", 3)
        self._p_o = self.DeclareVectorInputPort("p_o", 3)
        self._link = self.DeclareVectorInputPort("link_index", 1)
        self._p_local = self.DeclareVectorInputPort("p_r_local", 3)
        self._valid = self.DeclareVectorInputPort("valid", 1)
        self._xd = self.DeclareDiscreteState(np.r_[self._q_d, 0.0, 0.0])
        deps = {self.xd_ticket()}
        self.DeclareVectorOutputPort("q_ref", n, self._calc_q_ref, prerequisites_of_calc=deps)
        self.DeclareVectorOutputPort("x_ref", 2 * n, self._calc_x_ref, prerequisites_of_calc=deps)
        self.DeclareVectorOutputPort("xdot_ref", 2 * n, lambda c, o: o.SetFromVector(np.zeros(2 * n)),
                                     prerequisites_of_calc={self.nothing_ticket()})
        self.DeclareVectorOutputPort("flag", 1, self._calc_flag, prerequisites_of_calc=deps)
        self.DeclareVectorOutputPort("ref_counter", 1, self._calc_counter, prerequisites_of_calc=deps)
        self.DeclarePeriodicDiscreteUpdateEvent(self._period, self._offset, self._update)

    @property
    def config(self) -> PotentialFieldConfig:
        return self._config

    @property
    def period(self) -> float:
        return self._period

    def _state(self, context) -> np.ndarray:
        return context.get_discrete_state(self._xd).get_value()

    def _calc_q_ref(self, context, output):
        output.SetFromVector(self._state(context)[:self._n])

    def _calc_x_ref(self, context, output):
        output.SetFromVector(np.r_[self._state(context)[:self._n], np.zeros(self._n)])

    def _calc_flag(self, context, output):
        output.SetAtIndex(0, float(self._state(context)[self._n]))

    def _calc_counter(self, context, output):
        output.SetAtIndex(0, float(self._state(context)[self._n + 1]))

    def _measurement(self, context) -> Optional[dict]:
        """The closest pair at this frame, or None when there is no obstacle input."""
        if not self._Lambda.HasValue(context):
            return None
        Lambda = float(self._Lambda.Eval(context)[0])
        valid = float(self._valid.Eval(context)[0]) > 0.5 if self._valid.HasValue(context) else True
        if not valid or not Lambda < self._config.lambda0 + self._config.hysteresis:
            return dict(Lambda=Lambda, valid=valid)
        name = self.get_name() or "PotentialFieldReference"
        for port in (self._p_r, self._p_o, self._link, self._p_local):
            if not port.HasValue(context):
                raise SimulationError(f"{name}: input {port.get_name()!r} is not connected but Lambda is "
                                      f"(t = {context.get_time():.6g} s)")
        p_r, p_o = self._p_r.Eval(context), self._p_o.Eval(context)
        p_local = self._p_local.Eval(context)
        check_finite(name, context.get_time(), p_r=p_r, p_o=p_o, p_r_local=p_local)
        link_value = float(self._link.Eval(context)[0])
        link = int(round(link_value)) if math.isfinite(link_value) else -1
        if not 0 <= link < len(am.LINK_NAMES):
            raise SimulationError(f"{name}: link_index={link_value!r} at t = {context.get_time():.6g} s is not "
                                  f"in [0, {len(am.LINK_NAMES) - 1}]")
        return dict(Lambda=Lambda, valid=True, p_r=p_r, p_o=p_o, link_index=link, p_r_local=p_local)

    def _update(self, context, discrete_state):
        s = self._state(context).copy()
        n = self._n
        meas = self._measurement(context)
        if meas is None or "p_r" not in meas:
            q_star, flag = self._q_d.copy(), False
        else:
            x = self._x.Eval(context)
            check_finite(self.get_name() or "PotentialFieldReference", context.get_time(), x=x)
            q_star, flag = am.avoidance_step(self._config, np.asarray(x[:n], dtype=float),
                                             previous_flag=bool(s[n] > 0.5), **meas)
        if not np.array_equal(q_star, s[:n]):
            s[n + 1] += 1.0
        s[:n] = q_star
        s[n] = 1.0 if flag else 0.0
        discrete_state.get_mutable_vector(self._xd).SetFromVector(s)
