"""``handover-point-optimizer``: [EXTENSION] the ergonomic handover point of spec-ch9 §5.10.

Not a dissertation experiment: Ch. 9 fixes the handover point beforehand (Assumption 9.2,
"hand guiding"; p_h* = [0.47, 0.18, 0.47] m in §9.3). This one-shot optimisation
(:class:`~dnnism_drake.hri.ergonomics.ErgonomicHandoverPointOptimizer`) chooses p_h* instead
as the palm of the most comfortable posture of the operator's right arm (RULA-inspired cost
J, joint ranges, robot reachability, height and torso clearance), by IPOPT or SNOPT from
seeded restarts, and checks that the Panda's TCP reaches it (Drake ``InverseKinematics``).
No simulation runs: the experiment has no simulated time.

Acceptance (issue 11, spec §5.10): a feasible solution, ``cost_optimized <= cost_default``
(the best posture reaching the default p_h*, same program with p fixed), the TCP IK succeeds.

Metrics: ``cost_optimized``, ``cost_default``, ``feasible``, ``ik_ok``, ``p_h_star`` [m];
also ``p_h_default``, ``theta_deg`` / ``theta_default_deg`` (the postures), ``feasible_default``,
``max_violation``, ``restarts``, ``restart_costs`` / ``restart_costs_default`` (null = that
restart was not feasible), ``n_feasible`` / ``n_feasible_default``, ``solver``,
``ik_tcp_error_m``, ``ik_tilt_deg``, ``q_ik``, ``reach_distance_m`` (||p* - c||),
``torso_distance_m``, ``shift_from_default_m``, ``solve_time_s``, ``default_time_s``,
``ik_time_s``, ``wall_time_s``. Files: ``postures.png`` (side and top views of the arm at the
default and the optimised point, the torso, the reach sphere and the Panda at its IK
solution) and ``solution.npz``.
"""

# no `from __future__ import annotations`: pydrake.common.yaml needs the real field types
import dataclasses
import math
import time

import numpy as np

from dnnism_drake.experiments import Experiment, summary_row
from dnnism_drake.hri import ergonomics_math as em
from dnnism_drake.hri.ergonomics import Q_READY, ErgonomicHandoverPointOptimizer, ErgonomicOptimizerConfig

#: Value of the ``duration`` property (the registry's contract: every config has a duration > 0).
ONE_SHOT_DURATION = 1.0


def _default_optimizer() -> ErgonomicOptimizerConfig:
    return ErgonomicOptimizerConfig(enabled=True)


@dataclasses.dataclass
class HandoverPointOptimizerConfig:
    """Config of ``handover-point-optimizer`` ([EXTENSION], spec-ch9 §5.10).

    Attributes:
        optimizer: the optimizer (spec §5.10 values; stance and ranges [ASSUMPTION]); its
            ``enabled`` is True here for the record, the experiment optimises whatever its
            value (``enabled`` is the switch that a Ch. 9 scenario reads, False by default).
        plot_robot: draw the Panda's link chain at the IK solution in ``postures.png``.
    """

    optimizer: ErgonomicOptimizerConfig = dataclasses.field(default_factory=_default_optimizer)
    plot_robot: bool = True

    @property
    def duration(self) -> float:
        """A one-shot optimisation has no simulated time: a read-only constant (1.0) that only
        satisfies the registry's "duration > 0" contract; ``--duration`` does not apply (it is
        not a field)."""
        return ONE_SHOT_DURATION

    def validate(self) -> None:
        from dnnism_drake.errors import ConfigError

        if not isinstance(self.plot_robot, bool):
            raise ConfigError(f"HandoverPointOptimizerConfig.plot_robot={self.plot_robot!r} must be true or false")
        self.optimizer.validate()


def _robot_chain(plant, q) -> np.ndarray:
    """Origins of panda_link0..panda_link8 and panda_ee at q (for the plot)."""
    ctx = plant.CreateDefaultContext()
    plant.SetPositions(ctx, np.asarray(q, dtype=float))
    names = [f"panda_link{i}" for i in range(9)] + ["panda_ee"]
    return np.array([plant.GetFrameByName(n).CalcPoseInWorld(ctx).translation() for n in names])


def _plot_postures(opt: ErgonomicHandoverPointOptimizer, r, chains: dict):
    from dnnism_drake.analysis.plots import COLORS, figure_grid, finish

    fig, (ax_side, ax_top) = figure_grid(1, 2, sharex=True, width=9.0, row_height=4.2,
                                         title="handover-point-optimizer [EXTENSION]: arm posture at the default "
                                               "and the optimised p_h* (base frame)")
    cfg = opt.config
    top, bottom = opt.arm.torso_segment()
    c, rad = np.asarray(cfg.reach_center), float(cfg.reach_radius)
    circle = np.linspace(0.0, 2.0 * math.pi, 181)
    for ax, (i, j), name in ((ax_side, (0, 2), "z"), (ax_top, (0, 1), "y")):
        ax.plot(c[i] + rad * np.cos(circle), c[j] + rad * np.sin(circle), color="0.6", ls=":", lw=0.8,
                label="reach sphere (section)")
        ax.plot([top[i], bottom[i]], [top[j], bottom[j]], color="0.3", lw=4.0, alpha=0.4, solid_capstyle="round",
                label="torso axis")
        ax.plot(top[i], top[j], "o", color="0.3", ms=3)
        for (label, theta, color) in (("default p_h*", r.theta_default, COLORS[1]),
                                      ("optimised p_h*", r.theta, COLORS[0])):
            if not np.all(np.isfinite(theta)):
                continue
            pts = em.arm_points(theta, opt.arm)
            chain = np.array([pts[k] for k in ("shoulder", "elbow", "wrist", "palm")])
            ax.plot(chain[:, i], chain[:, j], "-o", color=color, ms=3, lw=1.6,
                    label=f"arm, {label} (J = {opt.cost(theta):.3f})")
        ax.plot(r.p_h_default[i], r.p_h_default[j], "x", color=COLORS[1], ms=8, mew=1.5)
        if r.feasible:
            ax.plot(r.p_h_star[i], r.p_h_star[j], "*", color=COLORS[0], ms=10)
        for label, chain, ls in (("Panda at IK(p_h*)", chains.get("ik"), "-"),
                                 ("Panda at the IK seed (q_ready)", chains.get("ready"), "--")):
            if chain is not None:
                ax.plot(chain[:, i], chain[:, j], ls, color=COLORS[2], lw=1.2, marker=".", ms=3,
                        alpha=1.0 if ls == "-" else 0.5, label=label)
        ax.set_aspect("equal", adjustable="datalim")
        ax.set_xlabel("x [m]")
        ax.set_ylabel(f"{name} [m]")
    ax_side.axhline(cfg.min_height, color="0.5", lw=0.6, ls="--", label="p_z min")
    ax_side.set_title("side view (x-z)")
    ax_top.set_title("top view (x-y); the person faces -x")
    ax_side.legend(loc="lower left", fontsize=7, frameon=False)
    return finish(fig, [ax_side, ax_top], legend=False)


