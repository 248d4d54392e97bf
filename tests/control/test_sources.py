"""Reference and disturbance sources (dnnism_drake.control.sources)."""

import numpy as np
import pytest

from dnnism_drake.control.sources import (piecewise_constant_source, piecewise_constant_value,
                                          sinusoid_source)
from dnnism_drake.errors import ConfigError


def _eval(system, t):
    ctx = system.CreateDefaultContext()
    ctx.SetTime(t)
    return system.get_output_port(0).Eval(ctx)


def test_piecewise_constant_reference_of_sec_5_5_1():
    times, values = [0.0, 20.0], [[1.25, 0.0], [-0.25, 0.0]]
    src = piecewise_constant_source(times, values)
    assert src.get_output_port(0).size() == 2
    for t, want in ((0.0, [1.25, 0]), (19.9999, [1.25, 0]), (20.0, [-0.25, 0]), (35.0, [-0.25, 0]),
                    (100.0, [-0.25, 0])):
        np.testing.assert_array_equal(_eval(src, t), want)
        np.testing.assert_array_equal(piecewise_constant_value(times, values, t), want)
    scalar = piecewise_constant_source([0.0, 1.0, 2.0], [3.0, 4.0, 5.0])
    assert _eval(scalar, 1.5)[0] == 4.0 and _eval(scalar, 7.0)[0] == 5.0


@pytest.mark.parametrize("times, values, name", [
    ([1.0, 2.0], [[0.0], [1.0]], "times"),
    ([0.0, 2.0, 1.0], [[0.0], [1.0], [2.0]], "times"),
    ([0.0, 1.0], [[0.0], [1.0], [2.0]], "values"),
    ([0.0, 1.0], [[0.0], [np.nan]], "values"),
    ([0.0, 1.0], [[0.0, 1.0], [1.0]], "one row of equal size"),   # ragged rows: ConfigError, not numpy's
])
def test_piecewise_constant_validation(times, values, name):
    with pytest.raises(ConfigError, match=name):
        piecewise_constant_source(times, values)


def test_sinusoid_source_with_phases():
    src = sinusoid_source([0.025, 0.015], [6 * np.pi, 8 * np.pi], [0.0, np.pi / 2])
    for t in (0.0, 0.01, 0.37):
        np.testing.assert_allclose(_eval(src, t), [0.025 * np.sin(6 * np.pi * t), 0.015 * np.cos(8 * np.pi * t)],
                                   atol=1e-15)
    np.testing.assert_allclose(_eval(sinusoid_source(0.1, 1.0), 0.5), [0.1 * np.sin(0.5)])
    with pytest.raises(ConfigError, match="incompatible"):
        sinusoid_source([1.0, 2.0], [1.0, 2.0, 3.0])
    with pytest.raises(ConfigError, match="frequencies"):
        sinusoid_source(1.0, np.inf)


# ----------------------------------------------------------------------------- reference sources
def _reference_diagram(reference, order=2):
    from pydrake.systems.framework import DiagramBuilder

    from dnnism_drake.control.sources import add_reference_ports

    b = DiagramBuilder()
    ports = add_reference_ports(b, reference, order=order)
    for name, port in ports.items():
        b.ExportOutput(port, name)
    d = b.Build()
    return d, d.CreateDefaultContext()


def _eval_ports(d, ctx, t):
    ctx.SetTime(t)
    return {name: d.GetOutputPort(name).Eval(ctx).copy() for name in ("x_ref", "xdot_ref", "y", "yd", "ydd")}


def _pp_reference():
    from pydrake.trajectories import PiecewisePolynomial

    knots = np.array([[0.0, 0.4, -0.2, 0.1], [1.0, 0.5, 0.8, 1.2]])
    return PiecewisePolynomial.CubicWithContinuousSecondDerivatives([0.0, 0.7, 1.5, 2.0], knots,
                                                                    np.zeros(2), np.zeros(2))


def _references():
    from dnnism_drake.control.sources import PiecewiseConstant, SinusoidalTrajectory

    return {
        "sine": SinusoidalTrajectory(offset=(0.3, -1.0, 2.0), amplitude=(1.0, 0.2, 0.0),
                                     frequency=(2.0, 7.0, 3.0), phase=(0.1, np.pi / 2, 0.0)),
        "steps": PiecewiseConstant([0.0, 0.5, 1.2], [[1.0, 2.0], [-1.0, 0.5], [0.25, 0.0]]),
        "piecewise_polynomial": _pp_reference(),
    }


