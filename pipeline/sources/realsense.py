"""Intel RealSense D455 source (pyrealsense2): colour + depth aligned to colour, hardware timestamps, .bag playback.

pyrealsense2 is imported only inside ``start()``, so the rest of the pipeline never needs it.
The default mode is the D455's 848x480 at 90 Hz for both streams; intrinsics are read from
the device (or the recording) after the pipeline starts.
"""
from __future__ import annotations

import logging
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from pipeline.perception.geometry import CameraIntrinsics
from pipeline.sources.base import RgbdFrame

log = logging.getLogger(__name__)


class RealSenseError(RuntimeError):
    """pyrealsense2 is missing, no device answered, or the recording cannot be opened."""


@dataclass(frozen=True, kw_only=True)
class RealSenseConfig:
    """width, height [px] and fps [Hz] of both streams; serial: device to open (None = first);
    bag_path: play this recording instead of a device; realtime_playback: pace playback in real
    time (False delivers every recorded frame)."""

    width: int = 848
    height: int = 480
    fps: int = 90
    serial: str | None = None
    bag_path: Path | None = None
    realtime_playback: bool = False


class RealSenseSource:
    """``CameraSource`` for a D455 (or a recording of one)."""

    def __init__(self, config: RealSenseConfig = RealSenseConfig()) -> None:
        self.config = config
        self._rs = None
        self._pipeline = None
        self._align = None
        self._depth_scale = 0.001
        self._intrinsics: CameraIntrinsics | None = None

    @property
    def intrinsics(self) -> CameraIntrinsics:
        if self._intrinsics is None:
            raise RealSenseError("intrinsics are known only after start()")
        return self._intrinsics

    def start(self) -> None:
        if self._pipeline is not None:
            return
        try:
            import pyrealsense2 as rs
        except ImportError as exc:
            raise RealSenseError("pyrealsense2 is not installed: pip install 'cyboracket-console[realsense]'") from exc
        cfg = rs.config()
        c = self.config
        if c.bag_path is not None:
            if not Path(c.bag_path).is_file():
                raise RealSenseError(f"recording {c.bag_path} not found")
            cfg.enable_device_from_file(str(c.bag_path), False)
        else:
            if c.serial:
                cfg.enable_device(c.serial)
            cfg.enable_stream(rs.stream.depth, c.width, c.height, rs.format.z16, c.fps)
            cfg.enable_stream(rs.stream.color, c.width, c.height, rs.format.rgb8, c.fps)
        pipeline = rs.pipeline()
        try:
            profile = pipeline.start(cfg)
        except RuntimeError as exc:
            raise RealSenseError(f"could not start the RealSense pipeline: {exc}") from exc
        device = profile.get_device()
        if c.bag_path is not None:
            device.as_playback().set_real_time(c.realtime_playback)
        self._depth_scale = float(device.first_depth_sensor().get_depth_scale())
        intr = profile.get_stream(rs.stream.color).as_video_stream_profile().get_intrinsics()
        self._intrinsics = CameraIntrinsics(fx=intr.fx, fy=intr.fy, cx=intr.ppx, cy=intr.ppy, width=intr.width, height=intr.height)
        self._align = rs.align(rs.stream.color)
        self._rs, self._pipeline = rs, pipeline
        log.info("RealSense started: %s, depth scale %.5f m", self._intrinsics, self._depth_scale)

    def read(self, timeout_s: float) -> RgbdFrame | None:
        if self._pipeline is None:
            raise RealSenseError("read() before start()")
        ok, frames = self._pipeline.try_wait_for_frames(int(max(timeout_s, 0.0) * 1000))
        if not ok:
            return None
        aligned = self._align.process(frames)
        color, depth = aligned.get_color_frame(), aligned.get_depth_frame()
        if not color or not depth:
            return None
        rgb = np.asanyarray(color.get_data())
        if rgb.ndim != 3:
            return None
        depth_m = np.asanyarray(depth.get_data()).astype(np.float32) * np.float32(self._depth_scale)
        return RgbdFrame(
            t_s=float(color.get_timestamp()) / 1000.0,  # device clock [ms] -> s (capture time)
            rgb=np.ascontiguousarray(rgb, dtype=np.uint8),
            depth_m=depth_m,
            intrinsics=self._intrinsics,
            frame_id=int(color.get_frame_number()),
            metadata={
                "source": "realsense",
                "timestamp_domain": str(color.get_frame_timestamp_domain()),
                "depth_t_s": float(depth.get_timestamp()) / 1000.0,
            },
        )

    def stop(self) -> None:
        if self._pipeline is not None:
            try:
                self._pipeline.stop()
            finally:
                self._pipeline = None
