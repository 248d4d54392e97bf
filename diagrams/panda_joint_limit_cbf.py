"""``panda-joint-limit-cbf`` (beyond the dissertation): the 7-DoF Panda kept inside its Table C.1
joint limits by the library's generic CBF safety filter while the Chapter 5 reference is pushed
0.2 rad past the limits of joints 4 and 6 (issue 8, "generic CBF safety filter").

The plant, disturbance and rate are those of ``panda-dnn-ism`` (§5.5.2): the project's Panda
(Gaz et al. inertials, reflected rotor inertia on, gravity compensated, continuous plant,
fixed-step semi-implicit Euler at Ts = 1e-4 s), h(t) of §5.5.2 at acceleration level
(τ_d = M(q) h), 15 s by default (``--duration`` shortens it).

Composition (why the filter sits BETWEEN the nominal law and the ISM)::

    q*(t) ─► FeedbackLinearizingNominal (5.73) ─u_nom─► CbfSafetyFilter ─u_n─► DnnIsmController ─u─► Panda
               ▲ f2, B = M⁻¹ (controller.f_hat_now / B_hat_now)  ▲ x    (model="oracle")       │ x
    OracleDynamics(x) ─► controller.f_true / B_true        h(t) ─► M(q) h ─► applied generalized force

The controller is the DNN-ISM controller in ``model="oracle"`` (the model-based ISM S0: the
true f2(x), B(x) = M(q)⁻¹ of the simulated plant, no networks, no learning window) with an
external nominal (``ExternalNominalConfig``): its integral sliding mode makes the closed loop
follow the NOMINAL model q̈ = f2 + B u_n despite h (the switching term u_r rejects h; the
disturbance never enters the filter's model). The filter therefore acts on u_n, the input of
exactly that model: u_n = argmin ||u − u_nom||² s.t. 14 exponential CBF rows (relative degree 2,
``PositionLimitBarrier``: ḧ + 2r ḣ + r² h >= 0 with h = q_max,i − margin − q_i and
q_i − q_min,i − margin) and a torque box. Filtering the TOTAL torque u = u_n + u_r instead would
leave h unmodelled in the barrier rows and would fight the switching term (undoing the ISM).

* Barrier tightening ``barrier_margin`` (the role of ε_σ in (6.57)): the real x deviates from
  the nominal-model trajectory by the sliding band (||σ|| ≲ γ̄ρTs ≈ 1e-3 rad/s here) and by the
  sample-and-hold; the barriers sit this far inside the Table C.1 limits, the violation is
  measured against the limits themselves.
* Torque box (the box analogue of (6.56) with ρ2 = 0): |u_n,i| <= τ_max,i − ρ1, so that
  |u_i| <= |u_n,i| + ||u_r|| = |u_n,i| + ρ1 <= τ_max,i (Table C.1): the plant's effort clamp
  (left ON) never acts.
* Oracle gains [OUR CHOICE, no dissertation value]: a constant ρ = ρ1 = 2 (ρ2 = 0, no phase 2):
  ρ γ_lo > ||h|| needs ρ > 0.25 / 0.33 = 0.75 on this model (λ_max(M) = 3.01 kg m² along the
  reference, max ||h|| = 0.25 rad/s²); the nominal Kp = 100, Kd = 20 (ω_n = 10 rad/s, critically
  damped) instead of Ch. 5's 5/5, whose 0.7 s time constant would never settle between two
  excursions (one every π s).

The pushed reference (:func:`pushed_reference`): the §5.5.2 q*(t) with
q4*(t) = a4 + A4 cos 2t, A4 = a4 − q4_min + overshoot (joint 4 is constant in Ch. 5: it gets
joint 6's cos 2t swing, scaled so that its lower extreme is ``overshoot`` below q4_min =
−3.0718 rad; a4 = −5π/6 unchanged) and q6*(t) = a6' + cos 2t with a6' = q6_min − overshoot + 1
(the Ch. 5 offset a6 = π/2 shifted down; a6' = 0.7825, close to the literal OCR reading π/4).
Both reach q_min − 0.2 at t = π/2 + kπ and are outside their range ~20-25 % of the time
(joint 4 on t ∈ (1.17, 1.97) s mod π, joint 6 on (1.25, 1.89) s mod π); q(0) = q*(0) is inside.

metrics.json: ``max_violation_rad`` (max over every 1e-4 s sample and joint of the excursion
past the Table C.1 limits; 0 = none), ``rms_q_err_inside_limits`` (RMS of ||q − q*|| over the
set S below), ``filter_active_fraction`` (samples with u_n != u_nom), ``qp_solve_ms_median``
(wall time of the filter's solve per sample, the solver call only), ``qp_failures`` (samples that
used the fallback); extras: ``min_margin_rad`` (per joint min distance to the limits; negative =
violation), ``max_violation_tightened_rad`` (against the tightened barrier bounds),
``rms_q_err_inside_limits_per_joint``, ``inside_set_fraction``, ``max_abs_tau`` (per joint) and
``max_tau_ratio`` (max |τ_i| / τ_max,i), ``max_norm_sigma``, ``wall_time_s``, ``steps``.

The tracking set S [OUR DEFINITION]: the samples t_k where every q_i*(t_k) is inside its range
by at least ``inside_margin`` (0.05 rad) AND the filter has been inactive on [t_k − settle_time,
t_k] AND t_k >= settle_time (0.5 s = 5 time constants of the nominal's double pole at −10 rad/s:
the set measures tracking, not the recovery after a release or the start transient from
q̇(0) = 0 != q̇*(0), as in ``panda-dnn-ism``).

Files: ``timeseries.npz``, ``fig_joints_4_6.png`` (q4, q6 with the limits, the barrier bounds and
q*), ``fig_filter.png`` (activity, barrier values, solve time), ``fig_torques.png`` (u, u_nom,
u_n with ±τ_max), ``replay.html`` (Meshcat, 25 frames/s; ``--set replay=false`` skips it).
"""

