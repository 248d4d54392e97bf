"""Shared pieces of the Chapter 5 Panda experiments: references, disturbance, metrics.

Every reference and disturbance of §5.5.2 / §5.6 (spec-ch5 §3.3, §3.4) is, per joint, a
constant plus one sinusoid, y_i(t) = c_i + A_i sin(ω_i t + φ_i). :class:`SinusoidalTrajectory`
holds the four vectors and evaluates y, ẏ, ÿ in closed form (pure numpy, used by the metrics
and the tests); :func:`add_trajectory_source` builds the same signal in a Diagram from Drake's
C++ primitives (``Sine`` + ``ConstantVectorSource`` + ``Adder``), so the per-step cost of the
sources is negligible next to the plant and the controller. The derivatives are the
analytic ones, as the dissertation gives them (§3.3) or says it takes them (§3.4, "obtained
deriving").

The functions :func:`panda_sim_reference`, :func:`panda_hardware_reference` and
:func:`panda_disturbance` carry the constants; their [UNSURE] readings are config fields of
:class:`PandaSimReferenceConfig` and :class:`PandaHardwareReferenceConfig`.

The window helpers (:func:`window_max_norm`, :func:`window_rms_norm`, :func:`window_mean`,
:func:`window_max_abs`) wrap :mod:`dnnism_drake.analysis.metrics` and return ``None`` when
the window is not covered by a (shortened) run, so that ``metrics.json`` never reports a
number for a window the run did not reach. An open window ("after 2 s") is reported when the
run passes its start.

Closed loops (shared by ``panda-dnn-ism``, ``panda-hardware-emulation``,
``panda-model-mismatch``, the closed-loop benchmark and the Ch. 5 notebook):

* the disturbance enters through
  :func:`dnnism_drake.plants.panda.disturbance.add_disturbance_injection` (τ_d = M(q) h from
  C++ blocks);
* :func:`build_panda_dnn_ism`: reference -> ``DnnIsmController`` -> Panda station, with
  full-rate loggers of the signals the metrics need (:data:`FULL_RATE_SIGNALS`, through one
  C++ selector) and plot-rate loggers of everything;
* :func:`build_panda_idc`: the same loop under Drake's C++ ``InverseDynamicsController``
  with its own (possibly wrong) internal model, sampled by a ``ZeroOrderHold``;
* :func:`simulate_loop` -> :class:`LoopRun` (q(0) = q*(0), q̇(0) = 0; NaN/inf ends the run
  early and is reported), :func:`time_loop` for benchmarks, :func:`diverged`;
* ``replay_period=`` of either builder: a Meshcat recorder on the station's SceneGraph
  (:func:`add_loop_replay`); :func:`save_loop_replay` writes the self-contained
  ``replay.html`` after the run. Its frames are taken on controller sample times
  (:func:`replay_frame_period`), so the recording leaves the simulation bit-for-bit unchanged.

Log timing: a sink publishing at t_k reads the controller's sample of t_{k-1} (Drake runs
publish events before the discrete update of the same time), so the controller logs are
re-timed to their sample times t_k; the plant state logs are x(t_k).
"""

import dataclasses
import math

import numpy as np

from dnnism_drake.analysis import metrics as M
from dnnism_drake.errors import ConfigError, as_vector, check_positive
from dnnism_drake.plants.panda.disturbance import DISTURBANCE_MODES as _INJECTIONS
from dnnism_drake.plants.panda.disturbance import add_disturbance_injection

PI = math.pi

# Table C.1 (spec-ch5 §3.6): joint position limits [rad].
PANDA_Q_MAX = np.array([2.8973, 1.7628, 2.8973, -0.0698, 2.8973, 3.7525, 2.8973])
PANDA_Q_MIN = np.array([-2.8973, -1.7628, -2.8973, -3.0718, -2.8973, -0.0175, -2.8973])


