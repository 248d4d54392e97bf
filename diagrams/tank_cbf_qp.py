"""``tank-cbf-qp``: scheme C of Chapter 6, the barrier-Lyapunov DNN-ISM with the modified
CLF/CBF-QP on the double tank (§6.3.4, Figs. 6.8-6.10; spec-ch6 §5, §6.C, §8.5, P17).

The plant (6.59) (:class:`~dnnism_drake.plants.double_tank.DoubleTankPlant`, x(0) = [0.375,
0.375] [ASSUMED]) with h = [0.025 sin 6πt, 0.015 cos 8πt]; the DNN-ISM controller
(:class:`~dnnism_drake.control.dnn_ism.DnnIsmController`) of the class without an x1 part
(``sliding.f1 = "none"``, n = m = 2, (6.39)-(6.42)), the barrier-Lyapunov error
(``error.kind = "blf"``, eps_sigma = 0.05 [UNSURE], (6.52)-(6.55)), 2 x 8 tanh nets with
Gamma = 10, weights adapting the whole run (no latch, spec §8.5), rho = 0.05 + 0.05 ||u_qp||
(Thm 6.3) and the external nominal u_n = u_qp of
:class:`~dnnism_drake.control.cbf.ClfCbfQp` (6.56)-(6.58) over the DNN model (R = 100 I,
l = 100, V = ||x - x*||^2, th^ = 0.275^4 - sum (x_i - 0.375)^4, ||u_qp|| <= 0.45/1.05); the
reference x* = [0.8, 0.4] on [0, 0.25), [0.4, 0] on [0.25, 0.6), [0.185, 0.185] after
(the first entry of the last one is unreadable [ASSUMED 0.185], spec §6.C); 1.5 s at
5e-4 s.

Both xi readings of P17(c) run in one experiment (two closed loops, same seed):

* ``qp`` (unsuffixed metrics keys): the ALTERNATIVE reading, xi(V) = 100 V, alpha(th^) = 9 th^
  (``tank_clf_cbf_qp_config("alternative")``), the documented variant under which R6 (the
  three phases of Fig. 6.9) reproduces;
* ``qp_literal`` (keys with the suffix ``_xi_literal``): the LITERAL reading xi(V) = 0.01 V,
  alpha(th^) = th^ (``tank_clf_cbf_qp_config("literal")``), which leaves the tanks short of
  ∂X^_a (spec §7 "My sanity simulations ... C", P17(c)).

Which is which: issue 8 names the literal keys with the suffix, so the unsuffixed keys are
those of the alternative reading (the one that reproduces Fig. 6.9); spec P17(c) keeps the
literal value as the default *configuration*, which it stays in the library preset
(``tank_clf_cbf_qp_config()`` is literal); here both run and both are reported.

Diagram (per reading), built with :func:`dnnism_drake.loops.build_dnn_ism_loop`::

    PiecewiseConstant x* ──► controller.x_ref, qp.x_ref       Sinusoid h ──► plant.h
    plant.x ──► controller.x, qp.x                             controller.u ──► plant.u
    controller.{f_hat_now, B_hat_now} ──► qp.{f_hat, B_hat}    qp.u_qp ──► controller.u_n
    (connect_external_nominal(..., nominal_output="u_qp");
     f_hat_now/B_hat_now do not depend on u_n: no algebraic loop)

Metrics (issue 8): ``max_norm_u``, ``max_norm_u_qp``, ``max_norm_sigma``, ``eps_sigma``,
``min_barrier`` (min over the samples of th^(x(t_k)), the robust barrier), ``x_end_phase1``
(x at the last sample before 0.25 s), ``x2_end_phase2`` (x2 at the last sample before
0.6 s), ``x_end_phase3`` (x at the last sample, 1.5 s - Ts), ``qp_solve_ms_median`` (the
configured solver path, closed form by default); each again with the suffix
``_xi_literal``. Extras: ``min_barrier_X_a`` (the smooth set th, radius 0.325),
``max_box_violation`` (X_a = [0.05, 0.7]^2), ``qp_failures`` (fallback samples),
``blf_violations``, ``qp_solve_ms_p99``, ``steps``, ``wall_time_s``, the phase-1 distance to
∂X^_a, and the P17(c) flag ``phase1_reaches_boundary``. Plots ``fig6_8``, ``fig6_9``,
``fig6_10`` (and the same with ``_xi_literal``); time series ``timeseries[_xi_literal].npz``.

Notes:
    * [UNSURE] eps_sigma = 0.05 (not printed; inferred from the radius drop 0.325 -> 0.275,
      (6.57)); p = 4 (illegible exponents); alpha = th^ vs 9 th^; the BLF form (log-BLF) and
      its factor (library default 2, from the proof B.5; the printed laws show 1).
    * [ASSUMED] x(0) = [0.375, 0.375]; the third reference [0.185, 0.185]; Psi_hat output
      bias b0 = 45.54, the centre of [gamma, gamma_bar] = [32.26, 58.82], chosen AFTER the
      spec's suggested 32 (§8.6; just outside that interval) failed; measured: b0 = 32, 33, 52 or 58.8 let sigma reach eps_sigma after
      the step of x* at 0.25 s (then the discrete BLF gain kappa_beta explodes, P18), b0 = 38
      and 45.54 keep ||sigma|| < eps_sigma for every seed tried); tanh; the QP at every
      sample with the barrier at x (literal (6.58c)).
    * The plant is integrated by fixed-step RK2 at the sample period; h enters x' unscaled.
"""

