"""Running one experiment: resolve its config, prepare the results folder, run, save.

:func:`run_experiment` is what ``dnnism-drake run`` does; :func:`resolve_config` and
:func:`run_config` are its two halves, used by the sweep (:mod:`dnnism_drake.experiments.sweep`)
to resolve every cell's config before any cell runs and to run a cell from its resolved config.
"""

from __future__ import annotations

import time
from pathlib import Path

from dnnism_drake.experiments.registry import Experiment, find_experiment


def as_experiment(name_or_experiment) -> Experiment:
    """An :class:`Experiment` from itself, a registered name or ``"module:ATTRIBUTE"``."""
    if isinstance(name_or_experiment, Experiment):
        return name_or_experiment
    return find_experiment(str(name_or_experiment))


def resolve_config(name_or_experiment, *, config_file: str | Path | None = None,
                   duration: float | None = None, overrides=()):
    """The validated config of an experiment: its defaults, then ``config_file`` (YAML), then
    ``duration``, then the ``dotted.key=value`` ``overrides`` in order. Bad names, types and
    values raise :class:`~dnnism_drake.errors.ConfigError` before anything runs."""
    from dnnism_drake.experiments.config import apply_overrides, load_config, validate_config

    exp = as_experiment(name_or_experiment)
    config = exp.config_type()
    if config_file is not None:
        config = load_config(exp.config_type, filename=config_file)
    overrides = list(overrides)
    if duration is not None:
        overrides = [f"duration={float(duration)!r}", *overrides]
    config = apply_overrides(config, overrides)
    validate_config(config)
    return config


def run_config(name_or_experiment, config, out: str | Path, *, progress: bool = True,
               overwrite: bool = False):
    """Runs an experiment from a resolved ``config`` into the folder ``out``; returns
    ``(metrics, results)``. The folder is checked first
    (:func:`~dnnism_drake.experiments.results.prepare_results_dir`): one that holds a run is
    refused unless ``overwrite``. ``metrics["wall_time_s"]`` is set when the experiment does not
    set it."""
    from dnnism_drake.experiments.results import Results, prepare_results_dir

    exp = as_experiment(name_or_experiment)
    results = Results(prepare_results_dir(out, overwrite=overwrite))
    results.save_config(config)
    t0 = time.perf_counter()
    metrics = dict(exp.run(config, results, progress))
    metrics.setdefault("wall_time_s", time.perf_counter() - t0)
    results.save_metrics(metrics)
    return metrics, results


def run_experiment(name: str, *, out: Path | None = None, duration: float | None = None,
                   config_file: Path | None = None, overrides=(), progress: bool = True,
                   overwrite: bool = False):
    """Runs experiment ``name`` and writes its results folder (default ``results/NAME``);
    returns ``(metrics, results)``, the :class:`~dnnism_drake.experiments.Results` (its folder
    is ``results.dir``).

    The config is read and validated before the folder is touched. A folder that already holds a
    run is refused unless ``overwrite`` (then emptied first; see
    :func:`~dnnism_drake.experiments.results.prepare_results_dir`)."""
    exp = as_experiment(name)
    config = resolve_config(exp, config_file=config_file, duration=duration, overrides=overrides)
    out = Path(out) if out is not None else Path("results") / exp.name
    return run_config(exp, config, out, progress=progress, overwrite=overwrite)
