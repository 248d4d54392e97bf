"""``panda-handover-literal``: the LITERAL hand-reaching reference (9.13),
``q* = q + kappa J(q)^T e`` at the measured q with kappa = 0.6, and no object (spec-ch9 §2.7,
P4, acceptance A8).

It documents the slowness of the literal reading: with q̇* = q̈* = 0 and Kp = Kd = 5 it is a
Jacobian-transpose task-space regulator of effective stiffness Kp kappa = 3 and joint damping
5, so from the ready pose (||e|| = 0.243) it takes tens of seconds to reach the hand; four
handovers in 90 s need the integrated reading (``panda-handover``). This is not a claim of the
dissertation. Controller and operator as in ``panda-handover`` (the hand keeps its first
orientation with the sway); 40 s at 1 ms.

Metrics (issue 11): ``err_t0`` (||e|| at t0), ``err_30s`` (at 30 s), ``err_ratio_30s``,
``windowed_err_nonincreasing`` (the mean of ||e|| over consecutive 10-s windows never
increases, A8), ``err_windows`` (those means), ``err_below_half_time_s``; the sigma and
rho_hat figures of :func:`~dnnism_drake.loops.handover.handover_metrics`. Files
``fig9_4_literal.png``, ``pose_error.png``, ``timeseries.npz``.
"""

# no `from __future__ import annotations`: pydrake.common.yaml needs the real field types
import dataclasses
from typing import Optional

import numpy as np

from dnnism_drake.errors import ConfigError
from dnnism_drake.experiments import Experiment, summary_row
from dnnism_drake.hri.handover import HandoverReferenceConfig, panda_handover_reference_config
from dnnism_drake.hri.handover_math import HandoverObject
from dnnism_drake.loops.handover import HandoverLoopConfig

__all__ = ["EXPERIMENT", "PandaHandoverLiteralConfig", "literal_metrics", "run", "summarize"]


@dataclasses.dataclass
class PandaHandoverLiteralConfig(HandoverLoopConfig):
    """Config of ``panda-handover-literal``: the loop fields with the measured-mode reference,
    no objects and 40 s, plus:

    Attributes:
        window: the averaging window of A8 [s]; 10.
        check_time: the time of ``err_30s`` [s]; 30.
        save_every: keep every n-th full-rate sample in ``timeseries.npz``.
    """

    duration: float = 40.0
    reference: HandoverReferenceConfig = dataclasses.field(default_factory=lambda: panda_handover_reference_config(mode="measured"))
    objects: list[HandoverObject] = dataclasses.field(default_factory=list)
    window: float = 10.0
    check_time: float = 30.0
    save_every: int = 10

    def validate(self, where: Optional[str] = None) -> None:
        where = where or type(self).__name__
        super().validate(where)
        if self.check_time > self.duration:
            raise ConfigError(f"{where}.check_time={self.check_time!r} must be <= duration={self.duration!r}")
        if not 0.0 < self.window <= self.duration:
            raise ConfigError(f"{where}.window={self.window!r} must be in (0, duration]")


def literal_metrics(run, config: PandaHandoverLiteralConfig) -> dict:
    """The A8 figures of the module docstring."""
    t = run.t_slow
    e = np.linalg.norm(run.e, axis=1)
    e0 = float(e[0])
    i30 = min(int(np.searchsorted(t, config.check_time - 1e-9)), e.size - 1)
    edges = np.arange(0.0, config.duration + 1e-9, config.window)
    windows = [float(np.mean(e[(t >= a) & (t < b)])) for a, b in zip(edges[:-1], edges[1:]) if np.any((t >= a) & (t < b))]
    below = np.flatnonzero(e < 0.5 * e0)
    return {
        "err_t0": e0,
        "err_30s": float(e[i30]),
        "err_ratio_30s": float(e[i30] / e0) if e0 > 0 else None,
        "err_windows": windows,
        "windowed_err_nonincreasing": bool(all(b <= a + 1e-12 for a, b in zip(windows[:-1], windows[1:]))),
        "err_below_half_time_s": float(t[below[0]]) if below.size else None,
        "pos_err_end_m": float(np.linalg.norm(run.e[-1, :3])),
    }


def run(config: PandaHandoverLiteralConfig, results, progress: bool = True) -> dict:
    """Runs the literal reference; writes the plots and time series."""
    import matplotlib.pyplot as plt

    from dnnism_drake.loops.handover import handover_metrics, plot_handover, simulate_handover

    config.validate()
    r = simulate_handover(config, progress=progress, desc="panda-handover-literal")
    results.save_timeseries("timeseries", **r.timeseries(config.save_every))
    plot_handover(r, config, results, name="fig9_4_literal", title="Literal reference (9.13), no object")
    fig, ax = plt.subplots(figsize=(8, 3.2))
    ax.plot(r.t_slow, np.linalg.norm(r.e, axis=1), label=r"$\|e\|$")
    ax.plot(r.t_slow, np.linalg.norm(r.e[:, :3], axis=1), label=r"$\|e_{pos}\|$ [m]")
    ax.plot(r.t_slow, np.linalg.norm(r.e[:, 3:], axis=1), label=r"$\|e_{or}\|$ [rad]")
    ax.axhline(0.5 * np.linalg.norm(r.e[0]), ls=":", color="k", label="half of the initial error")
    ax.set_xlabel("t [s]")
    ax.legend(fontsize=8)
    fig.tight_layout()
    results.save_figure(fig, "pose_error")
    m = literal_metrics(r, config)
    h = handover_metrics(r, config)
    for key in ("fraction_sigma_below_eps_overall", "max_sigma", "max_rho_hat", "max_abs_tau", "joint_limit_violations",
                "failure", "wall_time_s", "reference_mode"):
        m[key] = h[key]
    m["targets"] = {"A8_halved_within_30s": bool(m["err_ratio_30s"] is not None and m["err_ratio_30s"] <= 0.5),
                    "A8_windowed_nonincreasing": m["windowed_err_nonincreasing"]}
    return m


def summarize(m: dict) -> list:
    return [
        summary_row("||e|| at t0", m["err_t0"], "from the ready pose (spec: 0.243)"),
        summary_row("||e(30 s)|| / ||e(t0)||", m["err_ratio_30s"], at_most=0.5),
        summary_row("10-s window means non-increasing", None, "A8", m["windowed_err_nonincreasing"]),
        summary_row("time to halve ||e|| [s]", m["err_below_half_time_s"], "literal mode is slow (P4)"),
    ]


EXPERIMENT = Experiment(
    name="panda-handover-literal",
    summary="spec-ch9 A8 / P4: the literal reference (9.13) q* = q + 0.6 J^T e at the measured q, no object, "
            "adaptive DNN-ISM of Thm 9.1, 40 s at 1 ms (documents why the 90-s scenario uses the integrated reading)",
    config_type=PandaHandoverLiteralConfig,
    run=run,
    summarize=summarize,
)
