"""Rendered perception for the batch evaluation: head camera frames through the real perception front end.

``RenderedPerception`` plays the part ``measure_ball`` plays for the "truth"/"noisy" modes of
``sim.evaluation``, but the pipeline now sees what the onboard stack would: every control tick
``measure(t_s)`` captures the world's head RGB-D camera when a frame is due (``HeadRgbdCamera``
at its rate, colour + D455 depth), holds it for the camera latency, then runs
``PerceptionFrontend`` (detector, task filter, 2D tracker, gated depth, back-projection with
the world's camera pose at capture time, ``SimWorld.head_camera_pose()``) and returns the
measurement as the pipeline consumes it, ``(t_capture_s, p_world (3,) [m], R_world (3, 3) [m^2])``.

The renderer has no exposure time, so the ball's motion blur is added per frame: the ball's image
speed |d(u, v)/dt| [px/s] from its true camera-frame velocity times ``exposure_s`` is the streak
length, drawn as in the detector's training data (``sim.detector_dataset._blur_ball``); below
``min_blur_px`` it is skipped (a slow ball costs nothing).
"""
from __future__ import annotations

import collections
import dataclasses
import logging
from dataclasses import dataclass, field

import numpy as np

from pipeline.frames import invert_transform
from pipeline.perception.frontend import PerceptionConfig, PerceptionFrontend, PerceptionResult
from sim.detector_dataset import _blur_ball
from sim.rgbd_camera import HeadRgbdCamera, RgbdCameraConfig
from sim.scene import HEAD_CAMERA
from sim.world import SimWorld

log = logging.getLogger(__name__)


@dataclass(frozen=True, kw_only=True)
class RenderedPerceptionConfig:
    """camera: head camera render settings (rate_hz [Hz], latency_s [s], resolution, D455 model);
    perception: front-end settings; exposure_s: colour exposure for the ball's motion blur [s];
    min_blur_px: shortest streak drawn [px]; torch_threads: CPU threads for the detector (None: leave torch's);
    roi_px: side of the square region rendered while the front end has a track [px] (0: always the full
    frame): the detector's crop (128 px) around the track's prediction plus a margin for the prediction's
    drift over the frames in flight (latency) and the blur streak; without a track the full frame is rendered.
    """

    camera: RgbdCameraConfig = field(default_factory=lambda: RgbdCameraConfig(rate_hz=100.0, latency_s=0.02))
    perception: PerceptionConfig = field(default_factory=PerceptionConfig)
    exposure_s: float = 0.004
    min_blur_px: float = 1.0
    torch_threads: int | None = 1
    roi_px: int = 224

    def __post_init__(self) -> None:
        if self.roi_px < 0:
            raise ValueError(f"roi_px must be >= 0, got {self.roi_px}")
        if self.exposure_s < 0 or self.min_blur_px < 0:
            raise ValueError(f"exposure_s and min_blur_px must be >= 0, got {self.exposure_s}, {self.min_blur_px}")


def ball_image_motion(p_camera: np.ndarray, v_camera: np.ndarray, fx: float, fy: float) -> tuple[float, float]:
    """Image velocity (du/dt, dv/dt) [px/s] of a point at p_camera [m] moving with v_camera [m/s] (optical frame)."""
    x, y, z = p_camera
    vx, vy, vz = v_camera
    return fx * (vx * z - x * vz) / (z * z), fy * (vy * z - y * vz) / (z * z)


def roi_around(center_uv: tuple[float, float], side_px: int, width: int, height: int) -> tuple[int, int, int, int]:
    """(x0, y0, x1, y1) [px] of a side_px square centred on center_uv, shifted to lie inside the image
    (and cut to it when the image is smaller)."""
    w, h = min(side_px, width), min(side_px, height)
    x0 = int(np.clip(round(center_uv[0] - w / 2.0), 0, width - w))
    y0 = int(np.clip(round(center_uv[1] - h / 2.0), 0, height - h))
    return x0, y0, x0 + w, y0 + h


