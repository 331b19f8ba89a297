"""The console's 3D scene: robot, court and net through mjviser, plus the pipeline's beliefs drawn as overlays.

Overlays (all in the world frame): measured and gated ball points, the EKF estimate with
1/2/3-sigma covariance ellipsoids, the predicted trajectory with its bounce and landing, the
hit plane at z0, the planned base pose as a ghost footprint with a heading arrow (the fallback
plan in a dashed orange style), head and wrist targets as frames, and the head camera's
frustum showing its live image with the detection box and the track centre.

`ConsoleScene.update(snapshot)` is called from the console's scene thread only; it batches
every handle write in one `server.atomic()` so a client never sees half an update.
"""
from __future__ import annotations

import logging
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from cyboracket_console.runtime.snapshot import BallView, CameraView, PlanView, PredictionView, Snapshot, TargetsView
from cyboracket_console.viser_app.outcomes import LABEL_LIFT_M, OutcomeTracker
from pipeline.frames import matrix_to_quat_wxyz, rot_z

BASE_JOINT = "floating_base_joint"  # sim.world.BASE_JOINT
BALL_JOINT = "ball_free"  # sim.ball.BALL_JOINT
BALL_PARK_POSITION_M = (-2.0, 6.0, 0.0335)  # sim.world.BALL_PARK_POSITION_M

log = logging.getLogger(__name__)

HIDDEN_POSITION = (0.0, 0.0, -100.0)  # where unused markers wait (below the floor, out of view)
SIGMA_LEVELS = (1, 2, 3)
_IDENTITY_WXYZ = (1.0, 0.0, 0.0, 0.0)
# Where-the-ball-ended marker [RGB]: green return, amber hit without a return, red miss.
OUTCOME_MARKER_COLOURS = {"return": (60, 220, 90), "hit": (250, 200, 40), "into_net": (250, 200, 40),
                          "out": (250, 200, 40), "miss": (240, 60, 50)}  # fmt: skip


class SceneError(ValueError):
    """A snapshot field has the wrong shape or is not finite where the scene needs it."""


@dataclass(frozen=True, kw_only=True)
class SceneStyle:
    """Colours [RGB 0-255] and sizes [m] of the overlays.

    hit_plane_x_m / hit_plane_y_m: extent of the drawn hit plane in the robot's half [m]
    hit_plane_opacity: fill opacity of the hit plane [0, 1] (its outline is drawn opaque)
    ellipsoid_scale: display magnification of the sigma ellipsoids [-] (>= 1; 4-7 cm sigmas are sub-pixel
        at range); shown beside the ellipsoid toggles so nobody reads a drawn radius as a sigma
    trajectory_px / footprint_px: on-screen widths of the predicted trajectory and the planned footprint [px]
    measured_point_m: drawn size of a measured ball point [m]
    footprint_m: (length, width) of the base ghost footprint [m]
    feet_planted / feet_planned: the simulated gait's stance soles (solid) and next footholds (dashed)
    camera_fov_rad / camera_aspect: head-camera frustum (vertical FOV [rad], width / height)
    frustum_scale_m: drawn frustum depth [m]; max_ball_points: measured points kept on screen
    """

    measured: tuple[int, int, int] = (20, 230, 60)
    rejected: tuple[int, int, int] = (240, 30, 30)
    estimate: tuple[int, int, int] = (255, 220, 0)
    ellipsoid: tuple[int, int, int] = (255, 150, 0)
    trajectory: tuple[int, int, int] = (255, 80, 0)
    truth: tuple[int, int, int] = (250, 250, 250)
    landing: tuple[int, int, int] = (230, 30, 200)
    hit_plane: tuple[int, int, int] = (150, 70, 255)  # violet: reads on the light-blue court and the green surround
    plan: tuple[int, int, int] = (0, 210, 255)
    feet_planted: tuple[int, int, int] = (25, 25, 35)  # near-black soles: read on the light-blue court and its lines
    feet_planned: tuple[int, int, int] = (70, 70, 90)
    fallback: tuple[int, int, int] = (255, 140, 0)
    hit_plane_opacity: float = 0.22
    ellipsoid_scale: float = 3.0
    trajectory_px: float = 5.0
    footprint_px: float = 4.0
    measured_point_m: float = 0.05
    hit_plane_x_m: tuple[float, float] = (-3.0, 9.0)
    hit_plane_y_m: tuple[float, float] = (-5.5, 5.5)
    footprint_m: tuple[float, float] = (0.35, 0.45)
    camera_fov_rad: float = math.radians(57.0)
    camera_aspect: float = 848.0 / 480.0
    frustum_scale_m: float = 0.35
    max_ball_points: int = 120


