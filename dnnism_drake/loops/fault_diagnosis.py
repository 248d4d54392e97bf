"""The fault-diagnosis loop of Fig. 8.2 on the Panda (Sec. 8.2-8.4), shared by FE3, FE4, FE5 and
any scenario of your own.

spec-ch7-8 §2.6-§2.9, §3.2, P8-5..P8-11. :func:`build_fault_diagnosis_loop` wires

* the Panda of App. C.3 (our continuous MultibodyPlant, gravity and friction off, no torque
  clamp), started at q_ready;
* two sampled sensors (:class:`~dnnism_drake.faults.SensorFaultInjector`, period Ts): the
  positions q̃ = q + δ_q + ν (8.5a), with the scenario's sensor fault δ_q(t_k) and ν uniform in
  ±0.2° (Sec. 8.4, i.i.d. per joint and sample, seeded), and the velocities q̇ (noiseless by
  default; spec §2.7: the measured velocity is used directly, q̇_c := q̇_meas, P8-10);
* the fault-free end-effector position p_e (Ass. 8.5) from the TRUE q, sampled at Ts by
  :class:`SampledTcpPosition` (the numpy FK of the Franka Hand TCP ``panda_ee``,
  :func:`~dnnism_drake.plants.panda.kinematics.fk_ee`). The camera of Ass. 8.5 is out of scope
  here: this block is its ideal stand-in (exact, no delay, no rendering; P8-18);
* the DRL sensor-fault estimator :class:`~dnnism_drake.observers.drl.DrlSensorFaultEstimator` on
  (p_e, q̃): δ̂_q (8.15), the flags f_s (8.18) and q_c = q̃ − f_s ⊙ δ̂_q (8.19). Without an actor
  (``actor: none``) the block is left out: δ̂_q ≡ 0, f_s ≡ 0, q_c = q̃ (FE3);
* the inverse-dynamics PD :class:`~dnnism_drake.observers.residual.InverseDynamicsPd` on
  (q_c, q̇_c) with the same model (Ass. 8.1): y = K_p (q* − q_c) − K_d q̇_c and
  τ = M(q_c) y + n(q_c, q̇_c) (8.20);
* the acceleration fault δ_τ = M(q) δ_y(t) injected with the TRUE q (8.13), P8-11
  (:func:`~dnnism_drake.plants.panda.disturbance.add_acceleration_fault`);
* one or more :class:`~dnnism_drake.observers.bank.SosmUioBank` on (q_c, q̇_c, y): δ̂_y (8.28),
  the flags f_a (8.29), δ̂_τ = M(q_c) δ̂_y (8.30). Banks do not act on the plant, so several
  readings (e.g. α = 100 and α raised, P8-1) share one simulation.

Example (a scenario of your own, from the YAML-editable entries)::

    from dnnism_drake.faults import FaultEntry
    from dnnism_drake.loops.fault_diagnosis import FaultDiagnosisLoopConfig, simulate_fault_diagnosis

    faults = [FaultEntry(joint=4, kind="sensor", shape="step", onset=0.5, amplitude=0.08),
              FaultEntry(joint=2, kind="acceleration", shape="sinusoid", onset=1.0, amplitude=2.0,
                         frequency=6.0)]
    run = simulate_fault_diagnosis(FaultDiagnosisLoopConfig(duration=2.0, actor="default"), faults)
    run.delta_q_hat[:, 3], run.banks["bank"]["delta_y_hat"][:, 1]

Port dependencies (no algebraic loop): the sensors and :class:`SampledTcpPosition` output
discrete state (no direct feedthrough); the estimator, the PD and the bank's ``delta_tau_hat``
are direct feedthrough from those held samples; the plant's state output has no feedthrough
from its inputs. So every path from the plant back to the plant passes a sampled state.

Timing (as the FE3 module documents it): all sampled blocks update at t_k = k Ts (offset 0) and
at initialization; within one update every block reads the others' state before the update.
The sensors and p_e sample x(t_k); the estimator and the PD act on that sample at once, so τ on
[t_k, t_(k+1)) comes from x(t_k) (the DRL estimate is instantaneous: a correct estimate removes a
sensor step in the same sample, P8-9). The bank's update at t_k reads the held sample of
t_(k−1) and the y computed from it, which was applied on [t_(k−1), t_k): hence the banks'
``y_timing="applied_after"`` (:class:`~dnnism_drake.observers.bank.SosmUioBankConfig`) and one
sample of delay of δ̂_y by construction. :meth:`FaultDiagnosisLoop.collect` returns every signal
on the sample times t_k of the samples that produced it (sampled outputs re-timed once with
:func:`~dnnism_drake.loops.log_sampled_output`): ``q_meas``, ``delta_q``, ``p_e``,
``delta_q_hat``, ``sensor_flags``, ``q_c`` at index k are those of the sample x(t_k); ``x`` and
``delta_tau`` are the continuous signals at t_k; a bank's signals at index k are its state
after the update at t_k (from the sample of t_(k−1)).

Metrics helpers (pure numpy, no pydrake): :func:`joint_onsets`, :func:`joint_windows`,
:func:`windowed_rms`, :func:`windowed_rate`, :func:`diagnosis_metrics` (the per-joint sensor and
acceleration errors and flag rates of FE4 / FE5, each joint measured from its own onset).
"""

# no `from __future__ import annotations`: pydrake.common.yaml needs the real field types

import dataclasses
import math
from pathlib import Path
from typing import Optional

import numpy as np

from pydrake.systems.framework import BasicVector, LeafSystem

