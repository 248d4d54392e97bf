"""``panda-planar-constrained``: scheme A of Chapter 6, DNN-ISM with state-constraint avoidance on
the planar Franka Panda (§6.1.4, Fig. 6.2; spec-ch6 §6.A, §8.3).

Joints 2, 4, 6 move; joints 1, 3, 5, 7 are locked at 0 [ASSUMED] (``PandaConfig.planar``: the
three axes are parallel). The DNN-ISM controller
(:class:`~dnnism_drake.control.dnn_ism.DnnIsmController`, 2 x 16 tanh nets, Gamma_Phi = 10,
Gamma_Psi = 1, f1 = q̇ measured, C1 = C2 = I, rho = 0.5 + 1.5 ||u_n|| until t1, then the
adaptive gain (6.19) = (5.60) with ||C2δ|| = 1, varsigma = 0.002) takes its nominal u_n from
:class:`~dnnism_drake.control.constraints.ConstrainedNominal` (scheme A: the avoidance law
u_n,a = -B̂^+(f̂ + K_a (q - q_s)), the safe state x_s, the threshold d*, and the re-anchoring of
sigma at every change of delta_a). The box on q changes at 11 s and 16 s; h(t) of §6.A enters at
acceleration level (τ_d = M(q) h); 20 s at Ts = 1e-4 s. Diagram::

    q*(t) (Sine) ──x*, x*'──► controller ──u──► Panda (MbP, continuous, 3 DoF) ──x──► controller
             └──x*, x*'──► ConstrainedNominal ◄──x──┘        h(t) (Sine) ─► M(q) h ─► Panda
    controller.{f_hat_now, B_hat_now} ──► nominal;  nominal.{u_n, mode} ──► controller

Built with the library's public kit: :func:`~dnnism_drake.loops.build_dnn_ism_loop` (the Panda
handles, its disturbance injection, the nominal wired by ``connect_controller``),
:func:`~dnnism_drake.control.sources.add_reference_ports`,
:func:`~dnnism_drake.loops.log_sampled_output` (the nominal's signals re-timed to their sample
times), :func:`~dnnism_drake.loops.simulate_loop` (progress bar in simulated seconds) and
:func:`~dnnism_drake.loops.save_loop_replay`. (:func:`~dnnism_drake.loops.build_panda_dnn_ism`
cannot be used as is: it has no hook to add and wire an external nominal, and its default
q̇(0) = 0.)

metrics.json (issue 8), with the sets they are computed on (all on the full-rate grid t_k = k Ts):

* ``max_violation_rad``: max over t_k in [0, T] and the joints of max(0, q_lo - q, q - q_hi),
  x(t_k) against the box in force at t_k (half-open intervals [a, b), P24);
  ``max_violation_rad_per_joint`` the same per joint (joints 2, 4, 6).
* ``max_violation_rad_after_learning``: the same over t_k >= t1, where t1 is the supervisor's
  latch (phase 1 -> 2: the weights freeze and the gain adaptation (6.19) starts, Thm 6.2);
  null if the run never latches. ``max_violation_rad_after_2s`` is the same after 2 s (the
  window of the sigma figure), whatever t1 is.
* ``avoidance_windows``: the maximal runs [first, last] sample time with delta_a = 1, delta_a
  being the mode the nominal computed from x(t_k) (the controller applies it one sample
  later, see ConstrainedNominal's Notes); ``mode_switches`` the number of changes of delta_a,
  ``sigma_resets`` the controller's re-anchorings (equal unless a change falls on the last sample).
* ``max_norm_sigma_after_2s``: max ||sigma(t_k)|| over t_k >= 2 s; ``sigma_settle_time`` the
  first t_k after which ||sigma|| stays below ``sigma_band`` = 10 varsigma for the rest of the run
  (R2: "large only early"); ``max_norm_sigma_in_avoidance`` the max over the samples where the
  controller applies delta_a = 1.
* ``rms_q_err_admissible``: sqrt(mean ||q(t_k) - q*(t_k)||^2) over the set
  S = {t_k : q*(t_k) inside or on the box of t_k, and delta_a(t_k) = 0} (the last sample,
  t_k = T, has no nominal sample and is left out); it includes the
  recovery after each avoidance window (the non-critical joints coast during avoidance, P10).
  ``rms_q_err_before_avoidance`` restricts S to t_k before the first avoidance window, and
  ``max_q_err_admissible`` is the max over S.
* ``threshold_reading``: ``nominal.threshold_reading`` (``euclidean`` or ``squared``, P11).
* and ``t1``, ``d_star``, ``min_slack_rad``, ``q_err_end``, ``max_abs_tau``, ``rho_hat_end``,
  ``steps``, ``wall_time_s``, ``us_per_step``, ``failure``.

Figures: ``fig6_2_positions`` (q_i, q_i* and the time-varying bounds of each joint, avoidance
windows shaded) and ``fig6_2_signals`` (||sigma||, the torques u and u_n, delta_a);
``replay.html`` (25 frames/s; ``--set replay=false`` skips it).

Notes:
    * [UNSURE] c = π/2 in q*(t) (P13); d* = sqrt(0.05) in the units of d_c (P11); safe state
      reading A, x_s = x_c + 0.2 n̂ (P12); -0.045 for the OCR-lost sign of the 11-16 s bound.
    * [ASSUMED] q(0) = q*(0), q̇(0) = q̇*(0) = [0.5, 0, 0]; alpha1 = alpha2 = 1; rho_bar = 50;
      latch arming and dwell 0.05 s (spec §3.5); weights N(0, 0.1^2) with Psi_hat's output bias
      vec(I_3) (as ``panda_sim_config``). gamma_bar = 5, not the spec's 45: the project's Panda
      has the reflected rotor inertia (eig(M^-1) of the planar variant in [0.23, 4.4],
      ``plants.panda.report.planar_inverse_eigen_range``); 45 was for the link-only URDF.
    * Effort limits off (PyBullet's torque control does not clamp, as in panda-dnn-ism); the
      continuous plant does not enforce the URDF limits (P8), so violations are visible.
    * Integrator: fixed-step semi-implicit Euler at Ts (as the Panda experiments of Ch. 5).
    * The latch usually fires at t_arm (sigma stays below varsigma while the reference is
      tracked from x(0) = x*(0)), so the weights adapt only briefly: "after learning" is then
      nearly the whole run. The literal avoidance law has no damping (P10); the
      ``nominal.avoidance_damping`` / ``nominal.hysteresis`` options are off.
"""

