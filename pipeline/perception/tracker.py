"""Single-object 2D ball tracker (paper IV-A): constant-velocity propagation, gated association, bridging.

The track state is the centre (u, v) [px], its velocity [px/s] and the box size [px]. A new
detection is associated when it lies within a gate around the constant-velocity prediction, its
size agrees with the track's, and (when both move) its displacement points the same way as the
track's velocity. A matched detection updates the state with an alpha-beta filter (the smoothed
observation); a missing one is bridged by extrapolation for up to ``max_missed_frames`` frames,
after which the track is reset and the next detection starts a new one.
"""
from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from pipeline.perception.detection import Detection


@dataclass(frozen=True, kw_only=True)
class TrackerConfig:
    """max_missed_frames: frames bridged by extrapolation before a reset [-];
    gate_px: base association radius [px]; gate_size_factor: extra radius per px of box size [-];
    gate_speed_factor: extra radius per px of predicted motion [-];
    max_scale_ratio: accepted size ratio detection/track (and inverse) [-];
    min_direction_cos: least cosine between track velocity and displacement, checked when both
    exceed ``min_motion_px`` [px]; alpha, beta: alpha-beta gains for position and velocity [-];
    max_dt_s: a frame gap longer than this resets the track [s]."""

    max_missed_frames: int = 5
    gate_px: float = 12.0
    gate_size_factor: float = 1.0
    gate_speed_factor: float = 0.5
    max_scale_ratio: float = 2.5
    min_direction_cos: float = 0.0
    min_motion_px: float = 3.0
    alpha: float = 0.85
    beta: float = 0.5
    max_dt_s: float = 0.25


@dataclass(frozen=True, kw_only=True)
class TrackedObservation:
    """The tracker's output for one frame.

    t_s: capture time [s]; box [x1, y1, x2, y2] and center_uv [px] (smoothed or extrapolated);
    velocity_uv [px/s]; confidence [-] (detector score, decayed while extrapolating);
    track_id; extrapolated: no detection supported this frame; missed_frames: consecutive misses;
    metadata: the frame's metadata (frame id, source...).
    """

    t_s: float
    box: np.ndarray
    center_uv: tuple[float, float]
    velocity_uv: tuple[float, float]
    confidence: float
    track_id: int
    extrapolated: bool
    missed_frames: int
    metadata: Mapping[str, Any] = field(default_factory=dict)


