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