import dataclasses
import math

import numpy as np

from dnnism_drake.analysis.metrics import row_norms, window_max_norm
from dnnism_drake.control.constraints_math import (ConstrainedNominalConfig, TimeVaryingBox,
                                                   planar_panda_constrained_config, violation, windows)
from dnnism_drake.control.dnn_ism_math import DnnIsmConfig, NetworkConfig, panda_sim_config
from dnnism_drake.control.gains_math import GainConfig, SupervisorConfig
from dnnism_drake.control.nominal_math import ExternalNominalConfig
from dnnism_drake.control.sliding_math import SlidingConfig
from dnnism_drake.control.sources_math import SinusoidalTrajectory
from dnnism_drake.errors import ConfigError, check_positive
from dnnism_drake.experiments import Experiment
from dnnism_drake.loops import SimulationConfig
from dnnism_drake.plants.panda.station import PandaConfig

INJECTIONS = ("acceleration", "torque")


def planar_panda_controller_config(**overrides) -> DnnIsmConfig:
    """The §6.1.4 DNN-ISM controller of the planar Panda (spec-ch6 §6.A), with field overrides.

    n = 6, m = 3, f1 = q̇, C1 = C2 = I, 2 x 16 tanh nets, Gamma_Phi = 10, Gamma_Psi = 1, external
    nominal (scheme A), sigma re-anchored at every mode change, rho = 0.5 + 1.5 ||u_n|| until t1
    then (6.19) with alpha1 = alpha2 = 1 [ASSUMED], gamma_bar = 5 (reflected inertia on),
    rho_bar = 50 [ASSUMED], varsigma = 0.002, latch arming/dwell 0.05 s [ASSUMED, spec §3.5].
    """
    cfg = panda_sim_config(
        num_states=6, num_inputs=3, nominal=ExternalNominalConfig(),
        phi=NetworkConfig(hidden=[16, 16], learning_rate=10.0),
        psi=NetworkConfig(hidden=[16, 16], learning_rate=1.0),
        sliding=SlidingConfig(reset_on_mode=True),
        gain=GainConfig(rho1=0.5, rho2=1.5, law="adaptive", a1=1.0, a2=1.0, gamma_hi=5.0,
                        rho1_bar=50.0, rho2_bar=50.0),
        supervisor=SupervisorConfig(varsigma=0.002, t_arm=0.05, t_dwell=0.05))
    return dataclasses.replace(cfg, **overrides)


