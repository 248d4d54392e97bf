"""Shared timing helper of the benchmark scripts (run them as ``python benchmarks/NAME.py``)."""

import time

import numpy as np


def median_us(fn, calls: int, blocks: int) -> tuple[float, float]:
    """(median, min) over ``blocks`` interleaved blocks of the per-call time of ``fn`` [µs]."""
    per = max(1, calls // blocks)
    out = []
    for _ in range(blocks):
        t0 = time.perf_counter()
        for _ in range(per):
            fn()
        out.append((time.perf_counter() - t0) / per * 1e6)
    return float(np.median(out)), float(np.min(out))