import dataclasses
import math

import numpy as np

from dnnism_drake.control.cbf_math import FALLBACKS, SOLVER_PATHS, CbfFilterConfig, PositionLimitBarrier
from dnnism_drake.control.dnn_ism_math import DnnIsmConfig, panda_sim_config
from dnnism_drake.control.gains_math import GainConfig, SupervisorConfig
from dnnism_drake.control.nominal_math import ExternalNominalConfig, FeedbackLinearizingNominalConfig
from dnnism_drake.control.sources_math import SinusoidalTrajectory
from dnnism_drake.errors import ConfigError, check_positive
from dnnism_drake.experiments import Experiment
from dnnism_drake.loops import SimulationConfig
from dnnism_drake.plants.panda.parameters import Q_MAX, Q_MIN, TAU_MAX
from dnnism_drake.plants.panda.references import PandaDisturbanceConfig, PandaSimReferenceConfig
from dnnism_drake.plants.panda.station import PandaConfig

#: The joints (1-based) whose reference is pushed past the limits.
PUSHED_JOINTS = (4, 6)


def pushed_reference(base: PandaSimReferenceConfig, overshoot: float, time_offset: float = 0.0) -> SinusoidalTrajectory:
    """The §5.5.2 q*(t) of ``base`` with joints 4 and 6 pushed ``overshoot`` [rad] below q_min
    at their extremes (module docstring): q4* = a4 + (a4 − q4_min + overshoot) cos 2t,
    q6* = (q6_min − overshoot + 1) + cos 2t; evaluated at t + ``time_offset`` (every phase
    advanced by ω time_offset)."""
    tr = base.trajectory()
    off, amp, freq, ph = (list(v) for v in (tr.offset, tr.amplitude, tr.frequency, tr.phase))
    half = math.pi / 2
    a4 = off[3]
    off[3], amp[3], freq[3], ph[3] = a4, a4 - Q_MIN[3] + overshoot, 2.0, half
    off[5], amp[5], freq[5], ph[5] = Q_MIN[5] - overshoot + 1.0, 1.0, 2.0, half
    ph = [p + w * float(time_offset) for p, w in zip(ph, freq)]
    return SinusoidalTrajectory(offset=tuple(off), amplitude=tuple(amp), frequency=tuple(freq), phase=tuple(ph))


