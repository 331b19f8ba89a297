"""Ball detector inference: a native crop around a track; without one, native windows over tennis-coloured pixels.

Modes: "crop" (a ``crop_size`` square around the track's prediction), "colour" (the windows of
``acquisition.plan_search`` over a candidate mask, one net pass each), "native" (the whole frame at
native resolution, when the mask covers most of it), "none" (an empty mask: nothing to search) and
"full" (the frame letterboxed to ``full_input_size``, used when no candidate mask is given, e.g. by
``cyboracket detect --letterbox``). Every mode maps boxes back to original-image pixels through a
``LetterboxTransform``. Acquisition candidates (modes "colour" and "native") are re-scored over
several views (``rescore_views``): without a track nothing else vets a box, and the net's score of one
view is noisy near the gate (for window scores of 0.3-0.7 on validation, the mirrored 64 px crop
differs from the window by 0.15 in median, 0.29 at p90). Weights are the ``.pt`` written by ``cyboracket train-detector``; the shipped ones live in
``pipeline/perception/weights/ball_detector.pt`` with a JSON sidecar describing their training.
"""
from __future__ import annotations

import dataclasses
import logging
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from pipeline.perception.acquisition import AcquisitionConfig, SearchPlan, plan_search
from pipeline.perception.detection import Detection
from pipeline.perception.letterbox import LetterboxTransform, crop_around, crop_rect, letterbox

log = logging.getLogger(__name__)

DEFAULT_WEIGHTS = Path(__file__).resolve().parent / "weights" / "ball_detector.pt"


class DetectorWeightsError(RuntimeError):
    """The weights file is missing or not a BallDetectorNet checkpoint."""


@dataclass(frozen=True, kw_only=True)
class DetectorConfig:
    """full_input_size: (width, height) of the letterboxed full-frame input [px], multiples of 8;
    crop_size: side of the search crop around a track [px], multiple of 8 (128 px at 848x480 holds a
    ball of up to ~60 px and the track's prediction error at 100 Hz);
    acquisition: the colour-gated native-resolution search used without a track;
    score_threshold: least heatmap score kept [-]; max_detections: most candidates per frame;
    duplicate_margin_px: a peak whose centre lies inside a stronger peak's box grown by this margin
    [input px] is the same ball (a motion-blurred ball's streak can hold two peaks) and is dropped;
    rescore_crop_px: side of the re-scoring crops of acquisition candidates [px], multiple of 8 (the
    training crop size), 0 = keep the window's score (see ``rescore_views``)."""

    full_input_size: tuple[int, int] = (424, 240)
    crop_size: int = 128
    acquisition: AcquisitionConfig = field(default_factory=AcquisitionConfig)
    score_threshold: float = 0.2
    max_detections: int = 5
    duplicate_margin_px: float = 1.0
    rescore_crop_px: int = 64


@dataclass(frozen=True, kw_only=True)
class DetectionSet:
    """Candidates of one frame: ``mode`` is "crop", "colour", "native", "none" or "full"; ``transform`` maps
    input to image pixels (the first window's in "colour" mode, None in "none"); ``plan`` is the colour gate's."""

    detections: list[Detection]
    mode: str
    transform: LetterboxTransform | None = field(repr=False)
    plan: SearchPlan | None = field(default=None, repr=False)


def suppress_duplicates(boxes: np.ndarray, scores: np.ndarray, margin_px: float) -> tuple[np.ndarray, np.ndarray]:
    """Greedy suppression for boxes (N, 4) sorted by descending score: keep a box unless its centre lies
    inside a kept box grown by ``margin_px``."""
    keep: list[int] = []
    for i, b in enumerate(boxes):
        cu, cv = (b[0] + b[2]) / 2, (b[1] + b[3]) / 2
        if not any(boxes[k][0] - margin_px <= cu <= boxes[k][2] + margin_px and boxes[k][1] - margin_px <= cv <= boxes[k][3] + margin_px
                   for k in keep):  # fmt: skip
            keep.append(i)
    return boxes[keep], scores[keep]