@pytest.mark.parametrize("kind", ["sine", "steps", "piecewise_polynomial"])
def test_reference_derivatives_are_analytic_and_match_finite_differences(kind):
    """ẏ, ÿ of the Drake source = central differences of its own y, ẏ (away from jumps and
    knots), x_ref = [y; ẏ], xdot_ref = [ẏ; ÿ] (5.72), and the numpy twin gives the same."""
    from dnnism_drake.control.sources import evaluate_reference

    ref = _references()[kind]
    d, ctx = _reference_diagram(ref)
    h = 1e-5
    for t in (0.13, 0.41, 0.93, 1.77):
        o, p, m = _eval_ports(d, ctx, t), _eval_ports(d, ctx, t + h), _eval_ports(d, ctx, t - h)
        np.testing.assert_allclose((p["y"] - m["y"]) / (2 * h), o["yd"], atol=1e-7)
        np.testing.assert_allclose((p["yd"] - m["yd"]) / (2 * h), o["ydd"], atol=1e-5)
        np.testing.assert_array_equal(o["x_ref"], np.concatenate([o["y"], o["yd"]]))
        np.testing.assert_array_equal(o["xdot_ref"], np.concatenate([o["yd"], o["ydd"]]))
        y, yd, ydd = evaluate_reference(ref, t)
        np.testing.assert_allclose(o["y"], y, atol=1e-14)
        np.testing.assert_allclose(o["yd"], yd, atol=1e-12)
        np.testing.assert_allclose(o["ydd"], ydd, atol=1e-10)
    if kind == "sine":  # the derivative is not trivially zero: the test can fail
        assert np.max(np.abs(o["ydd"])) > 1.0


def test_sine_derivatives_are_the_closed_form():
    ref = _references()["sine"]
    t = np.linspace(0.0, 3.0, 31)
    y, yd, ydd = ref.evaluate(t)
    c, a, w, p = ref.arrays()
    arg = np.outer(t, w) + p
    np.testing.assert_allclose(y, c + a * np.sin(arg), atol=1e-15)
    np.testing.assert_allclose(yd, a * w * np.cos(arg), atol=1e-15)
    np.testing.assert_allclose(ydd, -a * w ** 2 * np.sin(arg), atol=1e-14)
    x, xd = ref.state(t)
    assert x.shape == (31, 6) and np.array_equal(xd[:, 3:], ydd)


def test_piecewise_constant_is_right_continuous_with_zero_derivatives():
    from dnnism_drake.control.sources import PiecewiseConstant

    ref = _references()["steps"]
    d, ctx = _reference_diagram(ref)
    for t, want in ((0.0, [1.0, 2.0]), (0.4999, [1.0, 2.0]), (0.5, [-1.0, 0.5]), (1.2, [0.25, 0.0]),
                    (9.0, [0.25, 0.0])):
        o = _eval_ports(d, ctx, t)
        np.testing.assert_array_equal(o["y"], want)
        np.testing.assert_array_equal(ref.value(t), want)
        np.testing.assert_array_equal(o["xdot_ref"], np.zeros(4))
    np.testing.assert_array_equal(ref.value(np.array([0.2, 0.6, 5.0])), [[1.0, 2.0], [-1.0, 0.5], [0.25, 0.0]])
    with pytest.raises(ConfigError, match="times"):
        PiecewiseConstant([0.5, 1.0], [[0.0], [1.0]])


def test_drake_trajectory_holds_its_end_value_with_zero_derivatives_outside():
    from dnnism_drake.control.sources import evaluate_reference

    ref = _pp_reference()
    d, ctx = _reference_diagram(ref)
    o = _eval_ports(d, ctx, 3.0)
    np.testing.assert_allclose(o["y"], ref.value(2.0).ravel(), atol=1e-14)
    np.testing.assert_array_equal(o["yd"], np.zeros(2))
    np.testing.assert_array_equal(o["ydd"], np.zeros(2))
    y, yd, ydd = evaluate_reference(ref, np.array([1.0, 3.0]))
    np.testing.assert_allclose(y[1], o["y"], atol=1e-14)
    np.testing.assert_array_equal(yd[1], 0.0)
    assert np.max(np.abs(yd[0])) > 0.1


def test_first_order_reference_and_bad_inputs():
    from pydrake.systems.framework import DiagramBuilder
    from pydrake.trajectories import PiecewisePolynomial

    from dnnism_drake.control.sources import SinusoidalTrajectory, add_reference_source

    ref = _references()["sine"]
    d, ctx = _reference_diagram(ref, order=1)
    o = _eval_ports(d, ctx, 0.3)
    np.testing.assert_array_equal(o["x_ref"], o["y"])
    np.testing.assert_array_equal(o["xdot_ref"], o["yd"])
    with pytest.raises(ConfigError, match="order"):
        add_reference_source(DiagramBuilder(), ref, order=3)
    with pytest.raises(ConfigError, match="cols"):
        add_reference_source(DiagramBuilder(), PiecewisePolynomial(np.ones((2, 2))))
    with pytest.raises(ConfigError, match="allowed"):
        add_reference_source(DiagramBuilder(), "sin(t)")
    with pytest.raises(ConfigError, match="amplitude"):
        SinusoidalTrajectory(offset=(0.0, 1.0), amplitude=(1.0,), frequency=(1.0, 1.0), phase=(0.0, 0.0))
    const = SinusoidalTrajectory.constant([1.5, -2.0])
    np.testing.assert_array_equal(const.evaluate(0.7)[0], [1.5, -2.0])
    np.testing.assert_array_equal(const.evaluate(0.7)[1], [0.0, 0.0])


def test_sources_math_does_not_import_pydrake():
    import subprocess
    import sys

    code = ("import sys; import dnnism_drake.control.sources_math, dnnism_drake.plants.panda.references; "
            "print('pydrake' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "False"
