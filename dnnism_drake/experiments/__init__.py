"""Experiment plumbing: typed YAML configs, results folders, progress bars, the registry.

An experiment is a config dataclass plus a ``run(config, results, progress)`` function
that builds its Diagram from library blocks, simulates it, writes time series and plots
into ``results`` and returns the scalar figures of merit (``metrics.json``). The modules
under ``diagrams/`` (installed as ``dnnism_drake.diagrams``) each define one ``EXPERIMENT``;
``dnnism-drake`` finds them through the registry in ``diagrams/__init__.py``.
"""

from dnnism_drake.experiments.config import (
    apply_overrides,
    dump_config,
    load_config,
    validate_config,
)
from dnnism_drake.experiments.registry import Experiment, find_experiment, list_experiments, summary_row
from dnnism_drake.experiments.results import Results
from dnnism_drake.experiments.simulate import advance_with_progress

__all__ = [
    "Experiment",
    "Results",
    "advance_with_progress",
    "apply_overrides",
    "dump_config",
    "find_experiment",
    "list_experiments",
    "load_config",
    "summary_row",
    "validate_config",
]
