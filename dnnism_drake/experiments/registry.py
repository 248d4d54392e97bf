"""The experiment registry: names, one-line summaries, config types and run functions.

Experiments live in the top-level ``diagrams`` package, one module per dissertation
experiment; ``diagrams/__init__.py`` maps each name to ``"module:attribute"`` (an
:class:`Experiment`) and a one-line summary. Modules are imported only when used, so ``list`` is fast.
"""

from __future__ import annotations

import dataclasses
import importlib
from typing import Callable

from dnnism_drake.errors import ConfigError


@dataclasses.dataclass(frozen=True)
class Experiment:
    """One runnable experiment.

    Args:
        name: the CLI name (``duffing-smc``).
        summary: one line for ``dnnism-drake list``, citing the dissertation section.
        config_type: the config dataclass (every field defaulted; has ``duration``).
        run: ``run(config, results, progress) -> dict`` of metrics; it writes time series
            and plots into ``results`` (a :class:`Results`).
    """

    name: str
    summary: str
    config_type: type
    run: Callable


def _registry() -> dict[str, tuple[str, str]]:
    diagrams = importlib.import_module("diagrams")
    return diagrams.EXPERIMENTS


def list_experiments() -> list[tuple[str, str]]:
    """Returns ``[(name, summary), ...]`` without importing the experiment modules."""
    return [(name, summary) for name, (_, summary) in _registry().items()]


def find_experiment(name: str) -> Experiment:
    """Imports and returns the experiment called ``name``; ConfigError if unknown."""
    reg = _registry()
    if name not in reg:
        raise ConfigError(f"unknown experiment {name!r}; known: {', '.join(reg)}")
    target, _ = reg[name]
    module_name, _, attr = target.partition(":")
    module = importlib.import_module(module_name)
    exp = getattr(module, attr or "EXPERIMENT", None)
    if not isinstance(exp, Experiment) or exp.name != name:
        raise RuntimeError(f"{target} is not the Experiment {name!r}")
    return exp
