"""``panda-collision-avoidance``: RGB-D collision avoidance around a moving human, Chapter 10
§10.3-§10.4 (Figs. 10.6, 10.9, 10.10; spec-ch10 §3.2 E2).

A fixed RGB-D camera (320 x 240 at 30 Hz, Kinect v1 depth noise on) watches the Panda and a
scripted person (scenarios (a)-(d) of spec §3.2, 40 s; YAML-editable waypoints). At every frame
the cloud minus the robot's digital twin (inflated by r_f), the floor and the bench is the
obstacle set O^b (10.8); its closest pair with the robot's surface gives Λ (10.9); the
potential field (10.10)-(10.11) on the robot point goes through its Jacobian into the joint
reference q* (10.12)-(10.14) while Λ < λ0 = 0.3 (η = 0.025), else q* = q_d (the ready pose); a
model-based ISM (spec §2.7; σ re-anchored at every jump of q*) tracks q* at 1 kHz. The loop is
:func:`dnnism_drake.loops.collision_avoidance.simulate_collision_avoidance` (public blocks only).

Runs: the main run with the camera pose the perception assumes = ``camera_pose_source`` (the
true pose by default; part 2's calibration will give an estimated one); with ``perturbed_run``
again with that pose moved by 2 cm / 2 deg (the calibration error a user should budget for); and
with ``speed_sweep`` scenario (a) alone at each approach speed (beyond the dissertation: the safe
envelope). Metrics (issue 12): ``min_distance_gt_m``, ``min_distance_perceived_m``,
``flag_matches_threshold``, ``ee_err_after_intrusion_m``, ``max_abs_qdot``,
``max_norm_sigma_between_jumps``, ``perception_ms_median``, ``perception_ms_p95``,
``render_ms_median``, ``camera_pose_source`` (definitions in
:func:`~dnnism_drake.loops.collision_avoidance.avoidance_metrics`), ``oc_human_fraction`` (the
share of the snapshots' O^c points that come from human pixels of the label image), the
``perturbed_*`` figures and ``speed_sweep`` rows. Files: ``fig10_10.png``, ``fig10_9.png``,
``timeseries.npz``, ``replay.html``, ``speed_sweep.png``.
"""

# no `from __future__ import annotations`: pydrake.common.yaml needs the real field types
import dataclasses
import json
from typing import Optional

import numpy as np

from dnnism_drake.errors import ConfigError
from dnnism_drake.experiments import Experiment, summary_row
from dnnism_drake.loops.collision_avoidance import CollisionAvoidanceConfig

__all__ = ["EXPERIMENT", "PandaCollisionAvoidanceConfig", "check_targets", "oc_human_fraction", "run", "summarize"]

#: The safety distance of §10.4 ("never ... smaller than 0.12 m").
SAFETY_M = 0.12


@dataclasses.dataclass
class PandaCollisionAvoidanceConfig(CollisionAvoidanceConfig):
    """Config of ``panda-collision-avoidance``: the loop fields of
    :class:`~dnnism_drake.loops.collision_avoidance.CollisionAvoidanceConfig` plus:

    Attributes:
        perturbed_run: also run with the camera pose perturbed by ``camera_pose_error``.
        speed_sweep: approach speeds [m/s] of scenario (a) to run alone (e.g. [0.1, 0.2, ...,
            1.0]); empty = none.
        sweep_duration: the length of each sweep run [s] (scenario (a) takes ~ 4 + 1.3 / v s).
        human_label: the RenderLabel of the human (``HumanConfig.label``) for the O^c check.
        save_every: keep every n-th full-rate sample in ``timeseries.npz``.
    """

    replay: bool = True
    perturbed_run: bool = True
    speed_sweep: list[float] = dataclasses.field(default_factory=list)
    sweep_duration: float = 0.0
    human_label: int = 100
    save_every: int = 10

    def validate(self, where: Optional[str] = None) -> None:
        where = where or type(self).__name__
        super().validate(where)
        for v in self.speed_sweep:
            if not (isinstance(v, (int, float)) and 0.01 <= v <= 3.0):
                raise ConfigError(f"{where}.speed_sweep: {v!r} m/s must be in [0.01, 3]")
        if self.sweep_duration < 0:
            raise ConfigError(f"{where}.sweep_duration={self.sweep_duration!r} must be >= 0 (0 = automatic)")
        if isinstance(self.save_every, bool) or int(self.save_every) != self.save_every or self.save_every < 1:
            raise ConfigError(f"{where}.save_every={self.save_every!r} must be an integer >= 1")


