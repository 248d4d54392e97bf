"""Cost of the Ch. 10 run-time perception (issue 12): depth frame -> O^b -> Λ, and the render.

Run: python benchmarks/bench_perception.py [--frames 40] [--width 320 --height 240] [--repeats 3]

Scene: our Panda (gravity off) on a floor, the default Kinect-like camera (2.6 m from the base,
1.4 m high) and the primitive person walking from 1.2 m to 0.45 m in front of the robot while
joint 1 swings by ±0.4 rad, so the twin and the obstacle set change at every frame. For every
frame the depth image is rendered once (timed: ``depth_ms``), then the perception step is timed
``--repeats`` times (median / p95 over all runs of all frames):

* ``perception``: ``ObstaclePointCloud.process_frame`` (Kinect model, back-projection, twin,
  crop, voxels, (10.8), DBSCAN) + ``NearestRobotObstacle.compute`` ((10.9)); that is the work of
  the two periodic updates, i.e. "depth frame -> Λ, after rendering" (target <= 30 ms median
  at 320x240 on the 2-core machine);
* its stages, timed separately on the same frame with the same functions.

It also prints Λ - d_gt, d_gt being the analytic distance between the twin's samples (link 0
excluded) and the human primitives (``human_math.distance_to_body``), and the colour / depth /
label render times of ``measure_render_ms``. Markdown tables on stdout.
"""

import argparse
import math
import os
import time

import numpy as np


def _stats(values):
    a = np.asarray(values, dtype=float)
    return float(np.median(a)), float(np.percentile(a, 95))


def _times_ms(fn, repeats):
    """Every run's wall time [ms] and the last result."""
    times, out = [], None
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn()
        times.append((time.perf_counter() - t0) * 1e3)
    return times, out


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=40)
    ap.add_argument("--width", type=int, default=320)
    ap.add_argument("--height", type=int, default=240)
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()

    from pydrake.systems.framework import DiagramBuilder

    from dnnism_drake.hri import human_math
    from dnnism_drake.hri.human import HumanConfig, add_human, base_pose_trajectory
    from dnnism_drake.plants.panda.station import PandaConfig, add_panda
    from dnnism_drake.vision import camera_math
    from dnnism_drake.vision import perception_math as pm
    from dnnism_drake.vision.camera import RgbdCameraConfig, add_rgbd_camera, depth_array, measure_render_ms
    from dnnism_drake.vision.perception import NearestRobotObstacle, ObstaclePointCloud
    from dnnism_drake.vision.scene import add_floor

    builder = DiagramBuilder()
    panda = add_panda(builder, PandaConfig())
    add_floor(panda.scene_graph)
    duration = args.frames / 30.0
    traj = base_pose_trajectory([0.0, duration], [[0.1, -1.2, 0.0, math.pi / 2], [0.1, -0.45, 0.0, math.pi / 2]])
    human = add_human(builder, panda.scene_graph, HumanConfig(), trajectory=traj)
    cam_cfg = RgbdCameraConfig(enabled=True, width=args.width, height=args.height, rate_hz=0.0)
    cam = add_rgbd_camera(builder, panda.scene_graph, cam_cfg, point_cloud=False)
    diagram = builder.Build()
    ctx = diagram.CreateDefaultContext()
    pctx = panda.plant.GetMyMutableContextFromRoot(ctx)
    cloud = ObstaclePointCloud(cam_cfg, panda=panda.config)
    nearest = NearestRobotObstacle(panda=panda.config, twin=cloud.twin)
    cfg = cloud.config
    depth_port = cam.depth_image
    depth_ctx = depth_port.get_system().GetMyContextFromRoot(ctx)
    hctx = human.system.GetMyContextFromRoot(ctx)

    rows = {k: [] for k in ("perception", "noise", "back-projection", "twin pose", "extraction", "nearest pair",
                            "depth render")}
    errors, sizes = [], []
    for k in range(args.frames):
        t = k / 30.0
        ctx.SetTime(t)
        q = panda.q_ready.copy()
        q[0] = 0.4 * math.sin(2.0 * math.pi * t / max(duration, 1e-9))
        panda.plant.SetPositions(pctx, panda.model_instance, q)
        x = np.r_[q, np.zeros(7)]
        ms, image = _times_ms(lambda: depth_port.Eval(depth_ctx), 1)
        rows["depth render"] += ms
        depth = depth_array(image)

        def perceive():
            frame = cloud.process_frame(depth, x, k)
            return frame, nearest.compute(frame.obstacles, x)

        ms, (frame, pair) = _times_ms(perceive, args.repeats)
        rows["perception"] += ms
        # The stages, with the same functions.
        ms, noisy = _times_ms(lambda: pm.kinect_noise(depth, cfg.noise, k), args.repeats)
        rows["noise"] += ms
        fx, fy, cx, cy = cloud._K
        ms, K = _times_ms(lambda: camera_math.depth_to_points(noisy, fx, fy, cx, cy, z_min=cam_cfg.depth_min_m,
                                                              z_max=cam_cfg.depth_max_m), args.repeats)
        rows["back-projection"] += ms
        ms, robot = _times_ms(lambda: cloud.twin.pose(pm.panda_link_transforms(q)), args.repeats)
        rows["twin pose"] += ms
        ms, ex = _times_ms(lambda: pm.extract_obstacles(K, cloud.X_BC, robot.points, cfg), args.repeats)
        rows["extraction"] += ms
        ms, _ = _times_ms(lambda: pm.nearest_pair(robot, ex.points, excluded_links=cfg.excluded_links), args.repeats)
        rows["nearest pair"] += ms
        prims = human.system.GetOutputPort("primitives").Eval(hctx)
        keep = robot.labels != 0
        d_gt = float(np.min(human_math.distance_to_body(robot.points[keep], prims)))
        errors.append((d_gt, pair.distance))
        sizes.append((frame.counts["cropped"], frame.obstacles.shape[0]))

    render = measure_render_ms(cam, ctx, repeats=5)
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    print(f"(load average {load:.2f} on {os.cpu_count()} cores at the end of the run)\n")
    print(f"### Perception at {args.width}x{args.height}, {args.frames} frames "
          f"({args.repeats} runs per frame, all runs counted)\n")
    print("| stage | median ms | p95 ms |\n|---|---|---|")
    for name, values in rows.items():
        med, p95 = _stats(values)
        label = f"**{name}**" if name == "perception" else name
        print(f"| {label} | {med:.1f} | {p95:.1f} |")
    print(f"| render colour / depth / label (measure_render_ms) | {render['color_ms']:.1f} / "
          f"{render['depth_ms']:.1f} / {render['label_ms']:.1f} | |")
    n_crop, n_obs = np.array(sizes).T
    print(f"\npoints per frame: cropped K^b median {np.median(n_crop):.0f}, O^b median {np.median(n_obs):.0f} "
          f"(max {n_obs.max():.0f}); twin {len(cloud.twin)} samples")
    e = np.array(errors)
    err = e[:, 1] - e[:, 0]
    print(f"\n| d_gt range m | Λ - d_gt median m | min m | max m |\n|---|---|---|---|\n"
          f"| {e[:, 0].min():.3f} - {e[:, 0].max():.3f} | {np.median(err):+.4f} | {err.min():+.4f} | {err.max():+.4f} |")


if __name__ == "__main__":
    main()
