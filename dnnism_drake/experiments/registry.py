"""The experiment registry: names, one-line summaries, config types and run functions.

Experiments live in the package ``dnnism_drake.diagrams`` (the repository's top-level
folder ``diagrams/``, installed under the library's namespace: PyPI has an unrelated
``diagrams``), one module per dissertation experiment; ``diagrams/__init__.py`` maps each
name to ``"module:attribute"`` (an :class:`Experiment`) and a one-line summary. Modules are
imported only when used, so ``list`` is fast.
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
        summarize: optional ``summarize(metrics) -> list[dict]``, the few headline figures
            that ``dnnism-drake run`` prints at the end of a run instead of every metric
            (those stay in ``metrics.json`` and ``dnnism-drake show``). Each row is a dict
            ``{"figure": str, "value": number | None, "target": str, "pass": bool | None}``;
            build rows with :func:`summary_row`. (Named ``summarize`` because ``summary``
            is the one-line description above.)
        seed_field: the dotted config field that ``dnnism-drake sweep --seeds N`` sets to
            0 .. N-1 (e.g. ``"controller.seed"``, the initial weights); None when the experiment
            has no random seed (then a sweep needs ``--seed-key`` to use ``--seeds``).
    """

    name: str
    summary: str
    config_type: type
    run: Callable
    summarize: Callable[[dict], list[dict]] | None = None
    seed_field: str | None = None


def summary_row(figure: str, value, target: str = "", passed: bool | None = None, *,
                at_most: float | None = None, at_least: float | None = None) -> dict:
    """One row of an experiment's end-of-run summary (see :attr:`Experiment.summarize`).

    Args:
        figure: what is measured, e.g. ``"max ||sigma|| on [2, 15] s"``.
        value: the measured number; None when it was not measured (a variant switched
            off), which makes the row "n.a.".
        target: the claim or target in words, e.g. ``"<= 2e-3"``; generated from
            ``at_most``/``at_least`` when empty.
        passed: True/False, or None when the figure has no pass/fail target; computed
            from ``at_most``/``at_least`` when those are given (a NaN value fails).
        at_most, at_least: a bound that the value must not exceed / fall below.

    Returns:
        ``{"figure", "value", "target", "pass"}``.
    """
    import math
    import numbers

    if not isinstance(figure, str) or not figure:
        raise ConfigError(f"summary_row: figure={figure!r} must be a non-empty string")
    if value is not None:
        if isinstance(value, bool) or not isinstance(value, numbers.Real):
            raise ConfigError(f"summary_row({figure!r}): value={value!r} must be a real number or None")
        value = float(value) if not isinstance(value, numbers.Integral) else int(value)
    bounds = [(b, op) for b, op in ((at_most, "<="), (at_least, ">=")) if b is not None]
    if bounds and passed is not None:
        raise ConfigError(f"summary_row({figure!r}): give passed= or at_most=/at_least=, not both")
    if bounds:
        if not target:
            target = " and ".join(f"{op} {b:.3g}" for b, op in bounds)
        if value is None:
            passed = None
        elif math.isnan(value):
            passed = False
        else:
            passed = all(value <= b if op == "<=" else value >= b for b, op in bounds)
    if passed is not None and not isinstance(passed, bool):
        passed = bool(passed)
    return {"figure": figure, "value": value, "target": str(target), "pass": passed}


def _registry() -> dict[str, tuple[str, str]]:
    diagrams = importlib.import_module("dnnism_drake.diagrams")
    return diagrams.EXPERIMENTS


def list_experiments() -> list[tuple[str, str]]:
    """Returns ``[(name, summary), ...]`` without importing the experiment modules."""
    return [(name, summary) for name, (_, summary) in _registry().items()]


def find_experiment(name: str) -> Experiment:
    """Imports and returns the experiment called ``name``; ConfigError if unknown.

    ``name`` is a registered name (``dnnism-drake list``) or, for an experiment of your own,
    ``"package.module:ATTRIBUTE"`` naming an :class:`Experiment` (importable on ``sys.path``;
    ``dnnism-drake run`` and ``sweep`` accept it too)."""
    reg = _registry()
    if name in reg:
        target, _ = reg[name]
        module_name, _, attr = target.partition(":")
        module = importlib.import_module(module_name)
        exp = getattr(module, attr or "EXPERIMENT", None)
        if not isinstance(exp, Experiment) or exp.name != name:
            raise RuntimeError(f"{target} is not the Experiment {name!r}")
        return exp
    if ":" in name:
        module_name, _, attr = name.partition(":")
        try:
            module = importlib.import_module(module_name)
        except ImportError as err:
            raise ConfigError(f"experiment {name!r}: cannot import {module_name!r} ({err})") from None
        exp = getattr(module, attr, None)
        if not isinstance(exp, Experiment):
            raise ConfigError(f"experiment {name!r}: {module_name}.{attr} is not an Experiment "
                              f"(got {type(exp).__name__})")
        return exp
    raise ConfigError(f"unknown experiment {name!r}; known: {', '.join(reg)} (or module:ATTRIBUTE)")