from dnnism_drake.errors import ConfigError, check_positive
from dnnism_drake.faults.profiles import FaultProfile, FaultScenario, scenario_from_entries
from dnnism_drake.observers.bank import SosmUioBankConfig
from dnnism_drake.observers.drl_math import DEFAULT_ACTOR  # the committed actor (``actor: default``)
from dnnism_drake.plants.panda.kinematics import fk_ee

__all__ = ["DEFAULT_ACTOR", "N_JOINTS", "Q_STEP", "FaultDiagnosisLoop", "FaultDiagnosisLoopConfig",
           "FaultDiagnosisRun", "SampledTcpPosition", "actor_path", "as_scenario", "build_fault_diagnosis_loop",
           "diagnosis_metrics", "joint_onsets", "joint_windows", "loop_fields", "resolve_actor",
           "estimate_panels", "flag_panels", "sensor_onset_transient", "simulate_fault_diagnosis", "window_starts",
           "windowed_rate", "windowed_rms"]

N_JOINTS = 7
#: spec §3.2: q* = q_ready + this [UNSURE: q0, q* not given].
Q_STEP = [0.3, 0.2, -0.3, 0.3, 0.2, -0.2, 0.3]


@dataclasses.dataclass
class FaultDiagnosisLoopConfig:
    """The loop of Fig. 8.2 on the Panda (spec-ch7-8 §3.2); every [UNSURE] default cites the spec.

    Attributes:
        duration: simulated time T [s]. [UNSURE: not stated] 5 s (spec §3.2: all FE events ≤ 3 s).
        period: Ts of the sensors, p_e, the estimator and the bank [s]. [UNSURE: not stated] 1 ms
            (the Panda's 1 kHz, keeps the ±0.5 thresholds quiet on healthy joints, P8-2). Must
            equal ``bank.period``.
        q_step: q* − q_ready [rad]. [UNSURE: q0, q* not given] spec §3.2 (within Table C.1 and
            the 2.175 rad/s speed limit with K_p = 31).
        kp, kd: the PD gains of y = K_p (q* − q_c) − K_d q̇_c (Sec. 8.4: 31 I, 2 I; [UNSURE]
            the OCR "31I;" could be 3).
        noise_amplitude: the position noise ν ~ U[−a, a] [rad]; 0.2° (Sec. 8.4 "white noise with
            amplitude 0.2 degrees"; [UNSURE] distribution → uniform, spec §3.2).
        velocity_noise_amplitude: the same on q̇ [rad/s]. [UNSURE: channel] 0 (spec §3.2: on q̃ only).
        noise_seed: the noise seed (the velocity sensor uses ``noise_seed + 1``).
        bank: the SOSM UIO bank (α = 100, α_r = 20 [UNSURE: F_i not given], β = 1, ±0.5 rad/s²,
            σ2 by velocity differences [UNSURE], y_timing "applied_after" for this wiring;
            spec §2.9 / P8-2..P8-4).
        actor: the DRL actor (Sec. 8.3.1): the path of an actor ``.npz``
            (:func:`~dnnism_drake.observers.drl_math.load_actor`; relative to the working
            directory), ``default`` = the committed ``dnnism_drake/observers/data/drl_sensor_fault_actor.npz``,
            or ``none`` (default) = no estimator: δ̂_q ≡ 0, f_s ≡ 0, q_c = q̃ (as FE3). The actor
            must have been trained with the same p_e (``p_e_offset``) and observation layout.
        sensor_threshold_low: Λ_s,low of (8.18) [rad] (1 or 7 entries); −0.026 (Sec. 8.4).
        sensor_threshold_high: Λ_s,high of (8.18) [rad] (1 or 7 entries); +0.026 (Sec. 8.4).
        enable_correction: apply (8.19) q_c = q̃ − f_s ⊙ δ̂_q (True, the dissertation), or pass q̃
            on unchanged (False: watch the estimator without closing the loop on it).
        p_e_offset: the observed point in the ``panda_ee`` frame [m]; [0, 0, 0] = the Franka Hand
            TCP (spec §3.2 [UNSURE: which frame]; the TCP is on the joint-7 axis, so δ_q,7 is
            unobservable, P8-6; e.g. [0.05, 0, 0] is the spec's ``marker_offset`` option).
        integrator: the plant's error-controlled Drake integrator; RK3 (the faults are smooth in
            time; the sample events bound the step).
        max_step: the integrator's largest step [s]; 1e-3 (≤ Ts).
        accuracy: the integrator's target accuracy; 1e-6.
    """

    duration: float = 5.0
    period: float = 1e-3
    q_step: list[float] = dataclasses.field(default_factory=lambda: list(Q_STEP))
    kp: list[float] = dataclasses.field(default_factory=lambda: [31.0])
    kd: list[float] = dataclasses.field(default_factory=lambda: [2.0])
    noise_amplitude: float = math.radians(0.2)
    velocity_noise_amplitude: float = 0.0
    noise_seed: int = 7
    bank: SosmUioBankConfig = dataclasses.field(default_factory=SosmUioBankConfig)
    actor: str = "none"
    sensor_threshold_low: list[float] = dataclasses.field(default_factory=lambda: [-0.026])
    sensor_threshold_high: list[float] = dataclasses.field(default_factory=lambda: [0.026])
    enable_correction: bool = True
    p_e_offset: list[float] = dataclasses.field(default_factory=lambda: [0.0, 0.0, 0.0])
    integrator: str = "runge_kutta3"
    max_step: float = 1e-3
    accuracy: float = 1e-6

    def validate(self, where: Optional[str] = None) -> None:
        """Raises ConfigError naming ``where.field`` (default the class name), the value and
        what is allowed. The actor file is not opened here (see :func:`resolve_actor`)."""
        where = where or type(self).__name__
        check_positive(where, "duration", self.duration)
        check_positive(where, "period", self.period)
        self.bank.validate(N_JOINTS, f"{where}.bank")
        if abs(self.bank.period - self.period) > 1e-12 * self.period:
            raise ConfigError(f"{where}: bank.period={self.bank.period!r} must equal period={self.period!r}")
        q = np.asarray(self.q_step, dtype=float).reshape(-1)
        if q.size != N_JOINTS or not np.all(np.isfinite(q)):
            raise ConfigError(f"{where}.q_step={self.q_step!r} must be {N_JOINTS} finite angles")
        self.pd_config(np.zeros(N_JOINTS)).validate(N_JOINTS, f"{where}")
        check_positive(where, "noise_amplitude", self.noise_amplitude, allow_zero=True)
        check_positive(where, "velocity_noise_amplitude", self.velocity_noise_amplitude, allow_zero=True)
        if isinstance(self.noise_seed, bool) or not isinstance(self.noise_seed, int) or self.noise_seed < 0:
            raise ConfigError(f"{where}.noise_seed={self.noise_seed!r} must be an integer >= 0")
        if not isinstance(self.actor, str) or not self.actor.strip():
            raise ConfigError(f"{where}.actor={self.actor!r} must be 'none' (no estimator), 'default' (the committed "
                              "actor) or the path of an actor .npz")
        low = self._thresholds(where, "sensor_threshold_low")
        high = self._thresholds(where, "sensor_threshold_high")
        if np.any(low >= high):
            raise ConfigError(f"{where}: sensor_threshold_low={self.sensor_threshold_low!r} must be < "
                              f"sensor_threshold_high={self.sensor_threshold_high!r} on every joint")
        if not isinstance(self.enable_correction, bool):
            raise ConfigError(f"{where}.enable_correction={self.enable_correction!r} must be true or false")
        off = np.asarray(self.p_e_offset, dtype=float).reshape(-1)
        if off.size != 3 or not np.all(np.isfinite(off)):
            raise ConfigError(f"{where}.p_e_offset={self.p_e_offset!r} must be 3 finite numbers [m]")
        check_positive(where, "max_step", self.max_step)
        check_positive(where, "accuracy", self.accuracy)
        from pydrake.systems.analysis import GetIntegrationSchemes

        if self.integrator not in GetIntegrationSchemes():
            raise ConfigError(f"{where}.integrator={self.integrator!r}; allowed: {GetIntegrationSchemes()}")

    def _thresholds(self, where, name) -> np.ndarray:
        a = np.atleast_1d(np.asarray(getattr(self, name), dtype=float))
        if a.ndim != 1 or a.size not in (1, N_JOINTS) or not np.all(np.isfinite(a)):
            raise ConfigError(f"{where}.{name}={getattr(self, name)!r} must be 1 or {N_JOINTS} finite numbers [rad]")
        return np.full(N_JOINTS, a[0]) if a.size == 1 else a

    def sensor_thresholds(self) -> tuple:
        """(Λ_s,low, Λ_s,high), 7 entries each."""
        return (self._thresholds(type(self).__name__, "sensor_threshold_low"),
                self._thresholds(type(self).__name__, "sensor_threshold_high"))

    def pd_config(self, q_ready):
        """The :class:`~dnnism_drake.observers.residual_math.InverseDynamicsPdConfig` with
        q* = q_ready + ``q_step``."""
        from dnnism_drake.observers.residual_math import InverseDynamicsPdConfig

        q_des = np.asarray(q_ready, dtype=float) + np.asarray(self.q_step, dtype=float)
        return InverseDynamicsPdConfig(kp=list(self.kp), kd=list(self.kd), q_des=q_des.tolist())


