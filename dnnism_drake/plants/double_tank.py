"""The double tank (6.59) of Sec. 6.3.4 (scheme C): tank 2 drains into tank 1, tank 1 drains out.

With water levels x = [x1, x2] [m] and inflows u = [u1, u2] [m³/s], Torricelli's law gives::

    x1' = −(a1/S1) √(2 g x1) + (a2/S1) √(2 g x2) + u1/S1 + h1
    x2' = −(a2/S2) √(2 g x2) + u2/S2 + h2

i.e. x' = f(x) + B u + h with B = diag(1/S1, 1/S2) (= diag(58.82, 32.26) for the defaults). The
square roots are taken of max(x, 0), so an (unphysical) negative level neither drains nor
produces NaN. The numerics are the pure functions :func:`double_tank_drift`,
:func:`double_tank_input_matrix` and :func:`double_tank_rhs`; :class:`DoubleTankPlant` only
declares the ports and the state.
"""

import dataclasses
import math

import numpy as np
from pydrake.systems.framework import BasicVector, ContinuousStateIndex, LeafSystem

from dnnism_drake.errors import ConfigError, SimulationError, as_vector, block_label, check_finite, check_positive


@dataclasses.dataclass
class DoubleTankConfig:
    """Parameters of the double tank (6.59) (values of Sec. 6.3.4).

    Attributes:
        S1: cross-section of tank 1 [m²] (0.017).
        S2: cross-section of tank 2 [m²] (0.031).
        a1: outlet area of tank 1 [m²] (0.007).
        a2: outlet area of tank 2, feeding tank 1 [m²] (0.007).
        g: gravitational acceleration [m/s²] (9.81).
        x0: initial levels [m]. Default [0.375, 0.375], the centre of the admissible box
            [0.05, 0.7]²: the dissertation does not give it [NOT REPORTED, spec-ch6 §6.C].

    Notes:
        [NOT REPORTED] x0 = [0.375, 0.375]. The disturbance h is added to ẋ unscaled, as
        printed in (6.59) (not through B).
    """

    S1: float = 0.017
    S2: float = 0.031
    a1: float = 0.007
    a2: float = 0.007
    g: float = 9.81
    x0: list[float] = dataclasses.field(default_factory=lambda: [0.375, 0.375])

    def validate(self) -> None:
        for name in ("S1", "S2", "a1", "a2", "g"):
            check_positive("DoubleTankConfig", name, getattr(self, name))
        as_vector("DoubleTankConfig", "x0", self.x0, size=2)


def _params(p: DoubleTankConfig | None) -> DoubleTankConfig:
    return DoubleTankConfig() if p is None else p


def double_tank_drift(x, p: DoubleTankConfig | None = None) -> np.ndarray:
    """f(x) of (6.59): [−(a1/S1)√(2g x1) + (a2/S1)√(2g x2); −(a2/S2)√(2g x2)], with √max(x, 0)."""
    p = _params(p)
    q1 = math.sqrt(2.0 * p.g * max(float(x[0]), 0.0))
    q2 = math.sqrt(2.0 * p.g * max(float(x[1]), 0.0))
    return np.array([(-p.a1 * q1 + p.a2 * q2) / p.S1, -p.a2 * q2 / p.S2])


def double_tank_input_matrix(p: DoubleTankConfig | None = None) -> np.ndarray:
    """B = diag(1/S1, 1/S2) of (6.59)."""
    p = _params(p)
    return np.diag([1.0 / p.S1, 1.0 / p.S2])


def double_tank_rhs(x, u, h=(0.0, 0.0), p: DoubleTankConfig | None = None) -> np.ndarray:
    """ẋ = f(x) + B u + h of (6.59)."""
    p = _params(p)
    u = np.asarray(u, dtype=float).reshape(2)
    return double_tank_drift(x, p) + np.array([u[0] / p.S1, u[1] / p.S2]) + np.asarray(h, dtype=float).reshape(2)


