"""Advancing a Drake Simulator with a progress bar in simulated time."""

from __future__ import annotations

import sys


def advance_with_progress(simulator, t_final: float, *, progress: bool = True,
                          desc: str = "simulating", chunks: int = 200) -> None:
    """Calls ``simulator.AdvanceTo`` up to ``t_final`` seconds, showing a tqdm bar.

    The bar counts simulated seconds. It is shown only when ``progress`` is true and the
    run is long enough to be worth it; output goes to stderr so that metrics printed on
    stdout stay clean.
    """
    context = simulator.get_context()
    t0 = context.get_time()
    span = t_final - t0
    if not progress or span <= 0:
        simulator.AdvanceTo(t_final)
        return
    from tqdm import tqdm

    step = span / chunks
    with tqdm(total=round(span, 6), desc=desc, unit="sim s", file=sys.stderr,
              bar_format="{desc}: {percentage:3.0f}%|{bar}| {n:.2f}/{total:.2f} sim s "
                         "[{elapsed}<{remaining}]", mininterval=0.5) as bar:
        t = t0
        for k in range(1, chunks + 1):
            t_next = t0 + span * k / chunks if k < chunks else t_final
            simulator.AdvanceTo(t_next)
            bar.update(t_next - t)
            t = t_next