def loop_fields(config) -> dict:
    """The :class:`FaultDiagnosisLoopConfig` fields of ``config`` (an experiment config that
    has them, e.g. a subclass), for ``FaultDiagnosisLoopConfig(**loop_fields(c))``."""
    return {f.name: getattr(config, f.name) for f in dataclasses.fields(FaultDiagnosisLoopConfig)
            if hasattr(config, f.name)}


def actor_path(actor) -> Optional[Path]:
    """The file of an ``actor`` setting: None for None / ``"none"``, :data:`DEFAULT_ACTOR` for
    ``"default"``, else the path (not checked)."""
    if actor is None or (isinstance(actor, str) and actor == "none"):
        return None
    return DEFAULT_ACTOR if str(actor) == "default" else Path(actor)


def resolve_actor(actor, where: str = "FaultDiagnosisLoopConfig.actor"):
    """None (no estimator), or an :class:`~dnnism_drake.observers.drl_math.ActorWeights`.

    ``actor`` is None or ``"none"`` (no estimator), an ``ActorWeights``, ``"default"``
    (:data:`DEFAULT_ACTOR`) or a path.

    Raises:
        ConfigError: the file does not exist (naming the path and how to get one) or does not
            load (:func:`~dnnism_drake.observers.drl_math.load_actor`'s message).
    """
    from dnnism_drake.observers.drl_math import ActorWeights, load_actor

    if isinstance(actor, ActorWeights):
        return actor
    path = actor_path(actor)
    if path is None:
        return None
    if not path.is_file():
        raise ConfigError(f"{where}={str(actor)!r}: the actor file {str(path)!r} does not exist; give the path of a "
                          "trained actor .npz, or 'none' to run without the DRL estimator")
    return load_actor(path)


