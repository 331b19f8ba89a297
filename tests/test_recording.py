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