def joint_limit_barriers(rate: float, margin: float, q_min=Q_MIN, q_max=Q_MAX) -> list:
    """The 2 nq exponential CBFs of the position limits for x = [q; q̇] and the acceleration model
    q̈ = f2 + B u (``accel_row`` = joint): upper bound q_max − margin, lower q_min + margin."""
    n = len(q_min)
    out = []
    for i in range(n):
        out.append(PositionLimitBarrier(q_index=i, v_index=n + i, accel_row=i, bound=float(q_max[i]) - margin,
                                        side="upper", rate=rate))
        out.append(PositionLimitBarrier(q_index=i, v_index=n + i, accel_row=i, bound=float(q_min[i]) + margin,
                                        side="lower", rate=rate))
    return out


def _controller_default() -> DnnIsmConfig:
    return panda_sim_config(model="oracle", nominal=ExternalNominalConfig(),
                            gain=GainConfig(rho1=2.0, rho2=0.0, law="constant"),
                            supervisor=SupervisorConfig(enabled=False))


@dataclasses.dataclass
class PandaJointLimitCbfConfig:
    """Config of ``panda-joint-limit-cbf`` (module docstring).

    Attributes:
        duration: simulated time [s]; 15 s, as ``panda-dnn-ism`` (§5.5.2).
        overshoot: how far past q_min the pushed q4*, q6* go at their extremes [rad] (issue 8: 0.2).
        time_offset: the run follows q*(t + time_offset) [s]; 0 = the reference as designed
            (the tests use 1.0: the limits are crossed from t = 0.17 s instead of 1.17 s).
        reference: the §5.5.2 constants of q*(t) (the [UNSURE] a1..a7; a6 is replaced, see
            :func:`pushed_reference`).
        disturbance: h(t) of §5.5.2 and its injection (acceleration level, (5.1)).
        panda: the plant: as ``panda-dnn-ism`` (reflected inertia on, gravity compensated,
            continuous, no collision geometry) but with the Table C.1 effort clamp ON (the torque
            box keeps |u| below it, so it never acts; on a robot it is there).
        controller: the ISM in ``model="oracle"`` with ``ExternalNominalConfig`` (u_n from the
            filter); constant ρ = 2 (module docstring), supervisor off (no learning, no phase 2).
        nominal: the nominal law (5.73); Kp = 100, Kd = 20 [OUR CHOICE, module docstring].
        barrier_rate: r of the exponential CBF (double pole at −r) [1/s]; 10: braking starts
            about v/r (0.12 rad at 1.2 rad/s) before the limit and needs about r |v| <= 12 rad/s²,
            inside Table C.1's q̈_max of joints 4 and 6 (12.5, 20) [OUR CHOICE].
        barrier_margin: the barriers' tightening inside the limits [rad] (role of ε_σ, (6.57));
            5e-3 covers the sliding band ~1e-3 rad/s through the double pole (1/r) and the
            sample-and-hold with a margin [OUR CHOICE].
        torque_box: the filter's input set: True (default) the box |u_n,i| <= τ_max,i − ρ1
            (Table C.1, module docstring); False: no input set.
        filter_solver: ``CbfFilterConfig.solver``: ``"closed_form"`` (default: the exact dual
            active-set solution of the box + 14 barrier rows, :func:`solve_polytope_qp`, about ten
            times faster than a solver call) or ``"drake"`` (Clarabel through the persistent
            program, the general path; the same minimiser to solver tolerance).
        filter_fallback: ``CbfFilterConfig.fallback`` after an infeasible solve:
            ``"max_barrier_rate"`` (the input of the box that maximises the violated rows' rate).
            (Three fields rather than an embedded ``CbfFilterConfig``: the box is derived from
            Table C.1 and ρ1, so it cannot disagree with them; see :meth:`filter_config`.)
        inside_margin: the tracking set S needs every q_i* inside its range by this [rad].
        settle_time: ... and the filter inactive for this long [s] (5 time constants of the
            nominal, 1/ω_n = 0.1 s).
        simulation: integrator (semi-explicit Euler, fixed step = Ts), plot log period.
        replay: write ``replay.html`` (Meshcat).
        save_every: keep every n-th controller sample in timeseries.npz and the plots.
    """

    duration: float = 15.0
    overshoot: float = 0.2
    time_offset: float = 0.0
    reference: PandaSimReferenceConfig = dataclasses.field(default_factory=PandaSimReferenceConfig)
    disturbance: PandaDisturbanceConfig = dataclasses.field(default_factory=PandaDisturbanceConfig)
    panda: PandaConfig = dataclasses.field(
        default_factory=lambda: PandaConfig(effort_limits=True, collision_geometry=False))
    controller: DnnIsmConfig = dataclasses.field(default_factory=_controller_default)
    nominal: FeedbackLinearizingNominalConfig = dataclasses.field(
        default_factory=lambda: FeedbackLinearizingNominalConfig(kp=100.0, kd=20.0))
    barrier_rate: float = 10.0
    barrier_margin: float = 5e-3
    torque_box: bool = True
    filter_solver: str = "closed_form"
    filter_fallback: str = "max_barrier_rate"
    inside_margin: float = 0.05
    settle_time: float = 0.5
    simulation: SimulationConfig = dataclasses.field(default_factory=SimulationConfig)
    replay: bool = True
    save_every: int = 10

    def validate(self) -> None:
        w = "PandaJointLimitCbfConfig"
        check_positive(w, "duration", self.duration)
        check_positive(w, "overshoot", self.overshoot, allow_zero=True)
        check_positive(w, "time_offset", self.time_offset, allow_zero=True)
        check_positive(w, "barrier_rate", self.barrier_rate)
        check_positive(w, "barrier_margin", self.barrier_margin, allow_zero=True)
        check_positive(w, "inside_margin", self.inside_margin, allow_zero=True)
        check_positive(w, "settle_time", self.settle_time, allow_zero=True)
        self.reference.validate()
        self.disturbance.validate()
        self.simulation.validate()
        c = self.controller
        if c.num_states != 14 or c.num_inputs != 7:
            raise ConfigError(f"{w}.controller: num_states={c.num_states!r}, num_inputs={c.num_inputs!r}; "
                              "the Panda needs 14 and 7")
        if c.model != "oracle":
            raise ConfigError(f"{w}.controller.model={c.model!r} must be 'oracle' (the filter uses the model it is "
                              "given: the true f2, B; no learning window)")
        if not isinstance(c.nominal, ExternalNominalConfig):
            raise ConfigError(f"{w}.controller.nominal must be !ExternalNominalConfig {{}} (u_n comes from the filter)")
        c.validate(f"{w}.controller")
        self.nominal.validate(f"{w}.nominal")
        for name, allowed in (("filter_solver", SOLVER_PATHS), ("filter_fallback", FALLBACKS)):
            if getattr(self, name) not in allowed:
                raise ConfigError(f"{w}.{name}={getattr(self, name)!r}; allowed: {allowed}")
        if self.torque_box and np.any(TAU_MAX <= self.controller.gain.rho1):
            raise ConfigError(f"{w}.controller.gain.rho1={self.controller.gain.rho1!r} must be < min tau_max = "
                              f"{float(TAU_MAX.min())!r} (the torque box |u_n| <= tau_max - rho1 would be empty)")
        self.filter_config().validate(7, f"{w}.filter_config()")
        if self.panda.nq != 7:
            raise ConfigError(f"{w}.panda.locked_joints={self.panda.locked_joints!r}: this experiment needs all "
                              "7 joints")
        if 2 * self.barrier_margin >= float(np.min(Q_MAX - Q_MIN)):
            raise ConfigError(f"{w}.barrier_margin={self.barrier_margin!r} must be < half the smallest joint range")
        if int(self.save_every) != self.save_every or self.save_every < 1:
            raise ConfigError(f"{w}.save_every={self.save_every!r} must be an integer >= 1")

    def filter_config(self) -> CbfFilterConfig:
        """The filter's :class:`CbfFilterConfig`: box |u_n,i| <= τ_max,i − ρ1 (or none)."""
        if not self.torque_box:
            return CbfFilterConfig(input_set="none", fallback=self.filter_fallback, solver=self.filter_solver)
        hi = [float(t) - float(self.controller.gain.rho1) for t in TAU_MAX]
        return CbfFilterConfig(input_set="box", lower=[-v for v in hi], upper=hi, fallback=self.filter_fallback,
                               solver=self.filter_solver)

    def trajectory(self) -> SinusoidalTrajectory:
        """The pushed reference q*(t) (:func:`pushed_reference`)."""
        return pushed_reference(self.reference, self.overshoot, self.time_offset)