class SampledTcpPosition(LeafSystem):
    """The fault-free end-effector position p_e (Ass. 8.5, (8.1)) from the true q, sampled.

    .. pydrake_system::

        name: SampledTcpPosition
        input_ports:
        - q
        output_ports:
        - p_e

    p_e[k] = R_ee(q(t_k)) ``offset`` + p_ee(q(t_k)) in ``panda_link0`` (the base frame of
    (8.1)), with the Franka Hand TCP ``panda_ee`` of
    :func:`~dnnism_drake.plants.panda.kinematics.fk_ee` (numpy modified-DH FK, equal to Drake's
    frame to 1e-12), held on [t_k, t_k + Ts). Discrete state, periodic update at t_k = k Ts and
    at initialization (like :class:`~dnnism_drake.faults.SensorFaultInjector`), so ``p_e`` has no
    direct feedthrough. It is the ideal stand-in of the camera of Ass. 8.5 (no delay, no noise,
    no rendering; P8-18).

    Args:
        period: Ts > 0 [s].
        offset: the point in the ``panda_ee`` frame [m] (P8-6 ``marker_offset``); default 0.
        name: the system's name.
    """

    def __init__(self, period: float, *, offset=(0.0, 0.0, 0.0), name: str = "p_e_sensor"):
        super().__init__()
        self.period = check_positive("SampledTcpPosition", "period", period)
        off = np.asarray(offset, dtype=float).reshape(-1)
        if off.size != 3 or not np.all(np.isfinite(off)):
            raise ConfigError(f"SampledTcpPosition: offset={list(np.atleast_1d(offset))!r} must be 3 finite "
                              "numbers [m]")
        self.offset = off
        self.set_name(name)
        self._q = self.DeclareVectorInputPort("q", N_JOINTS)
        self._p = self.DeclareDiscreteState(BasicVector(np.zeros(3)))
        self.DeclarePeriodicDiscreteUpdateEvent(self.period, 0.0, self._update)
        self.DeclareInitializationDiscreteUpdateEvent(self._update)
        self.DeclareStateOutputPort("p_e", self._p)

    def position(self, q) -> np.ndarray:
        """p_e(q) (the law of the update; for tests and offline use)."""
        T = fk_ee(q)
        return T[:3, :3] @ self.offset + T[:3, 3]

    def _update(self, context, discrete_state):
        discrete_state.set_value(self._p, self.position(self._q.Eval(context)))


@dataclasses.dataclass
class FaultDiagnosisRun:
    """One simulation of the loop, every signal on the sample times t_k (module docstring).

    Attributes:
        t: the sample times t_k (N,).
        x: the plant state [q; q̇] at t_k (N, 14).
        q_meas: q̃ of the sample x(t_k) (N, 7) (8.5a).
        delta_q: the sensor fault δ_q(t_k) the sensor added (N, 7).
        delta_y: the acceleration fault δ_y(t_k) of the scenario (N, 7).
        delta_tau: the injected torque δ_τ = M(q(t_k)) δ_y(t_k) (N, 7).
        p_e: the fault-free TCP position of the sample (N, 3); None without an estimator.
        delta_q_hat: δ̂_q (8.15) (N, 7); zeros without an estimator.
        sensor_flags: f_s (8.18) (N, 7); zeros without an estimator.
        q_c: the corrected positions (8.19) (N, 7); = q_meas without an estimator.
        banks: {label: {"delta_y_hat", "flags", "delta_tau_hat": (N, 7)}}.
        wall_time_s: the simulation's wall time [s].
        failure: None, or the error that stopped the simulation (the logs stop there).
        t_end: the simulated time reached [s].
    """

    t: np.ndarray
    x: np.ndarray
    q_meas: np.ndarray
    delta_q: np.ndarray
    delta_y: np.ndarray
    delta_tau: np.ndarray
    p_e: Optional[np.ndarray]
    delta_q_hat: np.ndarray
    sensor_flags: np.ndarray
    q_c: np.ndarray
    banks: dict
    wall_time_s: float = math.nan
    failure: Optional[str] = None
    t_end: float = math.nan

    @property
    def q(self) -> np.ndarray:
        """The true joint positions q(t_k) (N, 7)."""
        return self.x[:, :N_JOINTS]

    def timeseries(self, every: int = 1, suffix: str = "", bank_key: str = "{name}_{label}") -> dict:
        """Every logged signal, one sample in ``every``, for ``Results.save_timeseries``: the
        per-sample fields as ``<field><suffix>`` (``p_e`` only when logged) and each bank signal as
        ``bank_key.format(name=..., label=...)``."""
        k = int(every)
        out = {}
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            if isinstance(value, np.ndarray):
                out[f"{f.name}{suffix}"] = value[::k]
        for label, signals in self.banks.items():
            out.update({bank_key.format(name=name, label=label): a[::k] for name, a in signals.items()})
        return out


