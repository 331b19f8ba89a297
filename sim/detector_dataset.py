"""Domain-randomised rendered frames of a tennis ball, for training and benchmarking the detector.

A small self-contained MjSpec scene (court plane, lines, net, backdrops, clutter boxes, the ball,
distractor balls of other colours, an occluder and a mocap camera rig carrying ``head_rgbd``) is
re-coloured, re-lit and re-arranged for every sample, then rendered through ``HeadRgbdCamera``'s
colour and D455 depth models. Randomised: court/backdrop/clutter colours and textures, lighting,
camera pose, ball range 1-20 m and image position, ball colour within tennis yellow-green,
ball motion blur, partial occlusion, 0-3 distractor balls (red, white, orange, pink, blue...),
empty frames, exposure and sensor noise. Labels are the analytic image boxes of the spheres.
"""
from __future__ import annotations

import colorsys
import dataclasses
import logging
import os
from collections.abc import Iterator
from dataclasses import dataclass

os.environ.setdefault("MUJOCO_GL", "egl")

import cv2  # noqa: E402
import mujoco  # noqa: E402
import numpy as np  # noqa: E402

from pipeline.frames import matrix_to_quat_wxyz, rot_z  # noqa: E402
from pipeline.perception.geometry import CameraIntrinsics  # noqa: E402
from sim.rgbd_camera import (  # noqa: E402
    R_MJCAM_OPTICAL,
    HeadRgbdCamera,
    RgbdCameraConfig,
    apply_depth_model,
    apply_rgb_model,
    linear_blur_kernel,
)

log = logging.getLogger(__name__)

BALL_RADIUS_M = 0.0335
DISTRACTOR_COLOURS = {
    "red": (0.85, 0.08, 0.08),
    "white": (0.95, 0.95, 0.93),
    "orange": (1.0, 0.45, 0.05),
    "pink": (1.0, 0.4, 0.7),
    "blue": (0.1, 0.3, 0.9),
    "dark": (0.1, 0.1, 0.1),
    "purple": (0.5, 0.15, 0.7),
}
N_DISTRACTORS = 3
N_CLUTTER = 8
TEXTURES = ("checker", "gradient", "flat")


@dataclass(frozen=True, kw_only=True)
class DatasetConfig:
    """Randomisation ranges. Distances [m], angles [rad], pixels [px], probabilities [-].

    range_m: ball distance from the camera; p_empty: frames without the tennis ball;
    p_distractor: chance of each of the distractor balls being in view;
    p_occlusion: chance of a pole partly hiding the ball; p_motion_blur: chance the ball moves
    during the exposure, with blur length f * speed * |sin(angle to the optical axis)| * exposure / Z
    for a speed in ball_speed_mps and an exposure in exposure_s; max_blur_px caps it;
    camera: render settings (resolution sets the label pixel scale; fovy_deg the field of view).
    """

    camera: RgbdCameraConfig = RgbdCameraConfig()
    fovy_deg: float = float(np.rad2deg(CameraIntrinsics.d455(424, 240).vfov_rad))  # the D455 (86 deg HFOV)
    range_m: tuple[float, float] = (1.0, 20.0)
    p_empty: float = 0.12
    p_distractor: float = 0.35
    p_occlusion: float = 0.15
    p_motion_blur: float = 0.4
    ball_speed_mps: tuple[float, float] = (5.0, 35.0)
    exposure_s: tuple[float, float] = (0.001, 0.005)
    max_blur_px: float = 16.0
    max_exposure_change: float = 0.45
    max_rgb_noise: float = 6.0
    image_margin_px: float = 3.0


@dataclass(frozen=True, kw_only=True)
class BallLabel:
    """A rendered sphere: world/camera position [m], image box [x1, y1, x2, y2] [px], range [m]."""

    p_world: np.ndarray
    p_camera: np.ndarray
    box: np.ndarray
    range_m: float
    center_occluded: bool
    blur_px: float
    colour: str


@dataclass(frozen=True, kw_only=True)
class DatasetSample:
    """One rendered frame with its labels; ``ball`` is None in an empty frame."""

    rgb: np.ndarray
    depth_m: np.ndarray | None
    intrinsics: CameraIntrinsics
    T_world_camera: np.ndarray
    ball: BallLabel | None
    distractors: tuple[BallLabel, ...]