def run(config: HandoverPointOptimizerConfig, results, progress: bool = True) -> dict:
    """Solves the handover-point problem once; writes ``postures.png`` and ``solution.npz``.

    Returns the metrics listed in the module docstring.
    """
    t_start = time.perf_counter()
    config.validate()
    opt = ErgonomicHandoverPointOptimizer(config.optimizer)
    r = opt.solve()

    chains = {}
    if config.plot_robot:
        chains["ready"] = _robot_chain(opt.plant, config.optimizer.q_seed())
        if r.ik is not None:
            chains["ik"] = _robot_chain(opt.plant, r.ik.q)
    results.save_figure(_plot_postures(opt, r, chains), "postures")

    nan = math.nan
    top, bottom = opt.arm.torso_segment()
    metrics = {
        "cost_optimized": r.cost,
        "cost_default": r.cost_default,
        "feasible": r.feasible,
        "ik_ok": r.ik_ok,
        "p_h_star": r.p_h_star.tolist(),
        "p_h_default": r.p_h_default.tolist(),
        "theta_deg": np.degrees(r.theta).tolist(),
        "theta_default_deg": np.degrees(r.theta_default).tolist(),
        "feasible_default": r.feasible_default,
        "max_violation": r.max_violation,
        "restarts": r.restarts,
        "restart_costs": list(r.restart_costs),
        "restart_costs_default": list(r.restart_costs_default),
        "n_feasible": r.n_feasible,
        "n_feasible_default": r.n_feasible_default,
        "solver": r.solver,
        "ik_tcp_error_m": r.ik.position_error if r.ik is not None else nan,
        "ik_tilt_deg": r.ik.tilt_deg if r.ik is not None else nan,
        "ik_attempts": r.ik.attempts if r.ik is not None else 0,
        "q_ik": r.ik.q.tolist() if r.ik is not None else [nan] * len(Q_READY),
        "reach_distance_m": float(np.linalg.norm(r.p_h_star - np.asarray(config.optimizer.reach_center))),
        "torso_distance_m": float(math.sqrt(em.torso_distance_sq(r.p_h_star, opt.arm))) if r.feasible else nan,
        "shift_from_default_m": float(np.linalg.norm(r.p_h_star - r.p_h_default)),
        "solve_time_s": r.solve_time_s,
        "default_time_s": r.default_time_s,
        "ik_time_s": r.ik_time_s,
    }
    results.save_timeseries("solution", p_h_star=r.p_h_star, theta=r.theta, p_h_default=r.p_h_default,
                            theta_default=r.theta_default, palm_rotation=r.palm_rotation,
                            q_ik=np.asarray(metrics["q_ik"]), restart_costs=np.asarray(r.restart_costs),
                            restart_costs_default=np.asarray(r.restart_costs_default),
                            torso_top=top, torso_bottom=bottom)
    metrics["wall_time_s"] = time.perf_counter() - t_start
    return metrics


def _finite(v) -> bool:
    return v is not None and math.isfinite(v)


def summarize(m: dict) -> list:
    """The acceptance of spec §5.10 (issue 11): feasible, J(p_h*) <= J(default), TCP IK ok."""
    cd = m.get("cost_default")
    return [
        summary_row("feasible handover point found", None, "feasible", bool(m["feasible"])),
        summary_row("J at the optimised p_h*", m["cost_optimized"],
                    f"<= J(default) = {cd:.4g}" if _finite(cd) else "<= J(default) (n.a.)",
                    bool(_finite(m["cost_optimized"]) and _finite(cd) and m["cost_optimized"] <= cd + 1e-9)),
        summary_row("J at the default p_h* (best posture)", cd, "reference"),
        summary_row("TCP IK error at p_h* [m]", m["ik_tcp_error_m"], "IK ok (<= 1 mm, z down)", bool(m["ik_ok"])),
        summary_row("shift of p_h* from the default [m]", m["shift_from_default_m"]),
    ]


EXPERIMENT = Experiment(
    name="handover-point-optimizer",
    summary="[EXTENSION] spec-ch9 §5.10: ergonomic handover point p_h* from a RULA-like right-arm cost "
            "(MathematicalProgram, IPOPT/SNOPT restarts) vs the fixed p_h* of Assumption 9.2, Panda TCP IK check",
    config_type=HandoverPointOptimizerConfig,
    run=run,
    summarize=summarize,
)