@dataclasses.dataclass
class FaultDiagnosisLoop:
    """The built loop: the Diagram and its handles.

    Attributes:
        diagram: the Diagram.
        config: the :class:`FaultDiagnosisLoopConfig`.
        scenario: the :class:`~dnnism_drake.faults.FaultScenario` injected.
        panda: the :class:`~dnnism_drake.plants.panda.station.PandaHandles`.
        model: the controller's and the banks' model plant (Ass. 8.1).
        controller: the :class:`~dnnism_drake.observers.residual.InverseDynamicsPd`.
        position_sensor, velocity_sensor: the :class:`~dnnism_drake.faults.SensorFaultInjector` s.
        p_e_sensor: the :class:`SampledTcpPosition`, or None without an estimator.
        estimator: the :class:`~dnnism_drake.observers.drl.DrlSensorFaultEstimator`, or None.
        banks: {label: :class:`~dnnism_drake.observers.bank.SosmUioBank`}.
        loggers: ``"x"``, ``"delta_tau"`` (VectorLogSinks of continuous signals), ``"sensor"``,
            ``"estimator"`` (if any), ``"bank_<label>"`` (:class:`~dnnism_drake.loops.ControllerLog`).
    """

    diagram: object
    config: FaultDiagnosisLoopConfig
    scenario: FaultScenario
    panda: object
    model: object
    controller: object
    position_sensor: object
    velocity_sensor: object
    p_e_sensor: object
    estimator: object
    banks: dict
    loggers: dict

    def make_simulator(self):
        """A Simulator with the config's integrator, max step and accuracy."""
        from pydrake.systems.analysis import ResetIntegratorFromFlags, Simulator

        sim = Simulator(self.diagram)
        integ = ResetIntegratorFromFlags(sim, self.config.integrator, self.config.max_step)
        integ.set_target_accuracy(self.config.accuracy)
        return sim

    def collect(self, root_context, *, wall_time_s: float = math.nan, failure=None) -> FaultDiagnosisRun:
        """The :class:`FaultDiagnosisRun` of the logs in ``root_context`` (after a simulation),
        every signal cut to the samples all loggers hold."""
        xl = self.loggers["x"].FindLog(root_context)
        tx, x = xl.sample_times().copy(), xl.data().T.copy()
        dtau = self.loggers["delta_tau"].FindLog(root_context).data().T.copy()
        reads = {name: self.loggers[name].read(root_context) for name in self.loggers
                 if name not in ("x", "delta_tau")}
        n = min([tx.size, dtau.shape[0]] + [tk.size for tk, _ in reads.values()])
        t = tx[:n]
        sens = reads["sensor"][1]
        if self.estimator is not None:
            est = reads["estimator"][1]
            p_e, dq_hat, flags, q_c = (est[k][:n] for k in ("p_e", "delta_q_hat", "flags", "q_c"))
        else:
            p_e, dq_hat, flags, q_c = None, np.zeros((n, N_JOINTS)), np.zeros((n, N_JOINTS)), sens["q_meas"][:n]
        banks = {lab: {k: a[:n] for k, a in reads[f"bank_{lab}"][1].items()} for lab in self.banks}
        accel = self.scenario.acceleration
        return FaultDiagnosisRun(
            t=t, x=x[:n], q_meas=sens["q_meas"][:n], delta_q=sens["delta_q"][:n],
            delta_y=accel.values(t) if accel.size else np.zeros((n, N_JOINTS)),
            delta_tau=dtau[:n], p_e=p_e, delta_q_hat=dq_hat, sensor_flags=flags, q_c=q_c, banks=banks,
            wall_time_s=float(wall_time_s), failure=failure, t_end=float(root_context.get_time()))


def as_scenario(scenario, *, duration: Optional[float] = None, where: str = "scenario") -> FaultScenario:
    """A :class:`~dnnism_drake.faults.FaultScenario` from a scenario or a list of
    :class:`~dnnism_drake.faults.FaultEntry` (validated; onsets inside [0, duration) when given)."""
    if isinstance(scenario, (list, tuple)):
        return scenario_from_entries(list(scenario), num_joints=N_JOINTS, duration=duration, where=where)
    if not isinstance(scenario, FaultScenario):
        raise ConfigError(f"{where}={scenario!r} must be a FaultScenario or a list of FaultEntry")
    scenario.validate(where)
    for side in ("sensor", "acceleration"):
        prof = getattr(scenario, side)
        if prof.size not in (0, N_JOINTS):
            raise ConfigError(f"{where}.{side} has {prof.size} channels; the Panda has {N_JOINTS}")
        if duration is not None:
            prof.check_within(duration, f"{where}.{side}")
    return scenario