def planar_reference(c: float = math.pi / 2) -> SinusoidalTrajectory:
    """q*(t) of §6.1.4: [0.25 sin 2t, -c + 0.75 cos t, c + 0.9 cos t] (c = π/2 [UNSURE], P13)."""
    h = math.pi / 2
    return SinusoidalTrajectory(offset=(0.0, -c, c), amplitude=(0.25, 0.75, 0.9), frequency=(2.0, 1.0, 1.0),
                                phase=(0.0, h, h))


def planar_disturbance(scale: float = 1.0) -> SinusoidalTrajectory:
    """h(t) of §6.1.4 times ``scale``: [0.05 + 0.05 cos 8t, 0.075 sin 2t, 0.01 cos 10t]."""
    h, s = math.pi / 2, float(scale)
    return SinusoidalTrajectory(offset=(0.05 * s, 0.0, 0.0), amplitude=(0.05 * s, 0.075 * s, 0.01 * s),
                                frequency=(8.0, 2.0, 10.0), phase=(h, 0.0, h))


def _panda_default() -> PandaConfig:
    return PandaConfig.planar(effort_limits=False, collision_geometry=False)


@dataclasses.dataclass
class PandaPlanarConstrainedConfig:
    """Config of ``panda-planar-constrained`` (§6.1.4; spec-ch6 §6.A).

    Attributes:
        duration: simulated time [s] (20 in §6.1.4).
        reference_c: the constant c of q*(t) [rad]; π/2 [UNSURE, P13: π/4 or 3π/4 would put the
            reference outside the box from t ≈ 0 or 2.8 s].
        disturbance_scale: factor on h(t) of §6.1.4 (1; 0 switches it off).
        injection: where h enters: ``"acceleration"`` (τ_d = M(q) h, the (6.1) form, default) or
            ``"torque"`` (τ_d = h, PyBullet practice) [UNSURE, P9].
        q0, v0: the initial joint positions / velocities of joints 2, 4, 6; empty = q*(0), q̇*(0)
            [ASSUMED, not reported].
        controller: the DNN-ISM controller (:func:`planar_panda_controller_config`).
        nominal: scheme A's nominal and mode logic
            (:func:`~dnnism_drake.control.constraints_math.planar_panda_constrained_config`: the
            box, d* = sqrt(0.05), offset 0.2, K_a = 10 I, K_q = K_qd = 5 I). Its
            ``threshold_reading`` (``euclidean``, default, or ``squared``) selects the reading of
            the garbled threshold (P11): ``--set nominal.threshold_reading=squared``.
        panda: the plant: the planar variant (joints 1, 3, 5, 7 locked at 0 [ASSUMED]), reflected
            inertia on, gravity off (compensated, (C.1)), effort limits off, no collision geometry,
            continuous (time_step 0: the URDF limits are not enforced, P8).
        simulation: integrator (fixed-step semi-implicit Euler at Ts), plot log period (1 ms),
            replay frame period.
        replay: write ``replay.html`` (a Meshcat replay of the run).
        plot_torque_limit: the |u| axis limit of the torque plot [N m] (spikes are in metrics.json).
    """

    duration: float = 20.0
    reference_c: float = math.pi / 2
    disturbance_scale: float = 1.0
    injection: str = "acceleration"
    q0: list[float] = dataclasses.field(default_factory=list)
    v0: list[float] = dataclasses.field(default_factory=list)
    controller: DnnIsmConfig = dataclasses.field(default_factory=planar_panda_controller_config)
    nominal: ConstrainedNominalConfig = dataclasses.field(default_factory=planar_panda_constrained_config)
    panda: PandaConfig = dataclasses.field(default_factory=_panda_default)
    simulation: SimulationConfig = dataclasses.field(default_factory=SimulationConfig)
    replay: bool = True
    plot_torque_limit: float = 30.0

    def validate(self) -> None:
        w = "PandaPlanarConstrainedConfig"
        check_positive(w, "duration", self.duration)
        if not (isinstance(self.reference_c, (int, float)) and math.isfinite(self.reference_c)):
            raise ConfigError(f"{w}.reference_c={self.reference_c!r} must be a finite number [rad]")
        check_positive(w, "disturbance_scale", self.disturbance_scale, allow_zero=True)
        if self.injection not in INJECTIONS:
            raise ConfigError(f"{w}.injection={self.injection!r}; allowed: {INJECTIONS}")
        for name in ("q0", "v0"):
            v = getattr(self, name)
            if len(v) not in (0, 3) or not all(isinstance(a, (int, float)) and math.isfinite(a) for a in v):
                raise ConfigError(f"{w}.{name}={v!r} must be empty (the reference at t = 0) or 3 finite numbers")
        c = self.controller
        if c.num_states != 6 or c.num_inputs != 3:
            raise ConfigError(f"{w}.controller: num_states={c.num_states!r}, num_inputs={c.num_inputs!r}; the planar "
                              "Panda needs 6 and 3")
        if not isinstance(c.nominal, ExternalNominalConfig):
            raise ConfigError(f"{w}.controller.nominal must be !ExternalNominalConfig {{}} (u_n comes from the "
                              "ConstrainedNominal)")
        if not c.sliding.reset_on_mode:
            raise ConfigError(f"{w}.controller.sliding.reset_on_mode={c.sliding.reset_on_mode!r}: scheme A re-anchors "
                              "sigma at every mode change (6.7); it must be true")
        c.validate()
        self.nominal.validate(f"{w}.nominal")
        if abs(self.nominal.period - c.period) > 1e-12 * c.period:
            raise ConfigError(f"{w}.nominal.period={self.nominal.period!r} must equal controller.period={c.period!r}")
        if self.nominal.box.size != 3:
            raise ConfigError(f"{w}.nominal.box has {self.nominal.box.size} bounds per row; the planar Panda has 3")
        self.panda.validate()
        if self.panda.nq != 3:
            raise ConfigError(f"{w}.panda.locked_joints={self.panda.locked_joints!r}: this experiment needs 3 free "
                              "joints (PandaConfig.planar: 1, 3, 5, 7 locked)")
        self.simulation.validate()
        check_positive(w, "plot_torque_limit", self.plot_torque_limit)

    def reference(self) -> SinusoidalTrajectory:
        return planar_reference(self.reference_c)

    def disturbance(self):
        return None if self.disturbance_scale == 0 else planar_disturbance(self.disturbance_scale)

    def initial_state(self) -> np.ndarray:
        y, yd, _ = self.reference().evaluate(0.0)
        q = np.asarray(self.q0, float) if len(self.q0) else np.asarray(y, float)
        v = np.asarray(self.v0, float) if len(self.v0) else np.asarray(yd, float)
        return np.concatenate([q, v])