def build_scene(fovy_deg: float, width: int, height: int) -> mujoco.MjModel:
    """Compile the randomisation scene (geom groups 0/1 only, so the head-camera contract holds)."""
    spec = mujoco.MjSpec()
    spec.visual.global_.offwidth = max(width, 640)
    spec.visual.global_.offheight = max(height, 480)
    spec.stat.extent = 40.0
    spec.add_texture(name="sky", type=mujoco.mjtTexture.mjTEXTURE_SKYBOX, builtin=mujoco.mjtBuiltin.mjBUILTIN_GRADIENT,
                     rgb1=[0.6, 0.75, 0.95], rgb2=[0.95, 0.95, 1.0], width=64, height=64)
    for name in TEXTURES:
        builtin = {"checker": mujoco.mjtBuiltin.mjBUILTIN_CHECKER, "gradient": mujoco.mjtBuiltin.mjBUILTIN_GRADIENT,
                   "flat": mujoco.mjtBuiltin.mjBUILTIN_FLAT}[name]
        spec.add_texture(name=f"tex_{name}", type=mujoco.mjtTexture.mjTEXTURE_2D, builtin=builtin,
                         rgb1=[1.0, 1.0, 1.0], rgb2=[0.7, 0.7, 0.7], width=128, height=128,
                         mark=mujoco.mjtMark.mjMARK_RANDOM, random=0.05, markrgb=[0.5, 0.5, 0.5])
    for name in TEXTURES:
        for i in range(3):
            mat = spec.add_material(name=f"mat_{name}_{i}", texrepeat=[4.0 * (i + 1), 4.0 * (i + 1)], texuniform=True)
            mat.textures[mujoco.mjtTextureRole.mjTEXROLE_RGB] = f"tex_{name}"
    world = spec.worldbody
    world.add_light(name="sun", pos=[5, 0, 20], dir=[0, 0, -1], type=mujoco.mjtLightType.mjLIGHT_DIRECTIONAL, diffuse=[0.7] * 3, castshadow=0)
    world.add_light(name="fill", pos=[0, 5, 10], dir=[0.3, -0.5, -1], type=mujoco.mjtLightType.mjLIGHT_DIRECTIONAL, diffuse=[0.3] * 3, castshadow=0)
    world.add_geom(name="court", type=mujoco.mjtGeom.mjGEOM_PLANE, size=[40, 40, 0.1], material="mat_checker_0")
    lines = [(0, 0, 0.05, 5.5), (23.77, 0, 0.05, 5.5), (11.885, 4.115, 11.885, 0.03), (11.885, -4.115, 11.885, 0.03),
             (5.485, 0, 0.03, 4.115), (18.285, 0, 0.03, 4.115), (11.885, 0, 6.4, 0.03)]
    for i, (x, y, hx, hy) in enumerate(lines):
        world.add_geom(name=f"line{i}", type=mujoco.mjtGeom.mjGEOM_BOX, pos=[x, y, 0.001], size=[hx, hy, 0.001],
                       rgba=[0.95, 0.95, 0.95, 1])
    world.add_geom(name="net", type=mujoco.mjtGeom.mjGEOM_BOX, pos=[11.885, 0, 0.5], size=[0.01, 6.4, 0.5],
                   rgba=[0.1, 0.1, 0.1, 0.45])
    for i, (x, y, hx, hy) in enumerate([(36, 0, 0.2, 20), (-12, 0, 0.2, 20), (12, 18, 30, 0.2), (12, -18, 30, 0.2)]):
        world.add_geom(name=f"backdrop{i}", type=mujoco.mjtGeom.mjGEOM_BOX, pos=[x, y, 3], size=[hx, hy, 3],
                       material=f"mat_{TEXTURES[i % 3]}_{i % 3}")
    for i in range(N_CLUTTER):
        b = world.add_body(name=f"clutter{i}", mocap=True, pos=[0, 0, -50])
        b.add_geom(name=f"clutter{i}", type=mujoco.mjtGeom.mjGEOM_BOX, size=[0.3, 0.3, 0.5],
                   material=f"mat_{TEXTURES[i % 3]}_{i % 3}", contype=0, conaffinity=0)
    for name in ["ball"] + [f"distractor{i}" for i in range(N_DISTRACTORS)]:
        b = world.add_body(name=name, mocap=True, pos=[0, 0, -50])
        b.add_geom(name=name, type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[BALL_RADIUS_M, 0, 0], rgba=[0.8, 1, 0.1, 1],
                   contype=0, conaffinity=0)
    b = world.add_body(name="occluder", mocap=True, pos=[0, 0, -50])
    b.add_geom(name="occluder", type=mujoco.mjtGeom.mjGEOM_BOX, size=[0.01, 0.01, 0.5], rgba=[0.4, 0.4, 0.4, 1],
               contype=0, conaffinity=0)
    rig = world.add_body(name="camera_rig", mocap=True, pos=[0, 0, 1.3])
    rig.add_camera(name="head_rgbd", fovy=fovy_deg)
    return spec.compile()