#: Filter outputs logged at every sample (direct feedthrough evaluated at t_k: the value the
#: controller's update at t_k reads, no re-timing needed).
FILTER_LOGS = ("u", "active", "status", "solve_time", "barrier")


def build(config: PandaJointLimitCbfConfig, *, replay: bool | None = None):
    """The closed loop (module docstring); returns (loop, parts) with parts = {panda, oracle,
    nominal, filter}."""
    from pydrake.systems.framework import DiagramBuilder

    from dnnism_drake.control.cbf import CbfSafetyFilter
    from dnnism_drake.control.nominal import FeedbackLinearizingNominal
    from dnnism_drake.control.sources import add_reference_ports
    from dnnism_drake.loops import build_dnn_ism_loop
    from dnnism_drake.plants.panda import add_panda
    from dnnism_drake.plants.panda.disturbance import add_disturbance_injection
    from dnnism_drake.plants.panda.station import add_oracle

    config.validate()
    traj = config.trajectory()
    Ts = float(config.controller.period)
    b = DiagramBuilder()
    panda = add_panda(b, dataclasses.replace(config.panda, disturbance="none"))
    nominal = b.AddNamedSystem("nominal", FeedbackLinearizingNominal(config.nominal, num_states=14, num_inputs=7,
                                                                     n_f=7, name="nominal"))
    filt = b.AddNamedSystem("cbf_filter", CbfSafetyFilter(
        joint_limit_barriers(config.barrier_rate, config.barrier_margin), config.filter_config(), num_states=14,
        num_inputs=7, num_model_rows=7, period=Ts, name="cbf_filter"))

    def connect(builder, ctrl):
        oracle = add_oracle(builder, panda, name="oracle")
        builder.Connect(oracle.GetOutputPort("f2"), ctrl.GetInputPort("f_true"))
        builder.Connect(oracle.GetOutputPort("B_vec"), ctrl.GetInputPort("B_true"))
        ports = add_reference_ports(builder, traj, name="nominal_reference")
        builder.Connect(panda.state_output, nominal.GetInputPort("x"))
        builder.Connect(ports["x_ref"], nominal.GetInputPort("x_ref"))
        builder.Connect(ports["xdot_ref"], nominal.GetInputPort("xdot_ref"))
        for dst in (nominal, filt):
            builder.Connect(ctrl.GetOutputPort("f_hat_now"), dst.GetInputPort("f_hat" if dst is nominal else "f"))
            builder.Connect(ctrl.GetOutputPort("B_hat_now"), dst.GetInputPort("B_hat" if dst is nominal else "B"))
        builder.Connect(panda.state_output, filt.GetInputPort("x"))
        builder.Connect(nominal.GetOutputPort("u_n"), filt.GetInputPort("u_nom"))
        builder.Connect(filt.GetOutputPort("u"), ctrl.GetInputPort("u_n"))
        connect.oracle = oracle

    def set_state(root_context, x0):
        pc = panda.plant.GetMyMutableContextFromRoot(root_context)
        panda.plant.SetPositions(pc, panda.model_instance, np.asarray(x0[:7], float))
        panda.plant.SetVelocities(pc, panda.model_instance, np.asarray(x0[7:], float))

    extra = {"u_nom": nominal.GetOutputPort("u_n")}
    extra.update({f"filter_{k}": filt.GetOutputPort(k) for k in FILTER_LOGS})
    x0 = np.concatenate([traj.value(0.0).reshape(-1), np.zeros(7)])
    record = config.replay if replay is None else replay
    loop = build_dnn_ism_loop(
        panda, config.controller, traj, builder=b, state_port=panda.state_output, input_port=panda.actuation_input,
        disturbance=config.disturbance.trajectory(),
        disturbance_port=lambda bb, h: add_disturbance_injection(bb, panda, h, config.disturbance.injection),
        name="controller", log_period=config.simulation.log_period, extra_logs=extra, x0=x0, set_state=set_state,
        scene_graph=panda.scene_graph, replay_period=config.simulation.replay_period if record else None,
        connect_controller=connect)
    return loop, {"panda": panda, "oracle": connect.oracle, "nominal": nominal, "filter": filt}


