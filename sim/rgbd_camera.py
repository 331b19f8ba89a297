"""Rendered head RGB-D camera: MuJoCo colour + depth with a D455-like depth model, latency and rate.

Contract with the scene builder: robot *visual meshes* live in geom group 2 and the robot's
collision *primitives* in group 3. The head camera renders with group 2 switched off (and
group 3 off too, as collision shapes are not what a camera sees), so the heavy meshes never cost
rendering time and never occlude the ball; balls, court, net and props must be in groups 0/1.

Frames follow the OpenCV optical convention (x right, y down, z forward). MuJoCo cameras look
along their -z axis with +y up, so ``T_world_camera = T_world_mjcam @ diag(1, -1, -1)``;
intrinsics come from the camera's vertical ``fovy`` and the render resolution (square pixels,
principal point at the image centre).

Depth model (REFERENCE_NUMBERS.md, D455): the renderer's planar depth Z gets Gaussian noise
sigma_Z = Z^2 s / (f B) (``d455_depth_sigma_m``, at the stereo sensor's own focal length),
pixels nearer than ``min_range_m`` or beyond ``max_range_m`` become 0 (invalid), background
pixels in the stereo occlusion shadow left of a nearer object become 0, foreground pixels on a
depth discontinuity drop out at random (edge holes), and a few random pixels drop out.
"""
from __future__ import annotations

import collections
import logging
import os
from dataclasses import dataclass

os.environ.setdefault("MUJOCO_GL", "egl")

import cv2  # noqa: E402
import mujoco  # noqa: E402
import numpy as np  # noqa: E402

from pipeline.perception.geometry import (  # noqa: E402
    D455_BASELINE_M,
    D455_MIN_RANGE_M,
    CameraIntrinsics,
    d455_depth_sigma_m,
)
from pipeline.sources.base import RgbdFrame  # noqa: E402

log = logging.getLogger(__name__)

ROBOT_MESH_GROUP = 2
ROBOT_PRIMITIVE_GROUP = 3
R_MJCAM_OPTICAL = np.diag([1.0, -1.0, -1.0])  # optical axes expressed in MuJoCo's camera axes


class CameraConfigError(ValueError):
    """The model lacks the named camera, or the configuration is out of range."""


@dataclass(frozen=True, kw_only=True)
class RgbdCameraConfig:
    """Head camera settings.

    width, height: render resolution [px] (424x240 keeps software EGL rendering fast);
    rate_hz: capture rate [Hz]; latency_s: delay from capture to availability [s];
    min_range_m, max_range_m: valid depth interval [m];
    depth_noise: enable the range-dependent D455 noise;
    stereo_focal_px: focal length of the stereo depth sensor [px] (848-wide mode), for sigma_Z;
    stereo_shadow: invalidate the stereo occlusion shadow; max_shadow_px: its widest extent [px];
    edge_jump_rel: relative depth jump that marks a discontinuity [-];
    edge_hole_prob: probability a foreground pixel on a discontinuity drops out [-];
    dropout_prob: probability any pixel drops out [-];
    exposure_gain: RGB gain [-] (1 = as rendered); rgb_noise_sigma: additive RGB noise [0-255];
    motion_blur_px: length of a global linear blur (camera motion) [px], 0 disables;
    motion_blur_angle_rad: its direction in the image [rad];
    shadows, reflections: MuJoCo render effects; off by default, as shadow maps dominate software
    (EGL/llvmpipe) render time and a D455 colour stream gains nothing the detector needs from them.
    """

    width: int = 424
    height: int = 240
    rate_hz: float = 100.0
    latency_s: float = 0.0
    min_range_m: float = D455_MIN_RANGE_M
    max_range_m: float = 20.0
    depth_noise: bool = True
    stereo_focal_px: float = 454.6
    stereo_shadow: bool = True
    max_shadow_px: int = 24
    edge_jump_rel: float = 0.05
    edge_hole_prob: float = 0.15
    dropout_prob: float = 0.005
    exposure_gain: float = 1.0
    rgb_noise_sigma: float = 0.0
    motion_blur_px: float = 0.0
    motion_blur_angle_rad: float = 0.0
    shadows: bool = False
    reflections: bool = False

    def __post_init__(self) -> None:
        if self.width <= 0 or self.height <= 0 or self.rate_hz <= 0:
            raise CameraConfigError(f"width, height and rate_hz must be positive, got {self}")
        if not 0 < self.min_range_m < self.max_range_m:
            raise CameraConfigError(f"need 0 < min_range_m < max_range_m, got {self.min_range_m}, {self.max_range_m}")


