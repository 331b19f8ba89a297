"""Reachable region of the right-arm contact point in the pelvis frame, as a voxel occupancy grid.

The contact point is SONIC's right VR wrist point (right_wrist_yaw_link + pipeline.robot.SONIC_RIGHT_WRIST_OFFSET_M), moved
``racket_offset_m`` along the hand's +x axis for a racket. The region is sampled with forward
kinematics over the right arm's 7 joints (and the 3 waist joints) within their limits, with the legs
at zero and the pelvis fixed. The planner uses ``contains`` / ``distance_outside`` to decide whether
an interception point is in reach without moving the base, and ``summary`` for its defaults.
"""
from __future__ import annotations

import hashlib
import logging
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import NamedTuple

import numpy as np
from scipy import ndimage

from pipeline.kinematics.g1 import WAIST_JOINT_NAMES, G1Kinematics, arm_joint_names

log = logging.getLogger(__name__)

CONTACT_FRAME = "sonic_right_wrist"
SHOULDER_BODY = "right_shoulder_pitch_link"
_CACHE_VERSION = 1


@dataclass(frozen=True, kw_only=True)
class ReachConfig:
    """How the reachable region is sampled and stored.

    num_samples: random joint configurations sampled [-]
    seed: random generator seed [-]
    voxel_size_m: edge of one occupancy voxel [m]
    include_waist: also sample the waist joints [-]
    waist_half_range_rad: (yaw, roll, pitch) sampled within +/- these about zero, clipped to the
        joint limits [rad]; a balanced strike does not twist the torso to its 150 deg yaw limit
    racket_offset_m: contact point shift along the hand's +x axis from the SONIC wrist point [m]
    dilation_voxels: voxels the sampled occupancy is grown by to close gaps between samples [-]
    """

    num_samples: int = 40_000
    seed: int = 0
    voxel_size_m: float = 0.04
    include_waist: bool = True
    waist_half_range_rad: tuple[float, float, float] = (0.6, 0.2, 0.3)
    racket_offset_m: float = 0.0
    dilation_voxels: int = 1


class ReachSummary(NamedTuple):
    """Simple figures of the sampled contact points, pelvis frame [m] (volume [m^3])."""

    min_radius_m: float  # closest sample to the right shoulder (shoulder pitch joint at zero waist)
    max_radius_m: float  # farthest sample from the right shoulder
    z_min_m: float
    z_max_m: float
    x_min_m: float
    x_max_m: float
    y_min_m: float
    y_max_m: float
    volume_m3: float  # occupied voxel volume after dilation
    fraction_right: float  # share of occupied voxels with y < 0 (the robot's right)


class ReachRegion:
    """Occupancy grid over the pelvis frame; voxel (i, j, k) covers origin + [i, i+1) * voxel_size."""

    def __init__(self, occupancy: np.ndarray, origin_m: np.ndarray, voxel_size_m: float, summary: ReachSummary):
        self.occupancy = np.asarray(occupancy, dtype=bool)  # (nx, ny, nz)
        self.origin_m = np.asarray(origin_m, dtype=float)  # (3,) grid's minimum corner, pelvis frame
        self.voxel_size_m = float(voxel_size_m)
        self.summary = summary
        # Distance [m] from every voxel centre to the nearest occupied voxel centre (0 when occupied).
        self._distance_m = ndimage.distance_transform_edt(~self.occupancy, sampling=self.voxel_size_m)

    @property
    def shape(self) -> tuple[int, int, int]:
        return self.occupancy.shape

    def contains(self, p_pelvis_point: np.ndarray) -> bool | np.ndarray:
        """Whether a pelvis-frame point (3,) is in reach; for points (n, 3) an array (n,) of bools."""
        points, single = _as_points(p_pelvis_point)
        idx = np.floor((points - self.origin_m) / self.voxel_size_m).astype(int)  # (n, 3)
        inside_grid = np.all((idx >= 0) & (idx < np.array(self.shape)), axis=1)
        result = np.zeros(len(points), dtype=bool)
        ii = idx[inside_grid]
        result[inside_grid] = self.occupancy[ii[:, 0], ii[:, 1], ii[:, 2]]
        return bool(result[0]) if single else result

    def distance_outside(self, p_pelvis_point: np.ndarray) -> float | np.ndarray:
        """Approximate distance [m] from a point to the region (0 inside), accurate to about a voxel."""
        points, single = _as_points(p_pelvis_point)
        upper = self.origin_m + np.array(self.shape) * self.voxel_size_m
        clamped = np.clip(points, self.origin_m, upper - 1e-9)
        to_grid = np.linalg.norm(points - clamped, axis=1)  # (n,) distance to the grid box
        idx = np.floor((clamped - self.origin_m) / self.voxel_size_m).astype(int)
        centre_distance = self._distance_m[idx[:, 0], idx[:, 1], idx[:, 2]]
        # Voxel-centre distances overstate the gap by up to half a voxel diagonal; never below 0.
        result = to_grid + np.maximum(centre_distance - 0.5 * self.voxel_size_m, 0.0)
        result[self.contains(points)] = 0.0
        return float(result[0]) if single else result

    def occupied_centres(self) -> np.ndarray:
        """Centres (m, 3) of the occupied voxels, pelvis frame [m] (for drawing the region)."""
        return self.origin_m + (np.argwhere(self.occupancy) + 0.5) * self.voxel_size_m


