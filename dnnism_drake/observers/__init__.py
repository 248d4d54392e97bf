"""Unknown-input observers for fault diagnosis (Ch. 7-8).

* :mod:`.uio_math` / :mod:`.uio`: the ISM unknown-input observer of Sec. 7.2 (model-based,
  (7.2)-(7.7)) and the DNN-ISM UIO of Sec. 7.3 ((7.8)-(7.15)), one core
  (:class:`UioCore`, ``UioConfig.model = "known" | "dnn"``) and one LeafSystem
  (:class:`UnknownInputObserver`);
* :mod:`.sosm_math` / :mod:`.sosm`: the second-order sliding-mode UIO of Sec. 8.3.2, vectorised over
  channels;
* :mod:`.residual_math` / :mod:`.residual`: the inverse-dynamics residual of Sec. 8.2
  (:class:`InverseDynamicsPd`, :class:`AccelerationFromTorque`); :mod:`.bank`: :class:`SosmUioBank`
  on a robot model (per-joint α, α_r/F, β, thresholds; δ̂_τ = M(q_c) δ̂_y (8.30)) and
  :func:`raise_alpha_for_slew` for the untrackable faults (P8-1);
* :mod:`.drl_math` / :mod:`.drl`: the DRL sensor-fault estimator of Sec. 8.3.1 at run time (numpy actor
  (8.14)-(8.16) from an .npz, flags (8.18), correction (8.19)); :class:`DrlSensorFaultEstimator`.

The numerics (``*_math``) are imported here; the Drake blocks (``UnknownInputObserver``,
``connect_uio``, ``SosmUio``, ``SosmUioBank``, ``InverseDynamicsPd``, ``DrlSensorFaultEstimator``, ...)
are loaded on first use, so importing the package needs no pydrake.
"""

from dnnism_drake.observers.drl_math import (ActorWeights, actor_forward, actor_observation, correct_positions,
                                             load_actor, save_actor, sensor_fault_flags)
from dnnism_drake.observers.residual_math import InverseDynamicsPdConfig, acceleration_from_torque, pd_acceleration
from dnnism_drake.observers.sosm_math import SosmUioConfig, SosmUioLaw, sosm_switching, threshold_flags
from dnnism_drake.observers.uio_math import (
    OBSERVER_DRIFTS,
    UIO_MODELS,
    PlantModel,
    UioConfig,
    UioCore,
    UioLayout,
    UioModel,
    duffing_model,
    duffing_uio_config,
    fault_estimate,
    pi_injection,
    sigma_rate,
)

_DRAKE = {"UnknownInputObserver": "uio", "connect_uio": "uio", "SosmUio": "sosm", "PdAcceleration": "residual",
          "InverseDynamicsPd": "residual", "AccelerationFromTorque": "residual", "SosmUioBank": "bank",
          "SosmUioBankConfig": "bank", "raise_alpha_for_slew": "bank", "DrlSensorFaultEstimator": "drl"}


def __getattr__(name):  # the Drake blocks import pydrake: load them lazily
    if name in _DRAKE:
        import importlib

        return getattr(importlib.import_module(f"dnnism_drake.observers.{_DRAKE[name]}"), name)
    raise AttributeError(f"module 'dnnism_drake.observers' has no attribute {name!r}")


__all__ = [
    "AccelerationFromTorque",
    "ActorWeights",
    "DrlSensorFaultEstimator",
    "InverseDynamicsPd",
    "InverseDynamicsPdConfig",
    "OBSERVER_DRIFTS",
    "PdAcceleration",
    "PlantModel",
    "SosmUio",
    "SosmUioBank",
    "SosmUioBankConfig",
    "SosmUioConfig",
    "SosmUioLaw",
    "UIO_MODELS",
    "UioConfig",
    "UioCore",
    "UioLayout",
    "UioModel",
    "UnknownInputObserver",
    "acceleration_from_torque",
    "actor_forward",
    "actor_observation",
    "connect_uio",
    "correct_positions",
    "duffing_model",
    "duffing_uio_config",
    "fault_estimate",
    "load_actor",
    "pd_acceleration",
    "pi_injection",
    "raise_alpha_for_slew",
    "save_actor",
    "sensor_fault_flags",
    "sigma_rate",
    "sosm_switching",
    "threshold_flags",
]