def build_fault_diagnosis_loop(config: FaultDiagnosisLoopConfig, scenario, *, banks: Optional[dict] = None,
                               actor=dataclasses.MISSING) -> FaultDiagnosisLoop:
    """Builds the loop of Fig. 8.2 (module docstring).

    Args:
        config: the :class:`FaultDiagnosisLoopConfig` (validated here).
        scenario: a :class:`~dnnism_drake.faults.FaultScenario` or a list of
            :class:`~dnnism_drake.faults.FaultEntry` (``chapter8_fault_entries("FE4")``, a
            config's ``faults``); onsets must lie in [0, duration).
        banks: {label: :class:`~dnnism_drake.observers.bank.SosmUioBankConfig`}, one bank each
            (named ``bank_<label>``); default ``{"bank": config.bank}``. Each must have
            ``period == config.period``.
        actor: overrides ``config.actor``: an
            :class:`~dnnism_drake.observers.drl_math.ActorWeights`, a path, ``"default"``, or
            None / ``"none"`` (no estimator).

    Returns:
        a :class:`FaultDiagnosisLoop`.
    """
    from pydrake.systems.framework import DiagramBuilder
    from pydrake.systems.primitives import Demultiplexer, LogVectorOutput, Multiplexer

    from dnnism_drake.faults import SensorFaultInjector
    from dnnism_drake.loops.builders import make_control_plant
    from dnnism_drake.loops.logs import log_sampled_output
    from dnnism_drake.observers.bank import SosmUioBank
    from dnnism_drake.observers.drl import DrlSensorFaultEstimator
    from dnnism_drake.observers.residual import InverseDynamicsPd
    from dnnism_drake.plants.panda import PandaConfig, add_panda
    from dnnism_drake.plants.panda.disturbance import add_acceleration_fault

    where = "build_fault_diagnosis_loop"
    if not isinstance(config, FaultDiagnosisLoopConfig):
        raise ConfigError(f"{where}: config={type(config).__name__} must be a FaultDiagnosisLoopConfig")
    config.validate()
    scenario = as_scenario(scenario, duration=config.duration)
    banks = {"bank": config.bank} if banks is None else dict(banks)
    for label, bcfg in banks.items():
        if not isinstance(bcfg, SosmUioBankConfig):
            raise ConfigError(f"{where}: banks[{label!r}]={bcfg!r} must be a SosmUioBankConfig")
        bcfg.validate(N_JOINTS, f"{where}: banks[{label!r}]")
        if abs(bcfg.period - config.period) > 1e-12 * config.period:
            raise ConfigError(f"{where}: banks[{label!r}].period={bcfg.period!r} must equal period={config.period!r}")
    weights = resolve_actor(config.actor if actor is dataclasses.MISSING else actor)

    Ts = float(config.period)
    pcfg = PandaConfig(collision_geometry=False, effort_limits=False)
    b = DiagramBuilder()
    panda = add_panda(b, pcfg)
    model = make_control_plant(pcfg)
    ctrl = b.AddNamedSystem("controller", InverseDynamicsPd(model, config.pd_config(panda.q_ready)))
    split = b.AddNamedSystem("state_split", Demultiplexer([N_JOINTS, N_JOINTS]))
    b.Connect(panda.state_output, split.get_input_port(0))
    q_sens = b.AddNamedSystem("position_sensor", SensorFaultInjector(
        scenario.sensor, period=Ts, size=N_JOINTS, noise_amplitude=config.noise_amplitude, seed=config.noise_seed,
        name="position_sensor"))
    v_sens = b.AddNamedSystem("velocity_sensor", SensorFaultInjector(
        FaultProfile(), period=Ts, size=N_JOINTS, noise_amplitude=config.velocity_noise_amplitude,
        seed=config.noise_seed + 1, name="velocity_sensor"))
    b.Connect(split.get_output_port(0), q_sens.get_input_port(0))
    b.Connect(split.get_output_port(1), v_sens.get_input_port(0))
    q_meas, v_c = q_sens.GetOutputPort("y_meas"), v_sens.GetOutputPort("y_meas")
    sens_mux = b.AddNamedSystem("sensor_signals", Multiplexer([N_JOINTS, N_JOINTS]))
    b.Connect(q_meas, sens_mux.get_input_port(0))
    b.Connect(q_sens.GetOutputPort("fault"), sens_mux.get_input_port(1))
    loggers = {"x": LogVectorOutput(panda.state_output, b, Ts),
               "sensor": log_sampled_output(b, sens_mux.get_output_port(0), Ts, name="log_sensor",
                                            columns={"q_meas": slice(0, N_JOINTS),
                                                     "delta_q": slice(N_JOINTS, 2 * N_JOINTS)})}
    p_e_sensor = estimator = None
    if weights is None:
        q_c = q_meas
    else:
        low, high = config.sensor_thresholds()
        p_e_sensor = b.AddNamedSystem("p_e_sensor", SampledTcpPosition(Ts, offset=config.p_e_offset,
                                                                        name="p_e_sensor"))
        b.Connect(split.get_output_port(0), p_e_sensor.get_input_port(0))
        estimator = b.AddNamedSystem("drl_estimator", DrlSensorFaultEstimator(
            weights, thresholds_low=low.tolist(), thresholds_high=high.tolist(),
            enable_correction=config.enable_correction, name="drl_estimator"))
        b.Connect(p_e_sensor.GetOutputPort("p_e"), estimator.GetInputPort("p_e"))
        b.Connect(q_meas, estimator.GetInputPort("q_meas"))
        q_c = estimator.GetOutputPort("q_corrected")
        est_mux = b.AddNamedSystem("estimator_signals", Multiplexer([3, N_JOINTS, N_JOINTS, N_JOINTS]))
        b.Connect(p_e_sensor.GetOutputPort("p_e"), est_mux.get_input_port(0))
        for k, port in enumerate(("delta_q_hat", "flags", "q_corrected")):
            b.Connect(estimator.GetOutputPort(port), est_mux.get_input_port(k + 1))
        loggers["estimator"] = log_sampled_output(
            b, est_mux.get_output_port(0), Ts, name="log_estimator",
            columns={"p_e": slice(0, 3), "delta_q_hat": slice(3, 3 + N_JOINTS),
                     "flags": slice(3 + N_JOINTS, 3 + 2 * N_JOINTS), "q_c": slice(3 + 2 * N_JOINTS, 3 + 3 * N_JOINTS)})
    b.Connect(q_c, ctrl.GetInputPort("q"))
    b.Connect(v_c, ctrl.GetInputPort("v"))
    b.Connect(ctrl.GetOutputPort("tau"), panda.actuation_input)
    _, tau_block = add_acceleration_fault(b, panda, scenario.acceleration)
    loggers["delta_tau"] = LogVectorOutput(tau_block.get_output_port_generalized_force(), b, Ts)
    cols = {"delta_y_hat": slice(0, N_JOINTS), "flags": slice(N_JOINTS, 2 * N_JOINTS),
            "delta_tau_hat": slice(2 * N_JOINTS, 3 * N_JOINTS)}
    bank_systems = {}
    for label, bcfg in banks.items():
        bank = b.AddNamedSystem(f"bank_{label}", SosmUioBank(model, bcfg, name=f"bank_{label}"))
        b.Connect(q_c, bank.GetInputPort("q_c"))
        b.Connect(v_c, bank.GetInputPort("v_c"))
        b.Connect(ctrl.GetOutputPort("y"), bank.GetInputPort("y"))
        mux = b.AddNamedSystem(f"bank_{label}_signals", Multiplexer([N_JOINTS, N_JOINTS, N_JOINTS]))
        for k, port in enumerate(cols):
            b.Connect(bank.GetOutputPort(port), mux.get_input_port(k))
        loggers[f"bank_{label}"] = log_sampled_output(b, mux.get_output_port(0), Ts, columns=cols,
                                                      name=f"log_bank_{label}")
        bank_systems[label] = bank
    return FaultDiagnosisLoop(diagram=b.Build(), config=config, scenario=scenario, panda=panda, model=model,
                              controller=ctrl, position_sensor=q_sens, velocity_sensor=v_sens, p_e_sensor=p_e_sensor,
                              estimator=estimator, banks=bank_systems, loggers=loggers)