class RenderedPerception:
    """Head-camera frames of a ``SimWorld`` turned into ball measurements by ``PerceptionFrontend``."""

    def __init__(self, world: SimWorld, config: RenderedPerceptionConfig = RenderedPerceptionConfig(),
                 frontend: PerceptionFrontend | None = None, seed: int = 0) -> None:  # fmt: skip
        if config.torch_threads is not None:
            import torch

            torch.set_num_threads(config.torch_threads)
        self.world = world
        self.config = config
        self.camera = HeadRgbdCamera(world.model, HEAD_CAMERA, config.camera, seed=seed)
        self.frontend = frontend if frontend is not None else PerceptionFrontend(config.perception)
        self.radius_m = float(world.config.ball.radius_m)
        self._next_capture_s: float | None = None
        self._pending: collections.deque = collections.deque()  # (available_at_s, frame)
        self.last_result: PerceptionResult | None = None
        self.frames = 0
        self.roi_frames = 0
        self._R_world_camera_processed: np.ndarray | None = None  # camera rotation of the last processed frame
        # The pipeline's camera pose at a frame's stamp (RobotStateEstimator.T_world_camera; None: the world's true
        # pose at capture). Frames are always rendered from the true pose.
        self.camera_pose = None

    def reset(self) -> None:
        """New trial: no frames in flight, no track, the next ``measure`` captures at once."""
        self.frontend.reset()
        self.camera.reset()
        self._next_capture_s = None
        self._pending.clear()
        self.last_result = None
        self._R_world_camera_processed = None

    def reseed(self, seed) -> None:
        """Restart the camera's noise streams from ``seed`` (see HeadRgbdCamera.reseed): parallel evaluation
        reseeds from (seed, trial index) so that a trial's frames do not depend on the trials before it."""
        self.camera.reseed(seed)

    def measure(self, t_s: float) -> tuple[float, np.ndarray, np.ndarray] | None:
        """Call every control tick with the world's time ``t_s`` [s]: captures a due frame, and returns
        the newest measurement whose frame has become available (capture time + latency <= t_s), or None."""
        if self._next_capture_s is None or t_s + 1e-9 < self._next_capture_s - 1.0 / self.config.camera.rate_hz:
            self._next_capture_s = t_s
        if t_s + 1e-9 >= self._next_capture_s:
            self._pending.append((t_s + self.config.camera.latency_s, self._capture()))
            period = 1.0 / self.config.camera.rate_hz
            self._next_capture_s += period * max(1, int(np.floor((t_s - self._next_capture_s) / period)) + 1)
        measurement = None
        while self._pending and self._pending[0][0] <= t_s + 1e-9:
            _, frame = self._pending.popleft()
            T_world_camera = self._pipeline_camera_pose(frame)
            result = self.frontend.process(frame, T_world_camera)
            self._R_world_camera_processed = np.asarray(T_world_camera)[:3, :3].copy()
            self.last_result = result
            if result.measurement is not None:
                m = result.measurement
                measurement = (m.t_s, m.p_world, m.R_world)
        return measurement

    def _pipeline_camera_pose(self, frame) -> np.ndarray:
        """The camera pose the onboard stack has for ``frame``: its estimate at the frame's stamp, or the true
        pose at capture where no estimator is attached (the ideal executor's upper bound)."""
        if self.camera_pose is None:
            return frame.metadata["T_world_camera"]
        from sim.sensors import CAMERA_STAMP_DELAY_S

        return self.camera_pose(frame.t_s + CAMERA_STAMP_DELAY_S)

    def _capture(self):
        T_world_camera = self.world.head_camera_pose()
        # The region is chosen as the onboard stack would: with its own camera rotation, not the truth.
        T_region = T_world_camera
        if self.camera_pose is not None and self._R_world_camera_processed is not None:
            from sim.sensors import CAMERA_STAMP_DELAY_S

            T_region = self.camera_pose(float(self.world.data.time) + CAMERA_STAMP_DELAY_S)
        roi = self._region(float(self.world.data.time), T_region)
        frame = self.camera.capture(self.world.data, {"T_world_camera": T_world_camera}, roi_px=roi)
        self.frames += 1
        self.roi_frames += roi is not None
        blur = self._ball_blur(T_world_camera, frame.intrinsics)
        if blur is not None:
            box, length_px, angle_rad = blur
            frame = dataclasses.replace(frame, rgb=_blur_ball(frame.rgb, box, length_px, angle_rad))
        return frame

    def _region(self, t_s: float, T_world_camera: np.ndarray) -> tuple[int, int, int, int] | None:
        """The region to render: around the front end's own track prediction for t_s (carried through the camera's
        rotation since the last processed frame, as the front end will), or None (full frame) without a track.
        Only what the onboard stack knows is used: its track and the camera's pose, never the true ball."""
        if self.config.roi_px <= 0:
            return None
        tracker = getattr(self.frontend, "tracker", None)
        centre = tracker.predict(t_s) if tracker is not None else None
        if centre is None:
            return None
        intr = self.camera.intrinsics
        if self._R_world_camera_processed is not None:
            K = intr.K
            H = K @ (T_world_camera[:3, :3].T @ self._R_world_camera_processed) @ np.linalg.inv(K)
            q = H @ np.array([centre[0], centre[1], 1.0])
            if q[2] <= 1e-9:
                return None
            centre = (float(q[0] / q[2]), float(q[1] / q[2]))
        if not (-self.config.roi_px < centre[0] < intr.width + self.config.roi_px
                and -self.config.roi_px < centre[1] < intr.height + self.config.roi_px):  # fmt: skip
            return None  # the prediction left the image: look at everything
        return roi_around(centre, self.config.roi_px, intr.width, intr.height)

    def _ball_blur(self, T_world_camera: np.ndarray, intr) -> tuple[np.ndarray, float, float] | None:
        """(image box [px], streak length [px], direction [rad]) of the ball's motion blur, or None when slow/unseen."""
        if self.config.exposure_s <= 0:
            return None
        p_world, v_world = self.world.ball_state()
        T_camera_world = invert_transform(T_world_camera)
        p_cam = T_camera_world[:3, :3] @ p_world + T_camera_world[:3, 3]
        if p_cam[2] <= 0.1:
            return None
        du, dv = ball_image_motion(p_cam, T_camera_world[:3, :3] @ v_world, intr.fx, intr.fy)
        length = float(np.hypot(du, dv)) * self.config.exposure_s
        if length < self.config.min_blur_px:
            return None
        u, v = intr.fx * p_cam[0] / p_cam[2] + intr.cx, intr.fy * p_cam[1] / p_cam[2] + intr.cy
        r = intr.fx * self.radius_m / p_cam[2]
        if not (-r - length < u < intr.width + r + length and -r - length < v < intr.height + r + length):
            return None
        return np.array([u - r, v - r, u + r, v + r]), length, float(np.arctan2(dv, du))

    def close(self) -> None:
        self.camera.close()
