"""The project's own Franka Emika Panda (FER) model and station (App. C).

Modules:

* :mod:`.parameters`: the published numbers (DH table C.2, limits C.1, Gaz et al. p-hat
  inertials, FR3 reflected inertia, Franka Hand), with sources. No pydrake.
* :mod:`.kinematics`: modified-DH forward kinematics (4.5) and geometric Jacobian
  ``[J_p; J_o]`` in numpy. No pydrake.
* :mod:`.model`: the URDF generator (and the committed ``models/panda_arm.urdf``). No pydrake.
* :mod:`.station`: :class:`PandaConfig`, :func:`add_panda` -> :class:`PandaHandles`,
  :func:`add_oracle`, :func:`set_station_payload`.
* :mod:`.dynamics`: ground truth M, f2, B (5.72), :class:`OracleDynamics`,
  :func:`set_payload`.
* :mod:`.disturbance`: :class:`DisturbanceInjection` (tau_d = M(q) h or h).

The names below are imported lazily, so ``import dnnism_drake.plants.panda`` (and the
numpy-only modules) does not load pydrake.
"""

from __future__ import annotations

import importlib

from dnnism_drake.plants.panda.parameters import (  # noqa: F401  (numpy only)
    A_MAX,
    Q_MAX,
    Q_MIN,
    Q_READY,
    TAU_MAX,
    V_MAX,
)

_LAZY = {
    "PandaConfig": "station", "PandaHandles": "station", "add_panda": "station",
    "add_panda_model": "station", "finish_panda_station": "station", "add_oracle": "station",
    "set_station_payload": "station",
    "OracleDynamics": "dynamics", "GravityCompensation": "dynamics", "set_payload": "dynamics",
    "mass_matrix": "dynamics", "drift_f2": "dynamics", "input_matrix_B": "dynamics",
    "bias_term": "dynamics", "coriolis_matrix": "dynamics",
    "DisturbanceInjection": "disturbance",
    "generate_panda_urdf": "model", "DEFAULT_URDF_PATH": "model",
    "forward_kinematics": "kinematics", "fk_flange": "kinematics", "fk_ee": "kinematics",
    "geometric_jacobian": "kinematics",
}

__all__ = ["A_MAX", "Q_MAX", "Q_MIN", "Q_READY", "TAU_MAX", "V_MAX", *sorted(_LAZY)]


def __getattr__(name):
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    return getattr(importlib.import_module(f"{__name__}.{module}"), name)
