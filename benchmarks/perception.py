"""Perception benchmark: detector + task filter precision/recall, 3D error by range, per-frame time on one core.

Held-out frames come from sim/detector_dataset.py with a seed the shipped weights never saw.
A detection matches the ball when its centre lies within max(3 px, r + 2 px) of the true centre;
balls whose centre is hidden by an occluder count neither way (nor do boxes on them), nor does a
second box on the same ball. False positives are binned by the
depth measured at them. "crop" mode searches a native crop around the true centre displaced by 4 px
(what the tracker provides); "acquire" is the search without a track, native windows over the
tennis-coloured pixels (``pipeline.perception.acquisition``), candidates re-scored over five views
(``BallDetector.rescore_views``); ``--letterbox`` adds "full", the
whole frame letterboxed to the detector's ``full_input_size`` (424x240), for comparison.
The task filter gates "acquire" and "full" detections at ``acquisition_min_confidence`` and "crop"
ones at ``min_confidence`` (``TaskFilterConfig.confidence_gate``; ``--acquisition-min-confidence`` and
``--min-confidence`` override them for tuning).
Timing: the front end (detector + filter + tracker + depth + back-projection) on a frame after a
track exists, i.e. crop mode, and the acquisition separately; torch uses one thread.
3D error: the acquisition's detection centre back-projected at the box-gated depth (the front end's
``estimate_depth(..., diameter_px, focal_px)``), with the share of range errors within the
reported 3 sigma and the share of estimates from the box-size range.
Camera: ``HeadRgbdCamera.capture`` (colour + depth + D455 model) of the closed-loop scene
(``sim.world.SimWorld``) with a ball in view, and ``render_raw`` alone, frames/s from the median.
Sequences: ``RenderedPerception`` over ball-machine launches (standard preset) flying at the robot,
which is held standing in its model pose, per 100 Hz tick and per processed frame (front end only,
by search mode).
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
from pipeline.perception.task_filter import TaskFilter, TaskFilterConfig, tennis_colour_mask  # noqa: E402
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
    width: int = 848, height: int = 480, camera_frames: int = 200, min_confidence: float | None = None,
    letterbox: bool = False, sequences: int = 6, acquisition_min_confidence: float | None = None,
) -> None:
    """width, height: render resolution [px]; the "full" mode (``letterbox``) letterboxes to the detector's input size;
    min_confidence / acquisition_min_confidence: override the task filter's tracked / no-track gates of the
    detection figures (the front-end timings keep the defaults)."""
    torch.set_num_threads(1)
    rng = np.random.default_rng(seed)
    renderer = DetectorDatasetRenderer(DatasetConfig(camera=RgbdCameraConfig(width=width, height=height)), seed=seed)
    detector = BallDetector(weights=weights)
    task_filter = TaskFilter()
    frontend = PerceptionFrontend(weights=weights)
    gates = {"min_confidence": min_confidence, "acquisition_min_confidence": acquisition_min_confidence}
    gates = {name: value for name, value in gates.items() if value is not None}
    if gates:
        task_filter = TaskFilter(dataclasses.replace(TaskFilterConfig(), **gates))
    nb = len(BINS) + 1
    modes = ("acquire", "crop", "full") if letterbox else ("acquire", "crop")
    stats = {m: {"tp": np.zeros(nb, int), "fn": np.zeros(nb, int), "fp": np.zeros(nb, int)} for m in modes}
    err3d = [[] for _ in range(nb)]
    in3sigma = [[] for _ in range(nb)]
    from_box = [[] for _ in range(nb)]
    t_track, t_full, t_acq_mode = [], [], {}
    n_ignored = {m: 0 for m in modes}
    plan_modes: dict[str, int] = {}
    searched_share = []
    try:
        for k in tqdm(range(frames), desc="benchmark", unit="frame"):
            s = renderer.sample()
            truth = s.ball if s.ball is not None and not s.ball.center_occluded else None
            tc = r_px = None
            if s.ball is not None:
                tc = np.array([(s.ball.box[0] + s.ball.box[2]) / 2, (s.ball.box[1] + s.ball.box[3]) / 2])
                r_px = (s.ball.box[2] - s.ball.box[0]) / 2
            for mode in modes:
                if mode == "full":
                    ds = detector.detect_full(s.rgb)
                elif mode == "acquire":
                    ds = detector.detect_candidates(s.rgb, tennis_colour_mask(s.rgb, task_filter.config))
                    plan_modes[ds.mode] = plan_modes.get(ds.mode, 0) + 1
                    searched_share.append(1.0 if ds.plan.dense else ds.plan.searched_px / (s.rgb.shape[0] * s.rgb.shape[1]))
                else:
                    if truth is None:
                        continue
                    ds = detector.detect_crop(s.rgb, tuple(tc + rng.normal(0, crop_jitter_px, 2)))
                acc = task_filter.filter(ds.detections, s.rgb, s.depth_m, s.intrinsics, mode=ds.mode).accepted
                matched = False
                for det in acc:
                    on_ball = tc is not None and np.hypot(*(np.array(det.center_uv) - tc)) <= max(3.0, r_px + 2.0)
                    hit = on_ball and truth is not None and not matched
                    if hit:
                        matched = True
                        stats[mode]["tp"][_bin(truth.range_m)] += 1
                        if mode == "acquire":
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
            t_acq_mode.setdefault(r1.mode, []).append(r1.timings_ms["total"])
            if r1.tracked is not None:
                frame2 = RgbdFrame(t_s=k * 1.0 + 0.01, rgb=s.rgb, depth_m=s.depth_m, intrinsics=s.intrinsics, frame_id=k)
                r2 = frontend.process(frame2, s.T_world_camera)
                if r2.mode == "crop":
                    t_track.append(r2.timings_ms["total"])
    finally:
        renderer.close()
    names = [f"{lo}-{hi} m" for lo, hi in BINS] + ["no depth"]
    print(f"held-out frames: {frames} (seed {seed}), resolution {renderer.intr.width}x{renderer.intr.height}, weights {weights},"
          f" confidence gate {task_filter.config.min_confidence} (tracked crop),"
          f" {task_filter.config.acquisition_min_confidence} (without a track)")
    print(f"acquisition search plans: {plan_modes}; searched share of the frame: median {np.median(searched_share):.3f},"
          f" mean {np.mean(searched_share):.3f}")
    for mode in modes:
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
        # Two decimals: against a 99 % target, 98.97 % must not print as 99.0 %.
        print(f"  up to 12 m: recall {100 * tp / max(tp + fn, 1):.2f} %, precision {100 * tp / max(tp + fp, 1):.2f} %"
              f" ({tp}/{fn}/{fp})"
              f"   (all ranges: precision {100 * st['tp'].sum() / max(st['tp'].sum() + st['fp'].sum(), 1):.1f} %;"
              f" {n_ignored[mode]} boxes on an occluded-centre ball or a second box on the ball, counted neither way)")
    print("\n3D point error (acquisition detections, box-gated depth + back-projection) [cm]: median / p90 (n);"
          " range error within 3 sigma; share from the box-size range")
    for i, name in enumerate(names[:-1]):
        if err3d[i]:
            e = 100 * np.array(err3d[i])
            print(f"  {name:>9}  {np.median(e):6.1f} / {np.percentile(e, 90):6.1f}  ({len(e)})   "
                  f"{100 * np.mean(in3sigma[i]):5.1f} %   {100 * np.mean(from_box[i]):5.1f} %")
    for label, t in (("tracked frame (crop)", t_track), ("acquisition", t_full),
                     *((f"acquisition, {m} plan", t) for m, t in sorted(t_acq_mode.items()))):
        if t:
            print(f"per-frame time, {label}: median {np.median(t):.2f} ms, p90 {np.percentile(t, 90):.2f} ms (n={len(t)}, 1 thread)")
    if camera_frames > 0:
        camera_speed(camera_frames, width, height, sequences)


def _robot_holder(world):
    """A ``pre_step`` that keeps the uncontrolled robot standing in its current pose (it would fall and look away)."""
    from pipeline.frames import matrix_to_quat_wxyz

    T = world.base_pose()
    p0, quat0, q0 = T[:3, 3].copy(), matrix_to_quat_wxyz(T[:3, :3]), world.joint_q()

    def hold(w) -> None:
        w.set_base_state(p0, quat0, np.zeros(3), np.zeros(3))
        w.data.qpos[w.joint_qadr] = q0
        w.data.qvel[w.joint_dadr] = 0.0

    return hold


def camera_speed(frames: int, width: int, height: int, sequences: int) -> None:
    """Capture time of the closed-loop scene's head camera with a ball in view, then rendered perception
    over ``sequences`` ball-machine launches (standard preset, seed 0) until the ball passes the robot."""
    import mujoco

    from sim.ball_machine import BallMachine
    from sim.rendered_perception import RenderedPerception, RenderedPerceptionConfig
    from sim.rgbd_camera import HeadRgbdCamera
    from sim.world import SimWorld

    world = SimWorld()
    world.set_ball(np.array([6.0, 0.3, 1.3]), np.array([-12.0, 0.0, 2.0]))
    mujoco.mj_forward(world.model, world.data)
    camera = RgbdCameraConfig(width=width, height=height)
    cam = HeadRgbdCamera(world.model, config=camera)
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
    for label, t in (("capture (colour + depth + D455 model)", t_cap), ("render_raw (one pass)", t_raw)):
        print(f"head camera {width}x{height} ({world.info.g1_kind} G1), {label}: median {np.median(t):.2f} ms, "
              f"p90 {np.percentile(t, 90):.2f} ms -> {1e3 / np.median(t):.0f} frames/s (n={frames})")
    # RenderedPerception (capture + ball blur + front end) per control tick over launches flying at the robot.
    config = RenderedPerceptionConfig(camera=dataclasses.replace(RenderedPerceptionConfig().camera, width=width, height=height))
    rendered = RenderedPerception(world, config, seed=0)
    machine = BallMachine("standard", seed=0)
    world.reset()
    hold = _robot_holder(world)
    t_tick, t_frame, n_meas, ticks = [], {}, 0, 0
    try:
        for _ in range(sequences):
            launch = machine.sample()
            world.reset()
            rendered.reset()
            world.set_ball(launch.p_world, launch.v_world)
            mujoco.mj_forward(world.model, world.data)
            last_id = None
            while world.ball_state()[0][0] > 0.0 and world.t_s < 3.0:  # until the ball passes the robot's start line
                t0 = time.perf_counter()
                n_meas += rendered.measure(world.t_s) is not None
                t_tick.append(1e3 * (time.perf_counter() - t0))
                r = rendered.last_result
                if r is not None and r.frame_id != last_id:
                    last_id = r.frame_id
                    t_frame.setdefault("all", []).append(r.timings_ms["total"])
                    t_frame.setdefault(r.mode, []).append(r.timings_ms["total"])
                ticks += 1
                world.step(10, pre_step=hold)
    finally:
        rendered.close()
    print(f"rendered perception per 100 Hz tick over {sequences} launches (capture + blur + front end): median "
          f"{np.median(t_tick):.2f} ms, p90 {np.percentile(t_tick, 90):.2f} ms; measurements on {100 * n_meas / ticks:.0f} %"
          f" of ticks (n={ticks})")
    for mode, t in sorted(t_frame.items()):
        print(f"  front end per frame over the sequences, {mode}: median {np.median(t):.2f} ms, p90 {np.percentile(t, 90):.2f} ms"
              f" (n={len(t)})")


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=400)
    ap.add_argument("--seed", type=int, default=20261)
    ap.add_argument("--weights", default=str(DEFAULT_WEIGHTS))
    ap.add_argument("--crop-jitter-px", type=float, default=4.0)
    ap.add_argument("--width", type=int, default=848)
    ap.add_argument("--height", type=int, default=480)
    ap.add_argument("--letterbox", action="store_true", help="also score the letterboxed full-frame search")
    ap.add_argument("--sequences", type=int, default=6, help="ball-machine launches for the rendered-perception figures")
    ap.add_argument("--camera-frames", type=int, default=200, help="frames for the head-camera speed figure (0: skip)")
    ap.add_argument("--min-confidence", type=float, help="task-filter confidence gate of tracked (crop) detections (tuning)")
    ap.add_argument("--acquisition-min-confidence", type=float,
                    help="task-filter confidence gate of detections without a track (acquire, full) (tuning)")
    a = ap.parse_args()
    main(frames=a.frames, seed=a.seed, weights=a.weights, crop_jitter_px=a.crop_jitter_px, width=a.width, height=a.height,
         camera_frames=a.camera_frames, min_confidence=a.min_confidence, letterbox=a.letterbox, sequences=a.sequences,
         acquisition_min_confidence=a.acquisition_min_confidence)