# ----------------------------------------------------------------------------- numerics
@dataclasses.dataclass(frozen=True)
class SinusoidalTrajectory:
    """y(t) = offset + amplitude ⊙ sin(frequency ⊙ t + phase), per component.

    Args:
        offset, amplitude, frequency, phase: equal-length vectors; frequency in rad/s,
            phase in rad.
    """

    offset: tuple
    amplitude: tuple
    frequency: tuple
    phase: tuple

    def __post_init__(self):
        n = len(self.offset)
        for name in ("offset", "amplitude", "frequency", "phase"):
            v = as_vector("SinusoidalTrajectory", name, getattr(self, name), size=n)
            object.__setattr__(self, name, tuple(float(a) for a in v))

    @property
    def size(self) -> int:
        return len(self.offset)

    def _arrays(self):
        return (np.asarray(self.offset), np.asarray(self.amplitude),
                np.asarray(self.frequency), np.asarray(self.phase))

    def evaluate(self, t):
        """Returns (y, ẏ, ÿ); for an array t of shape (N,) each has shape (N, size)."""
        c, a, w, p = self._arrays()
        tt = np.asarray(t, dtype=float)
        arg = np.multiply.outer(tt, w) + p
        s, co = np.sin(arg), np.cos(arg)
        return c + a * s, a * w * co, -a * w * w * s

    def value(self, t):
        return self.evaluate(t)[0]

    def derivative(self, t):
        return self.evaluate(t)[1]

    def second_derivative(self, t):
        return self.evaluate(t)[2]

    def state(self, t):
        """(x*, ẋ*) = ([y; ẏ], [ẏ; ÿ]) for the reduced form (5.72)."""
        y, yd, ydd = self.evaluate(t)
        return np.concatenate([y, yd], axis=-1), np.concatenate([yd, ydd], axis=-1)


def panda_sim_reference(a1: float = PI / 2, a2: float = -PI / 4, a4: float = -5 * PI / 6,
                        a6: float = PI / 2, a7: float = -PI / 4) -> SinusoidalTrajectory:
    """q*(t) of §5.5.2 (spec-ch5 §3.3)::

        q*(t) = [a1 + sin t, a2 + 0.1 cos t, 0.1 sin 2t, a4, 0, a6 + cos 2t, a7]

    with q̇*, q̈* exactly the derivatives the dissertation prints. cos is written as
    sin(· + π/2).
    """
    h = PI / 2
    return SinusoidalTrajectory(
        offset=(a1, a2, 0.0, a4, 0.0, a6, a7),
        amplitude=(1.0, 0.1, 0.1, 0.0, 0.0, 1.0, 0.0),
        frequency=(1.0, 1.0, 2.0, 0.0, 0.0, 2.0, 0.0),
        phase=(0.0, h, 0.0, 0.0, 0.0, h, 0.0))


def panda_hardware_reference(b1: float = PI / 2, b2: float = -PI / 4, q4_offset: float = -3 * PI / 4,
                             q5_frequency: float = 3 * PI) -> SinusoidalTrajectory:
    """q*(t) of the real-robot experiment §5.6 (spec-ch5 §3.4)::

        q*(t) = [b1, b2, 0, q4_offset + 0.3 sin(0.2πt), 0.2 sin(q5_frequency t),
                 π/2 + 0.2 sin(0.4πt), 0.2 sin(πt)]
    """
    return SinusoidalTrajectory(
        offset=(b1, b2, 0.0, q4_offset, 0.0, PI / 2, 0.0),
        amplitude=(0.0, 0.0, 0.0, 0.3, 0.2, 0.2, 0.2),
        frequency=(0.0, 0.0, 0.0, 0.2 * PI, q5_frequency, 0.4 * PI, PI),
        phase=(0.0,) * 7)


def panda_disturbance(scale: float = 1.0) -> SinusoidalTrajectory:
    """h(t) of §5.5.2 (spec-ch5 §3.3), times ``scale``::

        h(t) = [0.1 sin 5t, 0.05 + 0.05 cos 8t, 0.2, 0, 0.075 sin 2t, 0, 0.01 cos 10t]

    ("0.0lcos(l()t)" in the OCR read as 0.01 cos 10t.)
    """
    h = PI / 2
    s = float(scale)
    return SinusoidalTrajectory(
        offset=(0.0, 0.05 * s, 0.2 * s, 0.0, 0.0, 0.0, 0.0),
        amplitude=(0.1 * s, 0.05 * s, 0.0, 0.0, 0.075 * s, 0.0, 0.01 * s),
        frequency=(5.0, 8.0, 0.0, 0.0, 2.0, 0.0, 10.0),
        phase=(0.0, h, 0.0, 0.0, 0.0, 0.0, h))


def reference_limit_margin(traj: SinusoidalTrajectory, duration: float,
                           q_min=PANDA_Q_MIN, q_max=PANDA_Q_MAX) -> float:
    """The smallest distance [rad] of q*(t), t in [0, duration], to the Table C.1 limits
    (negative: the reference leaves the range). Sampled at 1 ms."""
    t = np.arange(0.0, duration + 1e-12, 1e-3)
    q = traj.value(t)
    return float(min(np.min(q - q_min), np.min(q_max - q)))


