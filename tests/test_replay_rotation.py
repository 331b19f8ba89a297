"""Recording rotation: the sessions directory keeps its newest recordings within a byte budget (beside the per-file limit)."""
from __future__ import annotations

import os

import pytest

from cyboracket_console.runtime.recording import RecordingError, rotate_sessions


def _file(path, size: int, mtime: float):
    path.write_bytes(b"\0" * size)
    os.utime(path, (mtime, mtime))
    return path


def test_oldest_sessions_go_first_until_the_rest_fit(tmp_path):
    old = _file(tmp_path / "a.mcap", 400, 1000.0)
    mid = _file(tmp_path / "b.mcap", 400, 2000.0)
    new = _file(tmp_path / "c.mcap", 400, 3000.0)
    other = _file(tmp_path / "notes.txt", 10_000, 500.0)  # not a session: never touched
    assert rotate_sessions(tmp_path, 900) == [old]  # 400 + 400 fit in 900, the third does not
    assert mid.exists() and new.exists() and other.exists()
    assert rotate_sessions(tmp_path, 900) == []  # already within budget


def test_the_newest_session_is_kept_whatever_its_size(tmp_path, monkeypatch):
    big = _file(tmp_path / "big.mcap", 5000, 3000.0)
    older = _file(tmp_path / "older.mcap", 10, 1000.0)
    monkeypatch.setenv("CYBORACKET_SESSIONS_MAX_MB", "0.001")  # 1000 bytes
    assert rotate_sessions(tmp_path) == [older]
    assert big.exists()
    monkeypatch.setenv("CYBORACKET_SESSIONS_MAX_MB", "-3")
    with pytest.raises(RecordingError, match="CYBORACKET_SESSIONS_MAX_MB"):
        rotate_sessions(tmp_path)
    assert rotate_sessions(tmp_path / "missing", 10) == []