def simulate(config: PandaJointLimitCbfConfig, *, progress: bool = False, replay_path=None, x0=None) -> dict:
    """Runs the loop; returns the sampled signals as numpy arrays on the sample times t_k
    (``t``; x(t_k), q*(t_k), the controller's u, σ, ρ, the nominal u_nom and the filter's
    outputs at t_k, ``filter_u`` being the u_n the controller applies). ``x0``: the initial
    plant state (default q(0) = q*(0), q̇(0) = 0, as ``panda-dnn-ism``)."""
    from dnnism_drake.loops import collect_run, make_simulator, run_simulator, save_loop_replay

    loop, parts = build(config, replay=replay_path is not None and config.replay)
    simulator = make_simulator(loop, config.simulation, x0=x0)
    ctx = simulator.get_mutable_context()
    wall, failure = run_simulator(simulator, config.duration, progress=progress, desc="panda-joint-limit-cbf")
    run = collect_run(loop, ctx, wall_time_s=wall, failure=failure)
    if replay_path is not None and loop.replay is not None:
        save_loop_replay(loop, replay_path)
    # align everything on the controller samples t_k (x_full at t_k; the last x has no sample)
    tc = run.tc
    n = min(tc.size, run.t.size)
    out = {"t": tc[:n].copy(), "x": run.x[:n].copy(), "q_ref": run.q_ref[:n].copy(), "qd_ref": run.qd_ref[:n].copy(),
           "u": run.sig["u"][:n].copy(), "sigma": run.sig["sigma"][:n].copy(), "rho": run.sig["rho"][:n].copy()}
    for key in ("u_nom",) + tuple(f"filter_{k}" for k in FILTER_LOGS):
        log = loop.loggers[key].FindLog(ctx)
        out[key] = log.data().T[:n].copy()
    out["wall_time_s"] = wall
    out["failure"] = failure
    out["t_end"] = float(ctx.get_time())
    out["filter_failures"] = int(parts["filter"].GetOutputPort("failures").Eval(
        parts["filter"].GetMyContextFromRoot(ctx))[0])
    return out