# no `from __future__ import annotations`: pydrake.common.yaml needs the real field types
import dataclasses
import math
import time

import numpy as np

from dnnism_drake.control.cbf_math import ClfCbfQpConfig, tank_clf_cbf_qp_config
from dnnism_drake.control.dnn_ism_math import DnnIsmConfig, tank_config
from dnnism_drake.control.nominal_math import ExternalNominalConfig
from dnnism_drake.errors import ConfigError, as_vector, check_positive
from dnnism_drake.experiments import Experiment, summary_row
from dnnism_drake.loops import SimulationConfig
from dnnism_drake.plants.double_tank import DoubleTankConfig

#: The metrics keys of issue 8 (each also with SUFFIX_LITERAL).
KEYS = ("max_norm_u", "max_norm_u_qp", "max_norm_sigma", "eps_sigma", "min_barrier", "x_end_phase1",
        "x2_end_phase2", "x_end_phase3", "qp_solve_ms_median")
#: Suffix of the metrics (and files) of the literal xi reading.
SUFFIX_LITERAL = "_xi_literal"
#: The controller signals logged at every sample.
_SIGNALS = ("u", "sigma", "u_n", "rho", "blf_violations")
#: The QP outputs logged at every sample (raw: a publish at t_k reads the solve of t_k).
_QP_PORTS = ("u_qp", "status", "slack", "barrier", "V", "solve_time", "failures")


