"""A simulated backend that delivers synthetic RGB-D frames of a still ball, for runtime tests of the perception path.

The frames are drawn from geometry (a yellow-green disk of the ball's projected size at its
depth, seen by a camera at a known pose), so what the front end measures can be checked
against where the ball is. ``with_pose=False`` delivers frames with no camera pose, as a
G1 backend does before its first robot state.
"""
from __future__ import annotations

import numpy as np

from cyboracket_console.runtime.backends import CameraSample, LinkStatus, RobotSample
from pipeline.frames import make_transform
from pipeline.perception.detection import Detection
from pipeline.perception.detector import DetectionSet
from pipeline.perception.geometry import CameraIntrinsics
from pipeline.sources.base import RgbdFrame

BALL_RADIUS_M = 0.0335
# The head camera looking along world +x from 1.45 m: optical z -> world x, x -> -y, y -> -z.
T_WORLD_CAMERA = make_transform(np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]]), np.array([0.0, 0.0, 1.45]))


def ball_frame(k: int, t_s: float, intr: CameraIntrinsics, u: float, v: float, z_m: float) -> RgbdFrame:
    r_px = intr.fx * BALL_RADIUS_M / z_m
    rgb = np.full((intr.height, intr.width, 3), 90, dtype=np.uint8)
    yy, xx = np.mgrid[0 : intr.height, 0 : intr.width]
    disk = (xx + 0.5 - u) ** 2 + (yy + 0.5 - v) ** 2 <= r_px**2
    rgb[disk] = (205, 240, 50)  # tennis-ball yellow-green, hue 71 deg
    depth = np.full((intr.height, intr.width), 12.0, dtype=np.float32)
    depth[disk] = z_m
    return RgbdFrame(t_s=t_s, rgb=rgb, depth_m=depth, intrinsics=intr, frame_id=k, metadata={})


class BoxDetector:
    """Stands in for the network: the ball's true box with a fixed score, on the frames ``present(k)`` says."""

    def __init__(self, box: np.ndarray, confidence: float, present=lambda k: True) -> None:
        self.box, self.confidence, self.present, self.calls = box, confidence, present, 0

    def detect(self, rgb, search_center_uv=None, candidate_mask=None) -> DetectionSet:
        k, self.calls = self.calls, self.calls + 1
        mode = "crop" if search_center_uv is not None else "colour"
        dets = [Detection(box=self.box.copy(), confidence=self.confidence, source=f"net-{mode}")] if self.present(k) else []
        return DetectionSet(detections=dets, mode=mode, transform=None)


class FrameBackend:
    """RobotBackend on a simulated clock: a robot standing at the origin, 60 Hz frames of a still ball."""

    name = "frames"
    simulated = True

    def __init__(self, *, with_pose: bool = True, u: float = 212.0, v: float = 120.0, z_m: float = 3.0,
                 rate_hz: float = 60.0) -> None:  # fmt: skip
        self.intrinsics = CameraIntrinsics.d455(424, 240)
        self.with_pose, self.u, self.v, self.z_m = with_pose, u, v, z_m
        self._t = 0.0
        self._period = 1.0 / rate_hz
        self._next_frame = 0.0
        self._k = 0
        self._ready: list[CameraSample] = []
        self.published = 0

    @property
    def ball_box(self) -> np.ndarray:
        r = self.intrinsics.fx * BALL_RADIUS_M / self.z_m
        return np.array([self.u - r, self.v - r, self.u + r, self.v + r])

    def p_world_ball(self) -> np.ndarray:
        """Where the frames put the ball: the pixel back-projected at its depth, through T_WORLD_CAMERA."""
        i = self.intrinsics
        p_cam = np.array([(self.u - i.cx) / i.fx * self.z_m, (self.v - i.cy) / i.fy * self.z_m, self.z_m])
        return T_WORLD_CAMERA[:3, :3] @ p_cam + T_WORLD_CAMERA[:3, 3]

    def now_s(self) -> float:
        return self._t

    def start(self) -> None:
        pass

    def advance_to(self, t_s: float) -> None:
        self._t = t_s
        while self._next_frame <= t_s + 1e-9:
            frame = ball_frame(self._k, self._next_frame, self.intrinsics, self.u, self.v, self.z_m)
            self._ready.append(CameraSample(t_s=self._next_frame, t_arrival_s=self._next_frame, frame_id=self._k,
                                            frame=frame, T_world_camera=T_WORLD_CAMERA if self.with_pose else None))  # fmt: skip
            self._k += 1
            self._next_frame += self._period

    def robot_state(self) -> RobotSample:
        return RobotSample(t_s=self._t, q_joints=np.zeros(29), T_world_pelvis=make_transform(np.eye(3), [0.0, 0.0, 0.793]),
                           T_world_camera=T_WORLD_CAMERA)  # fmt: skip

    def poll_camera(self) -> list[CameraSample]:
        out, self._ready = self._ready, []
        return out

    def publish(self, message) -> None:
        self.published += 1

    def safe_stop(self) -> None:
        pass

    def link_status(self) -> LinkStatus:
        return LinkStatus(state_age_s=0.0, publish_age_s=0.0)

    def note_pipeline(self, plan_valid: bool, swing_active: bool) -> None:
        pass

    def poll_events(self) -> list:
        return []

    def close(self) -> None:
        pass