def camera_rotation(yaw_rad: float, pitch_down_rad: float, roll_rad: float) -> np.ndarray:
    """R_world_optical (3, 3) of a camera looking along yaw, tipped down by pitch, rolled about its axis."""
    cy, sy, cp, sp = np.cos(yaw_rad), np.sin(yaw_rad), np.cos(pitch_down_rad), np.sin(pitch_down_rad)
    z = np.array([cp * cy, cp * sy, -sp])
    x = np.array([sy, -cy, 0.0])
    y = np.cross(z, x)
    c, s = np.cos(roll_rad), np.sin(roll_rad)
    x, y = c * x + s * y, -s * x + c * y
    return np.stack([x, y, z], axis=1)


class DetectorDatasetRenderer:
    """Renders randomised ``DatasetSample``s; deterministic for a given seed."""

    def __init__(self, config: DatasetConfig = DatasetConfig(), seed: int = 0) -> None:
        self.config = config
        self.rng = np.random.default_rng(seed)
        self.model = build_scene(config.fovy_deg, config.camera.width, config.camera.height)
        self.data = mujoco.MjData(self.model)
        self.camera = HeadRgbdCamera(self.model, "head_rgbd", config.camera, seed=seed)
        self.intr = self.camera.intrinsics
        m = self.model
        self._mocap = {m.body(i).name: int(m.body_mocapid[i]) for i in range(m.nbody) if m.body_mocapid[i] >= 0}
        self._geom = {m.geom(i).name: i for i in range(m.ngeom)}

    def close(self) -> None:
        self.camera.close()

    def _place(self, name: str, p: np.ndarray, quat: np.ndarray | None = None) -> None:
        self.data.mocap_pos[self._mocap[name]] = p
        if quat is not None:
            self.data.mocap_quat[self._mocap[name]] = quat

    def _resize_box(self, name: str, half_size_m: np.ndarray) -> None:
        """Give box geom ``name`` new half-extents (3,) [m], with the bounding sphere and box that ``mj_ray`` culls by.

        ``mj_ray`` skips a geom whose ``geom_rbound`` / ``geom_aabb`` the ray misses; left at the compiled
        size, a box grown to 1.5 m hid the ball from the camera while the ray test called it visible.
        """
        gid = self._geom[name]
        self.model.geom_size[gid] = half_size_m
        self.model.geom_rbound[gid] = float(np.linalg.norm(half_size_m))
        self.model.geom_aabb[gid, 3:] = half_size_m

    def _random_colours(self) -> None:
        m, rng = self.model, self.rng
        court = colorsys.hsv_to_rgb(rng.choice([0.55, 0.6, 0.33, 0.05, 0.0, 0.75]) + rng.normal(0, 0.03),
                                    rng.uniform(0.2, 0.8), rng.uniform(0.3, 0.9))
        g = self._geom["court"]
        m.geom_rgba[g] = [*court, 1.0]
        m.geom_matid[g] = rng.integers(0, m.nmat)
        for name, gid in self._geom.items():
            if name.startswith(("backdrop", "clutter")):
                m.geom_rgba[gid] = [*rng.uniform(0.05, 1.0, 3), 1.0]
                m.geom_matid[gid] = rng.integers(0, m.nmat)
        for i in range(m.nlight):
            m.light_diffuse[i] = rng.uniform(0.15, 0.9) * rng.uniform(0.85, 1.0, 3)
            d = np.array([rng.normal(0, 0.6), rng.normal(0, 0.6), -1.0])
            m.light_dir[i] = d / np.linalg.norm(d)
        m.vis.headlight.ambient = [rng.uniform(0.1, 0.5)] * 3
        m.vis.headlight.diffuse = [rng.uniform(0.0, 0.4)] * 3

    def _ray_point(self, T: np.ndarray, uv: np.ndarray, dist_m: float) -> np.ndarray:
        ray = np.array([(uv[0] - self.intr.cx) / self.intr.fx, (uv[1] - self.intr.cy) / self.intr.fy, 1.0])
        return T[:3, :3] @ (dist_m * ray / np.linalg.norm(ray)) + T[:3, 3]

    def _random_visible_point(self, T: np.ndarray, dist_range: tuple[float, float]) -> np.ndarray:
        c = self.config
        for _ in range(50):
            uv = self.rng.uniform([c.image_margin_px] * 2, [self.intr.width - c.image_margin_px,
                                                            self.intr.height - c.image_margin_px])
            p = self._ray_point(T, uv, self.rng.uniform(*dist_range))
            if BALL_RADIUS_M < p[2] < 8.0:
                return p
        return self._ray_point(T, np.array([self.intr.cx, self.intr.cy]), 3.0)

    def _label(self, name: str, p_world: np.ndarray, T: np.ndarray, blur_px: float, colour: str) -> BallLabel | None:
        p_cam = T[:3, :3].T @ (p_world - T[:3, 3])
        if p_cam[2] <= 0.1:
            return None
        u, v = self.intr.fx * p_cam[0] / p_cam[2] + self.intr.cx, self.intr.fy * p_cam[1] / p_cam[2] + self.intr.cy
        r_px = self.intr.fx * BALL_RADIUS_M / p_cam[2]
        if not (-r_px < u < self.intr.width + r_px and -r_px < v < self.intr.height + r_px):
            return None
        d = T[:3, 3] - p_world
        dist = float(np.linalg.norm(d))
        geomid = np.array([-1], dtype=np.int32)
        start = p_world + d / dist * (BALL_RADIUS_M * 1.01)
        hit = mujoco.mj_ray(self.model, self.data, start, d / dist, None, 1, -1, geomid)
        occluded = bool(0 <= hit < dist - 0.05 and geomid[0] != self._geom[name])
        return BallLabel(p_world=p_world, p_camera=p_cam, box=np.array([u - r_px, v - r_px, u + r_px, v + r_px]),
                         range_m=dist, center_occluded=occluded, blur_px=blur_px, colour=colour)

    def sample(self, with_depth: bool = True) -> DatasetSample:
        """Render one randomised frame; ``with_depth=False`` skips the D455 depth model (training crops use
        colour only) and leaves ``depth_m`` None. The random stream differs between the two settings."""
        c, rng = self.config, self.rng
        self._random_colours()
        p_cam_world = np.array([rng.uniform(-3, 4), rng.uniform(-5, 5), rng.uniform(1.05, 1.6)])
        R = camera_rotation(rng.uniform(-0.6, 0.6), rng.uniform(-0.15, 0.35), rng.normal(0, 0.04))
        T = np.eye(4)
        T[:3, :3], T[:3, 3] = R, p_cam_world
        self._place("camera_rig", p_cam_world, matrix_to_quat_wxyz(R @ R_MJCAM_OPTICAL))
        for i in range(N_CLUTTER):
            # Props somewhere in view (some floating: appearance variety matters more than realism here).
            p = self._random_visible_point(T, (4.0, 30.0)) if rng.random() < 0.6 else np.array([0, 0, -50.0])
            self._resize_box(f"clutter{i}", rng.uniform([0.05, 0.05, 0.1], [1.5, 1.5, 1.5]))
            self._place(f"clutter{i}", p, matrix_to_quat_wxyz(rot_z(rng.uniform(0, np.pi))))
        has_ball = rng.random() >= c.p_empty
        p_ball = self._random_visible_point(T, c.range_m) if has_ball else np.array([0, 0, -50.0])
        self._place("ball", p_ball)
        h, s, v = rng.uniform(0.17, 0.21), rng.uniform(0.65, 1.0), rng.uniform(0.75, 1.0)
        self.model.geom_rgba[self._geom["ball"]] = [*colorsys.hsv_to_rgb(h, s, v), 1.0]
        distractor_colours = []
        for i in range(N_DISTRACTORS):
            name = f"distractor{i}"
            if rng.random() < c.p_distractor:
                colour = str(rng.choice(list(DISTRACTOR_COLOURS)))
                self.model.geom_rgba[self._geom[name]] = [*DISTRACTOR_COLOURS[colour], 1.0]
                self._place(name, self._random_visible_point(T, c.range_m))
            else:
                colour = ""
                self._place(name, np.array([0, 0, -50.0]))
            distractor_colours.append(colour)
        if has_ball and rng.random() < c.p_occlusion:
            # A vertical pole between camera and ball, shifted sideways so it covers part of the disc.
            t = rng.uniform(0.3, 0.8)
            along = p_ball - p_cam_world
            side = np.cross(along, [0, 0, 1.0])
            side /= np.linalg.norm(side)
            half_w = rng.uniform(0.2, 1.0) * BALL_RADIUS_M * t
            shift = half_w + rng.uniform(-0.7, 0.7) * BALL_RADIUS_M * t
            self._resize_box("occluder", np.array([half_w, half_w, 1.0]))
            self._place("occluder", p_cam_world + t * along + rng.choice([-1, 1]) * shift * side)
        else:
            self._place("occluder", np.array([0, 0, -50.0]))
        mujoco.mj_forward(self.model, self.data)
        rgb, depth_true = self.camera.render_raw(self.data)
        ball = self._label("ball", p_ball, T, 0.0, "tennis") if has_ball else None
        blur = 0.0
        if ball is not None and rng.random() < c.p_motion_blur:
            lateral = abs(np.sin(rng.uniform(0, np.pi)))  # part of the velocity across the line of sight
            blur = self.intr.fx * rng.uniform(*c.ball_speed_mps) * lateral * rng.uniform(*c.exposure_s) / ball.p_camera[2]
            blur = float(min(blur, c.max_blur_px))
            ball = dataclasses.replace(ball, blur_px=blur)
        if ball is not None and blur >= 1.0:
            rgb = _blur_ball(rgb, ball.box, blur, rng.uniform(0, np.pi))
        cam_cfg = dataclasses.replace(
            c.camera,
            exposure_gain=float(np.exp(rng.uniform(-c.max_exposure_change, c.max_exposure_change))),
            rgb_noise_sigma=float(rng.uniform(0, c.max_rgb_noise)),
        )
        rgb = apply_rgb_model(rgb, cam_cfg, rng)
        depth = apply_depth_model(depth_true, cam_cfg, self.intr.fx, rng) if with_depth else None
        distractors = []
        for i, colour in enumerate(distractor_colours):
            if colour:
                lab = self._label(f"distractor{i}", self.data.mocap_pos[self._mocap[f"distractor{i}"]].copy(), T, 0.0, colour)
                if lab is not None:
                    distractors.append(lab)
        return DatasetSample(rgb=rgb, depth_m=depth, intrinsics=self.intr, T_world_camera=T, ball=ball,
                             distractors=tuple(distractors))

    def samples(self, n: int, with_depth: bool = True) -> Iterator[DatasetSample]:
        for _ in range(n):
            yield self.sample(with_depth)