# ----------------------------------------------------------------------------- configs
@dataclasses.dataclass
class PandaSimReferenceConfig:
    """The constants of q*(t) in §5.5.2 (spec-ch5 §3.3); the OCR lost their fractions.

    Attributes:
        a1: q1* offset [rad]. Default π/2: OCR "%", π/2 or π/4 [UNSURE]; π/2 as in the spec's
            prototype and the review.
        a2: q2* offset [rad]. Default −π/4: OCR "-Z" [UNSURE]; −π/4 the likely reading.
        a4: q4* [rad]. Default −5π/6: OCR "-5m" [UNSURE]; −3π/4, −π/2 possible; −5π/6 is
            inside joint 4's range [−3.07, −0.07].
        a6: q6* offset [rad]. Default π/2: OCR "T4 cos(2t)" [UNSURE]; the literal π/4 makes
            q6* = π/4 + cos 2t dip to −0.215 < −0.0175 (joint-6 lower limit), π/2 keeps it in
            range (review-ch5 §1.2 item 2; a6 = π/4 passes A3 too).
        a7: q7* [rad]. Default −π/4: OCR "-%" [UNSURE].
    """

    a1: float = PI / 2
    a2: float = -PI / 4
    a4: float = -5 * PI / 6
    a6: float = PI / 2
    a7: float = -PI / 4

    def validate(self) -> None:
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if not (isinstance(v, (int, float)) and math.isfinite(v)):
                raise ConfigError(f"PandaSimReferenceConfig.{f.name}={v!r} must be a finite angle [rad]")

    def trajectory(self) -> SinusoidalTrajectory:
        return panda_sim_reference(self.a1, self.a2, self.a4, self.a6, self.a7)


@dataclasses.dataclass
class PandaHardwareReferenceConfig:
    """The constants of the real-robot q*(t) in §5.6 (spec-ch5 §3.4).

    Attributes:
        b1: q1* [rad]. Default π/2: OCR "5" (a fraction) [UNSURE]; 0 (the Franka ready pose)
            also possible.
        b2: q2* [rad]. Default −π/4: OCR "~F" [UNSURE].
        q4_offset: q4* offset [rad]. Default −3π/4: OCR "-3r" [UNSURE].
        q5_frequency: q5* angular frequency [rad/s]. Default 3π: OCR "3nt" [UNSURE]; gives
            a 17.8 rad/s² peak acceleration, above joint 5's 15 rad/s² limit; π/3 possible.
    """

    b1: float = PI / 2
    b2: float = -PI / 4
    q4_offset: float = -3 * PI / 4
    q5_frequency: float = 3 * PI

    def validate(self) -> None:
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if not (isinstance(v, (int, float)) and math.isfinite(v)):
                raise ConfigError(f"PandaHardwareReferenceConfig.{f.name}={v!r} must be finite")
        if self.q5_frequency < 0:
            raise ConfigError(f"PandaHardwareReferenceConfig.q5_frequency={self.q5_frequency!r} must be >= 0 rad/s")

    def trajectory(self) -> SinusoidalTrajectory:
        return panda_hardware_reference(self.b1, self.b2, self.q4_offset, self.q5_frequency)


@dataclasses.dataclass
class PandaDisturbanceConfig:
    """The matched disturbance h(t) of §5.5.2 and where it enters the plant.

    Attributes:
        injection: ``"acceleration"`` (default: (5.1) adds h to ẋ2, so τ_d = M(q) h) or
            ``"torque"`` (τ + h, what a real robot would see) [UNSURE, spec-ch5 §3.3].
        scale: multiplies h (1 = the dissertation's; 0 = no disturbance).
    """

    injection: str = "acceleration"
    scale: float = 1.0

    def validate(self) -> None:
        if self.injection not in _INJECTIONS:
            raise ConfigError(f"PandaDisturbanceConfig.injection={self.injection!r}; allowed: {_INJECTIONS}")
        if not (isinstance(self.scale, (int, float)) and math.isfinite(self.scale) and self.scale >= 0):
            raise ConfigError(f"PandaDisturbanceConfig.scale={self.scale!r} must be finite and >= 0")

    def trajectory(self) -> SinusoidalTrajectory:
        return panda_disturbance(self.scale)


