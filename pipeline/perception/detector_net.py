"""Small anchor-free single-stage ball detector (CenterNet-style heads on a stride-4 map), in torch.

Backbone: stride-2 and stride-4 convolutions, a dilated stride-8 context block upsampled back
onto the stride-4 features (1x1 fusion), then one shared head. Per stride-4 cell the head predicts
(heatmap logit, dx, dy, log w, log h): the ball centre is ``4 * (cell + 0.5 + (dx, dy))`` input
pixels and its box size ``exp(log w), exp(log h)`` input pixels. About 0.1 M parameters; fully
convolutional, so the same weights serve a full letterboxed frame and a small crop around a track.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
from torch import nn
from torch.nn import functional as F

STRIDE = 4


@dataclass(frozen=True, kw_only=True)
class DetectorNetConfig:
    """Widths of the net: c1 (stride 2), c2 (stride 4), c3 (stride 8 context) channels."""

    c1: int = 16
    c2: int = 32
    c3: int = 64


def _conv(c_in: int, c_out: int, stride: int = 1, dilation: int = 1) -> nn.Sequential:
    return nn.Sequential(
        nn.Conv2d(c_in, c_out, 3, stride=stride, padding=dilation, dilation=dilation, bias=False),
        nn.BatchNorm2d(c_out),
        nn.ReLU(inplace=True),
    )


class BallDetectorNet(nn.Module):
    """Input: (B, 3, H, W) float RGB in [0, 1], H and W multiples of 8. Output: (B, 5, H/4, W/4)."""

    def __init__(self, config: DetectorNetConfig = DetectorNetConfig()) -> None:
        super().__init__()
        self.config = config
        c1, c2, c3 = config.c1, config.c2, config.c3
        self.stem = nn.Sequential(_conv(3, c1, stride=2), _conv(c1, c1))
        self.s4 = nn.Sequential(_conv(c1, c2, stride=2), _conv(c2, c2))
        self.s8 = nn.Sequential(_conv(c2, c3, stride=2), _conv(c3, c3, dilation=2), _conv(c3, c3, dilation=4))
        self.fuse = nn.Sequential(nn.Conv2d(c2 + c3, c2, 1, bias=False), nn.BatchNorm2d(c2), nn.ReLU(inplace=True))
        self.head = nn.Conv2d(c2, 5, 1)
        with torch.no_grad():
            self.head.bias.zero_()
            self.head.bias[0] = -4.6  # prior probability ~1 % for the heatmap (focal-loss init)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        f4 = self.s4(self.stem(x))
        f8 = self.s8(f4)
        up = F.interpolate(f8, size=f4.shape[-2:], mode="nearest")
        return self.head(self.fuse(torch.cat([f4, up], dim=1)))


def count_parameters(net: nn.Module) -> int:
    return sum(p.numel() for p in net.parameters())


def decode_output(
    out: np.ndarray, score_threshold: float, max_detections: int = 10
) -> tuple[np.ndarray, np.ndarray]:
    """Decode one net output (5, h, w) into input-pixel boxes (N, 4) and scores (N,).

    A detection is a heatmap local maximum (3x3) whose sigmoid exceeds ``score_threshold``.
    """
    logits = out[0]
    h, w = logits.shape
    padded = np.pad(logits, 1, mode="constant", constant_values=-np.inf)
    neighbours = np.stack([padded[i : i + h, j : j + w] for i in range(3) for j in range(3)])
    is_peak = logits >= neighbours.max(axis=0)
    score_logit = -np.log(1.0 / score_threshold - 1.0) if 0.0 < score_threshold < 1.0 else -np.inf
    ys, xs = np.nonzero(is_peak & (logits > score_logit))
    if ys.size == 0:
        return np.zeros((0, 4)), np.zeros(0)
    scores = 1.0 / (1.0 + np.exp(-logits[ys, xs]))
    order = np.argsort(-scores)[:max_detections]
    ys, xs, scores = ys[order], xs[order], scores[order]
    cu = STRIDE * (xs + 0.5 + out[1, ys, xs])
    cv = STRIDE * (ys + 0.5 + out[2, ys, xs])
    bw = np.exp(np.clip(out[3, ys, xs], -3.0, 6.0))
    bh = np.exp(np.clip(out[4, ys, xs], -3.0, 6.0))
    boxes = np.stack([cu - bw / 2, cv - bh / 2, cu + bw / 2, cv + bh / 2], axis=1)
    return boxes, scores


def build_targets(
    boxes: list[np.ndarray], ignore: list[np.ndarray], out_hw: tuple[int, int]
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Training targets for one image: heatmap (h, w), regression (4, h, w), regression mask (h, w).

    boxes: ball boxes (4,) in input pixels; ignore: boxes whose neighbourhood must not be
    penalised (balls with a hidden centre). The heatmap is a Gaussian of the centre cell with
    sigma growing with the ball size (at least 0.7 cells); -1 marks ignored cells.
    """
    h, w = out_hw
    heat = np.zeros((h, w), np.float32)
    reg = np.zeros((4, h, w), np.float32)
    mask = np.zeros((h, w), np.float32)
    ys, xs = np.mgrid[0:h, 0:w].astype(np.float32)
    for b in ignore:
        cu, cv = (b[0] + b[2]) / 2 / STRIDE, (b[1] + b[3]) / 2 / STRIDE
        heat[((xs + 0.5 - cu) ** 2 + (ys + 0.5 - cv) ** 2) <= 2.0**2] = -1.0
    for b in boxes:
        bw, bh = max(b[2] - b[0], 1.0), max(b[3] - b[1], 1.0)
        cu, cv = (b[0] + b[2]) / 2 / STRIDE, (b[1] + b[3]) / 2 / STRIDE
        ix, iy = int(np.floor(cu)), int(np.floor(cv))
        if not (0 <= ix < w and 0 <= iy < h):
            continue
        sigma = max(0.7, 0.25 * max(bw, bh) / STRIDE)
        g = np.exp(-((xs - ix) ** 2 + (ys - iy) ** 2) / (2 * sigma**2))
        heat = np.where(heat >= 0, np.maximum(heat, g), heat)
        heat[iy, ix] = 1.0
        reg[:, iy, ix] = (cu - ix - 0.5, cv - iy - 0.5, np.log(bw), np.log(bh))
        mask[iy, ix] = 1.0
    return heat, reg, mask


def detection_loss(out: torch.Tensor, heat: torch.Tensor, reg: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """CenterNet loss: penalty-reduced focal loss on the heatmap plus L1 on offsets and log-sizes.

    out: (B, 5, h, w) net output; heat: (B, h, w) with -1 = ignore; reg: (B, 4, h, w); mask: (B, h, w).
    """
    logits = out[:, 0]
    p = torch.sigmoid(logits).clamp(1e-4, 1 - 1e-4)
    pos = (heat >= 1.0).float()
    valid = (heat >= 0).float()
    neg = valid * (1 - pos)
    pos_loss = -(torch.log(p) * (1 - p) ** 2 * pos).sum()
    neg_loss = -(torch.log(1 - p) * p**2 * (1 - heat.clamp(min=0)) ** 4 * neg).sum()
    n_pos = pos.sum().clamp(min=1.0)
    reg_l1 = (torch.abs(out[:, 1:] - reg) * mask[:, None]).sum() / n_pos
    return (pos_loss + neg_loss) / n_pos + reg_l1