def intrinsics_from_fovy(fovy_deg: float, width: int, height: int) -> CameraIntrinsics:
    """Square-pixel intrinsics of a MuJoCo camera with vertical field of view ``fovy_deg``."""
    f = (height / 2.0) / np.tan(np.deg2rad(fovy_deg) / 2.0)
    return CameraIntrinsics(fx=f, fy=f, cx=width / 2.0, cy=height / 2.0, width=width, height=height)


def camera_pose_world(data: mujoco.MjData, camera_id: int) -> np.ndarray:
    """T_world_camera (4, 4) of a MuJoCo camera, in the OpenCV optical convention."""
    T = np.eye(4)
    T[:3, :3] = data.cam_xmat[camera_id].reshape(3, 3) @ R_MJCAM_OPTICAL
    T[:3, 3] = data.cam_xpos[camera_id]
    return T


def apply_depth_model(
    depth_true_m: np.ndarray, config: RgbdCameraConfig, fx_px: float, rng: np.random.Generator
) -> np.ndarray:
    """Corrupt a perfect planar depth image (H, W) [m] like a D455; returns float32 with 0 = invalid."""
    z = depth_true_m.astype(np.float64)
    valid = (z >= config.min_range_m) & (z <= config.max_range_m) & np.isfinite(z)
    z = np.where(np.isfinite(z), z, 1e6)  # no return (sky) behaves as very far for the edge tests
    h, w = z.shape
    if config.stereo_shadow:
        # The right imager cannot see background just left of a nearer object: pixel j is occluded if
        # some pixel k columns to its right has a disparity larger by more than k (it hides j).
        disp = fx_px * D455_BASELINE_M / np.maximum(z, 1e-6)
        shadow = np.zeros_like(valid)
        for k in range(1, config.max_shadow_px + 1):
            shadow[:, : w - k] |= disp[:, k:] - k > disp[:, : w - k] + 0.5
        valid &= ~shadow
    if config.edge_hole_prob > 0:
        jump = np.zeros_like(valid)
        rel = config.edge_jump_rel
        dx = np.abs(np.diff(z, axis=1)) > rel * np.minimum(z[:, 1:], z[:, :-1])
        dy = np.abs(np.diff(z, axis=0)) > rel * np.minimum(z[1:], z[:-1])
        # Mark only the nearer side of each jump: the foreground rim that stereo matching erodes.
        jump[:, 1:] |= dx & (z[:, 1:] < z[:, :-1])
        jump[:, :-1] |= dx & (z[:, :-1] < z[:, 1:])
        jump[1:] |= dy & (z[1:] < z[:-1])
        jump[:-1] |= dy & (z[:-1] < z[1:])
        valid &= ~(jump & (rng.random((h, w)) < config.edge_hole_prob))
    if config.dropout_prob > 0:
        valid &= rng.random((h, w)) >= config.dropout_prob
    if config.depth_noise:
        z = z + rng.standard_normal((h, w)) * d455_depth_sigma_m(np.where(valid, z, 0.0), focal_px=config.stereo_focal_px)
    out = np.where(valid & (z > 0), z, 0.0).astype(np.float32)
    return out


def apply_rgb_model(rgb: np.ndarray, config: RgbdCameraConfig, rng: np.random.Generator) -> np.ndarray:
    """Exposure gain, global motion blur and sensor noise on a rendered (H, W, 3) uint8 image."""
    img = rgb
    if config.motion_blur_px >= 1.0:
        img = cv2.filter2D(img, -1, linear_blur_kernel(config.motion_blur_px, config.motion_blur_angle_rad))
    if config.exposure_gain != 1.0 or config.rgb_noise_sigma > 0:
        f = img.astype(np.float32) * config.exposure_gain
        if config.rgb_noise_sigma > 0:
            f += rng.standard_normal(f.shape, dtype=np.float32) * config.rgb_noise_sigma
        img = np.clip(f, 0, 255).astype(np.uint8)
    return img


def linear_blur_kernel(length_px: float, angle_rad: float) -> np.ndarray:
    """Normalised line kernel of ``length_px`` pixels along ``angle_rad`` (image x to the right, y down)."""
    n = int(np.ceil(length_px)) | 1
    k = np.zeros((n, n), np.float32)
    c = (n - 1) / 2.0
    for t in np.linspace(-length_px / 2.0, length_px / 2.0, 4 * n):
        x, y = c + t * np.cos(angle_rad), c + t * np.sin(angle_rad)
        k[int(round(y)), int(round(x))] += 1.0
    return k / k.sum()


