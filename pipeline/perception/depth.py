"""Robust ball depth from the aligned depth map around a tracked centre (paper IV-B).

Single-pixel depth is fragile for a small distant ball (background leakage, stereo holes, rim
noise), so Z comes from a window of the depth map: invalid / out-of-range samples are dropped,
the nearest mode is found from a low percentile (the ball is in front of what surrounds it) and
its median is taken; the visible surface is then moved back to the sphere's centre.

Depth-consistency gate (given the box diameter d [px] and the focal length f [px]): the ball's
known diameter D gives its own range Z_box = f D / d with sigma_Zbox = Z_box sigma_d / (d - sigma_d) (the longer side of 1/d), where
sigma_d = sqrt(s_d0^2 + (k_d d)^2) is the detector's diameter error (calibrated on rendered
validation frames: about 0.3 px rms for 1-3 px balls, with tails to 1 px, hence s_d0 = 0.5 px).
A small ball (d < ``foreground_test_max_px``) uses only the pixels of its disc. Depth samples whose ball-centre depth
differs from Z_box by more than ``consistency_sigmas`` combined sigmas are background or
foreground, not ball, and are dropped before the nearest-mode search. When no sample survives,
or the surviving stereo depth lies beyond ``stereo_max_range_m`` (a distant ball's 1-2 px
rarely survive stereo matching), or a small ball's chosen depth is no nearer than the ring of
pixels around it (its own pixels were lost: the mode is background), the estimate is Z_box with
its own, larger sigma.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pipeline.perception.geometry import D455_MIN_RANGE_M, d455_depth_sigma_m

BALL_RADIUS_M = 0.0335
BALL_DIAMETER_M = 2.0 * BALL_RADIUS_M


@dataclass(frozen=True, kw_only=True)
class DepthConfig:
    """min_range_m, max_range_m: accepted depth [m]; window_scale: half-window / box half-size [-];
    min_half_window_px: smallest half window [px]; foreground_percentile: percentile seeding the
    nearest mode [%]; mode_halfwidth_sigmas: mode half-width in D455 sigmas [-] (plus a ball
    radius); surface_to_centre_m: mean visible-surface-to-centre offset of the ball [m]
    (2/3 r for a sphere); min_valid: fewest samples for an estimate; stereo_focal_px: focal
    length of the stereo sensor for sigma_Z [px]; max_independent_samples: how many samples of
    the spatially correlated stereo noise count as independent; sigma_floor_m: smallest sigma_Z [m].
    Box-range gate: ball_diameter_m [m]; box_sigma_px: s_d0, the diameter error floor [px];
    box_sigma_rel: k_d, its part proportional to the diameter [-]; consistency_sigmas: gate width
    in combined sigmas [-]; stereo_max_range_m: farthest stereo depth trusted for a ball [m];
    box_fallback: use Z_box when the stereo depth fails the gate (False: report NoDepth);
    foreground_test_max_px: balls smaller than this [px] must also be in front of their
    surroundings: when the median depth of a ``ring_px`` [px] frame around the window (at least
    ``min_ring_samples`` valid) is not beyond the chosen depth by 3 sigma + a ball diameter, the
    "ball" depth is background and Z_box is used.
    """

    min_range_m: float = D455_MIN_RANGE_M
    max_range_m: float = 20.0
    window_scale: float = 1.0
    min_half_window_px: float = 1.5
    foreground_percentile: float = 20.0
    mode_halfwidth_sigmas: float = 3.0
    surface_to_centre_m: float = 2.0 / 3.0 * BALL_RADIUS_M
    min_valid: int = 1
    stereo_focal_px: float = 454.6
    max_independent_samples: int = 4
    sigma_floor_m: float = 0.005
    ball_diameter_m: float = BALL_DIAMETER_M
    box_sigma_px: float = 0.5
    box_sigma_rel: float = 0.12
    consistency_sigmas: float = 3.0
    stereo_max_range_m: float = 12.0
    box_fallback: bool = True
    foreground_test_max_px: float = 5.0
    ring_px: int = 3
    min_ring_samples: int = 6


@dataclass(frozen=True, kw_only=True)
class DepthEstimate:
    """z_m: ball-centre depth along the optical axis [m]; sigma_z_m [m]; n_valid: depth samples used;
    source: "stereo" (the depth map) or "box" (the box-size range f D / d, no depth samples)."""

    z_m: float
    sigma_z_m: float
    n_valid: int
    source: str = "stereo"


@dataclass(frozen=True, kw_only=True)
class NoDepth:
    """No usable depth: ``reason`` is "no_valid_samples" | "too_few_samples" | "outside_image" |
    "inconsistent_with_box" | "beyond_stereo_range" | "not_in_front" (the last three only without ``box_fallback``)."""

    reason: str
    n_valid: int = 0


def box_range(diameter_px: float, focal_px: float, config: DepthConfig = DepthConfig()) -> tuple[float, float]:
    """Ball-centre range from its image size: (Z_box = f D / d [m], sigma_Zbox [m]) (module docstring)."""
    if not (np.isfinite(diameter_px) and diameter_px > 0 and np.isfinite(focal_px) and focal_px > 0):
        raise ValueError(f"diameter_px and focal_px must be finite and positive, got {diameter_px}, {focal_px}")
    z = focal_px * config.ball_diameter_m / diameter_px
    sigma_d = float(np.hypot(config.box_sigma_px, config.box_sigma_rel * diameter_px))
    # Z is 1/d: a diameter one sigma too large moves Z by z sigma_d / (d - sigma_d), more than the linear
    # z sigma_d / d, and a 1-2 px box is that far off; the longer side keeps the sigma honest.
    return float(z), float(z * sigma_d / max(diameter_px - sigma_d, 0.25))


def estimate_depth(
    depth_m: np.ndarray, center_uv: tuple[float, float], half_size_px: float, config: DepthConfig = DepthConfig(),
    *, diameter_px: float | None = None, focal_px: float | None = None,
) -> DepthEstimate | NoDepth:
    """Ball depth from a window of ``depth_m`` (H, W) [m, 0/NaN invalid] around ``center_uv`` [px].

    With ``diameter_px`` (the box's ball diameter [px]) and ``focal_px`` [px], samples are gated by
    the box-size range and the box range is the fallback (module docstring).
    """
    gate = diameter_px is not None and focal_px is not None
    if gate:
        z_box, sigma_box = box_range(diameter_px, focal_px, config)
        box_estimate = DepthEstimate(z_m=z_box, sigma_z_m=sigma_box, n_valid=0, source="box")
    h, w = depth_m.shape
    half = max(config.min_half_window_px, config.window_scale * half_size_px)
    u, v = center_uv
    x0, x1 = int(np.floor(u - half)), int(np.ceil(u + half))
    y0, y1 = int(np.floor(v - half)), int(np.ceil(v + half))
    x0, y0, x1, y1 = max(x0, 0), max(y0, 0), min(x1, w), min(y1, h)
    if x1 <= x0 or y1 <= y0:
        return NoDepth(reason="outside_image")
    z = depth_m[y0:y1, x0:x1]
    if gate and diameter_px < config.foreground_test_max_px:
        # A small ball: only the pixels its disc covers (at least the 2x2 around the centre) are its own;
        # the rest of the window is background or an occluder, which the nearest mode would prefer.
        yy, xx = np.mgrid[y0:y1, x0:x1] + 0.5
        disc = (xx - u) ** 2 + (yy - v) ** 2 <= max(diameter_px / 2 + 0.5, 1.0) ** 2
        z = z[disc]
    z = z.ravel()
    z = z[np.isfinite(z) & (z >= config.min_range_m) & (z <= config.max_range_m)]
    if gate and z.size:
        tol = config.consistency_sigmas * np.sqrt(
            sigma_box**2 + d455_depth_sigma_m(z, focal_px=config.stereo_focal_px) ** 2 + BALL_RADIUS_M**2
        )
        z = z[np.abs(z + config.surface_to_centre_m - z_box) <= tol]
        if z.size == 0:
            return box_estimate if config.box_fallback else NoDepth(reason="inconsistent_with_box")
    if z.size == 0:
        return box_estimate if gate and config.box_fallback else NoDepth(reason="no_valid_samples")
    if z.size < config.min_valid:
        return NoDepth(reason="too_few_samples", n_valid=int(z.size))
    z_ref = float(np.percentile(z, config.foreground_percentile))
    for _ in range(2):
        tol = config.mode_halfwidth_sigmas * d455_depth_sigma_m(z_ref, focal_px=config.stereo_focal_px) + BALL_RADIUS_M
        mode = z[np.abs(z - z_ref) <= tol]
        if mode.size == 0:
            mode = z[:1]
        z_ref = float(np.median(mode))
    n = int(mode.size)
    z_surface = z_ref
    sigma_model = d455_depth_sigma_m(z_surface, focal_px=config.stereo_focal_px) / np.sqrt(min(n, config.max_independent_samples))
    spread = 1.4826 * float(np.median(np.abs(mode - z_surface))) / np.sqrt(n) if n > 1 else 0.0
    sigma = max(float(sigma_model), spread, config.sigma_floor_m)
    if gate and z_surface > config.stereo_max_range_m:
        return box_estimate if config.box_fallback else NoDepth(reason="beyond_stereo_range", n_valid=n)
    if gate and diameter_px < config.foreground_test_max_px:
        ring = _ring_samples(depth_m, (x0, y0, x1, y1), config.ring_px, config)
        margin = config.mode_halfwidth_sigmas * d455_depth_sigma_m(z_surface, focal_px=config.stereo_focal_px) + BALL_DIAMETER_M
        if ring.size >= config.min_ring_samples and float(np.median(ring)) <= z_surface + margin:
            # The "ball" depth is what surrounds it: its own pixels were lost and the mode is background.
            return box_estimate if config.box_fallback else NoDepth(reason="not_in_front", n_valid=n)
    return DepthEstimate(z_m=z_surface + config.surface_to_centre_m, sigma_z_m=sigma, n_valid=n)


def _ring_samples(depth_m: np.ndarray, window: tuple[int, int, int, int], ring_px: int, config: DepthConfig) -> np.ndarray:
    """Valid depth samples in a ``ring_px``-wide frame around ``window`` (x0, y0, x1, y1) [px]."""
    h, w = depth_m.shape
    x0, y0, x1, y1 = window
    X0, Y0, X1, Y1 = max(x0 - ring_px, 0), max(y0 - ring_px, 0), min(x1 + ring_px, w), min(y1 + ring_px, h)
    patch = depth_m[Y0:Y1, X0:X1].copy()
    patch[y0 - Y0 : y1 - Y0, x0 - X0 : x1 - X0] = np.nan
    z = patch.ravel()
    return z[np.isfinite(z) & (z >= config.min_range_m) & (z <= config.max_range_m)]
