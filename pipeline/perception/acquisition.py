"""Where to search a frame without a track: native-resolution windows over the pixels that could be a tennis ball.

The task filter accepts a box only if its inner core holds at least one pixel of tennis
yellow-green (``task_filter.tennis_colour_mask``). So a ball the filter would accept always has
such a pixel within ``0.35 d`` of its centre, and searching only around those pixels loses no
acceptable detection while skipping everything else. The image is cut into ``cell_px`` cells; a
cell holding a tennis-coloured pixel is active; each horizontal run of active cells in a cell row
becomes one search window, grown by ``margin_px`` on every side so the detector sees the context
it was trained with (and a ball straddling a cell border lies inside the window). Windows are
searched at the camera's native resolution, where a 6.7 cm ball at 12 m is still 2.5 px wide in
the D455's 848x480 mode (half that after the 2x downscale a full-frame letterbox would need).

A frame with no tennis-coloured pixel costs the colour mask only. When more than
``dense_fraction`` of the cells are active (a yellow-green wall or court), the windows would
cover most of the frame anyway, so the whole frame is searched in one native-resolution pass.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


class AcquisitionConfigError(ValueError):
    """Cell or margin sizes that would give detector inputs off the net's 8 px grid."""


@dataclass(frozen=True, kw_only=True)
class AcquisitionConfig:
    """cell_px: side of the colour-gating cells [px], multiple of 8;
    margin_px: context added around each run of active cells [px], multiple of 4 (windows stay multiples of 8);
    dense_fraction: share of active cells above which the whole frame is searched in one pass [-]."""

    cell_px: int = 64
    margin_px: int = 16
    dense_fraction: float = 0.45

    def __post_init__(self) -> None:
        if self.cell_px <= 0 or self.cell_px % 8 or self.margin_px < 0 or self.margin_px % 4:
            raise AcquisitionConfigError(
                f"cell_px must be a positive multiple of 8 and margin_px a non-negative multiple of 4, "
                f"got {self.cell_px}, {self.margin_px}"
            )
        if not 0.0 < self.dense_fraction <= 1.0:
            raise AcquisitionConfigError(f"dense_fraction must lie in (0, 1], got {self.dense_fraction}")


@dataclass(frozen=True, kw_only=True)
class SearchWindow:
    """A native-resolution detector input: top-left corner (x0, y0) and size (width, height) [px]; may overhang the image."""

    x0: int
    y0: int
    width: int
    height: int


@dataclass(frozen=True, kw_only=True)
class SearchPlan:
    """windows: what to search; dense: search the whole frame instead; active_cells / total_cells: the colour gate's verdict."""

    windows: tuple[SearchWindow, ...]
    dense: bool
    active_cells: int
    total_cells: int

    @property
    def searched_px(self) -> int:
        """Detector input pixels of the windows (0 for a dense plan: see the frame size)."""
        return sum(w.width * w.height for w in self.windows)


def active_cells(candidate_mask: np.ndarray, cell_px: int) -> np.ndarray:
    """(rows, cols) bool grid: does cell (i, j), covering pixels [i c, (i + 1) c) x [j c, (j + 1) c), hold a candidate?"""
    mask = np.asarray(candidate_mask, dtype=bool)
    if mask.ndim != 2:
        raise AcquisitionConfigError(f"candidate mask must be (H, W), got shape {mask.shape}")
    h, w = mask.shape
    rows, cols = -(-h // cell_px), -(-w // cell_px)
    padded = np.zeros((rows * cell_px, cols * cell_px), bool)
    padded[:h, :w] = mask
    return padded.reshape(rows, cell_px, cols, cell_px).any(axis=(1, 3))


def plan_search(candidate_mask: np.ndarray, config: AcquisitionConfig = AcquisitionConfig()) -> SearchPlan:
    """Search windows covering every candidate pixel of ``candidate_mask`` (H, W) bool with ``margin_px`` of context."""
    cells = active_cells(candidate_mask, config.cell_px)
    n_active, n_total = int(cells.sum()), int(cells.size)
    if n_active > config.dense_fraction * n_total:
        return SearchPlan(windows=(), dense=True, active_cells=n_active, total_cells=n_total)
    c, m = config.cell_px, config.margin_px
    h, w = candidate_mask.shape
    windows = []
    for i, row in enumerate(cells):
        j = 0
        while j < row.size:
            if not row[j]:
                j += 1
                continue
            start = j
            while j < row.size and row[j]:
                j += 1
            x0, x1 = _clip_to_grid(start * c - m, j * c + m, w)
            y0, y1 = _clip_to_grid(i * c - m, (i + 1) * c + m, h)
            windows.append(SearchWindow(x0=x0, y0=y0, width=x1 - x0, height=y1 - y0))
    return SearchPlan(windows=tuple(windows), dense=False, active_cells=n_active, total_cells=n_total)


def _clip_to_grid(lo: int, hi: int, size: int) -> tuple[int, int]:
    """[lo, hi) clipped to the image [0, size), then grown to a multiple of 8 (inwards where the image allows)."""
    lo, hi = max(lo, 0), min(hi, size)
    span = -(-(hi - lo) // 8) * 8
    lo = max(min(lo, size - span), 0) if span <= size else 0
    return lo, lo + span
