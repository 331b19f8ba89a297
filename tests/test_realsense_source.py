"""RealSenseSource against a fake pyrealsense2 module injected into sys.modules."""
import sys
import types

import numpy as np
import pytest

from pipeline.sources.base import CameraSource
from pipeline.sources.realsense import RealSenseConfig, RealSenseError, RealSenseSource


class _Frame:
    def __init__(self, data, t_ms, n):
        self._data, self._t, self._n = data, t_ms, n

    def __bool__(self):
        return True

    def get_data(self):
        return self._data

    def get_timestamp(self):
        return self._t

    def get_frame_number(self):
        return self._n

    def get_frame_timestamp_domain(self):
        return "hardware_clock"


def _make_fake_rs(log):
    rs = types.ModuleType("pyrealsense2")
    rs.stream = types.SimpleNamespace(depth="depth", color="color")
    rs.format = types.SimpleNamespace(z16="z16", rgb8="rgb8")

    class Config:
        def enable_stream(self, *a):
            log.append(("enable_stream",) + a)

        def enable_device(self, serial):
            log.append(("enable_device", serial))

        def enable_device_from_file(self, path, repeat):
            log.append(("from_file", path, repeat))

    intr = types.SimpleNamespace(fx=430.0, fy=431.0, ppx=420.5, ppy=241.2, width=848, height=480)

    class Profile:
        def get_device(self):
            return types.SimpleNamespace(
                first_depth_sensor=lambda: types.SimpleNamespace(get_depth_scale=lambda: 0.001),
                as_playback=lambda: types.SimpleNamespace(set_real_time=lambda rt: log.append(("real_time", rt))),
            )

        def get_stream(self, s):
            return types.SimpleNamespace(as_video_stream_profile=lambda: types.SimpleNamespace(get_intrinsics=lambda: intr))

    class Pipeline:
        n = 0

        def start(self, cfg):
            log.append(("start",))
            return Profile()

        def try_wait_for_frames(self, timeout_ms):
            Pipeline.n += 1
            if Pipeline.n > 2:
                return False, None
            depth = np.full((480, 848), 2500, np.uint16)
            rgb = np.zeros((480, 848, 3), np.uint8)
            t = 1000.0 + 11.1 * Pipeline.n
            return True, types.SimpleNamespace(color=_Frame(rgb, t, Pipeline.n), depth=_Frame(depth, t - 0.5, Pipeline.n))

        def stop(self):
            log.append(("stop",))

    class Align:
        def __init__(self, to):
            log.append(("align", to))

        def process(self, frames):
            return types.SimpleNamespace(get_color_frame=lambda: frames.color, get_depth_frame=lambda: frames.depth)

    rs.config, rs.pipeline, rs.align = Config, Pipeline, Align
    return rs


@pytest.fixture
def fake_rs(monkeypatch):
    log = []
    monkeypatch.setitem(sys.modules, "pyrealsense2", _make_fake_rs(log))
    return log


def test_reads_aligned_frames_with_device_intrinsics_and_timestamps(fake_rs):
    src = RealSenseSource()
    src.start()
    assert isinstance(src, CameraSource)
    assert ("enable_stream", "color", 848, 480, "rgb8", 90) in fake_rs and ("align", "color") in fake_rs
    assert src.intrinsics.fx == 430.0 and src.intrinsics.cy == 241.2
    f1, f2 = src.read(0.1), src.read(0.1)
    assert f1.depth_m.dtype == np.float32 and np.allclose(f1.depth_m, 2.5)  # z16 * 1 mm
    assert f2.t_s - f1.t_s == pytest.approx(0.0111)  # hardware clock, ~90 Hz
    assert f1.frame_id == 1 and f1.metadata["source"] == "realsense"
    assert src.read(0.1) is None  # timeout
    src.stop()
    src.stop()
    assert fake_rs.count(("stop",)) == 1


def test_bag_playback(fake_rs, tmp_path):
    bag = tmp_path / "rec.bag"
    bag.write_bytes(b"")
    src = RealSenseSource(RealSenseConfig(bag_path=bag))
    src.start()
    assert ("from_file", str(bag), False) in fake_rs and ("real_time", False) in fake_rs
    with pytest.raises(RealSenseError, match="not found"):
        RealSenseSource(RealSenseConfig(bag_path=tmp_path / "missing.bag")).start()


def test_missing_pyrealsense2_gives_clear_error(monkeypatch):
    monkeypatch.setitem(sys.modules, "pyrealsense2", None)
    with pytest.raises(RealSenseError, match="pyrealsense2 is not installed"):
        RealSenseSource().start()