def _blur_ball(rgb: np.ndarray, box: np.ndarray, length_px: float, angle_rad: float) -> np.ndarray:
    """Smear the ball along its image motion: blur a patch and blend it in with a soft swept mask."""
    h, w = rgb.shape[:2]
    cu, cv = (box[0] + box[2]) / 2, (box[1] + box[3]) / 2
    r = (box[2] - box[0]) / 2
    half = int(np.ceil(r + length_px / 2 + 3))
    x0, y0 = max(int(cu) - half, 0), max(int(cv) - half, 0)
    x1, y1 = min(int(cu) + half + 1, w), min(int(cv) + half + 1, h)
    if x1 <= x0 or y1 <= y0:
        return rgb
    k = linear_blur_kernel(length_px, angle_rad)
    patch = rgb[y0:y1, x0:x1]
    blurred = cv2.filter2D(patch, -1, k, borderType=cv2.BORDER_REFLECT)
    yy, xx = np.mgrid[y0:y1, x0:x1] + 0.5
    disc = (((xx - cu) ** 2 + (yy - cv) ** 2) <= (r + 1.0) ** 2).astype(np.float32)
    mask = np.clip(cv2.filter2D(disc, -1, k, borderType=cv2.BORDER_CONSTANT) * 3.0, 0, 1)[..., None]
    out = rgb.copy()
    out[y0:y1, x0:x1] = (mask * blurred + (1 - mask) * patch).astype(np.uint8)
    return out