def build(config: PandaPlanarConstrainedConfig, *, replay: bool | None = None):
    """The closed loop; returns (loop, nominal, nominal_log).

    ``loop`` is the :class:`~dnnism_drake.loops.Loop` of
    :func:`~dnnism_drake.loops.build_dnn_ism_loop` (``loop.plant`` the Panda handles),
    ``nominal`` the :class:`~dnnism_drake.control.constraints.ConstrainedNominal`, ``nominal_log``
    a :class:`~dnnism_drake.loops.ControllerLog` of its ``signals`` at every sample.
    """
    from pydrake.systems.framework import DiagramBuilder

    from dnnism_drake.control.constraints import ConstrainedNominal, connect_constrained_nominal
    from dnnism_drake.control.sources import add_reference_ports
    from dnnism_drake.loops import build_dnn_ism_loop, log_sampled_output
    from dnnism_drake.plants.panda import add_panda
    from dnnism_drake.plants.panda.disturbance import add_disturbance_injection

    config.validate()
    record = config.replay if replay is None else replay
    ref = config.reference()
    builder = DiagramBuilder()
    panda = add_panda(builder, dataclasses.replace(config.panda, disturbance="none"))
    Ts = float(config.controller.period)
    extras = {}

    def connect(b, ctrl):
        nom = b.AddNamedSystem("constrained_nominal", ConstrainedNominal(config.nominal, num_positions=panda.nq))
        ports = add_reference_ports(b, ref, name="nominal_reference")
        connect_constrained_nominal(b, nom, ctrl, state_port=panda.state_output, x_ref_port=ports["x_ref"],
                                    xdot_ref_port=ports["xdot_ref"])
        extras["nominal"] = nom
        extras["log"] = log_sampled_output(b, nom.GetOutputPort("signals"), Ts, columns=dict(nom.slices),
                                           name="log_nominal")

    def set_state(root_context, x0):
        pc = panda.plant.GetMyMutableContextFromRoot(root_context)
        panda.plant.SetPositions(pc, panda.model_instance, np.asarray(x0[:panda.nq], float))
        panda.plant.SetVelocities(pc, panda.model_instance, np.asarray(x0[panda.nq:], float))

    dist = config.disturbance()
    loop = build_dnn_ism_loop(
        panda, config.controller, ref, builder=builder, state_port=panda.state_output,
        input_port=panda.actuation_input, disturbance=dist,
        disturbance_port=(lambda b, h: add_disturbance_injection(b, panda, h, config.injection)),
        name="dnn_ism", log_period=config.simulation.log_period, x0=config.initial_state(), set_state=set_state,
        scene_graph=panda.scene_graph, replay_period=config.simulation.replay_period if record else None,
        connect_controller=connect)
    return loop, extras["nominal"], extras["log"]


