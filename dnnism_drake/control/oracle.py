"""Model oracles for the ideal (model-based) ISM, scheme S0 of spec-ch5 §1.

The oracle replaces the two DNNs by the true f2(x) and B(x) of the plant: with it the
integral sliding variable is the ideal one of (5.4)-(5.7) and sigma stays in the sampled
band |sigma| <~ Ts rho lambda_bar(C2 B) from t0 (Thm 2.3). Feed its outputs to a
:class:`~dnnism_drake.control.dnn_ism.DnnIsmController` with ``model="oracle"`` (ports
``f_true``, ``B_true``) or to the modular blocks. For the Panda use ``OracleDynamics`` of
:mod:`dnnism_drake.plants.panda` (outputs ``f2`` and ``B_vec``).
"""

from __future__ import annotations

import numpy as np
from pydrake.systems.framework import LeafSystem

from dnnism_drake.errors import ConfigError, check_positive
from dnnism_drake.plants.duffing import duffing_f2


class DuffingOracle(LeafSystem):
    """The true f2 and B = 1 of the Duffing oscillator (2.3), for the oracle ISM (S0).

    .. pydrake_system::

        name: DuffingOracle
        input_ports:
        - x
        output_ports:
        - f2
        - B_vec
        - f

    ``f2`` = x1 - x1^3 - eta_d x2 (1), ``B_vec`` = [1] (1), ``f`` = [x2; f2] (2, for the
    general case). Stateless; ``f2`` and ``f`` have direct feedthrough from ``x``.

    Args:
        eta_d: the damping eta_d >= 0 of (2.3).
        name: system name.
    """

    def __init__(self, eta_d: float = 1.0, *, name: str = "oracle"):
        super().__init__()
        self.eta_d = check_positive(f"DuffingOracle({name})", "eta_d", eta_d, allow_zero=True)
        self.set_name(name)
        self._x = self.DeclareVectorInputPort("x", 2)
        self.DeclareVectorOutputPort("f2", 1, lambda c, o: o.SetFromVector([duffing_f2(self._x.Eval(c), self.eta_d)]))
        self.DeclareVectorOutputPort("B_vec", 1, lambda c, o: o.SetFromVector([1.0]),
                                     prerequisites_of_calc={self.nothing_ticket()})
        self.DeclareVectorOutputPort("f", 2, self._calc_f)

    def _calc_f(self, context, output):
        x = self._x.Eval(context)
        output.SetFromVector([x[1], duffing_f2(x, self.eta_d)])


class FunctionOracle(LeafSystem):
    """Oracle from two Python functions: ``f2(x)`` (m, or n with f1) and ``B(x)`` (m x m).

    .. pydrake_system::

        name: FunctionOracle
        input_ports:
        - x
        output_ports:
        - f2
        - B_vec

    ``B_vec`` = vec(B(x)) column-major. Stateless, direct feedthrough from ``x``.

    Args:
        f2: callable x -> array of size ``n_f``.
        B: callable x -> m x m array.
        num_states, num_inputs: n and m.
        n_f: the size of f2's output (m, or n for [f1; f2]).
        name: system name.
    """

    def __init__(self, f2, B, *, num_states: int, num_inputs: int, n_f: int | None = None, name: str = "oracle"):
        super().__init__()
        n, m = int(num_states), int(num_inputs)
        n_f = m if n_f is None else int(n_f)
        if not callable(f2) or not callable(B):
            raise ConfigError(f"FunctionOracle({name}): f2={f2!r} and B={B!r} must be callables")
        self.set_name(name)
        self._x = self.DeclareVectorInputPort("x", n)
        self.DeclareVectorOutputPort("f2", n_f, lambda c, o: o.SetFromVector(np.asarray(f2(self._x.Eval(c)), float)))
        self.DeclareVectorOutputPort(
            "B_vec", m * m,
            lambda c, o: o.SetFromVector(np.asarray(B(self._x.Eval(c)), float).reshape(-1, order="F")))