def covariance_ellipsoid(P_pos: np.ndarray, n_sigma: float) -> tuple[np.ndarray, np.ndarray]:
    """Semi-axes and orientation of the n-sigma ellipsoid of a 3D position covariance.

    P_pos: symmetric positive semi-definite (3, 3) [m^2]. Returns (radii (3,) [m], R (3, 3)),
    where column i of R is the unit axis of radius i and det(R) = +1 (a proper rotation, so
    it converts to a quaternion). The ellipsoid is {p : (p - mu)^T P^-1 (p - mu) = n_sigma^2}.
    """
    P = np.asarray(P_pos, dtype=float)
    if P.shape != (3, 3) or not np.all(np.isfinite(P)):
        raise SceneError(f"position covariance must be a finite (3, 3) array, got shape {P.shape}")
    eigvals, eigvecs = np.linalg.eigh(0.5 * (P + P.T))  # ascending, orthonormal columns
    if eigvals[0] < -1e-12 * max(1.0, abs(eigvals[-1])):
        raise SceneError(f"position covariance is not positive semi-definite (eigenvalues {eigvals})")
    radii = n_sigma * np.sqrt(np.clip(eigvals, 0.0, None))
    R = eigvecs.copy()
    if np.linalg.det(R) < 0.0:
        R[:, 2] = -R[:, 2]
    return radii, R


def _wxyz(R: np.ndarray) -> np.ndarray:
    return np.asarray(matrix_to_quat_wxyz(np.asarray(R, dtype=float)), dtype=float)


def _finite(a: Any) -> bool:
    return a is not None and bool(np.all(np.isfinite(np.asarray(a, dtype=float))))


def _polyline_segments(points: np.ndarray) -> np.ndarray:
    """(N, 3) polyline -> (N - 1, 2, 3) segments for add_line_segments; a degenerate one when N < 2."""
    pts = np.asarray(points, dtype=np.float32).reshape(-1, 3)
    if len(pts) < 2:
        return np.full((1, 2, 3), HIDDEN_POSITION, dtype=np.float32)
    return np.stack([pts[:-1], pts[1:]], axis=1)


def _set_segments(handle, segments: np.ndarray, rgb: tuple[int, int, int]) -> None:
    """Replace a line-segment handle's (N, 2, 3) points with one colour per vertex (viser wants matching shapes)."""
    segments = np.asarray(segments, dtype=np.float32)
    handle.points = segments
    handle.colors = np.broadcast_to(np.asarray(rgb, dtype=np.uint8), segments.shape).copy()


def _set_points(handle, points: np.ndarray, rgb: tuple[int, int, int]) -> None:
    """Replace a point cloud's (N, 3) points (one hidden point when empty) with per-point colours."""
    pts = np.asarray(points, dtype=np.float32).reshape(-1, 3)
    if len(pts) == 0:
        pts = np.zeros((1, 3), np.float32) + HIDDEN_POSITION
    handle.points = pts
    handle.colors = np.broadcast_to(np.asarray(rgb, dtype=np.uint8), pts.shape).copy()


def _dashed_rectangle(centre: np.ndarray, yaw_rad: float, length_m: float, width_m: float, dashes: int) -> np.ndarray:
    """Outline of a yawed rectangle on the ground as segments; dashes > 1 leaves gaps (fallback style)."""
    hx, hy = length_m / 2.0, width_m / 2.0
    corners = np.array([[hx, hy, 0.0], [-hx, hy, 0.0], [-hx, -hy, 0.0], [hx, -hy, 0.0]])
    R = rot_z(yaw_rad)
    corners = corners @ R.T + centre
    segments = []
    for i in range(4):
        a, b = corners[i], corners[(i + 1) % 4]
        if dashes <= 1:
            segments.append((a, b))
            continue
        ts = np.linspace(0.0, 1.0, 2 * dashes + 1)
        for k in range(0, 2 * dashes, 2):
            segments.append((a + (b - a) * ts[k], a + (b - a) * ts[k + 1]))
    return np.asarray(segments, dtype=np.float32)


