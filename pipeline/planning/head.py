"""The head (torso) target of u_plan: its forward axis towards a pelvis-frame point, within yaw / pitch limits,
blended onto the stroke's torso yaw during a swing (SONIC's "head" VR point is torso_link + SONIC_HEAD_OFFSET_M)."""
from __future__ import annotations

import math

import numpy as np

from pipeline.frames import make_transform, rot_z
from pipeline.planning.targets_config import TargetConfig


def head_target(
    p_pelvis_look: np.ndarray | None, config: TargetConfig, stroke_yaw_rad: float | None = None, blend: float = 0.0,
    keep_pitch: bool = False,
) -> np.ndarray:
    """Head target (4, 4), pelvis frame: forward axis towards a pelvis-frame point (3,) [m], within the limits;
    during a stroke its yaw is blended (weight ``blend`` in [0, 1]) onto the stroke's torso yaw [rad], level
    (``keep_pitch``: the pitch stays on the point)."""
    p_torso = np.asarray(config.p_pelvis_torso_m)
    head_offset = np.asarray(config.p_pelvis_head_m) - p_torso
    yaw = pitch = 0.0
    if p_pelvis_look is not None:
        d = np.asarray(p_pelvis_look, dtype=float) - np.asarray(config.p_pelvis_head_m)
        yaw = float(np.clip(math.atan2(d[1], d[0]), -config.head_yaw_limit_rad, config.head_yaw_limit_rad))
        pitch = float(np.clip(math.atan2(-d[2], math.hypot(d[0], d[1])), -config.head_pitch_limit_rad, config.head_pitch_limit_rad))
    if stroke_yaw_rad is not None:
        w = min(max(float(blend), 0.0), 1.0)
        yaw, pitch = (1.0 - w) * yaw + w * float(stroke_yaw_rad), pitch if keep_pitch else (1.0 - w) * pitch
    c, s = math.cos(pitch), math.sin(pitch)
    R = rot_z(yaw) @ np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])
    return make_transform(R, p_torso + R @ head_offset)
