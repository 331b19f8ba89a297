"""Perception front end: one RGB-D frame -> detections -> task filter -> 2D track -> depth -> 3D measurement.

Search: with a track, a native crop around its prediction; without one, native windows over the
pixels the task filter's colour gate could accept (``acquisition``; the mask costs about 2 ms at 848x480).

Pixel uncertainty (paper eq. uvz_cov): sigma_u = sigma_v = sqrt(s0^2 + (k_size * d)^2 + (|v| t_exp)^2 / 12)
with s0 a base localisation error [px], d the box diameter [px] (larger boxes localise their centre
less exactly in absolute pixels), |v| the track's image speed [px/s] and t_exp the exposure [s]
(a blur streak of length L has a centre uncertainty of L / sqrt(12)); every extrapolated frame
multiplies it by (1 + missed_frames). sigma_Z comes from ``estimate_depth``, gated by the box-size
range Z_box = f D / d (``box_range_gate``; d = the smaller side of the tracked box, as motion blur
stretches only the other); a frame without depth then still gives a measurement from Z_box.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from pipeline.perception.depth import DepthConfig, DepthEstimate, NoDepth, box_range, estimate_depth
from pipeline.perception.detection import Detection
from pipeline.perception.detector import DEFAULT_WEIGHTS, BallDetector, DetectorConfig
from pipeline.perception.geometry import add_camera_pose_covariance, measurement_in_frame
from pipeline.perception.task_filter import TaskFilter, TaskFilterConfig, tennis_colour_mask
from pipeline.perception.tracker import BallTracker2D, TrackedObservation, TrackerConfig
from pipeline.sources.base import RgbdFrame


@dataclass(frozen=True, kw_only=True)
class PixelSigmaConfig:
    """base_px: s0 [px]; size_factor: k_size [-]; exposure_s: t_exp [s]; max_px: cap [px]."""

    base_px: float = 0.7
    size_factor: float = 0.08
    exposure_s: float = 0.004
    max_px: float = 20.0


@dataclass(frozen=True, kw_only=True)
class PerceptionConfig:
    """Stage configs; box_range_gate: gate depth by the box-size range (module docstring);
    colour_gated_acquisition: without a track, search native windows over the task filter's tennis-colour
    pixels (``acquisition``) instead of the letterboxed full frame; compensate_camera_motion: warp the 2D
    track by the camera's rotation between frames (the frame's T_world_camera) before predicting it;
    measure_extrapolated: also emit a 3D measurement for a frame the track only extrapolated through (off:
    a frame without a supporting detection measures nothing, the EKF predicts better than the image track);
    camera_rotation_sigma_rad / camera_position_sigma_m: the error of the camera pose a measurement is
    back-projected with, per axis [rad] / [m], added to its covariance (geometry.add_camera_pose_covariance).
    The defaults are the robot-state estimate's measured accuracy on the stepping executor (camera orientation
    error median 0.24 deg, p95 0.47 deg; odometry 1-2 cm over a rally; docs/BENCHMARKS.md): 0.3 deg and 1 cm.
    Without it a 0.3 deg error is 5 cm at 10 m, against a few mm of pixel noise across the ray, and the gate
    rejects a third of the measurements of a bobbing head camera."""

    detector: DetectorConfig = field(default_factory=DetectorConfig)
    task_filter: TaskFilterConfig = field(default_factory=TaskFilterConfig)
    tracker: TrackerConfig = field(default_factory=TrackerConfig)
    depth: DepthConfig = field(default_factory=DepthConfig)
    pixel_sigma: PixelSigmaConfig = field(default_factory=PixelSigmaConfig)
    box_range_gate: bool = True
    colour_gated_acquisition: bool = True
    compensate_camera_motion: bool = True
    measure_extrapolated: bool = False
    camera_rotation_sigma_rad: float = 0.0052
    camera_position_sigma_m: float = 0.01


@dataclass(frozen=True, kw_only=True)
class BallMeasurement:
    """One 3D ball measurement: positions [m] and covariances [m^2] in world and camera frames."""

    t_s: float
    p_world: np.ndarray
    R_world: np.ndarray
    p_camera: np.ndarray
    R_camera: np.ndarray
    uvz: tuple[float, float, float]
    sigma_uvz: tuple[float, float, float]
    n_depth_samples: int
    depth_source: str = "stereo"


@dataclass(frozen=True, kw_only=True)
class PerceptionResult:
    """Everything one frame produced; ``measurement`` is None without a track or without depth."""

    t_s: float
    frame_id: int
    mode: str
    raw: list[Detection]
    accepted: list[Detection]
    rejected: list[tuple[Detection, str]]
    tracked: TrackedObservation | None
    depth: DepthEstimate | NoDepth | None
    measurement: BallMeasurement | None
    timings_ms: dict[str, float]


def pixel_sigma(obs: TrackedObservation, config: PixelSigmaConfig) -> float:
    """sigma_u = sigma_v [px] of a tracked centre (see the module docstring)."""
    d = float(obs.box[2] - obs.box[0])
    speed = float(np.hypot(*obs.velocity_uv))
    s = np.sqrt(config.base_px**2 + (config.size_factor * d) ** 2 + (speed * config.exposure_s) ** 2 / 12.0)
    return float(min(s * (1 + obs.missed_frames), config.max_px))


class PerceptionFrontend:
    """Owns the detector, task filter and tracker state of one camera stream."""

    def __init__(self, config: PerceptionConfig = PerceptionConfig(), weights: str | Path | None = DEFAULT_WEIGHTS,
                 detector=None) -> None:
        self.config = config
        self.detector = detector if detector is not None else BallDetector(config.detector, weights)
        self.task_filter = TaskFilter(config.task_filter)
        self.tracker = BallTracker2D(config.tracker)
        self._R_world_camera_prev: np.ndarray | None = None

    def reset(self) -> None:
        self.tracker.reset()
        self._R_world_camera_prev = None

    def set_config(self, config: PerceptionConfig) -> None:
        """Live tuning: every stage reads its new config from the next frame on; the track is kept.

        The task filter (confidence gates, HSV bounds), the tracker (extrapolation, reset gap) and
        the detector (when it has a config) all read ``self.config`` per call, so replacing it is enough.
        """
        if not isinstance(config, PerceptionConfig):
            raise TypeError(f"PerceptionFrontend.set_config needs a PerceptionConfig, got {type(config).__name__}")
        self.config = config
        self.task_filter.config = config.task_filter
        self.tracker.config = config.tracker
        if hasattr(self.detector, "config"):
            self.detector.config = config.detector

    def _compensate_camera_motion(self, frame: RgbdFrame, T_world_camera: np.ndarray) -> None:
        """Warp the track by the camera's rotation since the previous frame (infinite homography K R K^-1)."""
        R_now = np.asarray(T_world_camera, dtype=float)[:3, :3]
        R_prev, self._R_world_camera_prev = self._R_world_camera_prev, R_now.copy()
        if R_prev is None or not self.config.compensate_camera_motion:
            return
        K = frame.intrinsics.K
        self.tracker.warp(K @ (R_now.T @ R_prev) @ np.linalg.inv(K))

    def process(self, frame: RgbdFrame, T_world_camera: np.ndarray) -> PerceptionResult:
        """Run all stages on ``frame``; ``T_world_camera`` (4, 4) maps the optical frame to the world."""
        timings = {}
        t0 = time.perf_counter()
        self._compensate_camera_motion(frame, T_world_camera)
        search = self.tracker.predict(frame.t_s)
        mask = None
        if search is None and self.config.colour_gated_acquisition:
            mask = tennis_colour_mask(frame.rgb, self.task_filter.config)
        dets = self.detector.detect(frame.rgb, search, candidate_mask=mask)
        t1 = time.perf_counter()
        filtered = self.task_filter.filter(dets.detections, frame.rgb, frame.depth_m, frame.intrinsics, mode=dets.mode)
        t2 = time.perf_counter()
        meta = {"frame_id": frame.frame_id, **dict(frame.metadata)}
        tracked = self.tracker.update(frame.t_s, filtered.accepted, meta)
        t3 = time.perf_counter()
        depth, measurement = None, None
        observed = tracked is not None and (not tracked.extrapolated or self.config.measure_extrapolated)
        if observed and (frame.depth_m is not None or self.config.box_range_gate):
            width, height = float(tracked.box[2] - tracked.box[0]), float(tracked.box[3] - tracked.box[1])
            diameter = min(width, height) if self.config.box_range_gate and min(width, height) > 0 else None
            if frame.depth_m is not None:
                depth = estimate_depth(frame.depth_m, tracked.center_uv, width / 2, self.config.depth,
                                       diameter_px=diameter, focal_px=frame.intrinsics.fx if diameter else None)  # fmt: skip
            elif diameter is not None:
                z_box, sigma_box = box_range(diameter, frame.intrinsics.fx, self.config.depth)
                depth = DepthEstimate(z_m=z_box, sigma_z_m=sigma_box, n_valid=0, source="box")
            if isinstance(depth, DepthEstimate):
                s_px = pixel_sigma(tracked, self.config.pixel_sigma)
                sig = (s_px, s_px, depth.sigma_z_m)
                u, v = tracked.center_uv
                p_cam, R_cam = measurement_in_frame(u, v, depth.z_m, sig, frame.intrinsics, np.eye(4))
                p_w, R_w = measurement_in_frame(u, v, depth.z_m, sig, frame.intrinsics, T_world_camera)
                R_w = add_camera_pose_covariance(p_w, R_w, np.asarray(T_world_camera, dtype=float)[:3, 3],
                                                 self.config.camera_rotation_sigma_rad,
                                                 self.config.camera_position_sigma_m)  # fmt: skip
                measurement = BallMeasurement(t_s=frame.t_s, p_world=p_w, R_world=R_w, p_camera=p_cam, R_camera=R_cam,
                                              uvz=(u, v, depth.z_m), sigma_uvz=sig, n_depth_samples=depth.n_valid,
                                              depth_source=depth.source)
        t4 = time.perf_counter()
        timings.update(detect=1e3 * (t1 - t0), filter=1e3 * (t2 - t1), track=1e3 * (t3 - t2), depth=1e3 * (t4 - t3),
                       total=1e3 * (t4 - t0))
        return PerceptionResult(t_s=frame.t_s, frame_id=frame.frame_id, mode=dets.mode, raw=dets.detections,
                                accepted=filtered.accepted, rejected=filtered.rejected, tracked=tracked, depth=depth,
                                measurement=measurement, timings_ms=timings)