def _inactive_for(active: np.ndarray, t: np.ndarray, settle: float) -> np.ndarray:
    """True at t_k if ``active`` was 0 at every sample of [t_k − settle, t_k]."""
    idx = np.flatnonzero(active)
    last = np.full(t.size, -np.inf)
    if idx.size:
        pos = np.searchsorted(idx, np.arange(t.size), side="right") - 1
        ok = pos >= 0
        last[ok] = t[idx[pos[ok]]]
    return (t - last) > settle + 1e-12


def inside_set(config: PandaJointLimitCbfConfig, r: dict) -> np.ndarray:
    """The tracking set S of the module docstring (a boolean mask over the samples)."""
    qr = r["q_ref"]
    m = config.inside_margin
    ref_inside = np.all((qr >= Q_MIN + m) & (qr <= Q_MAX - m), axis=1)
    after_start = r["t"] >= config.settle_time      # the start transient: q̇(0) = 0 != q̇*(0)
    return ref_inside & after_start & _inactive_for(r["filter_active"][:, 0] > 0.5, r["t"], config.settle_time)


def run_metrics(config: PandaJointLimitCbfConfig, r: dict) -> dict:
    """metrics.json of a run (module docstring)."""
    q = r["x"][:, :7]
    t = r["t"]
    steps = int(t.size)
    margin = np.minimum(Q_MAX - q, q - Q_MIN)                       # > 0 inside
    viol = np.maximum(-margin, 0.0)
    mb = config.barrier_margin
    viol_t = np.maximum(np.maximum(q - (Q_MAX - mb), (Q_MIN + mb) - q), 0.0)
    S = inside_set(config, r) if steps else np.zeros(0, bool)
    e = q - r["q_ref"]
    active = r["filter_active"][:, 0] > 0.5
    st = r["filter_solve_time"][:, 0] * 1e3
    u = r["u"]
    return {
        "max_violation_rad": float(viol.max()) if steps else None,
        "rms_q_err_inside_limits": float(np.sqrt(np.mean(np.sum(e[S] ** 2, axis=1)))) if S.any() else None,
        "filter_active_fraction": float(np.mean(active)) if steps else None,
        "qp_solve_ms_median": float(np.median(st)) if steps else None,
        "qp_failures": int(r["filter_failures"]),
        "qp_solve_ms_p99": float(np.percentile(st, 99)) if steps else None,
        "qp_solve_ms_median_active": float(np.median(st[active])) if active.any() else None,
        "fallback_samples": int(np.sum(r["filter_status"][:, 0] > 0.5)),
        "max_violation_tightened_rad": float(viol_t.max()) if steps else None,
        "min_margin_rad": margin.min(axis=0).tolist() if steps else None,
        "rms_q_err_inside_limits_per_joint": np.sqrt(np.mean(e[S] ** 2, axis=0)).tolist() if S.any() else None,
        "max_norm_q_err_inside_limits": float(np.max(np.linalg.norm(e[S], axis=1))) if S.any() else None,
        "inside_set_fraction": float(np.mean(S)) if steps else None,
        "reference_outside_fraction": float(np.mean(np.any((r["q_ref"] < Q_MIN) | (r["q_ref"] > Q_MAX), axis=1)))
        if steps else None,
        "max_abs_tau": np.abs(u).max(axis=0).tolist() if steps else None,
        "max_tau_ratio": float(np.max(np.abs(u) / TAU_MAX)) if steps else None,
        "max_abs_u_nom_ratio": float(np.max(np.abs(r["u_nom"]) / TAU_MAX)) if steps else None,
        "max_norm_sigma": float(np.max(np.linalg.norm(r["sigma"], axis=1))) if steps else None,
        "failure": r["failure"],
        "t_end": r["t_end"],
        "steps": steps,
        "wall_time_s": r["wall_time_s"],
        "us_per_step": 1e6 * r["wall_time_s"] / max(steps, 1),
    }