# ----------------------------------------------------------------------------- Drake blocks
def add_trajectory_source(builder, traj: SinusoidalTrajectory, name: str):
    """Adds y(t) = c + A sin(ωt + φ) built from C++ primitives; returns (y, ẏ, ÿ) ports.

    ``Sine`` gives A sin(ωt + φ) and its two derivatives; a ``ConstantVectorSource`` and an
    ``Adder`` add the offset to y. All three outputs depend on time only.
    """
    from pydrake.systems.primitives import Adder, ConstantVectorSource, Sine

    c, a, w, p = traj._arrays()
    sine = builder.AddNamedSystem(f"{name}_sine", Sine(a, w, p))
    const = builder.AddNamedSystem(f"{name}_offset", ConstantVectorSource(c))
    add = builder.AddNamedSystem(f"{name}_sum", Adder(2, traj.size))
    builder.Connect(sine.get_output_port(0), add.get_input_port(0))
    builder.Connect(const.get_output_port(0), add.get_input_port(1))
    return add.get_output_port(0), sine.get_output_port(1), sine.get_output_port(2)


def add_reference_source(builder, traj: SinusoidalTrajectory, name: str = "reference"):
    """Adds the reference of the reduced form (5.72); returns the (x_ref, xdot_ref) ports,
    x_ref = [q*; q̇*] and xdot_ref = [q̇*; q̈*] (each of size 2 n)."""
    from pydrake.systems.primitives import Multiplexer

    y, yd, ydd = add_trajectory_source(builder, traj, name)
    n = traj.size
    xr = builder.AddNamedSystem(f"{name}_x", Multiplexer([n, n]))
    xdr = builder.AddNamedSystem(f"{name}_xdot", Multiplexer([n, n]))
    builder.Connect(y, xr.get_input_port(0))
    builder.Connect(yd, xr.get_input_port(1))
    builder.Connect(yd, xdr.get_input_port(0))
    builder.Connect(ydd, xdr.get_input_port(1))
    return xr.get_output_port(0), xdr.get_output_port(0)


# ----------------------------------------------------------------------------- metrics
def window_max_norm(t, y, start, stop=None, *, duration):
    """max_t ||y(t)|| over [start, stop] (stop None = to the end); None if the run
    (``duration`` s) ends before the window does (:func:`analysis.metrics.reported_in_window`)."""
    return M.reported_in_window(M.max_norm_in_window, t, y, start, stop, t_end=duration)


def window_rms_norm(t, y, start, stop=None, *, duration):
    """sqrt(mean ||y||²) over [start, stop]; None if not covered."""
    return M.reported_in_window(M.rms_norm_in_window, t, y, start, stop, t_end=duration)


def window_mean(t, y, start, stop=None, *, duration):
    """Mean of a scalar signal over [start, stop]; None if not covered."""
    return M.reported_in_window(M.mean_in_window, t, y, start, stop, t_end=duration)


def window_max_abs(t, y, start, stop=None, *, duration):
    """max |y_i| over [start, stop]; None if not covered."""
    return M.reported_in_window(M.max_abs_in_window, t, y, start, stop, t_end=duration)


row_norms = M.row_norms  # one definition, in analysis.metrics


# ----------------------------------------------------------------------------- closed loops
#: The controller signals logged at EVERY sample (through one C++ selector, so logging costs
#: no Python call per step); everything else is logged at the plot period.
FULL_RATE_SIGNALS = ("u", "sigma", "rho", "rho_hat", "phase", "t1")

INTEGRATORS = ("semi_explicit_euler", "runge_kutta2", "runge_kutta3", "explicit_euler")