def oc_human_fraction(run, config, label: int = 100) -> Optional[float]:
    """The share of the snapshots' O^c points whose pixel of origin (projected back through the
    pose the perception used, which recovers it exactly) is a human pixel of the label image."""
    from dnnism_drake.vision.camera import render_intrinsics
    from dnnism_drake.vision.camera_math import project_points, transform_points

    hits = total = 0
    for s in run.snapshots:
        O = np.asarray(s["O_b"])
        if s["label"] is None or not O.size:
            continue
        lab = np.asarray(s["label"]).reshape(np.asarray(s["label"]).shape[:2])
        uv = project_points(transform_points(np.linalg.inv(s["X_BC"]), O), *render_intrinsics(config.camera))
        u = np.clip(np.round(uv[:, 0]).astype(int), 0, lab.shape[1] - 1)
        v = np.clip(np.round(uv[:, 1]).astype(int), 0, lab.shape[0] - 1)
        # a voxel centre may land one pixel off its points: accept the 3x3 neighbourhood
        near = np.zeros(u.size, dtype=bool)
        for du in (-1, 0, 1):
            for dv in (-1, 0, 1):
                uu = np.clip(u + du, 0, lab.shape[1] - 1)
                vv = np.clip(v + dv, 0, lab.shape[0] - 1)
                near |= lab[vv, uu] == label
        hits += int(np.sum(near))
        total += int(u.size)
    return None if total == 0 else hits / total


def check_targets(m: dict) -> dict:
    """The targets of issue 12 (spec §3.2 E2, §4); None when not measured."""
    def ge(key, bound):
        v = m.get(key)
        return None if v is None else bool(v >= bound)

    def le(key, bound):
        v = m.get(key)
        return None if v is None else bool(v <= bound)

    return {
        "min_distance_gt_0.12": ge("min_distance_gt_m", SAFETY_M),
        "min_distance_perceived_0.12": ge("min_distance_perceived_m", SAFETY_M),
        "flag_matches_threshold": bool(m["flag_matches_threshold"]),
        "ee_err_1cm_3s_after_intrusion": le("ee_err_after_intrusion_m", 0.01),
        "qdot_within_table_c1": le("max_qdot_ratio", 1.0),
        "sigma_0.05_between_jumps": le("max_norm_sigma_between_jumps", 0.05),
        "only_human_in_O_c": ge("oc_human_fraction", 0.99),
    }


def _sweep_config(config: PandaCollisionAvoidanceConfig, speed: float):
    from dnnism_drake.hri.script import scenario_a

    script = scenario_a(speed=speed)
    T = config.sweep_duration or float(script.end_time()) + 3.0
    base = CollisionAvoidanceConfig(**{f.name: getattr(config, f.name) for f in dataclasses.fields(CollisionAvoidanceConfig)})
    return dataclasses.replace(base, script=script, duration=T, replay=False, snapshots=[], timing_frames=0,
                               camera_pose_source="true")