# The G1's sole about its ankle-roll origin (sim.feasibility.FootGeometry, from Unitree's contact spheres):
# heel 0.05 m behind, toe 0.12 m ahead, 0.05-0.06 m wide.
SOLE_HEEL_M, SOLE_TOE_M, SOLE_HALF_WIDTH_M = 0.05, 0.12, 0.03
SOLE_LIFT_M = 0.005  # drawn just above the floor so the court does not hide it


def _sole_outline(p_ankle_world: np.ndarray, yaw_rad: float, dashes: int) -> np.ndarray:
    """Segments (N, 2, 3) of a sole outline on the ground under an ankle at p_ankle_world, heading yaw_rad."""
    length = SOLE_HEEL_M + SOLE_TOE_M
    centre_local = np.array([(SOLE_TOE_M - SOLE_HEEL_M) / 2.0, 0.0, 0.0])
    centre = np.array([p_ankle_world[0], p_ankle_world[1], SOLE_LIFT_M]) + rot_z(yaw_rad) @ centre_local
    return _dashed_rectangle(centre, yaw_rad, length, 2.0 * SOLE_HALF_WIDTH_M, dashes)


def draw_camera_overlay(camera: CameraView) -> np.ndarray | None:
    """The camera image (H, W, 3) uint8 with the detection box (green) and track centre (magenta) drawn in."""
    if camera.rgb is None:
        return None
    import cv2  # drawing only; kept out of module import so `--help` and tests without images stay light

    img = np.ascontiguousarray(np.asarray(camera.rgb, dtype=np.uint8)[..., :3]).copy()
    if camera.box is not None and _finite(camera.box):
        x1, y1, x2, y2 = (int(round(v)) for v in camera.box)
        cv2.rectangle(img, (x1, y1), (x2, y2), (40, 255, 80), 2)
        if camera.confidence is not None:
            cv2.putText(img, f"{camera.confidence:.2f}", (x1, max(y1 - 4, 10)), cv2.FONT_HERSHEY_SIMPLEX, 0.4,
                        (40, 255, 80), 1, cv2.LINE_AA)  # fmt: skip
    if camera.track_centre is not None and _finite(camera.track_centre):
        u, v = (int(round(c)) for c in camera.track_centre)
        cv2.drawMarker(img, (u, v), (255, 0, 255), cv2.MARKER_CROSS, 12, 2)
    return img


class RobotLayer:
    """The MuJoCo scene (robot with racket, court lines, net, ball) drawn by mjviser from measured state."""

    def __init__(self, server, mj_model) -> None:
        import mujoco
        from mjviser import ViserMujocoScene

        self._mujoco = mujoco
        self.model = mj_model
        self.data = mujoco.MjData(mj_model)
        self.viser_scene = ViserMujocoScene(server, mj_model, num_envs=1)
        # Our overlays live in the world frame: never shift the MuJoCo geometry to follow a body.
        self.viser_scene.camera_tracking_enabled = False
        hinge = [j for j in range(mj_model.njnt) if mj_model.jnt_type[j] == mujoco.mjtJoint.mjJNT_HINGE]
        self._joint_qadr = np.array([mj_model.jnt_qposadr[j] for j in hinge], dtype=int)
        self._base_qadr = self._free_joint_qadr(BASE_JOINT)
        self._ball_qadr = self._free_joint_qadr(BALL_JOINT, required=False)
        mujoco.mj_kinematics(mj_model, self.data)
        self.viser_scene.update_from_mjdata(self.data)

    def _free_joint_qadr(self, name: str, required: bool = True) -> int | None:
        jid = self._mujoco.mj_name2id(self.model, self._mujoco.mjtObj.mjOBJ_JOINT, name)
        if jid < 0:
            free = [j for j in range(self.model.njnt) if self.model.jnt_type[j] == self._mujoco.mjtJoint.mjJNT_FREE]
            if required and free:
                return int(self.model.jnt_qposadr[free[0]])
            return None
        return int(self.model.jnt_qposadr[jid])

    def set_state(self, q_joints: np.ndarray, T_world_pelvis: np.ndarray, p_world_ball: np.ndarray | None) -> None:
        """Fill MjData from measured joints (29,) [rad] and the pelvis pose (4, 4), run kinematics, redraw."""
        q = np.asarray(q_joints, dtype=float)
        if q.shape != self._joint_qadr.shape:
            raise SceneError(f"expected {len(self._joint_qadr)} joint positions (MuJoCo order), got shape {q.shape}")
        d = self.data
        d.qpos[self._joint_qadr] = q
        if self._base_qadr is not None:
            a = self._base_qadr
            d.qpos[a : a + 3] = T_world_pelvis[:3, 3]
            d.qpos[a + 3 : a + 7] = _wxyz(T_world_pelvis[:3, :3])
        if self._ball_qadr is not None:
            a = self._ball_qadr
            d.qpos[a : a + 3] = p_world_ball if p_world_ball is not None else BALL_PARK_POSITION_M
            d.qpos[a + 3 : a + 7] = _IDENTITY_WXYZ
        self._mujoco.mj_kinematics(self.model, d)
        self.viser_scene.update_from_mjdata(d)