class BallTracker2D:
    """Stateful tracker; ``update`` once per frame with that frame's filtered detections."""

    def __init__(self, config: TrackerConfig = TrackerConfig()) -> None:
        self.config = config
        self._next_id = 1
        self.reset()

    def reset(self) -> None:
        self.track_id: int | None = None
        self._c = np.zeros(2)
        self._v = np.zeros(2)
        self._size = 0.0
        self._t = 0.0
        self._missed = 0
        self._hits = 0
        self._confidence = 0.0

    @property
    def active(self) -> bool:
        return self.track_id is not None

    def predict(self, t_s: float) -> tuple[float, float] | None:
        """Predicted centre [px] at ``t_s``, or None without a track (used to place the search crop)."""
        if self.track_id is None:
            return None
        c = self._c + self._v * (t_s - self._t)
        return float(c[0]), float(c[1])

    def warp(self, H_new_prev: np.ndarray) -> None:
        """Carry the track through the camera's own motion: ``H_new_prev`` (3, 3) maps pixels of the previous
        frame to this one (for a pure rotation R of the camera, K R K^-1). A head that turns to follow the
        ball shifts it in the image by tens of pixels per frame; without this the constant-velocity
        prediction misses the detection, the gate rejects it and the track extrapolates off the ball."""
        if self.track_id is None:
            return
        H = np.asarray(H_new_prev, dtype=float)

        def apply(p: np.ndarray) -> np.ndarray:
            q = H @ np.array([p[0], p[1], 1.0])
            return q[:2] / q[2]

        h = 0.01  # velocity carried as the image of a short step along it [s]
        c_new = apply(self._c)
        self._v = (apply(self._c + self._v * h) - c_new) / h
        self._c = c_new

    def _associate(self, detections: list[Detection], dt: float) -> Detection | None:
        cfg = self.config
        c_pred = self._c + self._v * dt
        motion = float(np.linalg.norm(self._v * dt))
        gate = cfg.gate_px + cfg.gate_size_factor * self._size + cfg.gate_speed_factor * motion
        best, best_cost = None, np.inf
        for det in detections:
            z = np.array(det.center_uv)
            dist = float(np.linalg.norm(z - c_pred))
            if dist > gate:
                continue
            ratio = max(det.size_px, 1e-3) / max(self._size, 1e-3)
            if not 1.0 / cfg.max_scale_ratio <= ratio <= cfg.max_scale_ratio:
                continue
            disp = z - self._c
            if motion > cfg.min_motion_px and np.linalg.norm(disp) > cfg.min_motion_px:
                cos = float(disp @ (self._v * dt) / (np.linalg.norm(disp) * motion))
                if cos < cfg.min_direction_cos:
                    continue
            cost = dist / gate - 0.2 * det.confidence
            if cost < best_cost:
                best, best_cost = det, cost
        return best

    def _start(self, t_s: float, det: Detection) -> None:
        self.track_id = self._next_id
        self._next_id += 1
        self._c = np.array(det.center_uv)
        self._v = np.zeros(2)
        self._size = det.size_px
        self._t = t_s
        self._missed = 0
        self._hits = 1
        self._confidence = det.confidence

    def update(
        self, t_s: float, detections: list[Detection], metadata: Mapping[str, Any] | None = None
    ) -> TrackedObservation | None:
        """Fold in one frame's detections taken at ``t_s`` [s]; returns the frame's observation or None."""
        cfg = self.config
        meta = dict(metadata or {})
        if self.track_id is not None and (t_s - self._t > cfg.max_dt_s or t_s < self._t):
            self.reset()
        if self.track_id is None:
            if not detections:
                return None
            self._start(t_s, max(detections, key=lambda d: d.confidence))
            return self._observation(t_s, extrapolated=False, metadata=meta)
        dt = t_s - self._t
        det = self._associate(detections, dt)
        if det is None:
            self._missed += 1
            if self._missed > cfg.max_missed_frames:
                self.reset()
                return self.update(t_s, detections, meta) if detections else None
            self._c = self._c + self._v * dt
            self._t = t_s
            self._confidence *= 0.8
            return self._observation(t_s, extrapolated=True, metadata=meta)
        c_pred = self._c + self._v * dt
        residual = np.array(det.center_uv) - c_pred
        if self._hits == 1 and dt > 0:
            self._v = (np.array(det.center_uv) - self._c) / dt
            self._c = np.array(det.center_uv)
        else:
            self._c = c_pred + cfg.alpha * residual
            if dt > 0:
                self._v = self._v + cfg.beta * residual / dt
        self._size = 0.5 * self._size + 0.5 * det.size_px
        self._t = t_s
        self._missed = 0
        self._hits += 1
        self._confidence = det.confidence
        return self._observation(t_s, extrapolated=False, metadata=meta)

    def _observation(self, t_s: float, extrapolated: bool, metadata: dict) -> TrackedObservation:
        half = self._size / 2
        u, v = float(self._c[0]), float(self._c[1])
        return TrackedObservation(
            t_s=t_s,
            box=np.array([u - half, v - half, u + half, v + half]),
            center_uv=(u, v),
            velocity_uv=(float(self._v[0]), float(self._v[1])),
            confidence=float(self._confidence),
            track_id=int(self.track_id),
            extrapolated=extrapolated,
            missed_frames=self._missed,
            metadata=metadata,
        )
