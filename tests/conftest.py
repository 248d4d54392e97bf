"""Shared test set-up: a non-interactive matplotlib backend, the repository root on sys.path."""

import os
import sys
from pathlib import Path

os.environ.setdefault("MPLBACKEND", "Agg")

REPO_ROOT = Path(__file__).resolve().parents[1]
if str(REPO_ROOT) not in sys.path:  # `diagrams` is a top-level package of the repository
    sys.path.insert(0, str(REPO_ROOT))
