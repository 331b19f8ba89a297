"""Rendered head RGB-D camera: MuJoCo colour + depth with a D455-like depth model, latency and rate.

Contract with the scene builder: robot *visual meshes* live in geom group 2 and the robot's
collision *primitives* in group 3. The head camera renders with group 2 switched off (and
group 3 off too, as collision shapes are not what a camera sees), so the heavy meshes never cost
rendering time and never occlude the ball; balls, court, net and props must be in groups 0/1.

Frames follow the OpenCV optical convention (x right, y down, z forward). MuJoCo cameras look
along their -z axis with +y up, so ``T_world_camera = T_world_mjcam @ diag(1, -1, -1)``;
intrinsics come from the camera's vertical ``fovy`` and the render resolution (square pixels,
principal point at the image centre).

Speed: one scene update and one colour pass per frame, with colour and depth read back together
(the depth buffer of the colour pass), no MSAA, no shadows/reflections, into reused buffers; on
llvmpipe, one core: about 23 ms to render and read back a 848x480 frame and 7 ms for the D455 model
(the stereo shadow only on rows with a disparity step, the noise from ``GaussianField`` windows);
about 12 + 2 ms at 424x240.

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
SKY_FRACTION_OF_ZFAR = 0.25  # planar depth beyond this fraction of the far plane is the skybox: no return


class CameraConfigError(ValueError):
    """The model lacks the named camera, or the configuration is out of range."""


@dataclass(frozen=True, kw_only=True)
class RgbdCameraConfig:
    """Head camera settings.

    width, height: render resolution [px]; 848x480 is the D455's preferred depth mode, where a ball at
    12 m is 2.5 px wide (424x240 halves that and about halves the capture time in software EGL);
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
    (EGL/llvmpipe) render time and a D455 colour stream gains nothing the detector needs from them;
    msaa_samples: multisample anti-aliasing of the offscreen buffer [-]; 0 by default, as 4x MSAA
    costs 2-3x the render time in software and the detector is trained on the same setting.

    A capture may render only a region of interest (``capture(..., roi_px=(x0, y0, x1, y1))``): the same
    camera with an off-centre frustum that is exactly the sub-window of the full projection, so the region's
    pixels are the full frame's (colour bit-identical under llvmpipe; planar depth within the 24-bit depth
    buffer's last bits); the D455 model runs on the region plus the margin its stereo shadow and edge
    tests look at, so the region's depth statistics are the full frame's. Outside the region the frame is
    black with depth 0 (invalid).
    """

    width: int = 848
    height: int = 480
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
    msaa_samples: int = 0

    def __post_init__(self) -> None:
        if self.width <= 0 or self.height <= 0 or self.rate_hz <= 0:
            raise CameraConfigError(f"width, height and rate_hz must be positive, got {self}")
        if self.msaa_samples < 0 or self.max_shadow_px < 0:
            raise CameraConfigError(f"msaa_samples and max_shadow_px must be >= 0, got {self.msaa_samples}, {self.max_shadow_px}")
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


def stereo_shadow_mask(z_m: np.ndarray, fx_px: float, max_shadow_px: int) -> np.ndarray:
    """Background pixels the right imager cannot see (H, W) bool, for planar depth ``z_m`` [m].

    Pixel j is occluded when some pixel k = 1..max_shadow_px columns to its right has a disparity
    larger by more than k + 0.5 px (it hides j). max_k (disp[j + k] - k) is a dilation with a
    sloped structuring element, built in log2(max_shadow_px) steps by window doubling:
    M_n covers k in 1..n and M_2n[j] = max(M_n[j], M_n[j + n] - n).
    """
    h, w = z_m.shape
    mask = np.zeros((h, w), bool)
    if max_shadow_px <= 0 or w < 2:
        return mask
    disp = (fx_px * D455_BASELINE_M) / np.maximum(z_m, 1e-6)
    # disp[j + k] - disp[j] > k + 0.5 needs some single step disp[i + 1] - disp[i] > 1: rows without one
    # (most of a court scene) cannot hold a shadow and are skipped.
    rows = np.flatnonzero((np.diff(disp, axis=1) > 1.0).any(axis=1))
    if rows.size == 0:
        return mask
    if rows.size < h:
        mask[rows] = stereo_shadow_mask(z_m[rows], fx_px, max_shadow_px)
        return mask
    reach = np.full((h, w), -np.inf, dtype=disp.dtype)  # M_n[j] = max_{k=1..n} disp[j + k] - k
    reach[:, :-1] = disp[:, 1:] - 1.0
    n = 1
    while 2 * n <= max_shadow_px:
        if n < w:
            np.maximum(reach[:, :-n], reach[:, n:] - n, out=reach[:, :-n])
        n *= 2
    if n < max_shadow_px:  # cover n+1..max_shadow_px with a shifted copy of M_n (max is idempotent)
        r = max_shadow_px - n
        if r < w:
            reach[:, :-r] = np.maximum(reach[:, :-r], reach[:, r:] - r)
    return reach > disp + 0.5


def apply_depth_model(
    depth_true_m: np.ndarray, config: RgbdCameraConfig, fx_px: float, rng: np.random.Generator,
    unit_noise: np.ndarray | None = None,
) -> np.ndarray:
    """Corrupt a perfect planar depth image (H, W) [m] like a D455; returns float32 with 0 = invalid.

    Vectorised in float32 (a few passes over the image): a relative jump |z1 - z2| > rel min(z1, z2)
    is |log z1 - log z2| > log(1 + rel), one log per pixel instead of per-pair arithmetic; no return
    (inf) counts as very far; the edge-hole draws touch only the foreground rim, the dropouts a
    binomial count of random pixels; the noise is one standard normal per pixel, scaled by sigma_Z(z),
    drawn here or taken from ``unit_noise`` (H, W) (``GaussianField.window``: drawing 0.4 M normals costs 4 ms).
    """
    z = np.asarray(depth_true_m, dtype=np.float32)
    valid = (z >= config.min_range_m) & (z <= config.max_range_m)  # False for inf / nan (no return)
    h, w = z.shape
    if config.stereo_shadow:
        valid &= ~stereo_shadow_mask(z, fx_px, config.max_shadow_px)
    if config.edge_hole_prob > 0:
        with np.errstate(divide="ignore", invalid="ignore"):
            log_z = np.log(np.minimum(z, np.float32(1e6)))  # inf -> log(1e6): the sky is far, not undefined
        step = np.float32(np.log1p(config.edge_jump_rel))
        jump = np.zeros_like(valid)
        gx = log_z[:, 1:] - log_z[:, :-1]  # > 0: the right pixel is farther
        gy = log_z[1:] - log_z[:-1]
        # Mark only the nearer side of each jump: the foreground rim that stereo matching erodes.
        jump[:, :-1] |= gx > step
        jump[:, 1:] |= gx < -step
        jump[:-1] |= gy > step
        jump[1:] |= gy < -step
        rim = np.flatnonzero(jump & valid)
        valid.flat[rim[rng.random(rim.size) < config.edge_hole_prob]] = False
    if config.dropout_prob > 0:
        n_drop = rng.binomial(h * w, config.dropout_prob)
        valid.flat[rng.integers(0, h * w, n_drop)] = False
    if config.depth_noise:
        k = np.float32(d455_depth_sigma_m(1.0, focal_px=config.stereo_focal_px))  # sigma_Z = k z^2
        if unit_noise is not None and unit_noise.shape == (h, w):
            out = np.array(unit_noise, dtype=np.float32)
        else:
            out = rng.standard_normal((h, w), dtype=np.float32)
        with np.errstate(invalid="ignore", over="ignore"):  # no-return pixels (inf) are zeroed below
            out *= k
            out *= z
            out += 1.0
            out *= z  # z + k z^2 n
    else:
        out = z.copy()
    out[~valid] = 0.0
    np.maximum(out, 0.0, out=out)
    return out


class GaussianField:
    """Unit normal noise for (H, W) images: random windows of one (2H, 2W) field drawn once.

    Every pixel of a window is N(0, 1) and independent of the others; consecutive frames take
    windows at independent uniform offsets, so a pixel's noise differs from frame to frame (it
    repeats only when an offset repeats, 1 in H W). A window costs a copy instead of H W draws.
    """

    def __init__(self, height: int, width: int, rng: np.random.Generator) -> None:
        self._rng = rng
        self._field = rng.standard_normal((2 * height, 2 * width), dtype=np.float32)
        self.shape = (height, width)

    def window(self, shape: tuple[int, int] | None = None) -> np.ndarray:
        """An (h, w) window (default: the full image's shape; at most it) at a uniform random offset."""
        h, w = self.shape if shape is None else shape
        if h > self.shape[0] or w > self.shape[1]:
            raise CameraConfigError(f"noise window {h}x{w} larger than the image {self.shape[0]}x{self.shape[1]}")
        y = int(self._rng.integers(0, 2 * self.shape[0] - h + 1))
        x = int(self._rng.integers(0, 2 * self.shape[1] - w + 1))
        return self._field[y : y + h, x : x + w]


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


def _gl_context_class():
    """The GL context class MUJOCO_GL names *now* (egl unless set): ``mujoco.gl_context`` fixes its choice
    when mujoco is first imported, which another module may have done before this one set egl."""
    backend = os.environ.get("MUJOCO_GL", "egl").lower()
    if backend == "egl":
        from mujoco.egl import GLContext
    elif backend == "osmesa":
        from mujoco.osmesa import GLContext
    elif backend == "glfw":
        from mujoco.glfw import GLContext
    else:
        from mujoco.gl_context import GLContext
    if GLContext is None:
        raise CameraConfigError(f"no OpenGL backend for offscreen rendering (MUJOCO_GL={backend!r}; use egl or osmesa)")
    return GLContext


def _make_offscreen_context(model: mujoco.MjModel, width: int, height: int, msaa_samples: int):
    """An EGL/OSMesa GL context and an offscreen MjrContext with ``msaa_samples`` (model left unchanged)."""
    gl = _gl_context_class()(width, height)
    gl.make_current()
    saved = model.vis.quality.offsamples
    model.vis.quality.offsamples = msaa_samples
    try:
        context = mujoco.MjrContext(model, mujoco.mjtFontScale.mjFONTSCALE_50)
    finally:
        model.vis.quality.offsamples = saved
    mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN, context)
    context.readDepthMap = mujoco.mjtDepthMap.mjDEPTH_ZEROFAR  # read back reverse-Z: 1 at near, 0 at far
    return gl, context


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
        self._gl, self._context = _make_offscreen_context(model, config.width, config.height, config.msaa_samples)
        self._scene = mujoco.MjvScene(model, maxgeom=max(1000, 2 * model.ngeom))
        self._scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = int(config.shadows)
        self._scene.flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = int(config.reflections)
        self._mjv_camera = mujoco.MjvCamera()
        self._mjv_camera.type = mujoco.mjtCamera.mjCAMERA_FIXED
        self._mjv_camera.fixedcamid = cam_id
        self._rect = mujoco.MjrRect(0, 0, config.width, config.height)
        self._option = mujoco.MjvOption()
        self._option.geomgroup[ROBOT_MESH_GROUP] = 0
        self._option.geomgroup[ROBOT_PRIMITIVE_GROUP] = 0
        # Reused buffers: the GL read-back targets (rows bottom-up, as OpenGL stores them).
        self._rgb_gl = np.empty((config.height, config.width, 3), np.uint8)
        self._depth_gl = np.empty((config.height, config.width), np.float32)
        self._roi_gl: dict[tuple[int, int], tuple[np.ndarray, np.ndarray]] = {}
        self._rng = np.random.default_rng(seed)
        self._noise = GaussianField(config.height, config.width, self._rng)
        self._frame_id = 0
        self._next_capture_s: float | None = None
        self._pending: collections.deque[RgbdFrame] = collections.deque()

    def render_raw(self, data: mujoco.MjData, roi_px: tuple[int, int, int, int] | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Perfect rendered colour (H, W, 3) uint8 and planar depth (H, W) float32 [m, inf = no return].

        One scene update and one colour pass: the depth comes from the same pass's depth buffer,
        read back reverse-Z (1 at near, 0 at far) together with the colour in one ``mjr_readPixels``.
        Transparent geoms (the net's mesh, racket strings) do not write depth in a colour pass, so
        the depth sees through them, as a stereo pair mostly does through a net.

        roi_px: (x0, y0, x1, y1) full-frame pixel bounds (x1, y1 exclusive): render only that window, as
        (y1 - y0, x1 - x0) images, through the frustum that is exactly that sub-window of the full one.
        """
        self._gl.make_current()
        mujoco.mjv_updateScene(self.model, data, self._option, None, self._mjv_camera, mujoco.mjtCatBit.mjCAT_ALL, self._scene)
        if roi_px is None:
            rect, rgb_gl, depth_gl = self._rect, self._rgb_gl, self._depth_gl
        else:
            x0, y0, x1, y1 = self._check_roi(roi_px)
            self._sub_frustum(x0, y0, x1, y1)
            rect = mujoco.MjrRect(0, 0, x1 - x0, y1 - y0)
            rgb_gl, depth_gl = self._roi_buffers(y1 - y0, x1 - x0)
        mujoco.mjr_render(rect, self._scene, self._context)
        mujoco.mjr_readPixels(rgb_gl, depth_gl, rect, self._context)
        rgb = rgb_gl[::-1].copy()
        return rgb, self._linear_depth(depth_gl[::-1])

    def _check_roi(self, roi_px) -> tuple[int, int, int, int]:
        x0, y0, x1, y1 = (int(v) for v in roi_px)
        if not (0 <= x0 < x1 <= self.config.width and 0 <= y0 < y1 <= self.config.height):
            raise CameraConfigError(f"region {roi_px} not inside the {self.config.width}x{self.config.height} image")
        return x0, y0, x1, y1

    def _sub_frustum(self, x0: int, y0: int, x1: int, y1: int) -> None:
        """Narrow the scene's GL camera frustum (as mjv_updateScene left it for the full image) to the pixel window."""
        w, h = self.config.width, self.config.height
        for k in range(2):  # both eyes: mjr_render averages them when not in stereo
            cam = self._scene.camera[k]
            top, bottom = float(cam.frustum_top), float(cam.frustum_bottom)
            half_w = float(cam.frustum_width) or 0.5 * w / h * (top - bottom)  # mjr_render's own rule for width 0
            centre = float(cam.frustum_center)
            x_at = lambda u: centre + (2.0 * u / w - 1.0) * half_w  # noqa: E731 - near-plane x of pixel edge u
            y_at = lambda v: top - (v / h) * (top - bottom)  # noqa: E731 - near-plane y of pixel edge v (down)
            cam.frustum_center = 0.5 * (x_at(x0) + x_at(x1))
            cam.frustum_width = 0.5 * (x_at(x1) - x_at(x0))
            cam.frustum_top, cam.frustum_bottom = y_at(y0), y_at(y1)

    def _roi_buffers(self, h: int, w: int) -> tuple[np.ndarray, np.ndarray]:
        buffers = self._roi_gl.get((h, w))
        if buffers is None:
            if len(self._roi_gl) > 8:  # regions clipped at the border vary in size: keep a few
                self._roi_gl.clear()
            buffers = self._roi_gl[(h, w)] = (np.empty((h, w, 3), np.uint8), np.empty((h, w), np.float32))
        return buffers

    def _linear_depth(self, d_ndc: np.ndarray) -> np.ndarray:
        """Reverse-Z window depth (H, W) -> planar depth [m]; the cleared far plane (sky) -> inf."""
        extent = self.model.stat.extent
        near, far = np.float64(self.model.vis.map.znear * extent), np.float64(self.model.vis.map.zfar * extent)
        # Reverse-Z perspective: d = n (f - z) / (z (f - n))  <=>  z = d_coef / (d + c_coef).
        c_coef = near / (far - near)
        d_coef = far * near / (far - near)
        depth = (d_coef / (d_ndc.astype(np.float64) + c_coef)).astype(np.float32)
        depth[depth >= SKY_FRACTION_OF_ZFAR * far] = np.inf  # skybox (drawn at ~0.5-0.7 zfar) or cleared buffer: no return
        return depth

    def capture(self, data: mujoco.MjData, metadata: dict | None = None,
                roi_px: tuple[int, int, int, int] | None = None) -> RgbdFrame:  # fmt: skip
        """Render a frame now (capture time = ``data.time``), with the RGB and depth models applied.

        roi_px: (x0, y0, x1, y1) [px]: render only that region (class docstring of RgbdCameraConfig); the
        frame is still full-size, black with depth 0 outside it, and metadata["roi_px"] holds the bounds.
        """
        if roi_px is None:
            rgb, depth_true = self.render_raw(data)
            # The shadow is measured in this image's pixels, so it uses this image's focal length.
            depth = apply_depth_model(depth_true, self.config, self.intrinsics.fx, self._rng, self._noise.window())
            rgb = apply_rgb_model(rgb, self.config, self._rng)
        else:
            rgb, depth = self._capture_region(data, self._check_roi(roi_px))
        meta = {
            "source": "mujoco",
            "camera": self.camera_name,
            "T_world_camera": camera_pose_world(data, self.camera_id),
            "available_at_s": float(data.time) + self.config.latency_s,
        }
        if roi_px is not None:
            meta["roi_px"] = tuple(int(v) for v in roi_px)
        if metadata:
            meta.update(metadata)
        frame = RgbdFrame(
            t_s=float(data.time), rgb=rgb, depth_m=depth, intrinsics=self.intrinsics, frame_id=self._frame_id, metadata=meta
        )
        self._frame_id += 1
        return frame

    def _capture_region(self, data: mujoco.MjData, roi: tuple[int, int, int, int]) -> tuple[np.ndarray, np.ndarray]:
        """Full-size colour and depth with only ``roi`` rendered; the depth model sees the region plus a margin
        (1 px around for the edge test, max_shadow_px to the right for the stereo shadow), then is cut to it."""
        x0, y0, x1, y1 = roi
        cfg = self.config
        mx0, my0 = max(0, x0 - 1), max(0, y0 - 1)
        mx1, my1 = min(cfg.width, x1 + 1 + (cfg.max_shadow_px if cfg.stereo_shadow else 0)), min(cfg.height, y1 + 1)
        rgb_m, depth_true = self.render_raw(data, (mx0, my0, mx1, my1))
        noise = self._noise.window(depth_true.shape)
        depth_m = apply_depth_model(depth_true, cfg, self.intrinsics.fx, self._rng, noise)
        inner = (slice(y0 - my0, y1 - my0), slice(x0 - mx0, x1 - mx0))
        rgb = np.zeros((cfg.height, cfg.width, 3), np.uint8)
        depth = np.zeros((cfg.height, cfg.width), np.float32)
        rgb[y0:y1, x0:x1] = apply_rgb_model(rgb_m, cfg, self._rng)[inner]
        depth[y0:y1, x0:x1] = depth_m[inner]
        return rgb, depth

    def reseed(self, seed) -> None:
        """Restart the noise streams from ``seed`` (an int or a sequence of ints, as numpy's default_rng takes):
        a trial whose camera is reseeded from its own (seed, index) gets the same noise whatever ran before it."""
        self._rng = np.random.default_rng(seed)
        self._noise = GaussianField(self.config.height, self.config.width, self._rng)

    def reset(self) -> None:
        """Forget the capture schedule and frames in flight (a new episode starts at the next ``step``)."""
        self._next_capture_s = None
        self._pending.clear()

    def step(self, data: mujoco.MjData, metadata: dict | None = None) -> list[RgbdFrame]:
        """Capture if a frame is due at ``data.time``; return frames that became available."""
        t = float(data.time)
        if self._next_capture_s is not None and t + 1e-9 < self._next_capture_s - 1.0 / self.config.rate_hz:
            self.reset()  # time went backwards: the world was reset
        if self._next_capture_s is None:
            self._next_capture_s = t
        if t + 1e-9 >= self._next_capture_s:
            self._pending.append(self.capture(data, metadata))
            period = 1.0 / self.config.rate_hz
            self._next_capture_s += period * max(1, int(np.floor((t - self._next_capture_s) / period)) + 1)
        ready = []
        while self._pending and self._pending[0].metadata["available_at_s"] <= t + 1e-9:
            ready.append(self._pending.popleft())
        return ready

    def close(self) -> None:
        """Free the GL context (idempotent); call from the thread that made the camera."""
        if self._context is not None:
            self._gl.make_current()
            self._context.free()
            self._context = None
            self._gl.free()

    def __del__(self) -> None:
        try:
            self.close()
        except Exception:  # interpreter shutdown: the GL library may already be gone
            pass