class HeadRgbdCamera:
    """Renders the head camera of a MuJoCo model as ``RgbdFrame``s, at a rate and with a latency.

    ``capture(data)`` renders now; ``step(data)`` captures when a frame is due (every 1/rate_hz
    of simulation time) and returns the frames whose capture time + latency has passed.
    """

    def __init__(
        self,
        model: mujoco.MjModel,
        camera_name: str = "head_rgbd",
        config: RgbdCameraConfig = RgbdCameraConfig(),
        seed: int = 0,
    ) -> None:
        cam_id = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, camera_name)
        if cam_id < 0:
            names = [model.camera(i).name for i in range(model.ncam)]
            raise CameraConfigError(f"camera {camera_name!r} not in the model; cameras: {names}")
        if model.vis.global_.offwidth < config.width or model.vis.global_.offheight < config.height:
            model.vis.global_.offwidth = max(model.vis.global_.offwidth, config.width)
            model.vis.global_.offheight = max(model.vis.global_.offheight, config.height)
        self.model = model
        self.config = config
        self.camera_id = cam_id
        self.camera_name = camera_name
        self.intrinsics = intrinsics_from_fovy(float(model.cam_fovy[cam_id]), config.width, config.height)
        self._renderer = mujoco.Renderer(model, config.height, config.width)
        self._renderer.scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = int(config.shadows)
        self._renderer.scene.flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = int(config.reflections)
        self._option = mujoco.MjvOption()
        self._option.geomgroup[ROBOT_MESH_GROUP] = 0
        self._option.geomgroup[ROBOT_PRIMITIVE_GROUP] = 0
        self._rng = np.random.default_rng(seed)
        self._frame_id = 0
        self._next_capture_s: float | None = None
        self._pending: collections.deque[RgbdFrame] = collections.deque()

    def render_raw(self, data: mujoco.MjData) -> tuple[np.ndarray, np.ndarray]:
        """Perfect rendered colour (H, W, 3) uint8 and planar depth (H, W) float32 [m]."""
        r = self._renderer
        r.update_scene(data, camera=self.camera_id, scene_option=self._option)
        rgb = r.render().copy()
        r.enable_depth_rendering()
        sky = r.scene.flags[mujoco.mjtRndFlag.mjRND_SKYBOX]
        r.scene.flags[mujoco.mjtRndFlag.mjRND_SKYBOX] = 0  # the sky has no depth; drawing it costs ~1/3 of a pass
        try:
            r.update_scene(data, camera=self.camera_id, scene_option=self._option)
            depth = r.render().copy()
        finally:
            r.scene.flags[mujoco.mjtRndFlag.mjRND_SKYBOX] = sky
            r.disable_depth_rendering()
        far = self.model.stat.extent * self.model.vis.map.zfar
        depth[depth >= 0.999 * far] = np.inf  # sky: no return
        return rgb, depth

    def capture(self, data: mujoco.MjData, metadata: dict | None = None) -> RgbdFrame:
        """Render a frame now (capture time = ``data.time``), with the RGB and depth models applied."""
        rgb, depth_true = self.render_raw(data)
        # The shadow is measured in this image's pixels, so it uses this image's focal length.
        depth = apply_depth_model(depth_true, self.config, self.intrinsics.fx, self._rng)
        rgb = apply_rgb_model(rgb, self.config, self._rng)
        meta = {
            "source": "mujoco",
            "camera": self.camera_name,
            "T_world_camera": camera_pose_world(data, self.camera_id),
            "available_at_s": float(data.time) + self.config.latency_s,
        }
        if metadata:
            meta.update(metadata)
        frame = RgbdFrame(
            t_s=float(data.time), rgb=rgb, depth_m=depth, intrinsics=self.intrinsics, frame_id=self._frame_id, metadata=meta
        )
        self._frame_id += 1
        return frame

    def step(self, data: mujoco.MjData) -> list[RgbdFrame]:
        """Capture if a frame is due at ``data.time``; return frames that became available."""
        t = float(data.time)
        if self._next_capture_s is None:
            self._next_capture_s = t
        if t + 1e-9 >= self._next_capture_s:
            self._pending.append(self.capture(data))
            period = 1.0 / self.config.rate_hz
            self._next_capture_s += period * max(1, int(np.floor((t - self._next_capture_s) / period)) + 1)
        ready = []
        while self._pending and self._pending[0].metadata["available_at_s"] <= t + 1e-9:
            ready.append(self._pending.popleft())
        return ready

    def close(self) -> None:
        self._renderer.close()
