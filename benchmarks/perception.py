"""Perception benchmark: detector + task filter precision/recall, 3D error by range, per-frame time on one core.

Held-out frames come from sim/detector_dataset.py with a seed the shipped weights never saw.
A detection matches the ball when its centre lies within max(3 px, r + 2 px) of the true centre;
balls whose centre is hidden by an occluder count neither way (nor do boxes on them), nor does a
second box on the same ball. False positives are binned by the
depth measured at them. "crop" mode searches a crop around the true centre displaced by 4 px
(what the tracker provides); "full" is the letterboxed full-frame search used without a track.
Timing: the front end (detector + filter + tracker + depth + back-projection) on a frame after a
track exists, i.e. crop mode, and the full-frame acquisition separately; torch uses one thread.
3D error: the full-frame detection's centre back-projected at the box-gated depth (the front end's
``estimate_depth(..., diameter_px, focal_px)``), with the share of range errors within the
reported 3 sigma and the share of estimates from the box-size range.
Camera: ``HeadRgbdCamera.capture`` (colour + depth + D455 model) of the closed-loop scene
(``sim.world.SimWorld``) with a ball in view, and ``render_raw`` alone, frames/s from the median.
"""
from __future__ import annotations

import argparse
import dataclasses
import os
import time

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402
import torch  # noqa: E402
from tqdm import tqdm  # noqa: E402

from pipeline.perception.depth import DepthEstimate, estimate_depth  # noqa: E402
from pipeline.perception.detector import DEFAULT_WEIGHTS, BallDetector  # noqa: E402
from pipeline.perception.frontend import PerceptionFrontend  # noqa: E402
from pipeline.perception.geometry import backproject_pixel  # noqa: E402
from pipeline.perception.task_filter import TaskFilter, TaskFilterConfig  # noqa: E402
from pipeline.sources.base import RgbdFrame  # noqa: E402
from sim.detector_dataset import DatasetConfig, DetectorDatasetRenderer  # noqa: E402
from sim.rgbd_camera import RgbdCameraConfig  # noqa: E402

BINS = [(1, 4), (4, 8), (8, 12), (12, 16), (16, 20)]


def _bin(r: float) -> int:
    for i, (lo, hi) in enumerate(BINS):
        if lo <= r < hi or (i == len(BINS) - 1 and r == hi):
            return i
    return len(BINS)  # unknown / out of range