def double_tank_equilibrium(u, p: DoubleTankConfig | None = None) -> np.ndarray:
    """The steady levels for a constant inflow u >= 0 (h = 0): a2√(2g x2) = u2 and
    a1√(2g x1) = u1 + u2, i.e. x2 = (u2/a2)²/(2g), x1 = ((u1 + u2)/a1)²/(2g)."""
    p = _params(p)
    u1, u2 = (float(v) for v in np.asarray(u, dtype=float).reshape(2))
    if u2 < 0 or u1 + u2 < 0:
        raise ConfigError(f"double_tank_equilibrium: u={[u1, u2]!r} has no steady state (needs u2 >= 0, u1 + u2 >= 0)")
    return np.array([((u1 + u2) / p.a1) ** 2 / (2 * p.g), (u2 / p.a2) ** 2 / (2 * p.g)])


class DoubleTankPlant(LeafSystem):
    """The double tank (6.59) as a continuous-time LeafSystem.

    .. pydrake_system::

        name: DoubleTankPlant
        input_ports:
        - u
        - h
        output_ports:
        - x

    ``u`` (size 2, inflows [m³/s]) and ``h`` (size 2, disturbance [m/s], added to ẋ as in
    (6.59)); ``h`` may be left unconnected, in which case it is zero. ``x`` (size 2, levels
    [m]) is the continuous state; it has no direct feedthrough.

    Args:
        config: a :class:`DoubleTankConfig`.

    Notes:
        √max(x, 0) keeps the model defined for negative levels (spec-ch6 §8.5). The initial
        levels [0.375, 0.375] are [NOT REPORTED]; change them per context with
        :meth:`set_state`. A NaN/inf in ``u``, ``h`` or x during a simulation raises
        SimulationError naming the plant, the signal and the time.
    """

    def __init__(self, config: DoubleTankConfig | None = None):
        super().__init__()
        config = DoubleTankConfig() if config is None else config
        config.validate()
        self.config = config
        p = config
        self._k = (p.a1 / p.S1, p.a2 / p.S1, p.a2 / p.S2, 1.0 / p.S1, 1.0 / p.S2, 2.0 * p.g)
        self.DeclareContinuousState(BasicVector(np.asarray(config.x0, dtype=float)))
        self._u = self.DeclareVectorInputPort("u", 2)
        self._h = self.DeclareVectorInputPort("h", 2)
        self.DeclareStateOutputPort("x", ContinuousStateIndex(0))

    def set_state(self, context, x) -> None:
        """Sets the levels x = [x1, x2] in this plant's ``context``."""
        context.SetContinuousState(as_vector("DoubleTankPlant.set_state", "x", x, size=2))

    def DoCalcTimeDerivatives(self, context, derivatives):
        x = context.get_continuous_state_vector().get_value()
        u = self._u.Eval(context)
        k11, k12, k22, b1, b2, g2 = self._k
        q1 = math.sqrt(g2 * x[0]) if x[0] > 0.0 else 0.0
        q2 = math.sqrt(g2 * x[1]) if x[1] > 0.0 else 0.0
        d = derivatives.get_mutable_vector().get_mutable_value()
        d[0] = -k11 * q1 + k12 * q2 + b1 * u[0]
        d[1] = -k22 * q2 + b2 * u[1]
        if self._h.HasValue(context):
            h = self._h.Eval(context)
            d[0] += h[0]
            d[1] += h[1]
        if not math.isfinite(d[0] + d[1]):  # one scalar test; an error-controlled integrator would spin on NaN
            hv = self._h.Eval(context) if self._h.HasValue(context) else np.zeros(2)
            check_finite(self.get_name() or "DoubleTankPlant", context.get_time(), u=u, h=hv, x=x)
            raise SimulationError(f"{block_label(self.get_name() or 'DoubleTankPlant')}: non-finite xdot at "
                                  f"t = {context.get_time():.6g} s")
