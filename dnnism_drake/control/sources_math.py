"""Reference and disturbance signals with analytic derivatives, in pure numpy (no pydrake).

The Drake blocks that output these signals are in :mod:`dnnism_drake.control.sources`; the
classes here evaluate the same signals (and their first two time derivatives) at arbitrary
times, for metrics, plots and tests.

* :class:`SinusoidalTrajectory`: y(t) = c + A ⊙ sin(ω ⊙ t + φ), per component (a constant is
  A = 0; a cosine is φ = π/2). Every reference and disturbance of §5.5.2 and §5.6 has this
  form (spec-ch5 §3.3, §3.4).
* :class:`PiecewiseConstant`: y(t) = values[i] on [times[i], times[i+1]), right-continuous,
  with ẏ = ÿ = 0 (the set-point reference of §5.5.1; the jumps themselves are not
  differentiated, as in the dissertation).
* :func:`reference_state`: (x*, ẋ*) of the reduced second-order form (5.72),
  x = [q; q̇]: x* = [y; ẏ], ẋ* = [ẏ; ÿ]; or of a first-order plant, x* = y, ẋ* = ẏ.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from dnnism_drake.errors import ConfigError, as_matrix, as_vector


class _ReferenceSignal:
    """y, ẏ, ÿ and the reference state from ``evaluate(t) -> (y, ẏ, ÿ)`` (shared by the signals)."""

    def value(self, t):
        """y(t)."""
        return self.evaluate(t)[0]

    def derivative(self, t):
        """ẏ(t)."""
        return self.evaluate(t)[1]

    def second_derivative(self, t):
        """ÿ(t)."""
        return self.evaluate(t)[2]

    def state(self, t, order: int = 2):
        """(x*, ẋ*) = ([y; ẏ], [ẏ; ÿ]) for the reduced form (5.72) (``order=1``: (y, ẏ))."""
        return reference_state(*self.evaluate(t), order=order)


@dataclasses.dataclass(frozen=True)
class SinusoidalTrajectory(_ReferenceSignal):
    """y(t) = offset + amplitude ⊙ sin(frequency ⊙ t + phase), per component.

    Attributes:
        offset, amplitude, frequency, phase: equal-length vectors (stored as tuples of
            floats); frequency in rad/s, phase in rad.

    Raises:
        ConfigError: a vector is not finite or the lengths differ.
    """

    offset: tuple
    amplitude: tuple
    frequency: tuple
    phase: tuple

    def __post_init__(self):
        n = len(np.atleast_1d(np.asarray(self.offset, dtype=float)))
        for name in ("offset", "amplitude", "frequency", "phase"):
            v = as_vector("SinusoidalTrajectory", name, getattr(self, name), size=n)
            object.__setattr__(self, name, tuple(float(a) for a in v))

    @classmethod
    def constant(cls, value) -> "SinusoidalTrajectory":
        """The constant signal y(t) = value (ẏ = ÿ = 0)."""
        c = as_vector("SinusoidalTrajectory.constant", "value", value)
        z = (0.0,) * c.size
        return cls(offset=tuple(c), amplitude=z, frequency=z, phase=z)

    @property
    def size(self) -> int:
        """Number of components."""
        return len(self.offset)

    def arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(offset, amplitude, frequency, phase) as float arrays."""
        return (np.asarray(self.offset), np.asarray(self.amplitude),
                np.asarray(self.frequency), np.asarray(self.phase))

    _arrays = arrays  # the name used before the move to the library

    def evaluate(self, t):
        """Returns (y, ẏ, ÿ); for an array t of shape (N,) each has shape (N, size).

        ẏ = A ω cos(ω t + φ), ÿ = −A ω² sin(ω t + φ) (analytic).
        """
        c, a, w, p = self.arrays()
        tt = np.asarray(t, dtype=float)
        arg = np.multiply.outer(tt, w) + p
        s, co = np.sin(arg), np.cos(arg)
        return c + a * s, a * w * co, -a * w * w * s