@dataclasses.dataclass
class TankCbfQpConfig:
    """Config of ``tank-cbf-qp`` (§6.3.4; spec-ch6 §6.C).

    Attributes:
        duration: simulated time [s] (1.5 in §6.3.4).
        reference_times, reference_values: the piecewise-constant x* (0 / 0.25 / 0.6 s;
            [0.8, 0.4] and [0.4, 0] outside X_a, then [0.185, 0.185]: the first entry is
            unreadable [ASSUMED 0.185, the spec's choice], half-open intervals (P24)).
        h_amplitude, h_frequency, h_phase: h_i = A_i sin(w_i t + phi_i): 0.025 sin 6πt,
            0.015 cos 8πt (OCR "67t" / "87t" read as 6πt / 8πt, spec §6.C).
        box_lo, box_hi: the admissible box X_a = [0.05, 0.7]^2 (plots and the box metric).
        barrier_radius_X_a: radius of the smooth inner set th(x) >= 0 of X_a (0.325, (6.45));
            the QP uses the robust one, ``qp.barrier.radius`` = 0.325 - eps_sigma (6.57).
        plant: the tank (x(0) = [0.375, 0.375] [ASSUMED]).
        controller: the DNN-ISM (:func:`~dnnism_drake.control.dnn_ism_math.tank_config`).
        qp: the CLF/CBF-QP of the unsuffixed metrics: the ALTERNATIVE reading of P17(c),
            xi(V) = 100 V, alpha = 9 th^ (``tank_clf_cbf_qp_config("alternative")``).
        qp_literal: the QP of the ``_xi_literal`` metrics: xi(V) = 0.01 V, alpha = th^
            (``tank_clf_cbf_qp_config("literal")``).
        run_literal: also run ``qp_literal`` (default True: P17(c) asks for both readings).
        simulation: the integrator (fixed-step RK2 at the sample period) and plot log period.
        boundary_tol: the phase-1 state counts as "at ∂X^_a" if th^(x) <= boundary_tol *
            0.275^4 (0.05: within ~1 mm of the squircle) [our choice, for the P17 flag only].
        save_every: keep every n-th sample in the time series files.
    """

    duration: float = 1.5
    reference_times: list[float] = dataclasses.field(default_factory=lambda: [0.0, 0.25, 0.6])
    reference_values: list[list[float]] = dataclasses.field(
        default_factory=lambda: [[0.8, 0.4], [0.4, 0.0], [0.185, 0.185]])
    h_amplitude: list[float] = dataclasses.field(default_factory=lambda: [0.025, 0.015])
    h_frequency: list[float] = dataclasses.field(default_factory=lambda: [6.0 * math.pi, 8.0 * math.pi])
    h_phase: list[float] = dataclasses.field(default_factory=lambda: [0.0, 0.5 * math.pi])
    box_lo: list[float] = dataclasses.field(default_factory=lambda: [0.05, 0.05])
    box_hi: list[float] = dataclasses.field(default_factory=lambda: [0.7, 0.7])
    barrier_radius_X_a: float = 0.325
    plant: DoubleTankConfig = dataclasses.field(default_factory=DoubleTankConfig)
    controller: DnnIsmConfig = dataclasses.field(default_factory=tank_config)
    qp: ClfCbfQpConfig = dataclasses.field(default_factory=lambda: tank_clf_cbf_qp_config("alternative"))
    qp_literal: ClfCbfQpConfig = dataclasses.field(default_factory=lambda: tank_clf_cbf_qp_config("literal"))
    run_literal: bool = True
    simulation: SimulationConfig = dataclasses.field(
        default_factory=lambda: SimulationConfig(integrator="runge_kutta2", log_period=5e-3))
    boundary_tol: float = 0.05
    save_every: int = 10

    def validate(self) -> None:
        where = "TankCbfQpConfig"
        from dnnism_drake.control.sources import piecewise_constant_values

        for i, v in enumerate(self.reference_values):  # first: the error names this config's field
            as_vector(where, f"reference_values[{i}]", v, size=2)
        piecewise_constant_values(self.reference_times, self.reference_values)
        check_positive(where, "duration", self.duration)
        for name in ("h_amplitude", "h_frequency", "h_phase", "box_lo", "box_hi"):
            as_vector(where, name, getattr(self, name), size=2)
        if not np.all(np.asarray(self.box_lo) < np.asarray(self.box_hi)):
            raise ConfigError(f"{where}: the box box_lo={self.box_lo!r} < box_hi={self.box_hi!r} is empty")
        check_positive(where, "barrier_radius_X_a", self.barrier_radius_X_a)
        c = self.controller
        if not isinstance(c.nominal, ExternalNominalConfig):
            raise ConfigError(f"{where}.controller.nominal must be !ExternalNominalConfig {{}} (u_n = u_qp comes "
                              "from the QP)")
        if c.num_states != 2 or c.num_inputs != 2 or c.sliding.f1 != "none":
            raise ConfigError(f"{where}.controller: num_states={c.num_states!r}, num_inputs={c.num_inputs!r}, "
                              f"sliding.f1={c.sliding.f1!r}; the tank needs 2, 2 and 'none' (n = m, (6.39))")
        for name in ("qp", "qp_literal"):
            q = getattr(self, name)
            q.validate(f"{where}.{name}")
            if len(q.barrier.center) != 2:
                raise ConfigError(f"{where}.{name}.barrier.center={q.barrier.center!r} must have 2 entries")
            # Thm 6.3 / (6.56): the QP's input ball is tightened with the controller's rho
            for g in ("rho1", "rho2"):
                if abs(getattr(q, g) - getattr(c.gain, g)) > 1e-12:
                    raise ConfigError(f"{where}.{name}.{g}={getattr(q, g)!r} must equal controller.gain.{g}="
                                      f"{getattr(c.gain, g)!r} (U~ of (6.56) is tightened by the switching gain)")
        self.simulation.validate()
        if self.simulation.step > c.period * (1 + 1e-12):
            raise ConfigError(f"{where}.simulation.step={self.simulation.step!r} must be <= controller.period="
                              f"{c.period!r} (0 = the period)")
        check_positive(where, "boundary_tol", self.boundary_tol)
        if int(self.save_every) != self.save_every or self.save_every < 1:
            raise ConfigError(f"{where}.save_every={self.save_every!r} must be an integer >= 1")


