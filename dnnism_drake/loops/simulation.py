"""Simulating a :class:`~dnnism_drake.loops.Loop`: integrator set-up, progress bar, re-timed logs.

* :class:`SimulationConfig`: the integrator, the plot log period, the divergence criterion
  and the replay frame period (YAML-loadable);
* :func:`simulate_loop` -> :class:`LoopRun`: runs from x(0) (default: the loop's own, e.g.
  q(0) = q*(0), q̇(0) = 0 for the Panda), with a progress bar in simulated seconds; a
  NaN/inf (``SimulationError``) or an integrator failure ends the run early, keeps the logs
  up to then and reports the message;
* :func:`make_simulator` (a configured, uninitialised Simulator), :func:`time_loop` (wall
  time only, for benchmarks), :func:`diverged`, :func:`save_run`.

Timing of a :class:`LoopRun`: the plant state ``x`` is x(t) at the full-rate sample times
``t``; the controller signals (``sig``, ``log``) are on their own sample times t_k (``tc``,
``t_log``), already re-timed by the library (:mod:`dnnism_drake.loops.logs`): ``sig["u"][k]``
is the input the plant receives on [t_k, t_{k+1}) and ``sig["sigma"][0]`` is σ(t0).
"""

import dataclasses
import math
import time

import numpy as np

from dnnism_drake.analysis.metrics import row_norms
from dnnism_drake.errors import ConfigError

PI = math.pi

#: Integrators :class:`SimulationConfig` allows (fixed-step capable Drake schemes).
INTEGRATORS = ("semi_explicit_euler", "runge_kutta2", "runge_kutta3", "explicit_euler")

__all__ = ["INTEGRATORS", "LoopRun", "SimulationConfig", "diverged", "make_simulator", "save_run",
           "simulate_loop", "time_loop"]