def load_net(weights: str | Path = DEFAULT_WEIGHTS) -> BallDetectorNet:
    import torch

    from pipeline.perception.detector_net import BallDetectorNet, DetectorNetConfig

    path = Path(weights)
    if not path.is_file():
        raise DetectorWeightsError(f"detector weights {path} not found (train them with `cyboracket train-detector`)")
    try:
        ckpt = torch.load(path, map_location="cpu", weights_only=True)
        net = BallDetectorNet(DetectorNetConfig(**ckpt["net_config"]))
        net.load_state_dict(ckpt["state_dict"])
    except Exception as exc:  # a foreign or corrupt file: say which
        raise DetectorWeightsError(f"{path} is not a BallDetectorNet checkpoint: {exc}") from exc
    return net.eval()


class BallDetector:
    """Runs ``BallDetectorNet`` on an RGB image (H, W, 3) uint8."""

    def __init__(self, config: DetectorConfig = DetectorConfig(), weights: str | Path | BallDetectorNet = DEFAULT_WEIGHTS) -> None:
        sizes = (*config.full_input_size, config.crop_size, config.rescore_crop_px)
        if any(s % 8 for s in sizes) or config.rescore_crop_px < 0:
            raise ValueError(f"input sizes must be non-negative multiples of 8, got {config.full_input_size}, {config.crop_size},"
                             f" {config.rescore_crop_px}")
        from pipeline.perception.detector_net import BallDetectorNet

        self.config = config
        self.net = weights if isinstance(weights, BallDetectorNet) else load_net(weights)
        self.net.eval()

    def _forward(self, image: np.ndarray, transform: LetterboxTransform) -> tuple[np.ndarray, np.ndarray]:
        """Boxes (N, 4) in original-image pixels and scores (N,) of one net input (h, w, 3) uint8."""
        import torch

        from pipeline.perception.detector_net import decode_output

        x = torch.from_numpy(np.ascontiguousarray(image)).permute(2, 0, 1)[None].float().div_(255.0)
        with torch.inference_mode():
            out = self.net(x)[0].numpy()
        boxes, scores = decode_output(out, self.config.score_threshold, self.config.max_detections)
        boxes, scores = suppress_duplicates(boxes, scores, self.config.duplicate_margin_px)
        return transform.boxes_to_original(boxes), scores

    def _result(self, boxes: np.ndarray, scores: np.ndarray, mode: str, transform: LetterboxTransform | None,
                plan: SearchPlan | None = None) -> DetectionSet:  # fmt: skip
        return DetectionSet(
            detections=[Detection(box=b, confidence=float(s), source=f"net-{mode}") for b, s in zip(boxes, scores)],
            mode=mode,
            transform=transform,
            plan=plan,
        )

    def _run(self, image: np.ndarray, transform: LetterboxTransform, mode: str) -> DetectionSet:
        return self._result(*self._forward(image, transform), mode, transform)

    def detect_full(self, rgb: np.ndarray) -> DetectionSet:
        """The whole frame letterboxed (usually downscaled) to ``full_input_size``."""
        image, transform = letterbox(rgb, self.config.full_input_size)
        return self._run(image, transform, "full")

    def detect_native(self, rgb: np.ndarray) -> DetectionSet:
        """The whole frame at native resolution (padded to a multiple of 8)."""
        h, w = rgb.shape[:2]
        image, transform = crop_rect(rgb, 0, 0, -(-w // 8) * 8, -(-h // 8) * 8)
        return self._run(image, transform, "native")

    def detect_crop(self, rgb: np.ndarray, center_uv: tuple[float, float]) -> DetectionSet:
        image, transform = crop_around(rgb, center_uv, self.config.crop_size)
        return self._run(image, transform, "crop")

    def rescore_views(self, rgb: np.ndarray, boxes: np.ndarray, scores: np.ndarray) -> np.ndarray:
        """Scores (N,) of candidate boxes (N, 4) in image pixels, given their window scores (N,): the mean
        heatmap logit of five views, the window's and four ``rescore_crop_px`` crops (centred on the box,
        shifted by half a cell, and the mirror images of both), each view's logit being its maximum over
        the 3x3 cells at the crop centre. Chosen on validation seeds 778 and 5 (see the weights' sidecar)."""
        size = self.config.rescore_crop_px
        if size == 0 or len(boxes) == 0:
            return scores
        import torch

        from pipeline.perception.detector_net import STRIDE

        crops, cells = [], []
        for b in boxes:
            cu, cv = (b[0] + b[2]) / 2, (b[1] + b[3]) / 2
            for shift in (0.0, STRIDE / 2):
                image, transform = crop_around(rgb, (cu + shift, cv + shift), size)
                crops.append(image)
                cells.append((int((cu + shift + transform.pad_x) // STRIDE), int((cv + shift + transform.pad_y) // STRIDE)))
        x = torch.from_numpy(np.stack(crops)).permute(0, 3, 1, 2).float().div_(255.0)  # (2N, 3, S, S)
        with torch.inference_mode():
            heat = self.net(torch.cat([x, x.flip(-1)]))[:, 0].numpy()  # (4N, S/4, S/4)
        n = len(crops)
        heat = np.concatenate([heat[:n], heat[n:, :, ::-1]])
        views = np.array([heat[j, max(iy - 1, 0) : iy + 2, max(ix - 1, 0) : ix + 2].max()
                          for j, (ix, iy) in enumerate(cells + cells)]).reshape(2, len(boxes), 2)  # fmt: skip
        p = np.clip(scores, 1e-6, 1 - 1e-6)
        logit = (np.log(p / (1 - p)) + views.sum(axis=(0, 2))) / 5.0
        return 1.0 / (1.0 + np.exp(-logit))

    def _rescored(self, rgb: np.ndarray, ds: DetectionSet) -> DetectionSet:
        boxes = np.array([d.box for d in ds.detections]).reshape(-1, 4)
        scores = self.rescore_views(rgb, boxes, np.array([d.confidence for d in ds.detections]))
        order = np.argsort(-scores, kind="stable")
        return self._result(boxes[order], scores[order], ds.mode, ds.transform, ds.plan)

    def detect_candidates(self, rgb: np.ndarray, candidate_mask: np.ndarray) -> DetectionSet:
        """Acquisition: native windows over ``candidate_mask`` (H, W) bool (see ``acquisition``), candidates
        re-scored by ``rescore_views``."""
        return self._rescored(rgb, self._search_candidates(rgb, candidate_mask))

    def _search_candidates(self, rgb: np.ndarray, candidate_mask: np.ndarray) -> DetectionSet:
        if candidate_mask.shape != rgb.shape[:2]:
            raise ValueError(f"candidate mask {candidate_mask.shape} does not match the image {rgb.shape[:2]}")
        plan = plan_search(candidate_mask, self.config.acquisition)
        if plan.dense:
            return dataclasses.replace(self.detect_native(rgb), plan=plan)
        if not plan.windows:
            return self._result(np.zeros((0, 4)), np.zeros(0), "none", None, plan)
        all_boxes, all_scores, first = [], [], None
        for win in plan.windows:
            image, transform = crop_rect(rgb, win.x0, win.y0, win.width, win.height)
            boxes, scores = self._forward(image, transform)
            all_boxes.append(boxes)
            all_scores.append(scores)
            first = first or transform
        boxes, scores = np.concatenate(all_boxes), np.concatenate(all_scores)
        order = np.argsort(-scores, kind="stable")[: self.config.max_detections * len(plan.windows)]
        boxes, scores = suppress_duplicates(boxes[order], scores[order], self.config.duplicate_margin_px)
        return self._result(boxes[: self.config.max_detections], scores[: self.config.max_detections], "colour", first, plan)

    def detect(self, rgb: np.ndarray, search_center_uv: tuple[float, float] | None = None,
               candidate_mask: np.ndarray | None = None) -> DetectionSet:  # fmt: skip
        """Crop search around ``search_center_uv`` when given (a track exists); otherwise the colour-gated
        acquisition over ``candidate_mask`` when given, else the letterboxed full frame."""
        if search_center_uv is not None:
            return self.detect_crop(rgb, search_center_uv)
        if candidate_mask is not None:
            return self.detect_candidates(rgb, candidate_mask)
        return self.detect_full(rgb)
