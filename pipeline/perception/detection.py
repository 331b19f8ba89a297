"""A single ball candidate in original-image pixels, shared by the detectors, the task filter and the tracker."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True, kw_only=True)
class Detection:
    """box: [x1, y1, x2, y2] original-image pixels (continuous, OpenCV convention); confidence in [0, 1]."""

    box: np.ndarray
    confidence: float
    source: str = "net"

    @property
    def center_uv(self) -> tuple[float, float]:
        return float((self.box[0] + self.box[2]) / 2), float((self.box[1] + self.box[3]) / 2)

    @property
    def size_px(self) -> float:
        """Mean of box width and height [px]."""
        return float((self.box[2] - self.box[0] + self.box[3] - self.box[1]) / 2)

    @property
    def aspect(self) -> float:
        """Width / height [-]."""
        return float((self.box[2] - self.box[0]) / max(self.box[3] - self.box[1], 1e-6))

    def to_json(self) -> dict:
        return {"box": [round(float(b), 2) for b in self.box], "confidence": round(float(self.confidence), 4)}