def simulate(config: PandaPlanarConstrainedConfig, *, progress: bool = False, replay_path=None) -> dict:
    """Runs the loop; returns the sampled signals (numpy, time-major) and ``run`` (the LoopRun).

    Keys: ``t`` (full-rate x times), ``q``, ``qd``, ``q_ref``, ``tc`` and ``sigma``, ``u``,
    ``rho``, ``t1`` (controller, on their sample times), ``tn`` and ``mode``, ``d_c``, ``slack``,
    ``critical_index`` (nominal, on their sample times), ``t_log`` and ``u_n``, ``u_r``,
    ``reset_count`` (plot rate), ``wall_time_s``, ``steps``, ``failure``, ``t_end``.
    """
    from dnnism_drake.loops import collect_run, make_simulator, run_simulator, save_loop_replay

    loop, _, nlog = build(config, replay=replay_path is not None and config.replay)
    # simulate_loop, spelled out: its LoopRun does not return the nominal's log (the context is
    # local to it), so the same public steps are run here and the context is kept
    simulator = make_simulator(loop, config.simulation)
    ctx = simulator.get_mutable_context()
    wall, failure = run_simulator(simulator, config.duration, progress=progress, desc="panda-planar-constrained")
    rr = collect_run(loop, ctx, wall_time_s=wall, failure=failure)
    if replay_path is not None and config.replay:
        save_loop_replay(loop, replay_path)
    tn, ns = nlog.read(ctx)
    out = {"run": rr, "t": rr.t, "q": rr.x[:, :3], "qd": rr.x[:, 3:], "q_ref": rr.q_ref, "tc": rr.tc,
           "tn": tn, "t_log": rr.t_log, "wall_time_s": rr.wall_time_s, "steps": rr.steps,
           "failure": rr.failure, "t_end": rr.t_end}
    for k in ("sigma", "u", "rho", "t1", "rho_hat", "phase"):
        out[k] = rr.sig[k]
    for k in ("u_n", "u_r", "reset_count"):
        out[k] = rr.log[k]
    for k in ("mode", "d_c", "slack", "critical_index", "u_n"):
        out[f"nominal_{k}" if k == "u_n" else k] = ns[k]
    return out


