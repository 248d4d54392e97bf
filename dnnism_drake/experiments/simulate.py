"""Advancing a Drake Simulator with a progress bar in simulated time."""

from __future__ import annotations

import sys


def advance_with_progress(simulator, t_final: float, *, progress: bool = True,
                          desc: str = "simulating", updates: int = 200) -> None:
    """Calls ``simulator.AdvanceTo(t_final)``, showing a tqdm bar in simulated seconds.

    The bar is driven by a simulator monitor (called after every step), not by splitting the
    run into chunks: extra ``AdvanceTo`` stops would make the error-controlled integrator take
    different steps, so a run with the bar would differ (by round-off, which a chaotic or
    diverging run amplifies) from one without it. With the monitor, results are identical
    either way. Output goes to stderr so that metrics printed on stdout stay clean. A monitor
    the caller had set is restored afterwards (and not called meanwhile).
    """
    context = simulator.get_context()
    t0 = context.get_time()
    span = t_final - t0
    if not progress or span <= 0:
        simulator.AdvanceTo(t_final)
        return
    from pydrake.systems.framework import EventStatus
    from tqdm import tqdm

    step = span / max(int(updates), 1)
    shown = [t0, t0 + step]  # last time shown, next time to refresh
    with tqdm(total=round(span, 6), desc=desc, unit="sim s", file=sys.stderr,
              bar_format="{desc}: {percentage:3.0f}%|{bar}| {n:.2f}/{total:.2f} sim s "
                         "[{elapsed}<{remaining}]", mininterval=0.5) as bar:

        def monitor(root_context):
            t = root_context.get_time()
            if t >= shown[1]:
                bar.update(t - shown[0])
                shown[0], shown[1] = t, t + step
            return EventStatus.Succeeded()

        previous = simulator.get_monitor()
        simulator.set_monitor(monitor)
        try:
            simulator.AdvanceTo(t_final)
        finally:
            if previous is None:
                simulator.clear_monitor()
            else:
                simulator.set_monitor(previous)
        bar.update(t_final - shown[0])
