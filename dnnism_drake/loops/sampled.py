"""One plant under one sampled state-feedback controller: the loop of every SMC comparison.

:func:`simulate_sampled_loop` wires any plant with an input port ``u`` and an output port
``x`` (and, optionally, a disturbance input ``h``) to any controller with input ports ``x``
and ``x_ref`` and output ports ``u`` and ``sigma`` taken from discrete state (period Ts, first
sample at t = 0): the first-order relay and boundary-layer SMC
(:class:`~dnnism_drake.control.smc.SmcBaseline`), the super-twisting controller
(:class:`~dnnism_drake.control.super_twisting.SuperTwistingController`), the DNN-ISM
(:class:`~dnnism_drake.control.dnn_ism.DnnIsmController`) or a user's block. It simulates with a
fixed-step (or max-step bounded) integrator that lands on every sample and returns the
samples as a :class:`SampledRun` on the controller's instants t_k = k Ts.

Example (the §5.5.1 relay on the Duffing oscillator)::

    import numpy as np
    from pydrake.systems.primitives import Sine
    from dnnism_drake.control.smc import SmcBaseline
    from dnnism_drake.loops import simulate_sampled_loop
    from dnnism_drake.plants.duffing import DuffingConfig, DuffingPlant

    run = simulate_sampled_loop(
        DuffingPlant(DuffingConfig()),
        lambda b: b.AddNamedSystem("smc", SmcBaseline([1.0, 1.0], 0.25, 1e-4)),
        x_ref=[1.25, 0.0], disturbance=Sine([0.1], [1.0], [0.0]), duration=2.0, period=1e-4)
    print(np.abs(run.sigma[run.t >= 1.0]).max())
"""

from __future__ import annotations

import dataclasses
import time

import numpy as np

from dnnism_drake.errors import ConfigError, as_vector, check_positive


@dataclasses.dataclass
class SampledRun:
    """One closed-loop run, sampled at the controller's instants t_k = k Ts.

    ``x[k]`` is the plant state at t_k; ``sigma[k]`` and ``u[k]`` are the controller's
    samples computed at t_k from x(t_k) (u[k] is held on [t_k, t_k+1)); ``sigma`` and ``u``
    are 1-D for a single-input controller, (K, m) otherwise.
    """

    label: str
    t: np.ndarray
    x: np.ndarray
    sigma: np.ndarray
    u: np.ndarray
    wall_time_s: float
    params: dict = dataclasses.field(default_factory=dict)


def _held_samples(log, n_keep: int) -> np.ndarray:
    # A log sink publishes at t_k BEFORE the discrete update at t_k, so the value recorded at
    # t_{k+1} is the one computed at t_k: shift by one sample.
    return log.data()[:, 1:n_keep + 1].T


def check_sampled_loop(where: str, *, period: float, integrator: str, max_step: float | None = None,
                       duration: float | None = None) -> float:
    """Validates the timing of a sampled loop; returns the integrator step (``max_step`` or ``period``).

    Raises:
        ConfigError: a non-positive period, max_step or duration, max_step > period (every sample
            must be an integration point), or an unknown integration scheme; the message names
            ``where`` and the field.
    """
    from pydrake.systems.analysis import GetIntegrationSchemes

    if duration is not None:
        check_positive(where, "duration", duration)
    Ts = check_positive(where, "period", period)
    step = Ts if max_step is None else check_positive(where, "max_step", max_step)
    if step > Ts * (1 + 1e-12):
        raise ConfigError(f"{where}: max_step={max_step!r} must be <= period={period!r} (every controller "
                          "sample must be an integration point)")
    if integrator not in GetIntegrationSchemes():
        raise ConfigError(f"{where}: integrator={integrator!r}; allowed: {GetIntegrationSchemes()}")
    return step


