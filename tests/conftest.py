"""Shared test set-up: a non-interactive matplotlib backend.

The package under test is the installed one (``pip install -e '.[test]'``): the experiment
modules of the folder diagrams/ import as ``dnnism_drake.diagrams`` (pyproject.toml
``package-dir``), so the repository root is deliberately NOT put on sys.path (a stale
top-level ``import diagrams`` must fail here as it does for users).
"""

import os

os.environ.setdefault("MPLBACKEND", "Agg")