@dataclasses.dataclass
class SimulationConfig:
    """How the continuous plant is integrated and how much is logged.

    Attributes:
        integrator: Drake integrator for the continuous MultibodyPlant. Default
            ``"semi_explicit_euler"``: the dissertation's PyBullet steps with fixed-step
            semi-implicit Euler [NOT REPORTED, spec-ch5 §3.3 "integrator"], and so does the
            review's check of A3.
        fixed_step: use the integrator in fixed-step mode (True: steps of exactly
            ``step``; the controller's samples are discrete events, so the input is constant
            over each step and no error control is needed).
        step: the integrator step [s]; 0 = the controller period (1e-4 in §5.5.2).
        log_period: period of the logs used for plots and the saved time series [s] (1e-3;
            the metrics use full-rate logs of :data:`FULL_RATE_SIGNALS` and of x).
        divergence_threshold: a run counts as diverged if ||q − q*|| exceeds this [rad]
            or the simulation stops on NaN/inf (π: no bounded closed loop gets there from
            q(0) = q*(0)) [our choice; the dissertation gives no criterion].
        replay_period: frame period of ``replay.html`` [s], rounded up to a whole number of
            controller periods (:func:`replay_frame_period`: frames between samples would
            split integrator steps and change the results, ~1e-7 rad in 0.5 s for 1/32 s at
            Ts = 1e-4 s). Default 0.04 s (25 frames/s; a 15-60 s run records 375-1500
            frames at negligible cost), a whole number of periods at both 1e-4 s and 1/800 s.
    """

    integrator: str = "semi_explicit_euler"
    fixed_step: bool = True
    step: float = 0.0
    log_period: float = 1e-3
    divergence_threshold: float = PI
    replay_period: float = 0.04

    def validate(self) -> None:
        w = "SimulationConfig"
        if self.integrator not in INTEGRATORS:
            raise ConfigError(f"{w}.integrator={self.integrator!r}; allowed: {INTEGRATORS}")
        for name, zero_ok in (("step", True), ("log_period", False), ("divergence_threshold", False),
                              ("replay_period", False)):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and (v >= 0 if zero_ok else v > 0)):
                raise ConfigError(f"{w}.{name}={v!r} must be finite and {'>= 0' if zero_ok else '> 0'}")


@dataclasses.dataclass
class LoopRun:
    """The outcome of one closed-loop simulation (arrays are time-major).

    Attributes:
        t: full-rate sample times of ``x`` (plant state at the controller samples).
        x: (N, 2 nq) plant state; ``q_ref``/``qd_ref`` the reference at ``t``.
        tc: times of the full-rate controller signals (the sample times t_k).
        sig: {name: (N, k) array} for :data:`FULL_RATE_SIGNALS`.
        t_log, log: the plot-rate controller ``signals`` (all of them) by name, at the sample
            times t_k; t_x_log, x_log: the plot-rate plant state.
        tau_applied: (N, nq) the plant's net actuation (after its effort clamp), or None.
        wall_time_s: wall time of ``Simulator.Initialize`` + ``AdvanceTo``.
        steps: controller samples simulated; failure: the error text if the run stopped.
        t_end: the simulated time reached.
    """

    t: np.ndarray
    x: np.ndarray
    q_ref: np.ndarray
    qd_ref: np.ndarray
    tc: np.ndarray
    sig: dict
    t_log: np.ndarray
    log: dict
    t_x_log: np.ndarray
    x_log: np.ndarray
    tau_applied: object
    wall_time_s: float
    steps: int
    failure: object
    t_end: float

    @property
    def q_err_norm(self) -> np.ndarray:
        n = self.q_ref.shape[1]
        return row_norms(self.x[:, :n] - self.q_ref)


@dataclasses.dataclass
class PandaLoop:
    """A built Panda + controller Diagram and the handles :func:`simulate_loop` needs."""

    diagram: object
    panda: object
    controller: object
    traj: SinusoidalTrajectory
    period: float
    loggers: dict
    replay: object = None  # ReplayHandles of add_loop_replay, or None


#: Initial viewpoint of the loops' replays (world frame, m): the arm is at the origin; this
#: looks at its workspace from the front right, slightly above (q1* swings it about z).
REPLAY_CAMERA_POSITION = (1.3, -1.0, 0.9)
REPLAY_CAMERA_TARGET = (0.0, 0.0, 0.4)


def replay_frame_period(replay_period: float, control_period: float) -> float:
    """``replay_period`` rounded up to a whole number (>= 1) of ``control_period`` (never a
    finer frame period than asked for).

    The recorder's publish events then fall on controller sample times, where the fixed-step
    integrator ends a step anyway; a period off that grid would make the simulator end a
    step at every frame and so change the trajectory.
    """
    Ts = check_positive("replay_frame_period", "control_period", control_period)
    P = check_positive("replay_frame_period", "replay_period", replay_period)
    return max(1, math.ceil(P / Ts - 1e-9)) * Ts