def simulate_fault_diagnosis(config: FaultDiagnosisLoopConfig, scenario, *, banks: Optional[dict] = None,
                             actor=dataclasses.MISSING, progress: bool = False,
                             desc: str = "fault diagnosis") -> FaultDiagnosisRun:
    """Builds the loop (:func:`build_fault_diagnosis_loop`, same arguments), simulates it for
    ``config.duration`` (with a progress bar if asked; a failure is kept in ``failure`` with the
    logs up to it) and returns the :class:`FaultDiagnosisRun`."""
    from dnnism_drake.loops.simulation import run_simulator

    loop = build_fault_diagnosis_loop(config, scenario, banks=banks, actor=actor)
    sim = loop.make_simulator()
    wall, failure = run_simulator(sim, config.duration, progress=progress, desc=desc)
    return loop.collect(sim.get_context(), wall_time_s=wall, failure=failure)


# ---------------------------------------------------------------- metrics (pure numpy)

def joint_onsets(profile: FaultProfile, num_joints: int = N_JOINTS) -> np.ndarray:
    """Per joint, the earliest onset of a term with a nonzero amplitude on that joint; nan for a
    joint without a fault in ``profile``."""
    out = np.full(int(num_joints), np.nan)
    for term in profile.terms:
        a = np.asarray(term.amplitude, dtype=float)
        for j in np.flatnonzero(a != 0.0):
            out[j] = float(term.onset) if np.isnan(out[j]) else min(out[j], float(term.onset))
    return out


def joint_windows(t, onsets, start: float, end: float) -> np.ndarray:
    """The (N, n) mask of the per-joint metric windows [t_on,i + ``start``, ``end``].

    A joint without a fault (onset nan) takes the earliest onset of the others (the time the
    scenario starts: its error and flags are then false alarms while the others are faulty),
    or 0 when no joint has a fault.
    """
    t = np.asarray(t, dtype=float)
    t0 = np.asarray(window_starts(onsets, start))
    return (t[:, None] >= t0[None, :] - 1e-9) & (t[:, None] <= float(end) + 1e-9)


def window_starts(onsets, start: float) -> list:
    """The start t_on,i + ``start`` of each joint's window (the rule of :func:`joint_windows`)."""
    ons = np.asarray(onsets, dtype=float).copy()
    ons[np.isnan(ons)] = np.nanmin(ons) if np.any(~np.isnan(ons)) else 0.0
    return [float(v) for v in ons + float(start)]


def windowed_rms(err, mask) -> list:
    """Per column, RMS of ``err`` over the rows where ``mask`` (N, n) (or (N,)) is True; None
    for an empty window."""
    err = np.asarray(err, dtype=float)
    mask = np.asarray(mask, dtype=bool)
    if mask.ndim == 1:
        mask = np.repeat(mask[:, None], err.shape[1], axis=1)
    return [float(np.sqrt(np.mean(np.square(err[mask[:, j], j])))) if np.any(mask[:, j]) else None
            for j in range(err.shape[1])]


def windowed_rate(flags, mask) -> list:
    """Per column, the fraction of the window's samples with a flag (value > 0.5); None for an
    empty window."""
    flags = np.asarray(flags, dtype=float)
    mask = np.asarray(mask, dtype=bool)
    if mask.ndim == 1:
        mask = np.repeat(mask[:, None], flags.shape[1], axis=1)
    return [float(np.mean(flags[mask[:, j], j] > 0.5)) if np.any(mask[:, j]) else None
            for j in range(flags.shape[1])]


def diagnosis_metrics(run: FaultDiagnosisRun, scenario: FaultScenario, bank: str, *, sensor_window_start: float,
                      accel_window_start: float, end: float, sensor_thresholds, accel_thresholds) -> dict:
    """The per-joint figures of FE4 / FE5 (7 entries each, joint 1 first), every joint measured
    on its own window [t_on,i + start, ``end``] (:func:`joint_windows`) and ``_full`` over the
    whole run:

    * ``rms_sensor_fault_err`` / ``_full``: RMS(δ̂_q,i − δ_q,i) (A8-3; on a healthy joint the
      RMS of δ̂_q,i); ``sensor_flag_rate`` / ``_full``: the fraction of samples with f_s,i = 1;
      ``sensor_flag_rate_expected``: of |δ_q,i| outside [Λ_s,low, Λ_s,high] (the best a threshold
      flag can do); ``sensor_window_start``: each joint's window start;
    * ``rms_accel_fault_err`` / ``_full``: RMS(δ̂_y,i − δ_y,i) of the bank ``bank``;
      ``rms_torque_fault_err``: RMS(δ̂_τ,i − δ_τ,i); ``accel_flag_rate`` / ``_full``,
      ``accel_flag_rate_expected``, ``accel_window_start`` likewise;
    * ``sensor_faulty_joints``, ``accel_faulty_joints``: the 1-based joints with a fault.

    Args:
        run: the :class:`FaultDiagnosisRun`.
        scenario: the scenario it ran.
        bank: the bank label.
        sensor_window_start, accel_window_start: the delays after each joint's onset [s].
        end: the window end T [s] (min with the simulated time).
        sensor_thresholds, accel_thresholds: (low, high) arrays of 7.
    """
    t = run.t
    T = min(float(end), float(run.t_end))
    full = np.ones(t.size, bool)
    out = {}
    s_on = joint_onsets(scenario.sensor) if scenario.sensor.size else np.full(N_JOINTS, np.nan)
    a_on = joint_onsets(scenario.acceleration) if scenario.acceleration.size else np.full(N_JOINTS, np.nan)
    for key, onsets, start, err, flags, truth, (low, high) in (
            ("sensor", s_on, sensor_window_start, run.delta_q_hat - run.delta_q, run.sensor_flags, run.delta_q,
             sensor_thresholds),
            ("accel", a_on, accel_window_start, run.banks[bank]["delta_y_hat"] - run.delta_y,
             run.banks[bank]["flags"], run.delta_y, accel_thresholds)):
        win = joint_windows(t, onsets, start, T)
        low, high = np.asarray(low, dtype=float), np.asarray(high, dtype=float)
        expected = ((truth > high) | (truth < low)).astype(float)
        out[f"rms_{key}_fault_err"] = windowed_rms(err, win)
        out[f"rms_{key}_fault_err_full"] = windowed_rms(err, full)
        out[f"{key}_flag_rate"] = windowed_rate(flags, win)
        out[f"{key}_flag_rate_full"] = windowed_rate(flags, full)
        out[f"{key}_flag_rate_expected"] = windowed_rate(expected, win)
        out[f"{key}_window_start"] = window_starts(onsets, start)
        out[f"{key}_faulty_joints"] = [int(j) + 1 for j in np.flatnonzero(~np.isnan(onsets))]
        if key == "accel":
            out["rms_torque_fault_err"] = windowed_rms(run.banks[bank]["delta_tau_hat"] - run.delta_tau, win)
    return out