def main(
    frames: int = 400, seed: int = 20261, weights: str = str(DEFAULT_WEIGHTS), crop_jitter_px: float = 4.0,
    width: int = 424, height: int = 240, camera_frames: int = 200, min_confidence: float | None = None,
) -> None:
    """width, height: render resolution [px]; full-frame search always letterboxes to the detector's input size."""
    torch.set_num_threads(1)
    rng = np.random.default_rng(seed)
    renderer = DetectorDatasetRenderer(DatasetConfig(camera=RgbdCameraConfig(width=width, height=height)), seed=seed)
    detector = BallDetector(weights=weights)
    task_filter = TaskFilter()
    frontend = PerceptionFrontend(weights=weights)
    if min_confidence is not None:
        task_filter = TaskFilter(dataclasses.replace(TaskFilterConfig(), min_confidence=min_confidence))
    nb = len(BINS) + 1
    stats = {m: {"tp": np.zeros(nb, int), "fn": np.zeros(nb, int), "fp": np.zeros(nb, int)} for m in ("full", "crop")}
    err3d = [[] for _ in range(nb)]
    in3sigma = [[] for _ in range(nb)]
    from_box = [[] for _ in range(nb)]
    t_track, t_full = [], []
    n_ignored = {"full": 0, "crop": 0}
    try:
        for k in tqdm(range(frames), desc="benchmark", unit="frame"):
            s = renderer.sample()
            truth = s.ball if s.ball is not None and not s.ball.center_occluded else None
            tc = r_px = None
            if s.ball is not None:
                tc = np.array([(s.ball.box[0] + s.ball.box[2]) / 2, (s.ball.box[1] + s.ball.box[3]) / 2])
                r_px = (s.ball.box[2] - s.ball.box[0]) / 2
            for mode in ("full", "crop"):
                if mode == "full":
                    ds = detector.detect_full(s.rgb)
                else:
                    if truth is None:
                        continue
                    ds = detector.detect_crop(s.rgb, tuple(tc + rng.normal(0, crop_jitter_px, 2)))
                acc = task_filter.filter(ds.detections, s.rgb, s.depth_m, s.intrinsics).accepted
                matched = False
                for det in acc:
                    on_ball = tc is not None and np.hypot(*(np.array(det.center_uv) - tc)) <= max(3.0, r_px + 2.0)
                    hit = on_ball and truth is not None and not matched
                    if hit:
                        matched = True
                        stats[mode]["tp"][_bin(truth.range_m)] += 1
                        if mode == "full":
                            w_px, h_px = det.box[2] - det.box[0], det.box[3] - det.box[1]
                            est = estimate_depth(s.depth_m, det.center_uv, w_px / 2, diameter_px=min(w_px, h_px),
                                                 focal_px=s.intrinsics.fx)  # fmt: skip
                            if isinstance(est, DepthEstimate):
                                b = _bin(truth.range_m)
                                p = backproject_pixel(*det.center_uv, est.z_m, s.intrinsics)
                                err3d[b].append(np.linalg.norm(p - truth.p_camera))
                                in3sigma[b].append(abs(est.z_m - truth.p_camera[2]) <= 3 * est.sigma_z_m)
                                from_box[b].append(est.source == "box")
                    elif on_ball:
                        n_ignored[mode] += 1  # on the ball but its centre is hidden, or a second box on it
                    else:
                        est = estimate_depth(s.depth_m, det.center_uv, det.size_px / 2)
                        stats[mode]["fp"][_bin(est.z_m) if isinstance(est, DepthEstimate) else len(BINS)] += 1
                if truth is not None and not matched:
                    stats[mode]["fn"][_bin(truth.range_m)] += 1
            # Timing through the whole front end: acquire (full frame), then a tracked frame (crop).
            frontend.reset()
            frame = RgbdFrame(t_s=k * 1.0, rgb=s.rgb, depth_m=s.depth_m, intrinsics=s.intrinsics, frame_id=k)
            r1 = frontend.process(frame, s.T_world_camera)
            t_full.append(r1.timings_ms["total"])
            if r1.tracked is not None:
                frame2 = RgbdFrame(t_s=k * 1.0 + 0.01, rgb=s.rgb, depth_m=s.depth_m, intrinsics=s.intrinsics, frame_id=k)
                r2 = frontend.process(frame2, s.T_world_camera)
                if r2.mode == "crop":
                    t_track.append(r2.timings_ms["total"])
    finally:
        renderer.close()
    names = [f"{lo}-{hi} m" for lo, hi in BINS] + ["no depth"]
    print(f"held-out frames: {frames} (seed {seed}), resolution {renderer.intr.width}x{renderer.intr.height}, weights {weights},"
          f" confidence gate {task_filter.config.min_confidence}")
    for mode in ("full", "crop"):
        st = stats[mode]
        print(f"\n[{mode}] range     recall    precision   (tp/fn/fp)")
        for i, name in enumerate(names):
            tp, fn, fp = st["tp"][i], st["fn"][i], st["fp"][i]
            if tp + fn + fp == 0:
                continue
            rec = f"{100 * tp / (tp + fn):6.1f} %" if tp + fn else "    -   "
            prec = f"{100 * tp / (tp + fp):6.1f} %" if tp + fp else "    -   "
            print(f"  {name:>9}  {rec}  {prec}    ({tp}/{fn}/{fp})")
        tp, fn, fp = (st[k][:3].sum() for k in ("tp", "fn", "fp"))
        print(f"  up to 12 m: recall {100 * tp / max(tp + fn, 1):.1f} %, precision {100 * tp / max(tp + fp, 1):.1f} %"
              f"   (all ranges: precision {100 * st['tp'].sum() / max(st['tp'].sum() + st['fp'].sum(), 1):.1f} %;"
              f" {n_ignored[mode]} boxes on an occluded-centre ball or a second box on the ball, counted neither way)")
    print("\n3D point error (full-frame detections, box-gated depth + back-projection) [cm]: median / p90 (n);"
          " range error within 3 sigma; share from the box-size range")
    for i, name in enumerate(names[:-1]):
        if err3d[i]:
            e = 100 * np.array(err3d[i])
            print(f"  {name:>9}  {np.median(e):6.1f} / {np.percentile(e, 90):6.1f}  ({len(e)})   "
                  f"{100 * np.mean(in3sigma[i]):5.1f} %   {100 * np.mean(from_box[i]):5.1f} %")
    for label, t in (("tracked frame (crop)", t_track), ("acquisition (full frame)", t_full)):
        if t:
            print(f"per-frame time, {label}: median {np.median(t):.2f} ms, p90 {np.percentile(t, 90):.2f} ms (n={len(t)}, 1 thread)")
    if camera_frames > 0:
        camera_speed(camera_frames, width, height)


