"""The Duffing oscillator (2.3), the benchmark plant of Ch. 2, 5, 6 and 7.

From the rod (2.1) with sin x1 ≈ x1 − x1³/6, normalised so that g/l − a/(m l²) = 1 and
g/(6 l) = 1, with damping η_d = k/(m l²) and u = τ/(m l²), eq. (2.3) reads::

    x1' = x2
    x2' = x1 (1 − x1²) − η_d x2 + u + h

In the reduced form (2.16)-(2.17), (5.1): n = 2, m = 1, f1 = x2 (known), f2 = x1 − x1³ − η_d x2,
B = 1, and the matched disturbance h enters the x2 channel. The unforced system has the
equilibria x1 ∈ {−1, 0, 1} (a double well; 0 is unstable).

The numerics are the pure functions :func:`duffing_drift` and :func:`duffing_rhs`;
:class:`DuffingPlant` only declares the ports and the state.
"""

import dataclasses
import math

import numpy as np

from pydrake.systems.framework import BasicVector, ContinuousStateIndex, LeafSystem

from dnnism_drake.errors import ConfigError, SimulationError, as_vector, block_label, check_finite


@dataclasses.dataclass
class DuffingConfig:
    """Parameters of the Duffing oscillator (2.3).

    Attributes:
        eta_d: damping η_d = k/(m l²) >= 0. Default 1: Ch. 5 does not restate it; §2.4.3 uses
            "(2.3) with η = 1" [UNSURE, spec-ch5 §3.1].
        x0: initial state [x1, x2]. Default [0, 0]: the Ch. 5 experiments do not report it
            [NOT REPORTED, spec-ch5 §3.1].

    Notes:
        [UNSURE] η_d = 1; [NOT REPORTED] x0 = [0, 0] (see the attributes).
    """

    eta_d: float = 1.0
    x0: list[float] = dataclasses.field(default_factory=lambda: [0.0, 0.0])

    def validate(self) -> None:
        if not (isinstance(self.eta_d, (int, float)) and math.isfinite(self.eta_d) and self.eta_d >= 0):
            raise ConfigError(f"DuffingConfig.eta_d={self.eta_d!r} must be finite and >= 0 (a damping)")
        as_vector("DuffingConfig", "x0", self.x0, size=2)


def duffing_drift(x, eta_d: float = 1.0) -> np.ndarray:
    """The drift f(x) = [x2; x1(1 − x1²) − η_d x2] of (2.3) (B = [0; 1])."""
    x1, x2 = float(x[0]), float(x[1])
    return np.array([x2, x1 * (1.0 - x1 * x1) - eta_d * x2])


def duffing_rhs(x, u, h=0.0, eta_d: float = 1.0) -> np.ndarray:
    """ẋ of (2.3): f(x) + [0; u + h] for scalar (or size-1) u and h."""
    x1, x2 = float(x[0]), float(x[1])
    return np.array([x2, x1 * (1.0 - x1 * x1) - eta_d * x2 + float(np.asarray(u).reshape(-1)[0])
                     + float(np.asarray(h).reshape(-1)[0])])


def duffing_f2(x, eta_d: float = 1.0) -> float:
    """The unknown part f2(x) = x1 − x1³ − η_d x2 of the reduced form (5.1)."""
    x1, x2 = float(x[0]), float(x[1])
    return x1 - x1 ** 3 - eta_d * x2


class DuffingPlant(LeafSystem):
    """The Duffing oscillator (2.3) as a continuous-time LeafSystem.

    .. pydrake_system::

        name: DuffingPlant
        input_ports:
        - u
        - h
        output_ports:
        - x

    ``u`` (size 1) is the control, ``h`` (size 1) the matched disturbance; ``h`` may be left
    unconnected, in which case it is zero. ``x`` (size 2) is the continuous state
    [x1, x2]; it has no direct feedthrough.

    Args:
        config: a :class:`DuffingConfig` (η_d and the default initial state).

    Notes:
        η_d = 1 by default [UNSURE]; x(0) = [0, 0] by default [NOT REPORTED]. The initial
        state can be changed per context with :meth:`set_state`. A NaN/inf in ``u``, ``h`` or
        x during a simulation raises SimulationError naming the plant, the signal and the time
        (an error-controlled integrator would otherwise shrink its step forever).
    """

    def __init__(self, config: DuffingConfig | None = None):
        super().__init__()
        config = DuffingConfig() if config is None else config
        config.validate()
        self.config = config
        self._eta = float(config.eta_d)
        self.DeclareContinuousState(BasicVector(np.asarray(config.x0, dtype=float)), 1, 1, 0)
        self._u = self.DeclareVectorInputPort("u", 1)
        self._h = self.DeclareVectorInputPort("h", 1)
        self.DeclareStateOutputPort("x", ContinuousStateIndex(0))

    def set_state(self, context, x) -> None:
        """Sets x = [x1, x2] in this plant's ``context``."""
        x = as_vector("DuffingPlant.set_state", "x", x, size=2)
        context.SetContinuousState(x)

    def _raise_non_finite(self, context, x) -> None:
        """SimulationError naming the plant, the time and the first non-finite signal."""
        h = self._h.Eval(context) if self._h.HasValue(context) else np.zeros(1)
        check_finite(self.get_name() or "DuffingPlant", context.get_time(), u=self._u.Eval(context), h=h, x=x)
        raise SimulationError(f"{block_label(self.get_name() or 'DuffingPlant')}: non-finite xdot at "
                              f"t = {context.get_time():.6g} s")

    def DoCalcTimeDerivatives(self, context, derivatives):
        x = context.get_continuous_state_vector().get_value()
        x1 = x[0]
        a = x1 * (1.0 - x1 * x1) - self._eta * x[1] + self._u.Eval(context)[0]
        if self._h.HasValue(context):
            a += self._h.Eval(context)[0]
        if not math.isfinite(a + x[1]):  # one scalar test; an error-controlled integrator would spin on NaN
            self._raise_non_finite(context, x)
        d = derivatives.get_mutable_vector().get_mutable_value()
        d[0] = x[1]
        d[1] = a
