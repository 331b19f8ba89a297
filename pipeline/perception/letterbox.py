"""Aspect-preserving resize with padding (letterbox) and the exact box mapping back to the original image.

A ``LetterboxTransform`` is the affine map original pixel -> network-input pixel,
``p_in = scale * p_orig + pad``. Pixel coordinates are continuous (OpenCV
convention, consistent with K): pixel column j covers [j, j + 1). The same class describes a
crop around a track (scale 1, negative offsets), so full-frame and crop inference share one
box-mapping path.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

PAD_VALUE = 114  # mid-grey, as in YOLO letterboxing


class LetterboxError(ValueError):
    """Invalid letterbox request (empty image, non-positive target size)."""


@dataclass(frozen=True, kw_only=True)
class LetterboxTransform:
    """u_input = scale_x * u_original + pad_x, v_input = scale_y * v_original + pad_y, in pixels.

    scale_x, scale_y: resize factors [-] (equal up to the rounding of the resized size);
    pad_x, pad_y: offset of the original image's top-left corner in the
    input [px] (negative for a crop); input_size: (width, height) of the network input [px].
    """

    scale_x: float
    scale_y: float
    pad_x: float
    pad_y: float
    input_size: tuple[int, int]

    def boxes_to_original(self, boxes_input: np.ndarray) -> np.ndarray:
        """Boxes (N, 4) [x1, y1, x2, y2] in input pixels -> original-image pixels."""
        b = np.asarray(boxes_input, dtype=float).reshape(-1, 4).copy()
        b[:, [0, 2]] = (b[:, [0, 2]] - self.pad_x) / self.scale_x
        b[:, [1, 3]] = (b[:, [1, 3]] - self.pad_y) / self.scale_y
        return b

    def boxes_to_input(self, boxes_original: np.ndarray) -> np.ndarray:
        """Boxes (N, 4) [x1, y1, x2, y2] in original pixels -> input pixels."""
        b = np.asarray(boxes_original, dtype=float).reshape(-1, 4).copy()
        b[:, [0, 2]] = b[:, [0, 2]] * self.scale_x + self.pad_x
        b[:, [1, 3]] = b[:, [1, 3]] * self.scale_y + self.pad_y
        return b


def letterbox(
    image: np.ndarray, input_size: tuple[int, int], pad_value: int = PAD_VALUE, allow_upscale: bool = True
) -> tuple[np.ndarray, LetterboxTransform]:
    """Resize ``image`` (H, W, C) into ``input_size`` = (width, height) keeping its aspect ratio.

    The resized image is centred and the border filled with ``pad_value``. Returns the
    (height, width, C) input image and the transform that maps boxes between the two.
    """
    img = np.asarray(image)
    if img.ndim != 3 or img.shape[0] == 0 or img.shape[1] == 0:
        raise LetterboxError(f"image must be a non-empty (H, W, C) array, got shape {img.shape}")
    w_in, h_in = (int(s) for s in input_size)
    if w_in <= 0 or h_in <= 0:
        raise LetterboxError(f"input_size must be positive (width, height), got {input_size!r}")
    h, w = img.shape[:2]
    scale = min(w_in / w, h_in / h)
    if not allow_upscale:
        scale = min(scale, 1.0)
    w_new, h_new = max(1, round(w * scale)), max(1, round(h * scale))
    # The exact per-axis factors differ from `scale` by rounding; keep them so the mapping is exact.
    if (w_new, h_new) != (w, h):
        import cv2  # imported on use: the config and the core stay importable without OpenCV

        interp = cv2.INTER_AREA if scale < 1.0 else cv2.INTER_LINEAR
        resized = cv2.resize(img, (w_new, h_new), interpolation=interp)
    else:
        resized = img
    if resized.ndim == 2:
        resized = resized[:, :, None]
    pad_x, pad_y = (w_in - w_new) // 2, (h_in - h_new) // 2
    out = np.full((h_in, w_in, img.shape[2]), pad_value, dtype=img.dtype)
    out[pad_y : pad_y + h_new, pad_x : pad_x + w_new] = resized
    return out, LetterboxTransform(scale_x=w_new / w, scale_y=h_new / h, pad_x=float(pad_x), pad_y=float(pad_y), input_size=(w_in, h_in))


def crop_around(
    image: np.ndarray, center_uv: tuple[float, float], crop_size: int, pad_value: int = PAD_VALUE
) -> tuple[np.ndarray, LetterboxTransform]:
    """Square ``crop_size`` crop of ``image`` centred on ``center_uv`` at native resolution.

    Parts outside the image are filled with ``pad_value``. Returns the crop and the transform
    (scale 1, offset = -crop origin) that maps crop boxes back to the image.
    """
    if crop_size <= 0:
        raise LetterboxError(f"need a positive crop size, got {crop_size}")
    x0 = int(np.floor(center_uv[0] - crop_size / 2.0))
    y0 = int(np.floor(center_uv[1] - crop_size / 2.0))
    return crop_rect(image, x0, y0, crop_size, crop_size, pad_value)


def crop_rect(
    image: np.ndarray, x0: int, y0: int, width: int, height: int, pad_value: int = PAD_VALUE
) -> tuple[np.ndarray, LetterboxTransform]:
    """``width`` x ``height`` crop of ``image`` with its top-left corner at pixel (x0, y0), native resolution.

    Parts outside the image are filled with ``pad_value``; the transform has scale 1 and offset -origin.
    """
    img = np.asarray(image)
    if img.ndim != 3 or width <= 0 or height <= 0:
        raise LetterboxError(f"need an (H, W, C) image and a positive crop size, got {img.shape}, {width}x{height}")
    h, w = img.shape[:2]
    out = np.full((height, width, img.shape[2]), pad_value, dtype=img.dtype)
    sx0, sy0 = max(x0, 0), max(y0, 0)
    sx1, sy1 = min(x0 + width, w), min(y0 + height, h)
    if sx1 > sx0 and sy1 > sy0:
        out[sy0 - y0 : sy1 - y0, sx0 - x0 : sx1 - x0] = img[sy0:sy1, sx0:sx1]
    return out, LetterboxTransform(scale_x=1.0, scale_y=1.0, pad_x=float(-x0), pad_y=float(-y0), input_size=(width, height))