def camera_speed(frames: int, width: int, height: int) -> None:
    """Capture time of the closed-loop scene's head camera with a ball in view."""
    import mujoco

    from sim.rgbd_camera import HeadRgbdCamera
    from sim.world import SimWorld

    world = SimWorld()
    world.set_ball(np.array([6.0, 0.3, 1.3]), np.array([-12.0, 0.0, 2.0]))
    mujoco.mj_forward(world.model, world.data)
    cam = HeadRgbdCamera(world.model, config=RgbdCameraConfig(width=width, height=height))
    t_cap, t_raw = [], []
    try:
        for _ in range(5):
            cam.capture(world.data)
        for _ in range(frames):
            t0 = time.perf_counter()
            cam.capture(world.data)
            t1 = time.perf_counter()
            cam.render_raw(world.data)
            t2 = time.perf_counter()
            t_cap.append(1e3 * (t1 - t0))
            t_raw.append(1e3 * (t2 - t1))
            world.step(10)
    finally:
        cam.close()
    # RenderedPerception (capture + ball blur + front end) per control tick over a ball flying at the robot.
    from sim.rendered_perception import RenderedPerception

    rendered = RenderedPerception(world, seed=0)
    t_tick, n_meas, ticks = [], 0, 0
    try:
        for k in range(max(1, frames // 50)):
            world.reset()
            rendered.reset()
            world.set_ball(np.array([9.0, 0.3 - 0.2 * k, 1.3]), np.array([-15.0, 0.1 * k, 2.0]))
            mujoco.mj_forward(world.model, world.data)
            for _ in range(50):  # 0.5 s at 100 Hz
                t0 = time.perf_counter()
                n_meas += rendered.measure(world.t_s) is not None
                t_tick.append(1e3 * (time.perf_counter() - t0))
                ticks += 1
                world.step(10)
    finally:
        rendered.close()
    print(f"rendered perception per 100 Hz tick (capture + blur + front end): median {np.median(t_tick):.2f} ms, "
          f"p90 {np.percentile(t_tick, 90):.2f} ms; measurements on {100 * n_meas / ticks:.0f} % of ticks (n={ticks})")
    for label, t in (("capture (colour + depth + D455 model)", t_cap), ("render_raw (one pass)", t_raw)):
        print(f"head camera {width}x{height} ({world.info.g1_kind} G1), {label}: median {np.median(t):.2f} ms, "
              f"p90 {np.percentile(t, 90):.2f} ms -> {1e3 / np.median(t):.0f} frames/s (n={frames})")


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=400)
    ap.add_argument("--seed", type=int, default=20261)
    ap.add_argument("--weights", default=str(DEFAULT_WEIGHTS))
    ap.add_argument("--crop-jitter-px", type=float, default=4.0)
    ap.add_argument("--width", type=int, default=424)
    ap.add_argument("--height", type=int, default=240)
    ap.add_argument("--camera-frames", type=int, default=200, help="frames for the head-camera speed figure (0: skip)")
    ap.add_argument("--min-confidence", type=float, help="task-filter confidence gate for the detection figures (tuning)")
    a = ap.parse_args()
    main(frames=a.frames, seed=a.seed, weights=a.weights, crop_jitter_px=a.crop_jitter_px, width=a.width, height=a.height,
         camera_frames=a.camera_frames, min_confidence=a.min_confidence)