def _reference(config: TankCbfQpConfig):
    from dnnism_drake.control.sources import PiecewiseConstant

    return PiecewiseConstant(config.reference_times, config.reference_values)


def _disturbance(config: TankCbfQpConfig):
    from dnnism_drake.control.sources import SinusoidalTrajectory

    return SinusoidalTrajectory(offset=(0.0, 0.0), amplitude=tuple(config.h_amplitude),
                                frequency=tuple(config.h_frequency), phase=tuple(config.h_phase))


def build(config: TankCbfQpConfig, qp_config: ClfCbfQpConfig | None = None):
    """The closed loop of one xi reading (default ``config.qp``); returns (loop, qp).

    ``loop`` is the :class:`~dnnism_drake.loops.Loop` of :func:`~dnnism_drake.loops.build_dnn_ism_loop`;
    its ``loggers`` also hold the QP outputs (``qp_<port>``, logged at every sample).
    """
    from pydrake.systems.framework import DiagramBuilder

    from dnnism_drake.control.cbf import ClfCbfQp
    from dnnism_drake.control.dnn_ism import connect_external_nominal
    from dnnism_drake.control.sources import add_reference_ports
    from dnnism_drake.loops import build_dnn_ism_loop
    from dnnism_drake.plants.double_tank import DoubleTankPlant

    qp_config = config.qp if qp_config is None else qp_config
    Ts = float(config.controller.period)
    reference = _reference(config)
    b = DiagramBuilder()
    plant = b.AddNamedSystem("plant", DoubleTankPlant(config.plant))
    qp = b.AddNamedSystem("qp", ClfCbfQp(qp_config, num_states=2, period=Ts, name="qp"))

    def connect(builder, ctrl):
        # the QP's own copy of x* (a C++ source; build_dnn_ism_loop keeps its reference ports inside)
        ref = add_reference_ports(builder, reference, name="qp_reference", order=1)
        connect_external_nominal(builder, qp, ctrl, state_port=plant.GetOutputPort("x"), x_ref_port=ref["x_ref"],
                                 nominal_output="u_qp",
                                 from_controller=[("sigma", "sigma")] if qp.config.barrier_at == "z_hat" else ())

    loop = build_dnn_ism_loop(
        plant, config.controller, reference, builder=b, state_port=plant.GetOutputPort("x"),
        input_port=plant.GetInputPort("u"), disturbance=_disturbance(config),
        disturbance_port=plant.GetInputPort("h"), reference_order=1, name="controller",
        log_period=config.simulation.log_period, log_signals=_SIGNALS,
        extra_logs={f"qp_{p}": qp.GetOutputPort(p) for p in _QP_PORTS}, connect_controller=connect)
    return loop, qp


