"""Camera-source contract: the RGB-D frame every source produces and the Protocol the runtime talks to."""
from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from typing import Any, Protocol, runtime_checkable

import numpy as np

from pipeline.perception.geometry import CameraIntrinsics


class FrameFormatError(ValueError):
    """An RGB-D frame whose arrays do not match the documented shapes and dtypes."""


@dataclasses.dataclass(frozen=True, kw_only=True)
class RgbdFrame:
    """One synchronised colour + aligned depth capture.

    Attributes:
        t_s: capture time [s] on the source's clock (hardware timestamp for a real camera,
            simulation time of the exposure for a rendered one; *not* the time it was read).
        rgb: colour image, shape (H, W, 3), uint8, RGB channel order.
        depth_m: depth aligned to the colour image, shape (H, W), float32 [m];
            0 or NaN marks an invalid pixel.
        intrinsics: pinhole intrinsics of the colour image (OpenCV optical frame).
        frame_id: monotonically increasing index from the source.
        metadata: free-form extras (exposure, source name, ground truth in simulation...).
    """

    t_s: float
    rgb: np.ndarray
    depth_m: np.ndarray | None
    intrinsics: CameraIntrinsics
    frame_id: int = 0
    metadata: Mapping[str, Any] = dataclasses.field(default_factory=dict)

    def __post_init__(self) -> None:
        rgb = np.asarray(self.rgb)
        if rgb.ndim != 3 or rgb.shape[2] != 3 or rgb.dtype != np.uint8:
            raise FrameFormatError(f"rgb must be (H, W, 3) uint8, got shape {rgb.shape} dtype {rgb.dtype}")
        if self.depth_m is not None:
            depth = np.asarray(self.depth_m)
            if depth.shape != rgb.shape[:2]:
                raise FrameFormatError(f"depth_m shape {depth.shape} must equal rgb's (H, W) {rgb.shape[:2]}")
            if depth.dtype != np.float32:
                raise FrameFormatError(f"depth_m must be float32 metres, got dtype {depth.dtype}")
        h, w = rgb.shape[:2]
        if (int(self.intrinsics.width), int(self.intrinsics.height)) != (w, h):
            raise FrameFormatError(
                f"intrinsics are for {self.intrinsics.width}x{self.intrinsics.height} but the image is {w}x{h}"
            )

    @property
    def height(self) -> int:
        return int(self.rgb.shape[0])

    @property
    def width(self) -> int:
        return int(self.rgb.shape[1])


@runtime_checkable
class CameraSource(Protocol):
    """What the runtime needs from a camera: a rendered head camera, a RealSense, a recording."""

    @property
    def intrinsics(self) -> CameraIntrinsics:
        """Intrinsics of the colour stream (depth is aligned to it)."""
        ...

    def start(self) -> None:
        """Open the device/stream; idempotent."""
        ...

    def read(self, timeout_s: float) -> RgbdFrame | None:
        """Next frame, or None when none arrived within ``timeout_s`` [s] (or the stream ended)."""
        ...

    def stop(self) -> None:
        """Release the device; safe to call twice."""
        ...