def run(config: PandaCollisionAvoidanceConfig, results, progress: bool = True) -> dict:
    """Runs the experiment; writes the plots, time series and replay."""
    import matplotlib.pyplot as plt

    from dnnism_drake.loops.collision_avoidance import (avoidance_metrics, build_collision_avoidance_loop,
                                                        plot_avoidance, plot_snapshots, simulate_collision_avoidance)

    config.validate()
    loop = build_collision_avoidance_loop(config, replay=config.replay)
    r = simulate_collision_avoidance(config, loop=loop, progress=progress, desc="panda-collision-avoidance")
    results.save_timeseries("timeseries", **r.timeseries(config.save_every))
    plot_avoidance(r, config, results)
    plot_snapshots(r, config, results)
    if loop.replay is not None:
        from dnnism_drake.analysis.replay import save_replay
        save_replay(loop.replay, results.path("replay.html"))
    m = avoidance_metrics(r, config)
    m["oc_human_fraction"] = oc_human_fraction(r, config, config.human_label)
    m["snapshot_times"] = [s["t"] for s in r.snapshots]
    m["targets"] = check_targets(m)
    if config.perturbed_run:
        pc = dataclasses.replace(_sweep_config(config, 0.2), script=config.script, duration=config.duration,
                                 camera_pose_source="perturbed", timing_frames=0)
        rp = simulate_collision_avoidance(pc, progress=progress, desc="panda-collision-avoidance (perturbed pose)")
        mp = avoidance_metrics(rp, pc)
        plot_avoidance(rp, pc, results, name="fig10_10_perturbed",
                       title=f"Camera pose perturbed by {pc.camera_pose_error[0]:g} m / {pc.camera_pose_error[1]:g} deg")
        for key in ("min_distance_gt_m", "min_distance_perceived_m", "flag_matches_threshold", "flag_on_fraction",
                    "ee_err_after_intrusion_m", "ee_err_final_m", "max_abs_qdot", "max_norm_sigma_between_jumps",
                    "camera_pose_error", "failure"):
            m[f"perturbed_{key}"] = mp[key]
    rows = []
    for v in config.speed_sweep:
        sc = _sweep_config(config, float(v))
        rs = simulate_collision_avoidance(sc, progress=progress, desc=f"speed sweep {v:g} m/s")
        ms = avoidance_metrics(rs, sc)
        rows.append({"speed_m_s": float(v), "min_distance_gt_m": ms["min_distance_gt_m"],
                     "min_distance_perceived_m": ms["min_distance_perceived_m"], "max_abs_qdot": ms["max_abs_qdot"],
                     "failure": ms["failure"]})
    if rows:
        m["speed_sweep"] = rows
        fig, ax = plt.subplots(figsize=(6, 3.5))
        sp = [row["speed_m_s"] for row in rows]
        ax.plot(sp, [row["min_distance_gt_m"] for row in rows], "o-", label="ground truth")
        ax.plot(sp, [row["min_distance_perceived_m"] for row in rows], "s--", label=r"perceived $\Lambda$")
        ax.axhline(SAFETY_M, ls=":", color="k", label="0.12 m")
        ax.set_xlabel("approach speed of the hand [m/s]")
        ax.set_ylabel("min robot-human distance [m]")
        ax.legend(fontsize=8)
        fig.tight_layout()
        results.save_figure(fig, "speed_sweep")
    json.dumps(m, default=str)
    return m


def summarize(m: dict) -> list:
    rows = [
        summary_row("min ground-truth distance, whole robot [m]", m["min_distance_gt_m"], at_least=SAFETY_M),
        summary_row("min perceived distance Λ [m]", m["min_distance_perceived_m"], at_least=SAFETY_M),
        summary_row("flag = [Λ < λ0] on every sample", None, "exactly", m["flag_matches_threshold"]),
        summary_row("EE error 3 s after each intrusion [m]", m["ee_err_after_intrusion_m"], at_most=0.01),
        summary_row("max |q̇_i| / Table C.1", m["max_qdot_ratio"], at_most=1.0),
        summary_row("max ||σ|| between reference jumps", m["max_norm_sigma_between_jumps"], at_most=0.05),
        summary_row("O^c points on human pixels", m["oc_human_fraction"], at_least=0.99),
        summary_row(f"perception ms per frame (median, {m['resolution'][0]}x{m['resolution'][1]})",
                    m["perception_ms_median"], at_most=30.0),
        summary_row("render ms per frame (median)", m["render_ms_median"], "report"),
    ]
    if "perturbed_min_distance_gt_m" in m:
        rows.append(summary_row("perturbed pose: min ground-truth distance [m]", m["perturbed_min_distance_gt_m"],
                                "report (2 cm / 2 deg)"))
    for row in m.get("speed_sweep", []):
        rows.append(summary_row(f"sweep {row['speed_m_s']:g} m/s: min ground-truth distance [m]",
                                row["min_distance_gt_m"], "report"))
    return rows


EXPERIMENT = Experiment(
    name="panda-collision-avoidance",
    summary="§10.3-§10.4 / Figs. 10.9-10.10: RGB-D collision avoidance around a scripted human (scenarios (a)-(d)), "
            "camera at 30 Hz (320x240, Kinect noise), obstacle set (10.8), potential field (10.10)-(10.14), ISM, 40 s",
    config_type=PandaCollisionAvoidanceConfig,
    run=run,
    summarize=summarize,
)