#: ``sigma_settle_time`` is the time after which ||sigma|| stays below this many varsigma for the
#: rest of the run [our choice: the discrete chattering band of the Panda at Ts = 1e-4 s is well
#: above varsigma = 0.002 during transients (spec P3), and 10 varsigma = 0.02 separates the
#: practical sliding band from a loss of sliding].
SIGMA_BAND_FACTOR = 10.0


def _settle_time(t, s, band: float):
    """The first sample time after which ``s`` stays below ``band`` (t[0] if always; None if the
    last sample is above)."""
    above = np.flatnonzero(s >= band)
    if above.size == 0:
        return float(t[0]) if t.size else None
    k = int(above[-1]) + 1
    return float(t[k]) if k < t.size else None


def run_metrics(config: PandaPlanarConstrainedConfig, r: dict) -> dict:
    """The issue-8 figures of one run (module docstring); None where a window is not reached."""
    box = TimeVaryingBox(config.nominal.box)
    t, q, q_ref = r["t"], r["q"], r["q_ref"]
    Ts = float(config.controller.period)
    duration = float(r["t_end"])
    v = violation(t, q, box) if t.size else np.zeros((0, 3))
    vmax = v.max(axis=1) if t.size else np.zeros(0)
    t1v = float(r["t1"][-1, 0]) if r["tc"].size else -1.0
    t1 = t1v if t1v >= 0 else None
    # mode on the x grid (index k = round(t / Ts)); samples without a nominal sample count as mode 0
    k_x = np.rint(t / Ts).astype(int)
    mode_grid = np.ones(k_x.size)          # no nominal sample (the last x sample): not in S
    k_n = np.rint(r["tn"] / Ts).astype(int)
    ok = (k_n >= 0) & (k_n < k_x.size)
    mode_grid[k_n[ok]] = r["mode"][ok, 0]
    lo, hi = box.bounds_array(t) if t.size else (np.zeros((0, 3)), np.zeros((0, 3)))
    ref_inside = np.all((q_ref >= lo) & (q_ref <= hi), axis=1) if t.size else np.zeros(0, bool)
    S = ref_inside & (mode_grid < 0.5)
    e = row_norms(q - q_ref) if t.size else np.zeros(0)
    mode = r["mode"][:, 0]
    aw = windows(r["tn"], mode > 0.5)
    before = S & (t < aw[0][0]) if aw else S
    after_t1 = (t >= t1) if t1 is not None else None
    slack = np.minimum(q - lo, hi - q).min(axis=1) if t.size else np.zeros(0)
    sigma_n = row_norms(r["sigma"])
    band = SIGMA_BAND_FACTOR * float(config.controller.supervisor.varsigma)
    # delta_a as applied by the controller at t_k (the nominal's sample of t_{k-1})
    tc_mode = np.zeros(r["tc"].size)
    k_c = np.rint(r["tc"] / Ts).astype(int)
    pos = np.searchsorted(k_n, k_c - 1)
    hit = (pos < k_n.size) & (k_n[np.minimum(pos, k_n.size - 1)] == k_c - 1) if k_n.size else np.zeros(0, bool)
    tc_mode[hit] = r["mode"][pos[hit], 0]

    def rms(mask):
        return float(np.sqrt(np.mean(e[mask] ** 2))) if mask is not None and np.any(mask) else None

    steps = int(r["steps"])
    return {
        "max_violation_rad": float(vmax.max()) if vmax.size else None,
        "max_violation_rad_after_learning": float(vmax[after_t1].max()) if after_t1 is not None and after_t1.any()
        else None,
        "avoidance_windows": aw,
        "max_norm_sigma_after_2s": window_max_norm(r["tc"], r["sigma"], 2.0, duration=duration),
        "rms_q_err_admissible": rms(S),
        "threshold_reading": config.nominal.threshold_reading,
        "t1": t1,
        "max_violation_rad_after_2s": float(vmax[t >= 2.0].max()) if np.any(t >= 2.0) else None,
        "max_violation_rad_per_joint": v.max(axis=0).tolist() if t.size else None,
        "violation_windows": windows(t, vmax > 0),
        "mode_switches": int(np.count_nonzero(np.diff(mode) != 0)) if mode.size else 0,
        "sigma_resets": int(r["reset_count"][-1, 0]) if r["reset_count"].size else 0,
        "rms_q_err_before_avoidance": rms(before),
        "max_q_err_admissible": float(e[S].max()) if np.any(S) else None,
        "fraction_admissible_tracking": float(np.mean(S)) if S.size else None,
        "q_err_end": float(e[-1]) if e.size else None,
        "min_slack_rad": float(slack.min()) if slack.size else None,
        "max_norm_sigma": float(sigma_n.max()) if sigma_n.size else None,
        "sigma_band": band,
        "sigma_settle_time": _settle_time(r["tc"], sigma_n, band),
        "max_norm_sigma_in_avoidance": float(sigma_n[tc_mode > 0.5].max()) if np.any(tc_mode > 0.5) else None,
        "median_norm_sigma_after_2s": float(np.median(sigma_n[r["tc"] >= 2.0])) if np.any(r["tc"] >= 2.0) else None,
        "max_abs_tau": float(np.max(np.abs(r["u"]))) if r["u"].size else None,
        "rho_hat_end": r["rho_hat"][-1].tolist() if r["tc"].size else None,
        "phase_end": float(r["phase"][-1, 0]) if r["tc"].size else None,
        "d_star": float(config.nominal.d_star),
        "steps": steps,
        "wall_time_s": float(r["wall_time_s"]),
        "us_per_step": 1e6 * float(r["wall_time_s"]) / max(steps, 1),
        "t_end": duration,
        "failure": r["failure"],
    }


