"""A toy experiment for the sweep tests: no Drake, milliseconds per cell, every outcome on demand.

Imported by the sweep's worker processes by its module path (the tests put this folder on
PYTHONPATH), as a user's own experiment would be (``"module:ATTRIBUTE"``).
"""

import dataclasses
import os

import numpy as np

from dnnism_drake.errors import SimulationError
from dnnism_drake.experiments import Experiment


@dataclasses.dataclass
class ToyConfig:
    """Config of the toy.

    Attributes:
        duration: simulated time [s] (scales the result).
        a: the grid parameter; a > fail_above raises, a < 0 reports divergence, a == 99 kills the worker.
        seed: the random seed.
        fail_above: the threshold of the failure.
        sleep_s: seconds to sleep first (after writing this process's pid into the cell folder).
    """

    duration: float = 1.0
    a: float = 1.0
    seed: int = 0
    fail_above: float = 10.0
    sleep_s: float = 0.0


def run(config: ToyConfig, results, progress: bool = True) -> dict:
    if config.sleep_s > 0:
        import time

        results.path("pid.txt").write_text(str(os.getpid()))
        time.sleep(config.sleep_s)
    if config.a == 99:
        os._exit(3)   # a worker that dies (a segfault, say)
    if config.a > config.fail_above:
        raise SimulationError(f"toy: a={config.a} blew up at t = 0.5 s")
    rng = np.random.default_rng(config.seed)
    value = float(config.a * config.duration * rng.normal())
    results.save_timeseries("series", x=np.arange(3) * value)
    return {"value": value, "diverged": config.a < 0, "failure": "toy: negative a" if config.a < 0 else None,
            "nested": {"square": value * value}, "a_list": [1, 2],
            "wall_time_s": 0.001 * os.getpid()}


EXPERIMENT = Experiment(name="sweep-toy", summary="toy", config_type=ToyConfig, run=run, seed_field="seed")