@dataclass(frozen=True, kw_only=True)
class TrainingCrop:
    """A native-resolution crop with the tennis-ball boxes inside it (crop pixels)."""

    image: np.ndarray  # (S, S, 3) uint8
    boxes: tuple[np.ndarray, ...]
    ignore: tuple[np.ndarray, ...]


def hard_negative_centre(rgb: np.ndarray, crop_size: int, rng: np.random.Generator, candidates: int = 12) -> tuple[float, float]:
    """Of ``candidates`` random crop centres, the one whose crop looks most like clutter a ball could hide in:
    most pixels of tennis-like hue (yellow-green, saturated) plus the strongest texture (gradient energy)."""
    h, w = rgb.shape[:2]
    small = cv2.resize(rgb, (w // 4, h // 4), interpolation=cv2.INTER_AREA)
    hsv = cv2.cvtColor(small, cv2.COLOR_RGB2HSV_FULL).astype(np.float32)
    hue_deg = hsv[..., 0] * 360.0 / 256.0
    ballish = ((hue_deg >= 40) & (hue_deg <= 110) & (hsv[..., 1] >= 64) & (hsv[..., 2] >= 50)).astype(np.float32)
    grey = cv2.cvtColor(small, cv2.COLOR_RGB2GRAY).astype(np.float32)
    texture = np.abs(cv2.Laplacian(grey, cv2.CV_32F)) / 255.0
    score_map = ballish + texture
    best, best_score = (w / 2, h / 2), -1.0
    q = max(crop_size // 8, 1)  # half crop in the quarter-resolution map
    for _ in range(candidates):
        cu, cv = rng.uniform(0, w), rng.uniform(0, h)
        x, y = int(cu / 4), int(cv / 4)
        score = float(score_map[max(y - q, 0) : y + q, max(x - q, 0) : x + q].mean())
        if score > best_score:
            best, best_score = (cu, cv), score
    return best


def training_crops(sample: DatasetSample, crop_size: int, rng: np.random.Generator,
                   hard_negatives: bool = True) -> list[TrainingCrop]:  # fmt: skip
    """Crops for training: one around the ball (random placement), one anywhere, one on a distractor,
    and (``hard_negatives``) one on the most ball-coloured / textured patch of the frame."""
    h, w = sample.rgb.shape[:2]
    centres = []
    margin = 6
    if sample.ball is not None:
        cu, cv = (sample.ball.box[0] + sample.ball.box[2]) / 2, (sample.ball.box[1] + sample.ball.box[3]) / 2
        centres.append((cu + rng.uniform(-1, 1) * (crop_size / 2 - margin), cv + rng.uniform(-1, 1) * (crop_size / 2 - margin)))
    centres.append((rng.uniform(0, w), rng.uniform(0, h)))
    if hard_negatives:
        centres.append(hard_negative_centre(sample.rgb, crop_size, rng))
    if sample.distractors:
        d = sample.distractors[rng.integers(len(sample.distractors))]
        centres.append(((d.box[0] + d.box[2]) / 2 + rng.uniform(-20, 20), (d.box[1] + d.box[3]) / 2 + rng.uniform(-20, 20)))
    crops = []
    for cu, cv in centres:
        x0 = int(np.clip(np.floor(cu - crop_size / 2), 0, w - crop_size))
        y0 = int(np.clip(np.floor(cv - crop_size / 2), 0, h - crop_size))
        img = sample.rgb[y0 : y0 + crop_size, x0 : x0 + crop_size].copy()
        boxes, ignore = [], []
        if sample.ball is not None:
            b = sample.ball.box - np.array([x0, y0, x0, y0])
            bc = ((b[0] + b[2]) / 2, (b[1] + b[3]) / 2)
            if 0 <= bc[0] < crop_size and 0 <= bc[1] < crop_size:
                (ignore if sample.ball.center_occluded else boxes).append(b)
        crops.append(TrainingCrop(image=img, boxes=tuple(boxes), ignore=tuple(ignore)))
    return crops
