#!/usr/bin/env python3
"""Regenerates dnnism_drake/plants/panda/models/panda_arm.urdf from the published numbers.

Same as ``python -m dnnism_drake.plants.panda.model --write``; ``--check`` exits 1 if the
committed file is stale.
"""

import sys

from dnnism_drake.plants.panda.model import main

if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:] or ["--write"]))