def add_loop_replay(builder, panda, control_period: float, replay_period: float):
    """Adds a Meshcat recorder (localhost server, recording only, no live updates) on the
    station's SceneGraph (illustration role: the Panda's visual geometry); returns its
    :class:`~dnnism_drake.analysis.replay.ReplayHandles`."""
    from dnnism_drake.analysis.replay import add_replay_recorder

    return add_replay_recorder(builder, panda.scene_graph,
                               publish_period=replay_frame_period(replay_period, control_period),
                               live=False, camera_position=REPLAY_CAMERA_POSITION,
                               camera_target=REPLAY_CAMERA_TARGET)


def save_loop_replay(loop: PandaLoop, path):
    """Writes the recording of ``loop``'s last simulation as a self-contained HTML file;
    returns the path (None if the loop was built without ``replay_period``). Call it after
    :func:`simulate_loop` (a run stopped early keeps the frames up to that time)."""
    from dnnism_drake.analysis.replay import save_replay

    if loop.replay is None:
        return None
    return save_replay(loop.replay, path)


def add_loop_loggers(builder, panda, controller, period: float, log_period: float, *,
                     log_applied: bool = False) -> dict:
    """Adds the full-rate (selected signals, x) and plot-rate (all signals, x) loggers."""
    from pydrake.systems.primitives import LogVectorOutput

    from dnnism_drake.control.dnn_ism import add_signal_selector

    sel = add_signal_selector(builder, controller, FULL_RATE_SIGNALS, name="full_rate_selector")
    loggers = {
        "sig_full": LogVectorOutput(sel.get_output_port(), builder, period),
        "x_full": LogVectorOutput(panda.state_output, builder, period),
        "sig": LogVectorOutput(controller.GetOutputPort("signals"), builder, log_period),
        "x": LogVectorOutput(panda.state_output, builder, log_period),
    }
    if log_applied:
        loggers["tau_applied"] = LogVectorOutput(panda.net_actuation_output, builder, period)
    for k, v in loggers.items():
        v.set_name(f"log_{k}")
    return loggers


def build_panda_dnn_ism(controller_config, panda_config, traj: SinusoidalTrajectory, *,
                        disturbance: SinusoidalTrajectory | None, injection: str = "acceleration",
                        log_period: float = 1e-3, log_applied: bool = False,
                        name: str = "dnn_ism", full_logs: bool = True,
                        replay_period: float | None = None) -> PandaLoop:
    """The closed loop of Fig. 5.1 on the Panda station: reference -> DnnIsmController -> plant.

    The station is built with ``disturbance="none"`` and h (if any) is injected by
    :func:`add_disturbance_injection`. The plant's initial state is set by
    :func:`simulate_loop` (q(0) = q*(0), q̇(0) = 0 unless told otherwise). With
    ``full_logs=False`` only x is logged, at ``log_period`` (for timing: use :func:`time_loop`).
    With ``replay_period`` [s] a Meshcat recorder is attached (:func:`add_loop_replay`).
    """
    from pydrake.systems.framework import DiagramBuilder

    from dnnism_drake.control.dnn_ism import add_dnn_ism_controller
    from dnnism_drake.plants.panda import add_panda

    panda_config = dataclasses.replace(panda_config, disturbance="none")
    builder = DiagramBuilder()
    panda = add_panda(builder, panda_config)
    ctrl = add_dnn_ism_controller(builder, controller_config, state_port=panda.state_output,
                                  input_port=panda.actuation_input, name=name)
    xr, xdr = add_reference_source(builder, traj)
    builder.Connect(xr, ctrl.GetInputPort("x_ref"))
    builder.Connect(xdr, ctrl.GetInputPort("xdot_ref"))
    if disturbance is not None:
        h, _, _ = add_trajectory_source(builder, disturbance, "h")
        add_disturbance_injection(builder, panda, h, injection)
    if full_logs:
        loggers = add_loop_loggers(builder, panda, ctrl, float(controller_config.period), log_period,
                                   log_applied=log_applied)
    else:
        from pydrake.systems.primitives import LogVectorOutput

        loggers = {"x": LogVectorOutput(panda.state_output, builder, log_period)}
    period = float(controller_config.period)
    replay = None if replay_period is None else add_loop_replay(builder, panda, period, replay_period)
    return PandaLoop(builder.Build(), panda, ctrl, traj, period, loggers, replay)