def plot_run(config: PandaJointLimitCbfConfig, r: dict, results) -> None:
    """fig_joints_4_6 (q4, q6, q*, limits, barrier bounds), fig_filter, fig_torques."""
    from dnnism_drake.analysis import plots as P

    k = int(config.save_every)
    t = r["t"][::k]
    ones = np.ones_like(t)
    mb = config.barrier_margin
    panels = []
    for j in PUSHED_JOINTS:
        i = j - 1
        panels.append({"name": f"q{j}", "unit": "rad", "series": [
            {"y": r["x"][::k, i], "label": f"q{j}"},
            {"y": r["q_ref"][::k, i], "label": f"q{j}*", "ls": "--"},
            {"y": Q_MIN[i] * ones, "label": "Table C.1 limit", "color": "k", "lw": 0.8},
            {"y": Q_MAX[i] * ones, "color": "k", "lw": 0.8},
            {"y": (Q_MIN[i] + mb) * ones, "label": "barrier bound", "color": "C3", "ls": ":"}]})
        lo, hi = Q_MIN[i] - 1.5 * config.overshoot, max(float(np.max(r["q_ref"][:, i])) + 0.1, Q_MIN[i] + 0.5)
        panels[-1]["ylim"] = (lo, min(hi, Q_MAX[i] + 0.1))
    e = np.linalg.norm(r["x"][:, :7] - r["q_ref"], axis=1)[::k]
    panels.append({"name": "||q − q*||", "unit": "rad", "series": [{"y": e, "label": "||q − q*||"}]})
    results.save_figure(P.time_series_grid(t, panels, title="Joint-limit CBF filter: joints 4 and 6 (q* pushed 0.2 rad "
                                                           "past q_min)"), "fig_joints_4_6")
    st = r["filter_solve_time"][:, 0] * 1e3
    blk = max(1, min(100, st.size))
    nb = st.size // blk
    tb = r["t"][:nb * blk:blk]
    h = r["filter_barrier"][::k]
    hp = [{"y": h[:, 2 * (j - 1) + 1], "label": f"h lower q{j}"} for j in PUSHED_JOINTS]
    fig = P.time_series_grid(t, [
        {"name": "filter active", "series": [{"y": r["filter_active"][::k, 0], "label": "active"},
                                             {"y": r["filter_status"][::k, 0], "label": "fallback", "ls": "--"}],
         "ylim": (-0.1, 1.1)},
        {"name": "barrier h", "unit": "rad", "series": hp, "ref": [0.0]},
        {"name": "solve time", "unit": "ms", "series": [
            {"t": tb, "y": np.median(st[:nb * blk].reshape(nb, blk), axis=1),
             "label": f"median per {blk} samples (target 0.1 ms)"}], "ref": [0.1]},
    ], title="CBF safety filter activity")
    results.save_figure(fig, "fig_filter")
    panels = []
    for j in PUSHED_JOINTS:
        i = j - 1
        panels.append({"name": f"τ{j}", "unit": "N m", "series": [
            {"y": r["u"][::k, i], "label": "u = u_n + u_r", "alpha": 0.6},
            {"y": r["u_nom"][::k, i], "label": "u_nom (5.73)", "ls": "--"},
            {"y": r["filter_u"][::k, i], "label": "u_n (filtered)"},
            {"y": TAU_MAX[i] * ones, "label": "±τ_max", "color": "k", "lw": 0.8},
            {"y": -TAU_MAX[i] * ones, "color": "k", "lw": 0.8}]})
    panels.append({"name": "max_i |u_i|/τ_max,i", "series": [
        {"y": np.max(np.abs(r["u"][::k]) / TAU_MAX, axis=1), "label": "u"}], "ref": [1.0]})
    results.save_figure(P.time_series_grid(t, panels, title="Torques (joints 4, 6; all joints' ratio to Table C.1)"),
                        "fig_torques")


