"""`cyboracket detect`: run the ball detector and task filter on one image (optionally with depth).

The shipped detector searches the image like the front end without a track: native-resolution
windows over its tennis-coloured pixels (``--letterbox``: the whole image letterboxed to the
detector's full-frame input instead); boxes are printed in the original image's pixels.
"""
from __future__ import annotations

import argparse
import json
import logging
import sys
from pathlib import Path

log = logging.getLogger(__name__)


def register(subparsers: argparse._SubParsersAction) -> None:
    from cyboracket_console.cli import DefaultsHelpFormatter

    p = subparsers.add_parser(
        "detect",
        help="detect tennis balls in an RGB(-D) image",
        description=(
            "Run the ball detector (the shipped BallDetectorNet weights unless --weights or --onnx) and the task "
            "filter (colour, size, and with depth the geometry checks) on one image, as the front end does without a "
            "track: native-resolution windows over the tennis-coloured pixels (--letterbox: the whole image "
            "letterboxed to 424x240). Prints each accepted box in the original image's pixels with its confidence; "
            "with --depth and --intrinsics also the 3D point in the camera frame [m] and its covariance R [m^2]. "
            "Exit status 2 on unreadable input."
        ),
        formatter_class=DefaultsHelpFormatter,
    )
    p.add_argument("--rgb", type=Path, required=True, help="colour image (PNG/JPEG)")
    p.add_argument("--depth", type=Path, help="aligned depth map, .npy (H, W) in metres, 0/NaN invalid")
    p.add_argument("--intrinsics", type=float, nargs=4, metavar=("FX", "FY", "CX", "CY"), help="colour intrinsics [px]")
    p.add_argument("--weights", type=Path, help="BallDetectorNet weights (.pt) (default: the shipped pipeline/perception/weights/ball_detector.pt)")
    p.add_argument("--onnx", type=Path, help="use an Ultralytics YOLO ONNX model instead")
    p.add_argument("--class-id", type=int, default=32, help="ball class of the ONNX model (COCO sports ball = 32)")
    p.add_argument("--letterbox", action="store_true", help="search the whole image letterboxed to 424x240 instead of colour windows")
    p.add_argument("--json", action="store_true", help="print a JSON list (default: one line per detection)")
    p.set_defaults(func=run)


def _fail(message: str) -> int:
    print(f"cyboracket detect: error: {message}", file=sys.stderr)
    return 2


def run(args: argparse.Namespace) -> int:
    import cv2
    import numpy as np

    from pipeline.perception.depth import DepthEstimate, estimate_depth
    from pipeline.perception.geometry import CameraIntrinsics, measurement_in_frame
    from pipeline.perception.task_filter import TaskFilter, tennis_colour_mask

    bgr = cv2.imread(str(args.rgb), cv2.IMREAD_COLOR) if args.rgb.is_file() else None
    if bgr is None:
        return _fail(f"cannot read colour image {args.rgb}")
    rgb = cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)
    h, w = rgb.shape[:2]
    depth = intr = None
    if args.depth is not None:
        if args.intrinsics is None:
            return _fail("--depth needs --intrinsics FX FY CX CY")
        try:
            depth = np.load(args.depth, allow_pickle=False).astype(np.float32)
        except (OSError, ValueError) as exc:
            return _fail(f"cannot read depth {args.depth}: {exc}")
        if depth.shape != (h, w):
            return _fail(f"depth shape {depth.shape} does not match the image's {(h, w)}")
    if args.intrinsics is not None:
        fx, fy, cx, cy = args.intrinsics
        try:
            intr = CameraIntrinsics(fx=fx, fy=fy, cx=cx, cy=cy, width=w, height=h)
        except ValueError as exc:
            return _fail(str(exc))
    task_filter = TaskFilter()
    try:
        if args.onnx is not None:
            from pipeline.perception.onnx_detector import OnnxDetectorConfig, OnnxYoloDetector

            detector = OnnxYoloDetector(args.onnx, OnnxDetectorConfig(class_id=args.class_id))
        else:
            from pipeline.perception.detector import DEFAULT_WEIGHTS, BallDetector, DetectorConfig

            detector = BallDetector(DetectorConfig(), args.weights or DEFAULT_WEIGHTS)
        mask = None if args.letterbox or args.onnx is not None else tennis_colour_mask(rgb, task_filter.config)
        dets = detector.detect(rgb, candidate_mask=mask).detections
    except (RuntimeError, ValueError) as exc:
        return _fail(str(exc))
    accepted = task_filter.filter(dets, rgb, depth, intr).accepted
    out = []
    for det in accepted:
        item = det.to_json()
        if depth is not None and intr is not None:
            est = estimate_depth(depth, det.center_uv, det.size_px / 2, task_filter.config.depth)
            if isinstance(est, DepthEstimate):
                u, v = det.center_uv
                s_px = 0.7 + 0.08 * det.size_px
                p, R = measurement_in_frame(u, v, est.z_m, (s_px, s_px, est.sigma_z_m), intr, np.eye(4))
                item.update(p_camera=[round(float(x), 4) for x in p], R=np.round(R, 8).tolist())
        out.append(item)
    if args.json:
        print(json.dumps(out))
    else:
        for item in out:
            print(item)
    return 0