def simulate(config: TankCbfQpConfig, qp_config: ClfCbfQpConfig | None = None, *, progress: bool = False,
             desc: str = "tank-cbf-qp") -> dict:
    """Runs one reading; returns the per-sample signals on the sample times t_k (k = 0..N-1).

    ``x`` is x(t_k), ``u`` the input held on [t_k, t_k+1), ``u_qp`` the QP solution of t_k
    (= the controller's u_n,k), ``sigma`` sigma_k, ``barrier`` th^(x(t_k)), ``solve_time`` [s],
    ``status`` (1 = fallback); ``failures`` is the QP's fallback count at the end.
    """
    from dnnism_drake.experiments import advance_with_progress
    from dnnism_drake.loops import collect_run, make_simulator

    loop, qp = build(config, qp_config)
    simulator = make_simulator(loop, config.simulation)
    ctx = simulator.get_mutable_context()
    t0 = time.perf_counter()
    simulator.Initialize()
    advance_with_progress(simulator, config.duration, progress=progress, desc=desc)
    wall = time.perf_counter() - t0
    run = collect_run(loop, ctx, wall_time_s=wall)
    n = run.tc.size
    if not np.allclose(run.t[:n], run.tc, atol=1e-9 * config.duration, rtol=0):
        raise RuntimeError("tank-cbf-qp: the state and controller logs are not on the same samples")
    out = {"t": run.tc.copy(), "x": run.x[:n].copy(), "x_ref": run.q_ref[:n].copy(),
           "wall_time_s": wall, "steps": n}
    for k in _SIGNALS:
        out[k] = run.sig[k]
    for p in _QP_PORTS:
        # raw logs: a publish at t_k evaluates the QP in the context the update of t_k reads (one solve)
        out[p] = run.extra[f"qp_{p}"][1][:n].copy()
    out["failures"] = int(qp.GetOutputPort("failures").Eval(qp.GetMyContextFromRoot(ctx))[0])
    if not np.allclose(out["u_qp"], out["u_n"], atol=1e-12, rtol=0):
        raise RuntimeError("tank-cbf-qp: the logged u_qp and the controller's u_n differ (log timing)")
    return out


# ----------------------------------------------------------------------------------------------
# metrics, plots, run
# ----------------------------------------------------------------------------------------------

def superellipse_gap(x, center, radius: float, p: int) -> np.ndarray:
    """radius - ||x - c||_p [m] per row of x: > 0 inside {th >= 0}, 0 on its boundary (a distance
    along the ray from the centre, in the units of x)."""
    d = np.abs(np.atleast_2d(np.asarray(x, dtype=float)) - np.asarray(center, dtype=float))
    return radius - np.sum(d ** p, axis=1) ** (1.0 / p)


def _last_before(t, x, t_end):
    """The row of x at the last sample with t < t_end (None if none)."""
    i = int(np.searchsorted(t, t_end - 1e-9 * max(1.0, abs(t_end)))) - 1
    return None if i < 0 else x[i]


def run_metrics(config: TankCbfQpConfig, r: dict, qp_config: ClfCbfQpConfig | None = None) -> dict:
    """The metrics of one reading (unsuffixed keys; :func:`run` adds the suffix)."""
    from dnnism_drake.control.cbf_math import superellipse_barrier

    qp_config = config.qp if qp_config is None else qp_config
    t, x = r["t"], r["x"]
    bc = qp_config.barrier
    c, rad, p = np.asarray(bc.center, float), float(bc.radius), int(bc.p)
    th = np.array([superellipse_barrier(xi, c, rad, p)[0] for xi in x])
    th_Xa = np.array([superellipse_barrier(xi, c, config.barrier_radius_X_a, p)[0] for xi in x])
    lo, hi = np.asarray(config.box_lo), np.asarray(config.box_hi)
    box_viol = np.maximum(np.maximum(x - hi, lo - x), 0.0).max(axis=1)
    nu, nq, ns = (np.linalg.norm(r[k], axis=1) for k in ("u", "u_qp", "sigma"))
    st = r["solve_time"][:, 0] * 1e3
    # the end of each phase [t_i, t_i+1) of x*: the last sample before t_i+1 (the run's last
    # sample for the last phase); None for a phase the run does not complete (or reach, phase 3)
    rt = list(config.reference_times)
    t_last = float(t[-1]) + float(config.controller.period)
    x1 = _last_before(t, x, rt[1]) if len(rt) > 1 and t_last >= rt[1] - 1e-12 else None
    x2 = _last_before(t, x, rt[2]) if len(rt) > 2 and t_last >= rt[2] - 1e-12 else None
    x3 = x[-1] if len(rt) > 2 and t[-1] >= rt[2] else None
    gap1 = float(superellipse_gap(x1, c, rad, p)[0]) if x1 is not None else None
    eps = float(config.controller.error.eps_sigma)
    return {
        "max_norm_u": float(nu.max()),
        "max_norm_u_qp": float(nq.max()),
        "max_norm_sigma": float(ns.max()),
        "eps_sigma": eps,
        "min_barrier": float(th.min()),
        "x_end_phase1": None if x1 is None else [float(v) for v in x1],
        "x2_end_phase2": None if x2 is None else float(x2[1]),
        "x_end_phase3": None if x3 is None else [float(v) for v in x3],
        "qp_solve_ms_median": float(np.median(st)),
        "qp_solve_ms_p99": float(np.percentile(st, 99)),
        "qp_failures": int(r["failures"]),
        "qp_fallback_samples": int(np.sum(r["status"][:, 0] != 0)),
        "blf_violations": int(r["blf_violations"][-1, 0]),
        "samples_sigma_at_or_above_eps": int(np.sum(ns >= eps)),
        "min_barrier_X_a": float(th_Xa.min()),
        "max_box_violation": float(box_viol.max()),
        "u_bar": float(qp_config.u_bar),
        "u_qp_radius": float(qp_config.input_radius),
        "xi_gain": float(qp_config.xi_gain),
        "alpha_gain": float(qp_config.alpha_gain),
        "gap_to_boundary_end_phase1_m": gap1,
        "phase1_reaches_boundary": None if gap1 is None else bool(gap1 <= config.boundary_tol),
        "steps": int(r["steps"]),
        "wall_time_s": float(r["wall_time_s"]),
    }