def piecewise_constant_values(times, values) -> tuple[np.ndarray, np.ndarray]:
    """Validated (times, values) of a piecewise-constant signal; values is (len(times), n).

    Raises:
        ConfigError: ``times`` does not start at 0 or does not increase strictly, or
            ``values`` has not one finite row per time.
    """
    where = "piecewise_constant_source"
    t = as_vector(where, "times", times)
    if t[0] != 0.0 or np.any(np.diff(t) <= 0.0):
        raise ConfigError(f"{where}: times={t.tolist()!r} must start at 0 and increase strictly")
    try:
        v = np.asarray(values, dtype=float)
    except (TypeError, ValueError):
        raise ConfigError(f"{where}: values={values!r} must have one row of equal size per time") from None
    if v.ndim == 1:
        v = v.reshape(-1, 1)
    v = as_matrix(where, "values", v, rows=t.size)
    return t, v


def piecewise_constant_value(times, values, t: float) -> np.ndarray:
    """The value of the piecewise-constant signal at time ``t`` (right-continuous)."""
    tt, v = piecewise_constant_values(times, values)
    return v[max(0, int(np.searchsorted(tt, t, side="right")) - 1)].copy()


@dataclasses.dataclass(frozen=True)
class PiecewiseConstant(_ReferenceSignal):
    """y(t) = values[i] on [times[i], times[i+1]), the last row after; ẏ = ÿ = 0.

    The numpy twin of :func:`dnnism_drake.control.sources.piecewise_constant_source`
    (right-continuous: at a switching time y already has the new value). Example, the
    set-point reference of §5.5.1: ``PiecewiseConstant([0, 20], [[1.25, 0], [-0.25, 0]])``.

    Attributes:
        times: switching times [s]; start at 0 and increase strictly.
        values: one row (of size n) per time; a flat list is read as n = 1.

    Raises:
        ConfigError: see :func:`piecewise_constant_values`.
    """

    times: tuple
    values: tuple

    def __post_init__(self):
        t, v = piecewise_constant_values(self.times, self.values)
        object.__setattr__(self, "times", tuple(float(a) for a in t))
        object.__setattr__(self, "values", tuple(tuple(float(a) for a in row) for row in v))

    @property
    def size(self) -> int:
        """Number of components."""
        return len(self.values[0])

    def arrays(self) -> tuple[np.ndarray, np.ndarray]:
        """(times (K,), values (K, n)) as float arrays."""
        return np.asarray(self.times), np.asarray(self.values)

    def evaluate(self, t):
        """Returns (y, ẏ, ÿ) with ẏ = ÿ = 0; for t of shape (N,) each has shape (N, size)."""
        tt, v = self.arrays()
        t_arr = np.asarray(t, dtype=float)
        idx = np.maximum(np.searchsorted(tt, t_arr, side="right") - 1, 0)
        y = v[idx]
        z = np.zeros_like(y)
        return y, z, z.copy()



def reference_state(y, yd, ydd, order: int = 2):
    """(x*, ẋ*) from y, ẏ, ÿ (arrays whose last axis is the component).

    ``order=2``: the reduced form (5.72) with x = [q; q̇]: x* = [y; ẏ], ẋ* = [ẏ; ÿ].
    ``order=1``: a plant whose state is the tracked output itself: x* = y, ẋ* = ẏ.
    """
    order = check_order(order)
    if order == 1:
        return np.asarray(y), np.asarray(yd)
    return np.concatenate([y, yd], axis=-1), np.concatenate([yd, ydd], axis=-1)


def check_order(order) -> int:
    """Validates the ``order`` of a reference (1 or 2); ConfigError otherwise."""
    if order not in (1, 2) or isinstance(order, bool):
        raise ConfigError(f"reference order={order!r}; allowed: 1 (x* = y, ẋ* = ẏ) or 2 "
                          "(x* = [y; ẏ], ẋ* = [ẏ; ÿ], the reduced form (5.72))")
    return int(order)
