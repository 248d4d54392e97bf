"""Fault injectors: feedthrough, the added fault, sampling, reproducible seeded noise."""

import math

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource, LogVectorOutput, Sine

from dnnism_drake.errors import ConfigError
from dnnism_drake.faults import (ActuatorFaultInjector, FaultProfile, SensorFaultInjector, chapter7_actuator_fault,
                                 sinusoid_term, step_term)


def test_actuator_injector_adds_the_fault_and_declares_feedthrough():
    inj = ActuatorFaultInjector(chapter7_actuator_fault())
    assert inj.HasDirectFeedthrough(0, 0) and not inj.HasDirectFeedthrough(0, 1)
    ctx = inj.CreateDefaultContext()
    inj.get_input_port(0).FixValue(ctx, [0.3])
    for t in (0.0, 0.37, 14.9, 15.0, 17.2):
        ctx.SetTime(t)
        d = 0.1 * math.sin(2 * math.pi * t) + (0.05 * math.cos(math.pi * t) if t < 15 else 0.0)
        assert inj.GetOutputPort("fault").Eval(ctx)[0] == pytest.approx(d, abs=1e-14)
        assert inj.GetOutputPort("u_applied").Eval(ctx)[0] == pytest.approx(0.3 + d, abs=1e-14)
    zero = ActuatorFaultInjector(FaultProfile(), size=3)
    c0 = zero.CreateDefaultContext()
    zero.get_input_port(0).FixValue(c0, [1.0, 2.0, 3.0])
    np.testing.assert_array_equal(zero.GetOutputPort("u_applied").Eval(c0), [1.0, 2.0, 3.0])


@pytest.mark.parametrize("make, field", [
    (lambda: ActuatorFaultInjector(FaultProfile()), "size"),
    (lambda: ActuatorFaultInjector(FaultProfile(terms=[step_term([1.0])]), size=2), "size"),
    (lambda: ActuatorFaultInjector("0.1"), "profile"),
    (lambda: ActuatorFaultInjector(FaultProfile(terms=[step_term([1.0], onset=2, end=1)])), "onset"),
    (lambda: SensorFaultInjector(FaultProfile(terms=[step_term([1.0])]), period=0.0), "period"),
    (lambda: SensorFaultInjector(FaultProfile(terms=[step_term([1.0])]), period=1e-3, noise="pink"), "noise"),
    (lambda: SensorFaultInjector(FaultProfile(terms=[step_term([1.0])]), period=1e-3, noise_amplitude=-1), "noise_amplitude"),
    (lambda: SensorFaultInjector(FaultProfile(terms=[step_term([1.0])]), period=1e-3, seed=-3), "seed"),
])
def test_constructor_errors_name_the_field(make, field):
    with pytest.raises(ConfigError, match=field):
        make()


def _sensor_diagram(injector):
    b = DiagramBuilder()
    src = b.AddSystem(Sine(np.array([1.0, 2.0]), np.array([3.0, 1.0]), np.array([0.0, 0.5])))
    inj = b.AddSystem(injector)
    b.Connect(src.get_output_port(0), inj.get_input_port(0))
    meas = LogVectorOutput(inj.GetOutputPort("y_meas"), b)
    fault = LogVectorOutput(inj.GetOutputPort("fault"), b)
    return b.Build(), meas, fault


def _run(diagram, meas, fault, T=0.05, context=None):
    sim = Simulator(diagram, context) if context is not None else Simulator(diagram)
    sim.Initialize()
    sim.AdvanceTo(T)
    ctx = sim.get_context()
    lm, lf = meas.FindLog(ctx), fault.FindLog(ctx)
    return lm.sample_times().copy(), lm.data().copy(), lf.data().copy(), sim


def test_sensor_injector_samples_and_holds_the_faulty_signal():
    Ts = 0.01
    prof = FaultProfile(terms=[step_term([0.2, -0.1], onset=0.02), sinusoid_term([0.0, 0.5], 40.0)])
    inj = SensorFaultInjector(prof, period=Ts)
    assert not inj.HasDirectFeedthrough(0, 0) and not inj.HasDirectFeedthrough(0, 1)
    diagram, meas, fault = _sensor_diagram(inj)
    t, ym, f, _ = _run(diagram, meas, fault, T=0.1)
    y_true = lambda s: np.array([math.sin(3 * s), 2 * math.sin(s + 0.5)])
    for ti, col, fc in zip(t, ym.T, f.T):
        # the per-step log at t_k is taken at the end of the step, before the update at t_k:
        # it shows the sample t_(k-1) (and the initialization sample at t = 0)
        tk = max(round(ti / Ts) - 1, 0) * Ts
        np.testing.assert_allclose(fc, prof.value(tk), atol=1e-12)
        np.testing.assert_allclose(col, y_true(tk) + prof.value(tk), atol=1e-12)


def test_sensor_noise_is_bounded_seeded_and_reproducible():
    Ts, a = 1e-3, math.radians(0.2)
    make = lambda seed, kind="uniform": SensorFaultInjector(FaultProfile(), size=2, period=Ts, noise_amplitude=a,
                                                            noise=kind, seed=seed)
    d1, m1, f1 = _sensor_diagram(make(7))
    t1, y1, _, sim = _run(d1, m1, f1, T=0.2)
    # the same diagram again, in a fresh context: identical
    t1b, y1b, _, _ = _run(d1, m1, f1, T=0.2, context=d1.CreateDefaultContext())
    np.testing.assert_array_equal(y1, y1b)
    # a second instance with the same seed: identical; another seed: different
    d2, m2, f2 = _sensor_diagram(make(7))
    np.testing.assert_array_equal(_run(d2, m2, f2, T=0.2)[1], y1)
    d3, m3, f3 = _sensor_diagram(make(8))
    assert not np.allclose(_run(d3, m3, f3, T=0.2)[1], y1)
    # reset: back to t = 0 with the default state reproduces the run
    ctx = sim.get_mutable_context()
    ctx.SetTime(0.0)
    ctx.SetStateAndParametersFrom(d1.CreateDefaultContext())
    m1.FindMutableLog(ctx).Clear()
    sim.Initialize()
    sim.AdvanceTo(0.2)
    np.testing.assert_array_equal(m1.FindLog(ctx).data(), y1)
    # uniform noise: within ±a, mean ≈ 0, variance ≈ a²/3 (200 samples x 2 channels)
    y_true = np.vstack([np.sin(3 * t1), 2 * np.sin(t1 + 0.5)])
    tk = np.maximum(np.round(t1 / Ts) - 1, 0) * Ts
    nu = y1 - np.vstack([np.sin(3 * tk), 2 * np.sin(tk + 0.5)])
    assert np.max(np.abs(nu)) <= a and np.max(np.abs(nu)) > 0.9 * a
    assert abs(np.var(nu) - a * a / 3) < 0.2 * a * a / 3
    assert y_true.shape == y1.shape
    g = make(3, "gauss")
    samples = np.array([g.noise_sample(k) for k in range(2000)])
    assert np.std(samples) == pytest.approx(a, rel=0.05)
    np.testing.assert_array_equal(g.noise_sample(17), g.noise_sample(17))