def _squircle(center, radius, p, num=721):
    a = np.linspace(0.0, 2.0 * np.pi, num)
    ca, sa = np.cos(a), np.sin(a)
    s = (np.abs(ca) ** p + np.abs(sa) ** p) ** (-1.0 / p)
    return center[0] + radius * s * ca, center[1] + radius * s * sa


def plot_run(config: TankCbfQpConfig, r: dict, results, qp_config: ClfCbfQpConfig | None = None,
             suffix: str = "", label: str = "") -> None:
    """Figures mirroring Fig. 6.8 (the x1-x2 plane with X_a, the smooth set th = 0 and the robust
    ∂X^_a), Fig. 6.9 (levels, ||u|| with U_r, ||u_qp|| with U~_r) and Fig. 6.10 (||sigma|| with eps_sigma)."""
    from dnnism_drake.analysis import plots as P

    qp_config = config.qp if qp_config is None else qp_config
    bc = qp_config.barrier
    c, p = np.asarray(bc.center, float), int(bc.p)
    x, xr, t = r["x"], r["x_ref"], r["t"]
    fig, axes = P.figure_grid(1, 1, sharex=False, width=4.6, row_height=4.2,
                              title=f"Double tank in the x1-x2 plane{label} (cf. Fig. 6.8)")
    ax = axes[0]
    lo, hi = config.box_lo, config.box_hi
    ax.plot([lo[0], hi[0], hi[0], lo[0], lo[0]], [lo[1], lo[1], hi[1], hi[1], lo[1]], color="0.3", ls="--",
            lw=0.8, label="X_a (box)")
    ax.plot(*_squircle(c, config.barrier_radius_X_a, p), color="#009E73", lw=0.8, label="ϑ = 0")
    ax.plot(*_squircle(c, float(bc.radius), p), color="#D55E00", lw=1.0, label="∂X̂_a (ϑ̂ = 0)")
    ax.plot(x[:, 0], x[:, 1], color="#0072B2", lw=1.0, label="x(t)")
    refs = np.asarray(config.reference_values, dtype=float)
    ax.plot(refs[:, 0], refs[:, 1], "k*", ms=6, label="x*")
    ax.plot(x[0, 0], x[0, 1], "o", color="#0072B2", ms=4)
    ax.set_aspect("equal")
    P.label_axes(ax, "x_2", "m", xlabel="x_1 [m]")
    P.finish(fig, axes)
    results.save_figure(fig, f"fig6_8{suffix}")
    ones = np.ones_like(t)
    panels = [
        {"name": "x_1", "unit": "m", "series": [{"y": x[:, 0], "label": "x_1"},
                                                {"y": xr[:, 0], "label": "x_1*", "ls": "--"}]},
        {"name": "x_2", "unit": "m", "series": [{"y": x[:, 1], "label": "x_2"},
                                                {"y": xr[:, 1], "label": "x_2*", "ls": "--"}]},
        {"name": "‖u‖", "unit": "m³/s", "series": [{"y": np.linalg.norm(r["u"], axis=1), "label": "‖u‖"},
                                                   {"y": qp_config.u_bar * ones, "label": "U_r", "ls": ":"}]},
        {"name": "‖u_qp‖", "unit": "m³/s", "series": [
            {"y": np.linalg.norm(r["u_qp"], axis=1), "label": "‖u_qp‖"},
            {"y": qp_config.input_radius * ones, "label": "Ũ_r", "ls": ":"}]},
    ]
    results.save_figure(P.time_series_grid(t, panels, title=f"Levels and inputs{label} (cf. Fig. 6.9)"),
                        f"fig6_9{suffix}")
    eps = config.controller.error.eps_sigma
    fig = P.time_series_grid(t, [{"name": "‖σ‖", "series": [{"y": np.linalg.norm(r["sigma"], axis=1), "label": "‖σ‖"},
                                                          {"y": eps * ones, "label": "ε_σ", "ls": ":"}]}],
                             title=f"Sliding variable and the BLF bound{label} (cf. Fig. 6.10)")
    results.save_figure(fig, f"fig6_10{suffix}")