@dataclasses.dataclass
class SimulationConfig:
    """How the continuous plant is integrated and how much is logged.

    Attributes:
        integrator: Drake integrator for the continuous plant. Default
            ``"semi_explicit_euler"``: the dissertation's PyBullet steps with fixed-step
            semi-implicit Euler [NOT REPORTED, spec-ch5 §3.3 "integrator"], and so does the
            review's check of A3.
        fixed_step: use the integrator in fixed-step mode (True: steps of exactly
            ``step``; the controller's samples are discrete events, so the input is constant
            over each step and no error control is needed).
        step: the integrator step [s]; 0 = the controller period (1e-4 in §5.5.2).
        log_period: period of the logs used for plots and the saved time series [s] (1e-3;
            the metrics use full-rate logs of :data:`~dnnism_drake.loops.FULL_RATE_SIGNALS`
            and of x).
        divergence_threshold: a run counts as diverged if ||q − q*|| exceeds this [rad]
            or the simulation stops on NaN/inf (π: no bounded closed loop gets there from
            q(0) = q*(0)) [our choice; the dissertation gives no criterion].
        replay_period: frame period of ``replay.html`` [s], rounded up to a whole number of
            controller periods (:func:`~dnnism_drake.loops.replay_frame_period`: frames
            between samples would split integrator steps and change the results, ~1e-7 rad
            in 0.5 s for 1/32 s at Ts = 1e-4 s). Default 0.04 s (25 frames/s; a 15-60 s run
            records 375-1500 frames at negligible cost), a whole number of periods at both
            1e-4 s and 1/800 s.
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
        t: full-rate sample times of ``x`` (the plant state at the controller samples).
        x: (N, n_x) plant state x(t); ``q_ref``/``qd_ref`` the reference y*, ẏ* at ``t``
            (q*, q̇* of a second-order plant).
        tc: the sample times t_k of the full-rate controller signals (re-timed by the
            library: see the module docstring).
        sig: {name: (N, k) array} of the full-rate controller signals (for a DnnIsmController
            :data:`~dnnism_drake.loops.FULL_RATE_SIGNALS`; for a baseline only ``u``).
        t_log, log: the plot-rate controller signals (all of them) by name, at their sample
            times; t_x_log, x_log: the plot-rate plant state.
        tau_applied: (N, nq) the plant's net actuation (after its effort clamp), or None.
        wall_time_s: wall time of ``Simulator.Initialize`` + ``AdvanceTo``.
        steps: controller samples simulated; failure: the error text if the run stopped.
        t_end: the simulated time reached.
        extra: {name: (t, (N, k) array)} of the ``extra_logs`` of the loop builder (raw
            LogVectorOutput samples, not re-timed).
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
    extra: dict = dataclasses.field(default_factory=dict)

    @property
    def q_err_norm(self) -> np.ndarray:
        """||y(t) − y*(t)|| at ``t``, y = the first len(y*) state components (||q − q*||)."""
        n = self.q_ref.shape[1]
        return row_norms(self.x[:, :n] - self.q_ref)


def initial_state(loop, *, x0=None, q0=None, v0=None):
    """The plant state a run of ``loop`` starts from: ``x0`` if given; else, if ``q0`` or ``v0``
    is given, [q0; v0] (defaults q0 = y*(0), v0 = 0; second-order plants); else the loop's
    default (``loop.x0_default``; None = the plant's own default state)."""
    from dnnism_drake.control.sources import evaluate_reference
    from dnnism_drake.errors import as_vector

    if x0 is not None:
        return as_vector("simulate_loop", "x0", x0)
    if q0 is None and v0 is None:
        return loop.x0_default
    y0 = np.atleast_1d(evaluate_reference(loop.reference, 0.0)[0])
    q = y0 if q0 is None else as_vector("simulate_loop", "q0", q0, size=y0.size)
    v = np.zeros(q.size) if v0 is None else as_vector("simulate_loop", "v0", v0, size=q.size)
    return np.concatenate([q, v])


def make_simulator(loop, sim: SimulationConfig | None = None, *, x0=None, q0=None, v0=None):
    """A Simulator of ``loop`` with the plant at its initial state (:func:`initial_state`) and
    the integrator of ``sim`` (step 0 = the loop's period); not yet initialized."""
    from pydrake.systems.analysis import ResetIntegratorFromFlags, Simulator

    sim = SimulationConfig() if sim is None else sim
    simulator = Simulator(loop.diagram)
    ctx = simulator.get_mutable_context()
    x_init = initial_state(loop, x0=x0, q0=q0, v0=v0)
    if x_init is not None:
        loop.set_state(ctx, x_init)
    step = sim.step if sim.step > 0 else loop.period
    ResetIntegratorFromFlags(simulator, sim.integrator, step)
    integ = simulator.get_mutable_integrator()
    if sim.fixed_step:
        integ.set_fixed_step_mode(True)
    integ.set_maximum_step_size(step)
    return simulator


def simulate_loop(loop, duration: float, sim: SimulationConfig | None = None, *, progress: bool = False,
                  desc: str = "simulating", x0=None, q0=None, v0=None) -> LoopRun:
    """Simulates ``loop`` for ``duration`` s and collects the re-timed logs.

    Args:
        loop: a :class:`~dnnism_drake.loops.Loop`.
        duration: simulated time [s].
        sim: integrator and logging (default :class:`SimulationConfig`).
        progress: show a progress bar (stderr) in simulated seconds; it does not change the
            results (:func:`~dnnism_drake.experiments.advance_with_progress`).
        desc: the bar's label.
        x0: the initial plant state; or ``q0``/``v0`` for a second-order plant (defaults
            q*(0) and 0); none of them: the loop's default (:func:`initial_state`).

    A SimulationError (NaN/inf) or an integrator failure ends the run early; the logs up to
    that time are kept and ``failure`` holds the message.
    """
    sim = SimulationConfig() if sim is None else sim
    simulator = make_simulator(loop, sim, x0=x0, q0=q0, v0=v0)
    wall, failure = run_simulator(simulator, duration, progress=progress, desc=desc)
    return collect_run(loop, simulator.get_mutable_context(), wall_time_s=wall, failure=failure)


def run_simulator(simulator, duration: float, *, progress: bool = False, desc: str = "simulating"):
    """``Initialize`` and advance ``simulator`` to ``duration`` with a progress bar, keeping what
    was simulated when it fails.

    Returns:
        (wall_time_s, failure): failure is None, or ``"SimulationError: ..."`` (a block's NaN/inf,
        with its name and time) / ``"RuntimeError: ..."`` (an integrator failure); the context
        then holds the state and the logs up to the failure.
    """
    from dnnism_drake.errors import SimulationError
    from dnnism_drake.experiments import advance_with_progress

    failure = None
    t0 = time.perf_counter()
    try:
        simulator.Initialize()
        advance_with_progress(simulator, duration, progress=progress, desc=desc)
    except (SimulationError, RuntimeError) as err:
        failure = f"{type(err).__name__}: {err}"
    return time.perf_counter() - t0, failure


def time_loop(loop, duration: float, sim: SimulationConfig | None = None) -> tuple[float, np.ndarray]:
    """Wall time [s] of ``Initialize`` + ``AdvanceTo(duration)`` (no progress bar) and the
    final plant state; for benchmarks."""
    simulator = make_simulator(loop, sim)
    t0 = time.perf_counter()
    simulator.Initialize()
    simulator.AdvanceTo(duration)
    wall = time.perf_counter() - t0
    return wall, loop.state(simulator.get_context())


def collect_run(loop, root_context, *, wall_time_s: float = math.nan, failure=None) -> LoopRun:
    """The :class:`LoopRun` of the logs in ``root_context`` (after a simulation of ``loop``)."""
    from dnnism_drake.control.sources import evaluate_reference

    Ts = loop.period
    t_end = root_context.get_time()

    def get(name):
        log = loop.loggers[name].FindLog(root_context)
        return log.sample_times().copy(), log.data().T.copy()

    t, x = get("x_full")
    q_ref, qd_ref, _ = evaluate_reference(loop.reference, t)
    q_ref, qd_ref = q_ref.reshape(t.size, -1), qd_ref.reshape(t.size, -1)
    txl, xl = get("x")
    tau = get("tau_applied")[1] if "tau_applied" in loop.loggers else None
    tc, sig = loop.controller_logs["sig_full"].read(root_context)
    if "sig" in loop.controller_logs:
        tl, log = loop.controller_logs["sig"].read(root_context)
    else:
        tl, log = tc, dict(sig)
    steps = int(round(t_end / Ts)) + 1 if t_end > 0 else 0
    extra = {k: get(k) for k in loop.loggers if k not in ("x_full", "x", "tau_applied")}
    return LoopRun(t=t, x=x, q_ref=q_ref, qd_ref=qd_ref, tc=tc, sig=sig, t_log=tl, log=log,
                   t_x_log=txl, x_log=xl, tau_applied=tau, wall_time_s=wall_time_s, steps=steps,
                   failure=failure, t_end=t_end, extra=extra)


def diverged(run: LoopRun, duration: float, sim: SimulationConfig | None = None) -> bool:
    """True if the run stopped early (NaN/inf) or ||q − q*|| exceeded
    ``sim.divergence_threshold``."""
    sim = SimulationConfig() if sim is None else sim
    if run.failure is not None or run.t_end < duration - 1e-9:
        return True
    e = run.q_err_norm
    return bool(e.size and (not np.all(np.isfinite(e)) or np.max(e) > sim.divergence_threshold))


def save_run(results, name: str, run: LoopRun, reference) -> None:
    """Plot-rate time series of one run (``{name}.npz``): the plant state and the reference
    (``q_ref``, ``qd_ref``) at ``t_x``, every controller signal at its sample times ``t``."""
    from dnnism_drake.control.sources import evaluate_reference

    q_ref, qd_ref, _ = evaluate_reference(reference, run.t_x_log)
    results.save_timeseries(name, t_x=run.t_x_log, x=run.x_log, q_ref=q_ref, qd_ref=qd_ref,
                            t=run.t_log, **run.log)
