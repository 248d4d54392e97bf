"""Cost of the markerless camera-to-robot calibration of Ch. 10 (issue 13; target: the whole
calibration <= 10 s on this machine, excluding training).

Run: python benchmarks/bench_calibration.py [--poses 5] [--repeats 3]

Scene: the E1 scene (640x480); camera poses ``default_rng([0, k])`` as ``calibrate-camera``.
For tier T2 (the committed weights and lookups) every stage is timed on the frames of each pose,
``--repeats`` times: the detector's numpy forward on one frame, the CDA encoding of one crop,
the first guess of the three frames (detections, crops, encodings, lookups, vote), the ICP
(twin posed at q, box cloud, point-to-plane coarse to fine) and the whole ``calibrate``. T0 and
T1 (lookups from a 15-azimuth x 2-elevation grid, 1 render per cell, built once and timed
separately: the offline step) are timed on the whole calibration. Medians and p95 over all
runs (ms), on stdout as a Markdown table.
"""

import argparse
import time

import numpy as np


def _stats(values):
    a = np.asarray(values, dtype=float)
    return float(np.median(a)), float(np.percentile(a, 95))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--poses", type=int, default=5)
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()

    from dnnism_drake.diagrams.calibrate_camera import CalibrateCameraConfig, camera_poses, render_frames
    from dnnism_drake.vision.calibration import calibration_tier
    from dnnism_drake.vision.calibration_data import CalibrationScene, OrientationGridConfig, render_orientation_set
    from dnnism_drake.vision.calibration_math import crop_box

    cfg = CalibrateCameraConfig(num_poses=args.poses)
    scene = CalibrationScene(cfg.scene)
    cases = [render_frames(scene, p, t) for p, t in camera_poses(cfg)]
    rows = {}
    t0 = time.perf_counter()
    cal2 = calibration_tier("T2")
    rows["T2 load (weights + lookups)"] = [1e3 * (time.perf_counter() - t0)]
    det, enc = cal2.detector, cal2.encoder
    for frames, _ in cases:
        f = frames[0]
        box = det.detect(f.rgb)[:4]
        crop = crop_box(f.rgb, box, 128, 0.1)
        for _ in range(args.repeats):
            for name, fn in (("T2 detector forward (640x480 frame)", lambda: det.detect(f.rgb)),
                             ("T2 CDA encode (128x128 crop)", lambda: enc.encode(crop)),
                             ("T2 first guess (3 frames)", lambda: cal2.first_guess(frames))):
                t = time.perf_counter()
                fn()
                rows.setdefault(name, []).append(1e3 * (time.perf_counter() - t))
            T0, ests, _ = cal2.first_guess(frames)
            t = time.perf_counter()
            cal2.refine(frames, ests, T0)
            rows.setdefault("T2 ICP refinement", []).append(1e3 * (time.perf_counter() - t))
            t = time.perf_counter()
            cal2.calibrate(frames)
            rows.setdefault("T2 whole calibration", []).append(1e3 * (time.perf_counter() - t))
    grid = OrientationGridConfig(azimuth_deg=[float(a) for a in range(-70, 71, 10)], elevation_deg=[12.0, 26.0],
                                 renders_per_cell=1, num_backgrounds=4)
    t = time.perf_counter()
    sets = [render_orientation_set(scene, grid, q, q_index=i) for i, q in enumerate(scene.config.q_hc)]
    rows["T0/T1 lookup renders (90, offline)"] = [1e3 * (time.perf_counter() - t)]
    for tier in ("T0", "T1"):
        t = time.perf_counter()
        cal = calibration_tier(tier, sets=sets, robot_labels=scene.robot_labels)
        rows[f"{tier} build from the renders (offline)"] = [1e3 * (time.perf_counter() - t)]
        for frames, _ in cases:
            for _ in range(args.repeats):
                t = time.perf_counter()
                cal.calibrate(frames)
                rows.setdefault(f"{tier} whole calibration", []).append(1e3 * (time.perf_counter() - t))
    print(f"| stage ({args.poses} poses x {args.repeats} runs) | median [ms] | p95 [ms] | runs |")
    print("|---|---|---|---|")
    for name, v in rows.items():
        m, p = _stats(v)
        print(f"| {name} | {m:.1f} | {p:.1f} | {len(v)} |")


if __name__ == "__main__":
    main()