def plot_run(config: PandaPlanarConstrainedConfig, r: dict, results, metrics: dict | None = None) -> None:
    """Figures mirroring Fig. 6.2: joint positions with the bounds and the reference; ||sigma||,
    the torques and delta_a."""
    from dnnism_drake.analysis.plots import figure_grid, finish, label_axes, plot_series, shade_window

    box = TimeVaryingBox(config.nominal.box)
    step = max(1, int(round(config.simulation.log_period / config.controller.period)))
    t, q, qr = r["t"][::step], r["q"][::step], r["q_ref"][::step]
    lo, hi = box.bounds_array(t)
    aw = windows(r["tn"], r["mode"][:, 0] > 0.5)
    fig, ax = figure_grid(3, 1, row_height=1.9, title="Fig. 6.2: planar Panda, DNN-ISM with constraint avoidance "
                          f"({config.nominal.threshold_reading} d_c)")
    for i, (a, joint) in enumerate(zip(ax, (2, 4, 6))):
        a.plot(t, q[:, i], lw=1.0, color="C0", label=f"q{joint}")
        a.plot(t, qr[:, i], lw=0.8, ls="--", color="C1", label=f"q{joint}*")
        a.step(t, lo[:, i], where="post", lw=0.9, color="C2", label="bounds")
        a.step(t, hi[:, i], where="post", lw=0.9, color="C2")
        for w0, w1 in aw:
            shade_window(a, w0, w1, label="avoidance" if (w0, w1) == tuple(aw[0]) else None)
        label_axes(a, f"q{joint}", "rad", xlabel=i == 2)
    results.save_figure(finish(fig, ax, legend="first"), "fig6_2_positions")
    tl = r["t_log"]
    k_c = max(1, int(round(config.simulation.log_period / config.controller.period)))
    lim = float(config.plot_torque_limit)
    fig, ax = figure_grid(4, 1, row_height=1.8, title="Fig. 6.2: sliding variable, torques and mode")
    ax[0].semilogy(r["tc"][::k_c], np.maximum(row_norms(r["sigma"][::k_c]), 1e-9), lw=0.8, label="||σ||")
    ax[0].axhline(config.controller.supervisor.varsigma, color="0.3", ls="--", lw=0.8, label="ς")
    label_axes(ax[0], "||σ||", "-")
    plot_series(ax[1], r["tc"][::k_c], r["u"][::k_c], labels=["u2", "u4", "u6"])
    ax[1].set_ylim(-lim, lim)
    label_axes(ax[1], "u", "N m")
    plot_series(ax[2], tl, r["u_n"], labels=["u_n2", "u_n4", "u_n6"])
    ax[2].set_ylim(-lim, lim)
    label_axes(ax[2], "u_n", "N m")
    ax[3].step(r["tn"][::k_c], r["mode"][::k_c, 0], where="post", lw=0.9, label="δ_a")
    ax[3].set_ylim(-0.1, 1.1)
    label_axes(ax[3], "δ_a", "-", xlabel=True)
    for a in ax:
        for w0, w1 in aw:
            shade_window(a, w0, w1)
    results.save_figure(finish(fig, ax), "fig6_2_signals")