class ConsoleScene:
    """All scene handles of the console; `update(snapshot)` moves them."""

    def __init__(self, server, mj_model=None, style: SceneStyle | None = None) -> None:
        self.server = server
        self.style = s = style or SceneStyle()
        self.robot = RobotLayer(server, mj_model) if mj_model is not None else None
        sc = server.scene
        self.show_sigma: dict[int, bool] = {k: True for k in SIGMA_LEVELS}
        self.ellipsoid_scale = float(s.ellipsoid_scale)  # display only; the Display panel shows and sets it
        self.last_sigma_m: np.ndarray | None = None  # 1-sigma semi-axes (3,) [m] of the last drawn estimate
        self.measured = sc.add_point_cloud("/ball/measured", np.zeros((1, 3), np.float32) + HIDDEN_POSITION,
                                           colors=s.measured, point_size=s.measured_point_m, point_shape="circle")  # fmt: skip
        self.rejected = sc.add_point_cloud("/ball/rejected", np.zeros((1, 3), np.float32) + HIDDEN_POSITION,
                                           colors=s.rejected, point_size=1.3 * s.measured_point_m, point_shape="diamond")  # fmt: skip
        self.estimate = sc.add_icosphere("/ball/estimate", radius=0.035, color=s.estimate, position=HIDDEN_POSITION)
        self.truth = sc.add_icosphere("/ball/truth", radius=0.02, color=s.truth, opacity=0.6, position=HIDDEN_POSITION)
        self.ellipsoids = {
            k: sc.add_icosphere(f"/ball/sigma_{k}", radius=1.0, color=s.ellipsoid, opacity=0.35 / k,
                                subdivisions=3, position=HIDDEN_POSITION, scale=(1e-3, 1e-3, 1e-3))  # fmt: skip
            for k in SIGMA_LEVELS
        }
        self.trajectory = sc.add_line_segments("/prediction/trajectory", _polyline_segments(np.zeros((0, 3))),
                                               colors=s.trajectory, thickness=s.trajectory_px,
                                               thickness_units="screen")  # fmt: skip
        self.landing = sc.add_icosphere("/prediction/landing", radius=0.07, color=s.landing, position=HIDDEN_POSITION)
        self.crossings = sc.add_point_cloud("/prediction/crossings", np.zeros((1, 3), np.float32) + HIDDEN_POSITION,
                                            colors=s.hit_plane, point_size=0.08, point_shape="sparkle")  # fmt: skip
        (x0, x1), (y0, y1) = s.hit_plane_x_m, s.hit_plane_y_m
        self.hit_plane = sc.add_box("/prediction/hit_plane", color=s.hit_plane, dimensions=(x1 - x0, y1 - y0, 0.002),
                                    opacity=s.hit_plane_opacity, position=((x0 + x1) / 2, (y0 + y1) / 2, 1.0),
                                    cast_shadow=False, receive_shadow=False, visible=False)  # fmt: skip
        self.hit_plane_outline = sc.add_line_segments("/prediction/hit_plane_outline", self._hit_plane_outline(1.0),
                                                      colors=s.hit_plane, thickness=3.0, thickness_units="screen",
                                                      visible=False)  # fmt: skip
        self.hit_marker = sc.add_icosphere("/plan/hit", radius=0.06, color=s.plan, opacity=0.8, position=HIDDEN_POSITION)
        self.footprint = sc.add_line_segments("/plan/footprint", _dashed_rectangle(np.array(HIDDEN_POSITION), 0.0, *s.footprint_m, 1),
                                              colors=s.plan, thickness=s.footprint_px, thickness_units="screen")  # fmt: skip
        self.heading = sc.add_line_segments("/plan/heading", _polyline_segments(np.zeros((0, 3))), colors=s.plan,
                                            thickness=s.footprint_px + 1.0, thickness_units="screen")  # fmt: skip
        self.fallback_footprint = sc.add_line_segments(
            "/plan/fallback_footprint", _dashed_rectangle(np.array(HIDDEN_POSITION), 0.0, *s.footprint_m, 4),
            colors=s.fallback, thickness=0.75 * s.footprint_px, thickness_units="screen")  # fmt: skip
        self.feet = sc.add_line_segments("/robot/feet", _polyline_segments(np.zeros((0, 3))), colors=s.feet_planted,
                                         thickness=3.0, thickness_units="screen")  # fmt: skip
        self.fallback_hit = sc.add_icosphere("/plan/fallback_hit", radius=0.05, color=s.fallback, wireframe=True,
                                             position=HIDDEN_POSITION)  # fmt: skip
        self.targets = {
            name: sc.add_frame(f"/targets/{name}", axes_length=0.15, axes_radius=0.008, position=HIDDEN_POSITION)
            for name in ("head", "left_wrist", "right_wrist")
        }
        self.frustum = sc.add_camera_frustum("/camera/head", fov=s.camera_fov_rad, aspect=s.camera_aspect,
                                             scale=s.frustum_scale_m, color=(200, 200, 200), position=HIDDEN_POSITION)  # fmt: skip
        # The last ball's outcome, as a label where it ended (see viser_app/outcomes.py).
        self.outcomes = OutcomeTracker()
        self.outcome_label = sc.add_label("/outcome/label", "", position=HIDDEN_POSITION, visible=False,
                                          font_screen_scale=1.4, anchor="bottom-center")  # fmt: skip
        self.outcome_marker = sc.add_icosphere("/outcome/marker", radius=0.08, color=(255, 255, 255), opacity=0.9,
                                               position=HIDDEN_POSITION)  # fmt: skip
        self._outline_z: float | None = None
        self.last_seq: int | None = None
        self.last_camera_t_s: float | None = None
        self.updates = 0

    # --- toggles (called from GUI callbacks: display-only state, never pipeline state) ------
    def set_sigma_visible(self, n_sigma: int, visible: bool) -> None:
        if n_sigma not in self.ellipsoids:
            raise SceneError(f"unknown sigma level {n_sigma}; choose one of {SIGMA_LEVELS}")
        self.show_sigma[n_sigma] = bool(visible)
        self.ellipsoids[n_sigma].visible = bool(visible)

    def set_ellipsoid_scale(self, scale: float) -> None:
        """Display magnification of the sigma ellipsoids (>= 1)."""
        if not (math.isfinite(scale) and 1.0 <= scale <= 20.0):
            raise SceneError(f"ellipsoid scale must lie in [1, 20], got {scale}")
        self.ellipsoid_scale = float(scale)

    def _hit_plane_outline(self, z_m: float) -> np.ndarray:
        (x0, x1), (y0, y1) = self.style.hit_plane_x_m, self.style.hit_plane_y_m
        c = np.array([[x0, y0, z_m], [x1, y0, z_m], [x1, y1, z_m], [x0, y1, z_m]], dtype=np.float32)
        return np.stack([c, np.roll(c, -1, axis=0)], axis=1)

    @staticmethod
    def placeholder_image() -> np.ndarray:
        """A dark frame shown until the head camera delivers one."""
        return np.full((96, 160, 3), 30, dtype=np.uint8)

    @staticmethod
    def camera_overlay(snap: Snapshot) -> np.ndarray | None:
        """The snapshot's head-camera image with detection box and track centre, or None without one."""
        return None if snap.camera is None else draw_camera_overlay(snap.camera)

    # --- update -------------------------------------------------------------------------
    def update(self, snap: Snapshot, *, draw_robot: bool = True, track_outcomes: bool = True) -> None:
        """Move every handle to the snapshot's state, in one atomic batch.

        track_outcomes: False for a recorded snapshot (review): the live balls' outcomes are not followed
        and the outcome label is hidden."""
        with self.server.atomic():
            if draw_robot and self.robot is not None and snap.robot is not None:
                p_ball = snap.ball.truth_world if snap.ball is not None and _finite(snap.ball.truth_world) else None
                self.robot.set_state(snap.robot.q_joints, snap.robot.T_world_pelvis, p_ball)
            if track_outcomes:
                self._update_outcome(snap)
            else:
                self.outcome_label.visible = self.outcome_marker.visible = False
            self._update_ball(snap.ball)
            self._update_prediction(snap.prediction)
            self._update_plans(snap.plans)
            self._update_targets(snap.targets)
            self._update_feet(snap.robot if draw_robot else None)
            self._update_camera(snap)
        self.last_seq = snap.seq
        self.updates += 1

    def _update_ball(self, ball: BallView | None) -> None:
        s = self.style
        empty = np.zeros((0, 3))
        # Points of a ball whose outcome is known are history: the next ball starts on a clean court.
        measured = empty if ball is None else self.outcomes.fresh(ball.measured_world)[-s.max_ball_points :]
        rejected = empty if ball is None else self.outcomes.fresh(ball.rejected_world)[-s.max_ball_points :]
        _set_points(self.measured, measured, s.measured)
        _set_points(self.rejected, rejected, s.rejected)
        self.truth.position = ball.truth_world if ball is not None and _finite(ball.truth_world) else HIDDEN_POSITION
        has_estimate = ball is not None and _finite(ball.p_world)
        self.estimate.position = np.asarray(ball.p_world, dtype=float) if has_estimate else HIDDEN_POSITION
        if not has_estimate or ball.P_pos is None or not _finite(ball.P_pos):
            for h in self.ellipsoids.values():
                h.position = HIDDEN_POSITION
            return
        self.last_sigma_m = covariance_ellipsoid(ball.P_pos, 1)[0]
        for k, handle in self.ellipsoids.items():
            radii, R = covariance_ellipsoid(ball.P_pos, k)
            handle.scale = tuple(float(max(r * self.ellipsoid_scale, 1e-4)) for r in radii)
            handle.wxyz = _wxyz(R)
            handle.position = np.asarray(ball.p_world, dtype=float)
            handle.visible = self.show_sigma[k]

    def _update_outcome(self, snap: Snapshot) -> None:
        ended = self.outcomes.update(snap)
        if ended is not None:
            p = np.asarray(ended.p_world_anchor, dtype=float)
            self.outcome_label.text = ended.label
            self.outcome_label.position = p + np.array([0.0, 0.0, LABEL_LIFT_M])
            self.outcome_marker.position = p
            self.outcome_marker.color = OUTCOME_MARKER_COLOURS.get(ended.outcome, OUTCOME_MARKER_COLOURS["miss"])
        visible = self.outcomes.label_visible
        if self.outcome_label.visible != visible:
            self.outcome_label.visible = visible
            self.outcome_marker.visible = visible

    def _update_prediction(self, pred: PredictionView | None) -> None:
        s = self.style
        if pred is None:
            _set_segments(self.trajectory, _polyline_segments(np.zeros((0, 3))), s.trajectory)
            self.landing.position = HIDDEN_POSITION
            _set_points(self.crossings, np.zeros((0, 3)), s.hit_plane)
            self.hit_plane.visible = self.hit_plane_outline.visible = False
            return
        traj = np.asarray(pred.trajectory_world, dtype=float).reshape(-1, 3)
        colour = s.trajectory if pred.export_ok else (150, 150, 150)  # grey: the export gate holds it back
        _set_segments(self.trajectory, _polyline_segments(traj[np.all(np.isfinite(traj), axis=1)]), colour)
        self.landing.position = pred.landing_world if _finite(pred.landing_world) else HIDDEN_POSITION
        _set_points(self.crossings, np.asarray(pred.crossings_world, float).reshape(-1, 3), s.hit_plane)
        (x0, x1), (y0, y1) = s.hit_plane_x_m, s.hit_plane_y_m
        self.hit_plane.position = ((x0 + x1) / 2, (y0 + y1) / 2, float(pred.hit_height_m))
        if self._outline_z != float(pred.hit_height_m):
            self._outline_z = float(pred.hit_height_m)
            self.hit_plane_outline.points = self._hit_plane_outline(self._outline_z)
        self.hit_plane.visible = self.hit_plane_outline.visible = True

    def _update_plans(self, plans: PlanView) -> None:
        s = self.style
        current_colour = s.fallback if getattr(plans.current, "is_fallback", False) else s.plan
        self._draw_plan(plans.current, self.footprint, self.hit_marker, 1, self.heading, current_colour)
        fallback = plans.fallback if plans.fallback is not None and plans.fallback is not plans.current else None
        self._draw_plan(fallback, self.fallback_footprint, self.fallback_hit, 4, None, s.fallback)

    def _draw_plan(self, plan: Any, footprint, hit_marker, dashes: int, heading, colour) -> None:
        length, width = self.style.footprint_m
        usable = plan is not None and getattr(plan, "valid", False) and _finite(getattr(plan, "p_world_base_des", None))
        if not usable:
            _set_segments(footprint, _dashed_rectangle(np.array(HIDDEN_POSITION), 0.0, length, width, dashes), colour)
            hit_marker.position = HIDDEN_POSITION
            if heading is not None:
                _set_segments(heading, _polyline_segments(np.zeros((0, 3))), colour)
            return
        p_base = np.asarray(plan.p_world_base_des, dtype=float).copy()
        p_base[2] = 0.01
        yaw = float(plan.psi_des_rad)
        _set_segments(footprint, _dashed_rectangle(p_base, yaw, length, width, dashes), colour)
        hit_marker.position = plan.p_world_hit if _finite(plan.p_world_hit) else HIDDEN_POSITION
        if heading is not None:
            R = rot_z(yaw)
            tip = p_base + R @ np.array([0.6, 0.0, 0.0])
            left, right = tip + R @ np.array([-0.15, 0.08, 0.0]), tip + R @ np.array([-0.15, -0.08, 0.0])
            _set_segments(heading, np.asarray([(p_base, tip), (tip, left), (tip, right)]), colour)

    def _update_targets(self, targets: TargetsView | None) -> None:
        poses = {
            "head": None if targets is None else targets.T_world_head,
            "left_wrist": None if targets is None else targets.T_world_left_wrist,
            "right_wrist": None if targets is None else targets.T_world_right_wrist,
        }
        for name, T in poses.items():
            handle = self.targets[name]
            if T is None or not _finite(T):
                handle.position = HIDDEN_POSITION
                continue
            T = np.asarray(T, dtype=float)
            handle.position = T[:3, 3]
            handle.wxyz = _wxyz(T[:3, :3])

    def _update_feet(self, robot) -> None:
        """The stance soles (solid) and planned footholds (dashed, at the pelvis heading) on the ground."""
        segs, colours = [], []
        if robot is not None:
            yaw_pelvis = float(math.atan2(robot.T_world_pelvis[1, 0], robot.T_world_pelvis[0, 0]))
            for _, p, yaw in robot.feet_planted:
                segs.append(_sole_outline(np.asarray(p, dtype=float), yaw, 1))
                colours.append(self.style.feet_planted)
            for _, p in robot.feet_planned:
                segs.append(_sole_outline(np.asarray(p, dtype=float), yaw_pelvis, 3))
                colours.append(self.style.feet_planned)
        if not segs:
            _set_segments(self.feet, np.zeros((1, 2, 3)) + np.asarray(HIDDEN_POSITION), self.style.feet_planted)
            return
        points = np.concatenate(segs).astype(np.float32)
        rgb = np.concatenate([np.broadcast_to(np.asarray(c, np.uint8), (len(g), 2, 3)) for g, c in zip(segs, colours)])
        self.feet.points = points
        self.feet.colors = rgb.copy()

    def _update_camera(self, snap: Snapshot) -> None:
        if snap.robot is None or not _finite(snap.robot.T_world_camera):
            self.frustum.position = HIDDEN_POSITION
            return
        T = np.asarray(snap.robot.T_world_camera, dtype=float)
        # viser's frustum looks along +z with +y down: the OpenCV optical frame of T_world_camera.
        self.frustum.position = T[:3, 3]
        self.frustum.wxyz = _wxyz(T[:3, :3])
        cam = snap.camera
        if cam is not None and cam.rgb is not None and cam.t_s != self.last_camera_t_s:
            self.frustum.image = draw_camera_overlay(cam)
            self.last_camera_t_s = cam.t_s