def _readings(config: TankCbfQpConfig):
    out = [("", config.qp, " (ξ = 100 V, α = 9 ϑ̂)")]
    if config.run_literal:
        out.append((SUFFIX_LITERAL, config.qp_literal, " (literal ξ = 0.01 V, α = ϑ̂)"))
    return out


def run(config: TankCbfQpConfig, results, progress: bool = True) -> dict:
    """Runs both readings; writes timeseries[_xi_literal].npz and the plots; returns the metrics."""
    config.validate()
    metrics = {}
    k = int(config.save_every)
    for suffix, qp_config, label in _readings(config):
        r = simulate(config, qp_config, progress=progress, desc=f"tank-cbf-qp{suffix}")
        results.save_timeseries(f"timeseries{suffix}",
                                **{key: v[::k] for key, v in r.items() if isinstance(v, np.ndarray)})
        plot_run(config, r, results, qp_config, suffix, label)
        for key, v in run_metrics(config, r, qp_config).items():
            metrics[f"{key}{suffix}"] = v
    metrics["wall_time_total_s"] = float(sum(v for key, v in metrics.items() if key.startswith("wall_time_s")))
    return metrics


def summarize(m: dict) -> list:
    """The headline figures (R6-R8 of spec-ch6 §7) of both readings."""
    rows = []
    for suffix, name in (("", "alternative ξ"), (SUFFIX_LITERAL, "literal ξ")):
        if f"max_norm_u{suffix}" not in m:
            continue
        rows += [
            summary_row(f"max ‖u‖ ({name})", m[f"max_norm_u{suffix}"], at_most=m[f"u_bar{suffix}"] + 1e-9),
            summary_row(f"max ‖u_qp‖ ({name})", m[f"max_norm_u_qp{suffix}"], at_most=m[f"u_qp_radius{suffix}"] + 1e-9),
            summary_row(f"max ‖σ‖ ({name})", m[f"max_norm_sigma{suffix}"], f"< ε_σ = {m[f'eps_sigma{suffix}']}",
                        m[f"max_norm_sigma{suffix}"] < m[f"eps_sigma{suffix}"]),
            summary_row(f"min ϑ̂(x) ({name})", m[f"min_barrier{suffix}"], "≈ ≥ 0 (sampled, P17(f))"),
            summary_row(f"gap to ∂X̂_a at 0.25 s [m] ({name})", m[f"gap_to_boundary_end_phase1_m{suffix}"],
                        "≈ 0 (R6 phase 1)"),
            summary_row(f"x2 at 0.6 s ({name})", m[f"x2_end_phase2{suffix}"], "≈ 0.10 (R6 phase 2)"),
        ]
    return rows


EXPERIMENT = Experiment(
    name="tank-cbf-qp",
    summary="§6.3.4 / Figs. 6.8-6.10: barrier-Lyapunov DNN-ISM with the CLF/CBF-QP on the double tank, "
            "both ξ readings (P17), 1.5 s at 5e-4 s",
    config_type=TankCbfQpConfig,
    run=run,
    summarize=summarize,
    seed_field="controller.seed",
)
