"""Tests for pipeline.perception.frontend: what the front end turns into 3D measurements."""
from __future__ import annotations

import numpy as np

from pipeline.perception.detection import Detection
from pipeline.perception.detector import DetectionSet
from pipeline.perception.frontend import PerceptionConfig, PerceptionFrontend
from pipeline.perception.geometry import CameraIntrinsics
from pipeline.sources.base import RgbdFrame


class _ScriptedDetector:
    """Returns the ball's box on the frames listed, nothing on the others."""

    def __init__(self, box: np.ndarray, frames_with_ball: set[int]) -> None:
        self.box, self.frames, self.calls = box, frames_with_ball, 0

    def detect(self, rgb, search_center_uv=None, candidate_mask=None) -> DetectionSet:
        k, self.calls = self.calls, self.calls + 1
        dets = [Detection(box=self.box.copy(), confidence=0.9)] if k in self.frames else []
        return DetectionSet(detections=dets, mode="crop" if search_center_uv is not None else "native", transform=None)


def _frame(k: int, intr: CameraIntrinsics, u: float, v: float, r_px: float, z_m: float) -> RgbdFrame:
    rgb = np.full((intr.height, intr.width, 3), 90, dtype=np.uint8)
    yy, xx = np.mgrid[0 : intr.height, 0 : intr.width]
    disk = (xx + 0.5 - u) ** 2 + (yy + 0.5 - v) ** 2 <= r_px**2
    rgb[disk] = (205, 240, 50)  # tennis-ball yellow-green
    depth = np.full((intr.height, intr.width), 12.0, dtype=np.float32)
    depth[disk] = z_m
    return RgbdFrame(t_s=0.01 * k, rgb=rgb, depth_m=depth, intrinsics=intr, frame_id=k, metadata={})


def test_a_frame_the_track_only_extrapolates_through_gives_no_3d_measurement():
    intr = CameraIntrinsics.d455(424, 240)
    z = 3.0
    r_px = intr.fx * 0.0335 / z
    u, v = 212.0, 120.0
    box = np.array([u - r_px, v - r_px, u + r_px, v + r_px])
    for measure_extrapolated, expect in ((False, [True, True, False, False, True]), (True, [True] * 5)):
        frontend = PerceptionFrontend(PerceptionConfig(measure_extrapolated=measure_extrapolated),
                                      detector=_ScriptedDetector(box, {0, 1, 4}))  # fmt: skip
        got = []
        for k in range(5):
            result = frontend.process(_frame(k, intr, u, v, r_px, z), np.eye(4))
            assert result.tracked is not None and result.tracked.extrapolated == (k in (2, 3))
            got.append(result.measurement is not None)
        assert got == expect


class _ScoredDetector:
    """Returns the ball's box with the scripted confidence of each call, in the mode the real detector would use."""

    def __init__(self, box: np.ndarray, confidences: list[float]) -> None:
        self.box, self.confidences, self.calls = box, confidences, 0

    def detect(self, rgb, search_center_uv=None, candidate_mask=None) -> DetectionSet:
        conf, self.calls = self.confidences[self.calls], self.calls + 1
        mode = "crop" if search_center_uv is not None else "colour"
        return DetectionSet(detections=[Detection(box=self.box.copy(), confidence=conf, source=f"net-{mode}")],
                            mode=mode, transform=None)  # fmt: skip


def test_front_end_gates_acquisition_harder_than_tracked_crops():
    from pipeline.perception.task_filter import TaskFilterConfig

    intr = CameraIntrinsics.d455(424, 240)
    z, u, v = 3.0, 212.0, 120.0
    r_px = intr.fx * 0.0335 / z
    box = np.array([u - r_px, v - r_px, u + r_px, v + r_px])
    config = PerceptionConfig(task_filter=TaskFilterConfig(min_confidence=0.45, acquisition_min_confidence=0.6))
    # no track: 0.5 is below the acquisition gate, 0.7 starts the track; tracked crops at 0.5 pass
    frontend = PerceptionFrontend(config, detector=_ScoredDetector(box, [0.5, 0.7, 0.5, 0.5]))
    results = [frontend.process(_frame(k, intr, u, v, r_px, z), np.eye(4)) for k in range(4)]
    assert [r.mode for r in results] == ["colour", "colour", "crop", "crop"]
    assert results[0].accepted == [] and [reason for _, reason in results[0].rejected] == ["confidence"]
    assert results[0].tracked is None
    for r in results[1:]:
        assert len(r.accepted) == 1 and r.tracked is not None and not r.tracked.extrapolated