def run(config: PandaPlanarConstrainedConfig, results, progress: bool = True) -> dict:
    """Runs the experiment; writes timeseries.npz, the plots and replay.html; returns the metrics."""
    config.validate()
    r = simulate(config, progress=progress, replay_path=results.path("replay.html") if config.replay else None)
    metrics = run_metrics(config, r)
    step = max(1, int(round(config.simulation.log_period / config.controller.period)))
    box = TimeVaryingBox(config.nominal.box)
    t = r["t"][::step]
    lo, hi = box.bounds_array(t)
    results.save_timeseries("timeseries", t=t, q=r["q"][::step], qd=r["qd"][::step], q_ref=r["q_ref"][::step],
                            q_lo=lo, q_hi=hi, tc=r["tc"][::step], sigma=r["sigma"][::step], u=r["u"][::step],
                            rho=r["rho"][::step], tn=r["tn"][::step], mode=r["mode"][::step],
                            d_c=r["d_c"][::step], critical_index=r["critical_index"][::step],
                            t_log=r["t_log"], u_n=r["u_n"], u_r=r["u_r"])
    try:
        plot_run(config, r, results, metrics)
    except Exception as err:  # a plot must never hide the numbers
        metrics["plot_error"] = f"{type(err).__name__}: {err}"
    return metrics


def summarize(m: dict) -> list[dict]:
    """The end-of-run table: R1-R3 of spec-ch6 §7 beside the measured figures."""
    from dnnism_drake.experiments import summary_row

    aw = m.get("avoidance_windows") or []
    return [
        summary_row("max box violation after t1 [rad] (R1)", m.get("max_violation_rad_after_learning"), at_most=0.0),
        summary_row("max box violation, whole run [rad] (R3, reported)", m.get("max_violation_rad")),
        summary_row("t1 (latch) [s]", m.get("t1")),
        summary_row("avoidance windows", len(aw), "; ".join(f"[{a:.3f}, {b:.3f}]" for a, b in aw) or "none"),
        summary_row("max ||σ|| for t >= 2 s (R2)", m.get("max_norm_sigma_after_2s")),
        summary_row("||σ|| < 10 ς from t = ... [s] (R2)", m.get("sigma_settle_time")),
        summary_row("RMS ||q − q*|| where q* admissible, δ_a = 0 [rad]", m.get("rms_q_err_admissible")),
        summary_row("RMS ||q − q*|| before the first avoidance [rad]", m.get("rms_q_err_before_avoidance")),
    ]


EXPERIMENT = Experiment(
    name="panda-planar-constrained",
    summary="§6.1.4 / Fig. 6.2: DNN-ISM with time-varying box avoidance (scheme A) on the planar Panda, 20 s at 1e-4 s",
    config_type=PandaPlanarConstrainedConfig,
    run=run,
    summarize=summarize,
    seed_field="controller.seed",
)
