"""Matched disturbance injection into the Panda plant (item 3 of issue 3).

The system class (5.1) puts the unknown term at acceleration level,
x2_dot = f2(x) + B(x) u + h. With B = M^{-1} this is the generalized force

    tau_d = M(q) h        ("acceleration": q_ddot = M^{-1}(tau - C q_dot) + h exactly),

fed to the plant's ``applied_generalized_force`` input. On a real robot an unknown term
would rather be a torque, ``tau_d = h`` ("torque"); both are offered, the default follows
(5.1) [UNSURE in the spec: the injection point].
"""

from __future__ import annotations

import numpy as np

from dnnism_drake.errors import ConfigError, check_finite
from dnnism_drake.plants.panda.dynamics import PandaDynamicsSystem

DISTURBANCE_MODES = ("acceleration", "torque")


class DisturbanceInjection(PandaDynamicsSystem):
    """tau_d = M(q) h (acceleration level, (5.1)) or tau_d = h (torque level).

    .. pydrake_system::

        name: DisturbanceInjection
        input_ports:
        - x
        - h
        output_ports:
        - tau

    Args:
        plant: the finalized plant holding the Panda.
        model_instance: the Panda's model instance.
        mode: ``"acceleration"`` or ``"torque"``.

    The output ``tau`` has the size of the whole plant's v (the Panda's entries filled, the
    rest 0), so it connects directly to ``plant.get_applied_generalized_force_input_port()``.
    It depends on ``x`` and ``h`` only (acceleration) or on ``h`` only (torque); ``x`` needs no
    connection in torque mode. M is evaluated in the system's own scratch plant context, with
    the payload copy of its parameter (see ``set_station_payload``).
    """

    def __init__(self, plant, model_instance=None, *, mode: str = "acceleration"):
        if mode not in DISTURBANCE_MODES:
            raise ConfigError(f"DisturbanceInjection: mode={mode!r}; allowed {DISTURBANCE_MODES}")
        super().__init__(plant, model_instance)
        self.mode = mode
        self._h_port = self.DeclareVectorInputPort("h", self.nq)
        self._nv_full = plant.num_velocities()
        if mode == "acceleration":
            pre = self._prerequisites(self._x_port.ticket(), self._h_port.ticket())
        else:
            pre = {self._h_port.ticket()}
        self.DeclareVectorOutputPort("tau", self._nv_full, self._calc, prerequisites_of_calc=pre)

    def _calc(self, context, output):
        h = self._h_port.Eval(context)
        check_finite(self.get_name() or "DisturbanceInjection", context.get_time(), h=h)
        if self.mode == "acceleration":
            self._update_scratch(context)
            tau_p = self._mass_matrix() @ h
        else:
            tau_p = h
        tau = np.zeros(self._nv_full)
        tau[self._v_idx] = tau_p
        output.SetFromVector(tau)
