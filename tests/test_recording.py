"""MCAP session recording: every channel present for the mcap reader, JSON-safe payloads, crash tolerance, reader queries."""
import json
import math

import numpy as np
import pytest

from cyboracket_console.runtime.recording import CHANNELS, RecordingError, SessionRecorder, load_session


def _write(path, n=50):
    rec = SessionRecorder(path)
    for i in range(n):
        rec.write("/robot/state", i * 0.02, {"q_joints": np.full(29, float(i)), "T_world_pelvis": np.eye(4)})
    rec.write("/swing/events", 0.3, {"from_phase": "READY", "to_phase": "APPROACH", "reason": "plan"})
    rec.write("/trials", 0.9, {"index": 0, "outcome": "late", "hit": False, "returned": False, "reason": "late", "launch": {}})
    rec.write("/ekf/state", 0.1, {"x": np.array([1.0, math.nan, 2.0])})
    rec.write_image(0.2, np.full((24, 32, 3), 200, np.uint8))
    return rec


def test_mcap_reader_sees_every_channel_with_json_schemas(tmp_path):
    from mcap.reader import make_reader

    path = tmp_path / "s.mcap"
    _write(path).close()
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        topics = {c.topic: c for c in summary.channels.values()}
        assert set(topics) == set(CHANNELS)
        assert all(c.message_encoding == "json" for c in topics.values())
        assert {s.encoding for s in summary.schemas.values()} == {"jsonschema"}
        decoded = [json.loads(m.data) for _, _, m in reader.iter_messages(topics=["/ekf/state"])]
    assert decoded[0]["x"] == [1.0, None, 2.0]  # NaN becomes null: valid JSON for Foxglove


def test_reader_queries(tmp_path):
    path = tmp_path / "s.mcap"
    _write(path).close()
    rec = load_session(path)
    assert not rec.truncated
    assert len(rec.messages("/robot/state")) == 50
    times = [m.t_s for m in rec.messages("/robot/state")]
    assert times == sorted(times)
    t, q = rec.joint_state_at(0.311)
    assert t == pytest.approx(0.32) and q[0] == 16.0  # nearest sample, not the one before
    assert rec.swing_events()[0].to_phase == "APPROACH"
    assert rec.trials()[0].miss_reason == "late"
    img = rec.messages("/camera/image")[0].data
    assert img["format"] == "jpeg" and len(img["data"]) > 0
    with pytest.raises(RecordingError, match="no channel"):
        rec.messages("/nope")


def test_crash_loses_at_most_the_unflushed_tail(tmp_path):
    path = tmp_path / "crash.mcap"
    rec = SessionRecorder(path, flush_interval_s=0.0)  # flush on every write
    for i in range(30):
        rec.write("/robot/state", i * 0.01, {"q_joints": [float(i)]})
    # Simulate a crash: no finish(), and the last bytes torn off.
    rec._file.flush()
    data = path.read_bytes()
    path.write_bytes(data[:-5])
    loaded = load_session(path)
    assert loaded.truncated
    assert len(loaded.messages("/robot/state")) >= 29


def test_unknown_channel_and_missing_file(tmp_path):
    rec = SessionRecorder(tmp_path / "x.mcap")
    with pytest.raises(RecordingError, match="unknown channel"):
        rec.write("/bogus", 0.0, {})
    rec.close()
    rec.close()  # idempotent
    with pytest.raises(RecordingError, match="not found"):
        load_session(tmp_path / "missing.mcap")


def test_size_limit_stops_recording_with_a_warning_and_a_readable_file(tmp_path, caplog):
    """A tiny limit: writes past it are dropped without an exception, one warning names the file, the
    MCAP stays readable (it was closed with its summary) and the file passes the limit by at most the
    documented one chunk (256 KiB) plus summary."""
    import logging

    path = tmp_path / "s.mcap"
    limit = 20_000
    rec = SessionRecorder(path, flush_interval_s=0.0, max_bytes=limit)
    rng = np.random.default_rng(0)
    with caplog.at_level(logging.WARNING, logger="cyboracket_console.runtime.recording"):
        for i in range(400):  # ~400 x 400 B of incompressible numbers, far beyond 20 kB
            rec.write("/robot/state", i * 0.02, {"q_joints": rng.standard_normal(29), "T_world_pelvis": np.eye(4)})
    assert rec.limit_reached and rec.closed
    warnings = [r for r in caplog.records if r.levelno == logging.WARNING and "size limit" in r.getMessage()]
    assert len(warnings) == 1 and str(path) in warnings[0].getMessage()
    rec.close()  # idempotent after the limit closed it
    n = len(load_session(path).messages("/robot/state"))
    assert 0 < n < 400
    assert limit <= path.stat().st_size <= limit + 256 * 1024 + 64 * 1024


def test_size_limit_default_and_environment(monkeypatch, tmp_path):
    from cyboracket_console.runtime.recording import DEFAULT_MAX_BYTES, default_max_bytes

    monkeypatch.delenv("CYBORACKET_RECORDING_MAX_MB", raising=False)
    assert default_max_bytes() == DEFAULT_MAX_BYTES == 500_000_000
    monkeypatch.setenv("CYBORACKET_RECORDING_MAX_MB", "2.5")
    assert default_max_bytes() == 2_500_000
    for bad in ("0", "-1", "nan", "lots"):
        monkeypatch.setenv("CYBORACKET_RECORDING_MAX_MB", bad)
        with pytest.raises(RecordingError, match="CYBORACKET_RECORDING_MAX_MB"):
            default_max_bytes()
    with pytest.raises(RecordingError, match="max_bytes"):
        SessionRecorder(tmp_path / "x.mcap", max_bytes=0)
