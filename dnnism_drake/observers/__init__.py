"""Unknown-input observers for fault diagnosis (Ch. 7-8).

* :mod:`.uio_math` / :mod:`.uio`: the ISM unknown-input observer of Sec. 7.2 (model-based,
  (7.2)-(7.7)) and the DNN-ISM UIO of Sec. 7.3 ((7.8)-(7.15)), one core
  (:class:`UioCore`, ``UioConfig.model = "known" | "dnn"``) and one LeafSystem
  (:class:`UnknownInputObserver`);
* :mod:`.sosm_math` / :mod:`.sosm`: the bank of second-order sliding-mode UIOs of Sec. 8.3.2.

The numerics (``*_math``) are imported here; the Drake blocks (``UnknownInputObserver``,
``connect_uio``, ``SosmUio``) are loaded on first use, so importing the package needs no pydrake.
"""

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

_DRAKE = {"UnknownInputObserver": "uio", "connect_uio": "uio", "SosmUio": "sosm"}


def __getattr__(name):  # the Drake blocks import pydrake: load them lazily
    if name in _DRAKE:
        import importlib

        return getattr(importlib.import_module(f"dnnism_drake.observers.{_DRAKE[name]}"), name)
    raise AttributeError(f"module 'dnnism_drake.observers' has no attribute {name!r}")


__all__ = [
    "OBSERVER_DRIFTS",
    "UIO_MODELS",
    "PlantModel",
    "SosmUio",
    "SosmUioConfig",
    "UioConfig",
    "UioCore",
    "UioLayout",
    "UioModel",
    "UnknownInputObserver",
    "connect_uio",
    "duffing_model",
    "duffing_uio_config",
    "fault_estimate",
    "pi_injection",
    "sigma_rate",
]

from dnnism_drake.observers.sosm_math import SosmUioConfig  # noqa: E402  (helper F's SOSM UIO bank, Sec. 8.3.2)