def simulate_loop(loop: PandaLoop, duration: float, sim: SimulationConfig, *, progress: bool = False,
                  desc: str = "simulating", q0=None, v0=None) -> LoopRun:
    """Simulates ``loop`` from q(0) = q*(0) (or ``q0``), q̇(0) = 0 (or ``v0``) for ``duration`` s.

    A SimulationError (NaN/inf) or an integrator failure ends the run early; the logs up to
    that time are kept and ``failure`` holds the message.
    """
    import time

    from dnnism_drake.errors import SimulationError
    from dnnism_drake.experiments import advance_with_progress

    simulator = make_simulator(loop, sim, q0=q0, v0=v0)
    ctx = simulator.get_mutable_context()
    failure = None
    t0 = time.perf_counter()
    try:
        simulator.Initialize()
        advance_with_progress(simulator, duration, progress=progress, desc=desc)
    except (SimulationError, RuntimeError) as err:
        failure = f"{type(err).__name__}: {err}"
    wall = time.perf_counter() - t0
    t_end = ctx.get_time()
    return _collect(loop, ctx, wall, failure, t_end)


def make_simulator(loop: PandaLoop, sim: SimulationConfig, *, q0=None, v0=None):
    """A Simulator of ``loop`` with the plant at q(0) = q*(0) (or ``q0``), q̇(0) = 0 (or ``v0``)
    and the integrator of ``sim`` (not yet initialized)."""
    from pydrake.systems.analysis import ResetIntegratorFromFlags, Simulator

    panda = loop.panda
    simulator = Simulator(loop.diagram)
    ctx = simulator.get_mutable_context()
    pc = panda.plant.GetMyMutableContextFromRoot(ctx)
    n = panda.nq
    panda.plant.SetPositions(pc, panda.model_instance,
                             loop.traj.value(0.0) if q0 is None else np.asarray(q0, float))
    panda.plant.SetVelocities(pc, panda.model_instance, np.zeros(n) if v0 is None else np.asarray(v0, float))
    step = sim.step if sim.step > 0 else loop.period
    ResetIntegratorFromFlags(simulator, sim.integrator, step)
    integ = simulator.get_mutable_integrator()
    if sim.fixed_step:
        integ.set_fixed_step_mode(True)
    integ.set_maximum_step_size(step)
    return simulator


def time_loop(loop: PandaLoop, duration: float, sim: SimulationConfig) -> tuple[float, np.ndarray]:
    """Wall time [s] of ``Initialize`` + ``AdvanceTo(duration)`` (no progress bar) and the
    final plant state; for benchmarks."""
    import time

    simulator = make_simulator(loop, sim)
    t0 = time.perf_counter()
    simulator.Initialize()
    simulator.AdvanceTo(duration)
    wall = time.perf_counter() - t0
    ctx = loop.panda.plant.GetMyContextFromRoot(simulator.get_context())
    return wall, loop.panda.plant.GetPositionsAndVelocities(ctx, loop.panda.model_instance)


def _collect(loop: PandaLoop, ctx, wall: float, failure, t_end: float) -> LoopRun:
    Ts = loop.period

    def get(name):
        log = loop.loggers[name].FindLog(ctx)
        return log.sample_times().copy(), log.data().T.copy()

    t, x = get("x_full")
    q_ref, qd_ref, _ = loop.traj.evaluate(t)
    txl, xl = get("x")
    tau = get("tau_applied")[1] if "tau_applied" in loop.loggers else None
    # a sink publishing at t_k reads the sample of t_{k-1} (publish before update): re-time
    ts, s = get("sig_full")
    tc, s = ts[1:] - Ts, s[1:]
    layout = getattr(getattr(loop.controller, "core", None), "layout", None)
    if layout is None:  # a controller without the DNN-ISM layout: only u is logged
        sig = {"u": s}
        tl, log = tc, {"u": s}
    else:
        from dnnism_drake.control.dnn_ism import split_selected_signals

        sig = split_selected_signals(s, loop.controller, FULL_RATE_SIGNALS)
        tl, sl = get("sig")
        tl, sl = tl[1:] - Ts, sl[1:]
        log = {name: sl[:, getattr(layout, name)] for name in layout.SIGNALS}
    steps = int(round(t_end / Ts)) + 1 if t_end > 0 else 0
    return LoopRun(t=t, x=x, q_ref=q_ref, qd_ref=qd_ref, tc=tc, sig=sig, t_log=tl, log=log,
                   t_x_log=txl, x_log=xl, tau_applied=tau, wall_time_s=wall, steps=steps,
                   failure=failure, t_end=t_end)