def run(config: PandaJointLimitCbfConfig, results, progress: bool = True) -> dict:
    """Runs the experiment; writes timeseries.npz, the plots and replay.html; returns the metrics."""
    r = simulate(config, progress=progress, replay_path=results.path("replay.html") if config.replay else None)
    k = int(config.save_every)
    results.save_timeseries("timeseries", **{key: v[::k] for key, v in r.items() if isinstance(v, np.ndarray)})
    m = run_metrics(config, r)
    try:
        plot_run(config, r, results)
    except Exception as err:  # a plot must never hide the numbers
        m["plot_error"] = f"{type(err).__name__}: {err}"
    return m


def summarize(m: dict) -> list[dict]:
    """End-of-run table: the issue-8 targets of the joint-limit filter."""
    from dnnism_drake.experiments import summary_row

    return [
        summary_row("max violation of the Table C.1 limits [rad]", m.get("max_violation_rad"), "0 at every sample",
                    passed=None if m.get("max_violation_rad") is None else m["max_violation_rad"] == 0.0),
        summary_row("RMS ||q − q*|| on S (q* inside by 0.05 rad, filter off 0.5 s) [rad]",
                    m.get("rms_q_err_inside_limits")),
        summary_row("filter active fraction", m.get("filter_active_fraction")),
        summary_row("QP solve median [ms]", m.get("qp_solve_ms_median"), at_most=0.1),
        summary_row("QP failures (fallback samples)", m.get("qp_failures"), at_most=0),
        summary_row("max |τ_i| / τ_max,i", m.get("max_tau_ratio"), at_most=1.0),
    ]


EXPERIMENT = Experiment(
    name="panda-joint-limit-cbf",
    summary="beyond Ch. 6: the 7-DoF Panda under the ISM (oracle model) with the generic CBF safety filter on u_n, "
            "q* pushed 0.2 rad past the joint-4/6 limits, 15 s at 1e-4 s",
    config_type=PandaJointLimitCbfConfig,
    run=run,
    summarize=summarize,
    seed_field="controller.seed",
)
