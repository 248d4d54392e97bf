"""Ready-made diagrams: one module per dissertation experiment.

Each module builds its Diagram from ``dnnism_drake`` blocks and defines an
:class:`dnnism_drake.experiments.Experiment`. ``EXPERIMENTS`` maps the command-line name
to ``"module:attribute"`` and a one-line summary (kept here so that ``dnnism-drake list``
imports nothing heavy).
"""

EXPERIMENTS: dict[str, tuple[str, str]] = {
}