def make_control_plant(panda_config):
    """A stand-alone finalized MultibodyPlant of the Panda for a model-based controller
    (e.g. Drake's ``InverseDynamicsController``): the controller's INTERNAL model, built from
    ``panda_config`` (which may differ from the simulated plant's)."""
    from pydrake.multibody.plant import MultibodyPlant

    from dnnism_drake.plants.panda.station import add_panda_model

    plant = MultibodyPlant(0.0)
    add_panda_model(plant, dataclasses.replace(panda_config, disturbance="none", collision_geometry=False))
    plant.Finalize()
    return plant


def build_panda_idc(model_config, panda_config, traj: SinusoidalTrajectory, *, kp, kd, ki=0.0,
                    period: float, disturbance: SinusoidalTrajectory | None,
                    injection: str = "acceleration", log_period: float = 1e-3,
                    log_applied: bool = False, full_logs: bool = True,
                    replay_period: float | None = None) -> PandaLoop:
    """The Panda under Drake's C++ ``InverseDynamicsController`` (computed torque with the
    reference acceleration as feed-forward), sampled with a ``ZeroOrderHold`` of ``period``.

    The controller's internal plant is built from ``model_config``; the simulated plant from
    ``panda_config`` (they differ in a model-mismatch study). τ = M̂(q)(q̈* + Kp e_q + Kd e_q̇ +
    Ki ∫e_q) + Ĉ(q, q̇) q̇ with e = x* − x. ``replay_period``: as in :func:`build_panda_dnn_ism`.
    """
    from pydrake.systems.controllers import InverseDynamicsController
    from pydrake.systems.framework import DiagramBuilder
    from pydrake.systems.primitives import LogVectorOutput, ZeroOrderHold

    from dnnism_drake.plants.panda import add_panda

    panda_config = dataclasses.replace(panda_config, disturbance="none")
    builder = DiagramBuilder()
    panda = add_panda(builder, panda_config)
    n = panda.nq
    model = make_control_plant(model_config)
    idc = builder.AddNamedSystem("idc", InverseDynamicsController(
        model, np.full(n, float(kp)), np.full(n, float(ki)), np.full(n, float(kd)), True))
    idc._dnnism_model_plant = model  # keep the internal plant alive with the system
    zoh = builder.AddNamedSystem("idc_zoh", ZeroOrderHold(float(period), n))
    xr, xdr = add_reference_source(builder, traj)
    _, _, qdd = add_trajectory_source(builder, traj, "reference_acc")
    builder.Connect(panda.state_output, idc.get_input_port_estimated_state())
    builder.Connect(xr, idc.get_input_port_desired_state())
    builder.Connect(qdd, idc.get_input_port_desired_acceleration())
    builder.Connect(idc.get_output_port_control(), zoh.get_input_port())
    builder.Connect(zoh.get_output_port(), panda.actuation_input)
    del xdr
    if disturbance is not None:
        h, _, _ = add_trajectory_source(builder, disturbance, "h")
        add_disturbance_injection(builder, panda, h, injection)
    loggers = {"x": LogVectorOutput(panda.state_output, builder, log_period)}
    if full_logs:
        loggers["sig_full"] = LogVectorOutput(zoh.get_output_port(), builder, float(period))
        loggers["x_full"] = LogVectorOutput(panda.state_output, builder, float(period))
    if log_applied:
        loggers["tau_applied"] = LogVectorOutput(panda.net_actuation_output, builder, float(period))
    replay = None if replay_period is None else add_loop_replay(builder, panda, float(period), replay_period)
    return PandaLoop(builder.Build(), panda, idc, traj, float(period), loggers, replay)


def diverged(run: LoopRun, duration: float, sim: SimulationConfig) -> bool:
    """True if the run stopped early (NaN/inf) or ||q − q*|| left the divergence threshold."""
    if run.failure is not None or run.t_end < duration - 1e-9:
        return True
    e = run.q_err_norm
    return bool(e.size and (not np.all(np.isfinite(e)) or np.max(e) > sim.divergence_threshold))


def save_run(results, name: str, run: LoopRun, traj: SinusoidalTrajectory) -> None:
    """Plot-rate time series of one run (``{name}.npz``): the plant state and reference at
    ``t_x``, every controller signal at its sample times ``t``."""
    q_ref, qd_ref, _ = traj.evaluate(run.t_x_log)
    results.save_timeseries(name, t_x=run.t_x_log, x=run.x_log, q_ref=q_ref, qd_ref=qd_ref,
                            t=run.t_log, **run.log)