def sensor_onset_transient(run: FaultDiagnosisRun, scenario: FaultScenario, bank: str, *,
                           half_width: float = 0.1) -> dict:
    """The sensor-fault onset transient of P8-9, for each joint whose sensor fault starts after
    t = 0 (FE5: joint 1 at 1.5 s). At the onset sample k_on (the first sample whose logged δ_q,i
    differs from the previous one):

    * ``q_c_jump``: the jump of the residual sensor error (q_c,i − q_i)[k_on] − (q_c,i − q_i)[k_on − 1]
      [rad]; ≈ δ_q,i without correction, ≈ 0 (the noise difference) when the DRL estimate removes
      the step in the same sample;
    * ``accel_err_peak``: max |δ̂_y,i − δ_y,i| on [t_on, t_on + ``half_width``] of the bank
      ``bank`` (the observer's e1 jump, P8-9), and ``accel_err_peak_before`` on
      [t_on − ``half_width``, t_on) (the level without the transient).

    Returns ``{"joints", "onset", "q_c_jump", "accel_err_peak", "accel_err_peak_before"}``
    (lists over those joints; None where the run did not reach the onset).
    """
    t = run.t
    ons = joint_onsets(scenario.sensor) if scenario.sensor.size else np.full(N_JOINTS, np.nan)
    out = {"joints": [], "onset": [], "q_c_jump": [], "accel_err_peak": [], "accel_err_peak_before": []}
    err = np.abs(run.banks[bank]["delta_y_hat"] - run.delta_y)
    resid = run.q_c - run.q
    for j in np.flatnonzero(~np.isnan(ons) & (ons > 0.0)):
        t_on = float(ons[j])
        out["joints"].append(int(j) + 1)
        out["onset"].append(t_on)
        change = np.flatnonzero(np.diff(run.delta_q[:, j]) != 0.0) + 1
        change = change[t[change] >= t_on - 1.5 * (t[1] - t[0])] if t.size > 1 else change[:0]
        if change.size == 0:
            out["q_c_jump"].append(None)
            out["accel_err_peak"].append(None)
            out["accel_err_peak_before"].append(None)
            continue
        k = int(change[0])
        after = (t >= t[k] - 1e-9) & (t <= t[k] + half_width + 1e-9)
        before = (t >= t[k] - half_width - 1e-9) & (t < t[k] - 1e-9)
        out["q_c_jump"].append(float(resid[k, j] - resid[k - 1, j]))
        out["accel_err_peak"].append(float(err[after, j].max()))
        out["accel_err_peak_before"].append(float(err[before, j].max()) if np.any(before) else None)
    return out


def estimate_panels(t_step: int, truth, estimates: dict, *, symbol: str, unit: str, thresholds=None,
                    joints=None) -> list:
    """Panels for :func:`~dnnism_drake.analysis.plots.time_series_grid`: per joint the fault
    (``truth``, (N, 7)) and each estimate ({label: (N, 7)}), every ``t_step``-th sample, with the
    thresholds (low, high) (7 entries each) drawn dashed (the figures of Figs. 8.4-8.6)."""
    joints = range(1, N_JOINTS + 1) if joints is None else joints
    k = int(t_step)
    panels = []
    for j in joints:
        series = [{"y": np.asarray(truth)[::k, j - 1], "label": symbol, "lw": 1.2}]
        series += [{"y": np.asarray(e)[::k, j - 1], "label": lab} for lab, e in estimates.items()]
        panel = {"name": f"joint {j}", "unit": unit, "series": series}
        if thresholds is not None:
            panel["ref"] = [float(thresholds[0][j - 1]), float(thresholds[1][j - 1])]
        panels.append(panel)
    return panels


def flag_panels(t_step: int, flags: dict, *, symbol: str, joints=None) -> list:
    """Per joint the 0/1 flags ({label: (N, 7)}), offset by 0.05 per label so they do not hide
    each other."""
    joints = range(1, N_JOINTS + 1) if joints is None else joints
    k = int(t_step)
    return [{"name": f"{symbol},{j}", "series": [{"y": np.asarray(f)[::k, j - 1] + 0.05 * i, "label": lab}
                                                  for i, (lab, f) in enumerate(flags.items())]}
            for j in joints]