def simulate_sampled_loop(plant, make_controller, x_ref, *, duration: float, period: float,
                          disturbance=None, integrator: str = "runge_kutta2", max_step: float | None = None,
                          fixed_step: bool = True, label: str = "", progress: bool = False,
                          params: dict | None = None, where: str = "simulate_sampled_loop") -> SampledRun:
    """Simulates ``plant`` under one sampled controller and returns its samples.

    Args:
        plant: a Drake System with input port ``u``, output port ``x`` and, if ``disturbance``
            is given, input port ``h`` (e.g. :class:`~dnnism_drake.plants.duffing.DuffingPlant`);
            its initial state is its default context's.
        make_controller: ``make_controller(builder) -> system`` adds the controller; it has
            vector input ports ``x`` and ``x_ref`` and output ports ``u`` and ``sigma`` from
            discrete state with period ``period`` and first sample at t = 0.
        x_ref: the constant set point x* (a vector of the plant's state size), or a Drake
            output port that provides x*(t).
        duration: simulated time [s].
        period: the controller's sampling period Ts [s] (the log period).
        disturbance: None, or a Drake source System whose output 0 drives the plant's ``h``
            (e.g. a ``Sine``).
        integrator: a Drake integration scheme (``GetIntegrationSchemes()``).
        max_step: the integrator's (fixed or maximum) step, <= ``period`` (default: ``period``)
            so that every sample is an integration point.
        fixed_step: fixed-step mode (an error-controlled scheme then runs at ``max_step``).
        label: the curve's label; params: extra values stored in the run (e.g. ``{"rho": 0.5}``).
        progress: show a progress bar in simulated time.
        where: the name used in error messages.

    Returns:
        A :class:`SampledRun` with samples t_k = k Ts, k = 0 .. round(duration/Ts) − 1.

    Raises:
        ConfigError: a non-positive duration or period, max_step > period, an unknown scheme, a
            scheme without error control asked to run with ``fixed_step=False``, or an x_ref of
            the wrong size.
    """
    from pydrake.systems.analysis import ResetIntegratorFromFlags, Simulator
    from pydrake.systems.framework import DiagramBuilder, OutputPort
    from pydrake.systems.primitives import ConstantVectorSource, LogVectorOutput

    from dnnism_drake.experiments import advance_with_progress

    step = check_sampled_loop(where, period=period, integrator=integrator, max_step=max_step, duration=duration)
    Ts = float(period)

    builder = DiagramBuilder()
    plant = builder.AddNamedSystem(plant.get_name() or "plant", plant)
    n = plant.GetOutputPort("x").size()
    controller = make_controller(builder)
    if isinstance(x_ref, OutputPort):
        x_ref_port = x_ref
    else:
        x_ref_port = builder.AddNamedSystem(
            "x_ref", ConstantVectorSource(as_vector(where, "x_ref", x_ref, size=n))).get_output_port()
    if disturbance is not None:
        d = builder.AddNamedSystem(disturbance.get_name() or "h", disturbance)
        builder.Connect(d.get_output_port(0), plant.GetInputPort("h"))
    builder.Connect(controller.GetOutputPort("u"), plant.GetInputPort("u"))
    builder.Connect(plant.GetOutputPort("x"), controller.GetInputPort("x"))
    builder.Connect(x_ref_port, controller.GetInputPort("x_ref"))
    log_x = LogVectorOutput(plant.GetOutputPort("x"), builder, Ts)
    log_u = LogVectorOutput(controller.GetOutputPort("u"), builder, Ts)
    log_s = LogVectorOutput(controller.GetOutputPort("sigma"), builder, Ts)
    diagram = builder.Build()

    simulator = Simulator(diagram)
    scheme = ResetIntegratorFromFlags(simulator, integrator, step)
    try:
        scheme.set_fixed_step_mode(bool(fixed_step))
    except RuntimeError:
        raise ConfigError(f"{where}: fixed_step=False: integrator {integrator!r} has no error control "
                          "(fixed-step only)") from None
    simulator.Initialize()
    t0 = time.perf_counter()
    advance_with_progress(simulator, duration, progress=progress, desc=label or where)
    wall = time.perf_counter() - t0

    context = simulator.get_context()
    lx, lu, ls = (lg.FindLog(context) for lg in (log_x, log_u, log_s))
    k = lx.num_samples() - 1  # the last log time has no "next" sample to read the held value from
    u, sigma = _held_samples(lu, k), _held_samples(ls, k)
    return SampledRun(label=label, t=lx.sample_times()[:k].copy(), x=lx.data()[:, :k].T.copy(),
                      sigma=(sigma[:, 0] if sigma.shape[1] == 1 else sigma).copy(),
                      u=(u[:, 0] if u.shape[1] == 1 else u).copy(), wall_time_s=wall, params=dict(params or {}))