def sample_contact_points(
    kinematics: G1Kinematics, config: ReachConfig = ReachConfig()
) -> tuple[np.ndarray, np.ndarray]:
    """Random in-limit joint vectors (n, 29) and the contact points they give (n, 3), pelvis frame."""
    rng = np.random.default_rng(config.seed)
    names = arm_joint_names("right") + (WAIST_JOINT_NAMES if config.include_waist else ())
    active = np.array([kinematics.joint_index(n) for n in names])
    lower, upper = kinematics.q_lower[active].copy(), kinematics.q_upper[active].copy()
    if config.include_waist:
        half = np.asarray(config.waist_half_range_rad, dtype=float)
        lower[-3:], upper[-3:] = np.maximum(lower[-3:], -half), np.minimum(upper[-3:], half)
    q = np.zeros((config.num_samples, len(kinematics.joint_names)))
    q[:, active] = rng.uniform(lower, upper, (config.num_samples, len(active)))
    points = kinematics.points_in_pelvis(q, CONTACT_FRAME, np.array([config.racket_offset_m, 0.0, 0.0]))
    return q, points


def build_reach_region(kinematics: G1Kinematics, config: ReachConfig = ReachConfig()) -> ReachRegion:
    """Sample the arm (+ waist), voxelise the contact points and dilate the occupancy."""
    if config.num_samples < 1000 or config.voxel_size_m <= 0:
        raise ValueError(f"need num_samples >= 1000 and voxel_size_m > 0, got {config}")
    _, points = sample_contact_points(kinematics, config)
    pad = config.dilation_voxels + 1
    origin = np.floor(points.min(axis=0) / config.voxel_size_m - pad) * config.voxel_size_m
    idx = np.floor((points - origin) / config.voxel_size_m).astype(int)
    shape = tuple(idx.max(axis=0) + pad + 1)
    occupancy = np.zeros(shape, dtype=bool)
    occupancy[idx[:, 0], idx[:, 1], idx[:, 2]] = True
    if config.dilation_voxels > 0:
        occupancy = ndimage.binary_dilation(
            occupancy, structure=ndimage.generate_binary_structure(3, 3), iterations=config.dilation_voxels
        )
    p_shoulder = kinematics.frame_pose(np.zeros(len(kinematics.joint_names)), SHOULDER_BODY)[:3, 3]
    radius = np.linalg.norm(points - p_shoulder, axis=1)
    centres = origin + (np.argwhere(occupancy) + 0.5) * config.voxel_size_m
    summary = ReachSummary(
        min_radius_m=float(radius.min()),
        max_radius_m=float(radius.max()),
        z_min_m=float(points[:, 2].min()),
        z_max_m=float(points[:, 2].max()),
        x_min_m=float(points[:, 0].min()),
        x_max_m=float(points[:, 0].max()),
        y_min_m=float(points[:, 1].min()),
        y_max_m=float(points[:, 1].max()),
        volume_m3=float(occupancy.sum() * config.voxel_size_m**3),
        fraction_right=float(np.mean(centres[:, 1] < 0.0)),
    )
    return ReachRegion(occupancy, origin, config.voxel_size_m, summary)


def load_or_build_reach_region(
    kinematics: G1Kinematics, config: ReachConfig = ReachConfig(), cache_dir: str | Path | None = None
) -> ReachRegion:
    """``build_reach_region`` with an .npz cache in ``cache_dir`` keyed by the model and the config."""
    if cache_dir is None:
        return build_reach_region(kinematics, config)
    path = Path(cache_dir) / f"reach_right_{_cache_key(kinematics, config)}.npz"
    if path.is_file():
        with np.load(path) as stored:
            summary = ReachSummary(*(float(v) for v in stored["summary"]))
            return ReachRegion(stored["occupancy"], stored["origin_m"], float(stored["voxel_size_m"]), summary)
    region = build_reach_region(kinematics, config)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".tmp.npz")
    np.savez_compressed(
        tmp, occupancy=region.occupancy, origin_m=region.origin_m, voxel_size_m=region.voxel_size_m,
        summary=np.array(region.summary, dtype=float),
    )  # fmt: skip
    tmp.replace(path)
    log.info("cached reach region in %s", path)
    return region


def _cache_key(kinematics: G1Kinematics, config: ReachConfig) -> str:
    """Hash of what the region depends on: joint placements and limits, frames, and the config."""
    model = kinematics.model
    h = hashlib.sha256(f"v{_CACHE_VERSION}{sorted(asdict(config).items())}".encode())
    for placement in model.jointPlacements:
        h.update(np.round(placement.homogeneous, 9).tobytes())
    h.update(np.round(kinematics.q_lower, 9).tobytes() + np.round(kinematics.q_upper, 9).tobytes())
    h.update(np.round(model.frames[model.getFrameId(CONTACT_FRAME)].placement.homogeneous, 9).tobytes())
    return h.hexdigest()[:16]


def _as_points(p: np.ndarray) -> tuple[np.ndarray, bool]:
    points = np.asarray(p, dtype=float)
    single = points.shape == (3,)
    points = points.reshape(-1, 3) if single or (points.ndim == 2 and points.shape[1] == 3) else None
    if points is None or not np.all(np.isfinite(points)):
        raise ValueError(f"points must be finite with shape (3,) or (n, 3), got {np.shape(p)}")
    return points, single
