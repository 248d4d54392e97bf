"""Reference and disturbance sources that Drake's primitives do not give in one call.

Drake's ``Sine`` (h(t) = A sin(ω t + φ), per component) and ``ConstantVectorSource`` cover the
Duffing disturbance and the constant set points. This module adds the piecewise-constant
reference of §5.5.1 (x* = [1.25, 0] on [0, 20) s, then [−0.25, 0]) and of the double-tank
scheme (spec-ch6 §6.C), and a vector sinusoid with per-component phases (the tank disturbance
h = [0.025 sin 6πt, 0.015 cos 8πt]).
"""

import numpy as np
from pydrake.systems.primitives import Sine, TrajectorySource
from pydrake.trajectories import PiecewisePolynomial

from dnnism_drake.errors import ConfigError, as_matrix, as_vector


def piecewise_constant_values(times, values):
    """Validated (times, values) of a piecewise-constant signal; values is (len(times), n)."""
    where = "piecewise_constant_source"
    t = as_vector(where, "times", times)
    if t[0] != 0.0 or np.any(np.diff(t) <= 0.0):
        raise ConfigError(f"{where}: times={t.tolist()!r} must start at 0 and increase strictly")
    v = np.asarray(values, dtype=float)
    if v.ndim == 1:
        v = v.reshape(-1, 1)
    v = as_matrix(where, "values", v, rows=t.size)
    return t, v


def piecewise_constant_source(times, values) -> TrajectorySource:
    """A source whose output is ``values[i]`` on [times[i], times[i+1]) and the last row after.

    Right-continuous: at a switching time the output already has the new value. ``times`` must
    start at 0 and increase strictly; ``values`` has one row (of size n) per time.

    Example: ``piecewise_constant_source([0, 20], [[1.25, 0], [-0.25, 0]])`` (§5.5.1).
    """
    t, v = piecewise_constant_values(times, values)
    breaks = np.append(t, t[-1] + 1.0)  # a final knot; constant extrapolation holds the last row
    samples = np.vstack([v, v[-1]]).T
    return TrajectorySource(PiecewisePolynomial.ZeroOrderHold(breaks, samples))


def piecewise_constant_value(times, values, t: float) -> np.ndarray:
    """The value of the same signal at time ``t`` (pure numpy; for tests and metrics)."""
    tt, v = piecewise_constant_values(times, values)
    return v[max(0, int(np.searchsorted(tt, t, side="right")) - 1)].copy()


def sinusoid_source(amplitudes, frequencies, phases=0.0) -> Sine:
    """h_i(t) = A_i sin(ω_i t + φ_i) per component (ω in rad/s); scalars broadcast.

    A cosine is a phase of π/2: the tank disturbance is
    ``sinusoid_source([0.025, 0.015], [6π, 8π], [0, π/2])``.
    """
    a = np.atleast_1d(np.asarray(amplitudes, dtype=float))
    w = np.atleast_1d(np.asarray(frequencies, dtype=float))
    p = np.atleast_1d(np.asarray(phases, dtype=float))
    try:
        a, w, p = np.broadcast_arrays(a, w, p)
    except ValueError:
        raise ConfigError(f"sinusoid_source: amplitudes {a.tolist()!r}, frequencies {w.tolist()!r} and "
                          f"phases {p.tolist()!r} have incompatible sizes") from None
    for name, arr in (("amplitudes", a), ("frequencies", w), ("phases", p)):
        as_vector("sinusoid_source", name, arr)
    return Sine(a.astype(float).copy(), w.astype(float).copy(), p.astype(float).copy())
