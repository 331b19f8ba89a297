"""Session recording to MCAP (JSON-schema channels Foxglove displays) and the reader review mode uses.

Writer: ``SessionRecorder(path)`` registers every channel in ``CHANNELS`` up front (so an empty
session still lists them), writes one JSON message per ``write(topic, t_s, payload)`` and
flushes a finished chunk at least every ``flush_interval_s`` of wall time, so a crash loses
at most about that much. Images go out as ``foxglove.CompressedImage`` (base64 JPEG).

Reader: ``load_session(path) -> SessionRecording``: messages per channel in time order, swing
events, the robot joint state nearest a time, and the trials table. A file whose writer died
(no summary, a torn last record) is read up to the last complete record and flagged
``truncated``.

Times: every payload carries ``t_s``, the runtime's clock (simulation time in simulation);
the MCAP log time is ``start_wall_time + t_s`` in nanoseconds so Foxglove shows wall dates.
"""
from __future__ import annotations

import base64
import bisect
import json
import logging
import math
import os
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

log = logging.getLogger(__name__)

RECORDING_FILE_MODE = 0o600  # sessions are readable by the operator's account only
# Size limit of one session file [bytes], default 500 MB (about 3 h 20 min at the console's ~2.5 MB/min);
# $CYBORACKET_RECORDING_MAX_MB overrides it (a positive number of megabytes, 1 MB = 1e6 bytes).
DEFAULT_MAX_BYTES = 500_000_000
MAX_MB_ENV_VAR = "CYBORACKET_RECORDING_MAX_MB"


def default_max_bytes() -> int:
    """The session size limit [bytes]: $CYBORACKET_RECORDING_MAX_MB megabytes, else DEFAULT_MAX_BYTES."""
    raw = os.environ.get(MAX_MB_ENV_VAR)
    if raw is None or raw.strip() == "":
        return DEFAULT_MAX_BYTES
    try:
        mb = float(raw)
    except ValueError:
        raise RecordingError(f"${MAX_MB_ENV_VAR} must be a positive number of megabytes, got {raw!r}") from None
    if not math.isfinite(mb) or mb <= 0:
        raise RecordingError(f"${MAX_MB_ENV_VAR} must be a positive number of megabytes, got {raw!r}")
    return int(mb * 1e6)
# Rotation of the sessions directory: the console keeps the newest sessions whose sizes add up to at most
# this budget [bytes] (default 5 GB, about 33 h at ~2.5 MB/min) and deletes older ones at start;
# $CYBORACKET_SESSIONS_MAX_MB overrides it (a positive number of megabytes).
DEFAULT_SESSIONS_MAX_BYTES = 5_000_000_000
SESSIONS_MAX_MB_ENV_VAR = "CYBORACKET_SESSIONS_MAX_MB"


def rotate_sessions(sessions_dir: str | Path, max_total_bytes: int | None = None, *, keep_newest: int = 1) -> list[Path]:
    """Delete the oldest ``*.mcap`` in sessions_dir until the rest fit in max_total_bytes; returns what was deleted.

    max_total_bytes: the budget [bytes, > 0; None: $CYBORACKET_SESSIONS_MAX_MB megabytes, else
    DEFAULT_SESSIONS_MAX_BYTES]. The keep_newest newest files are never deleted, whatever their size.
    """
    if max_total_bytes is None:
        raw = os.environ.get(SESSIONS_MAX_MB_ENV_VAR, "").strip()
        try:
            mb = float(raw) if raw else DEFAULT_SESSIONS_MAX_BYTES / 1e6
        except ValueError:
            mb = math.nan
        if not math.isfinite(mb) or mb <= 0:
            raise RecordingError(f"${SESSIONS_MAX_MB_ENV_VAR} must be a positive number of megabytes, got {raw!r}")
        max_total_bytes = int(mb * 1e6)
    if max_total_bytes <= 0:
        raise RecordingError(f"max_total_bytes must be positive, got {max_total_bytes!r}")
    d = Path(sessions_dir)
    if not d.is_dir():
        return []
    files = sorted(d.glob("*.mcap"), key=lambda p: (p.stat().st_mtime, p.name), reverse=True)  # newest first
    total, deleted = 0, []
    for i, f in enumerate(files):
        size = f.stat().st_size
        if i >= keep_newest and total + size > max_total_bytes:
            f.unlink()
            deleted.append(f)
            log.info("session rotation: deleted %s (%d bytes) to keep %s under %d bytes", f, size, d, max_total_bytes)
        else:
            total += size
    return deleted


_NUM = {"type": "number"}
_VEC = {"type": "array", "items": {"type": ["number", "null"]}}
_OBJ = {"type": "object"}
_STR = {"type": "string"}


def _schema(title: str, **props: Any) -> dict:
    return {"title": title, "type": "object", "properties": {"t_s": _NUM, **props}}


# topic -> (schema name, JSON schema). Names are part of the reader contract: add, never rename.
CHANNELS: dict[str, tuple[str, dict]] = {
    "/camera/image": ("foxglove.CompressedImage", {
        "title": "foxglove.CompressedImage", "type": "object",
        "properties": {
            "timestamp": {"type": "object", "properties": {"sec": {"type": "integer"}, "nsec": {"type": "integer"}}},
            "frame_id": _STR, "data": {"type": "string", "contentEncoding": "base64"}, "format": _STR,
        },
    }),
    "/perception/detection": ("cyboracket.Detection", _schema(
        "cyboracket.Detection", frame_id={"type": "integer"}, box=_VEC, centre_uv=_VEC, confidence=_NUM,
        p_world=_VEC, R_world=_VEC, status=_STR)),
    "/ekf/state": ("cyboracket.EkfState", _schema(
        "cyboracket.EkfState", x=_VEC, P=_VEC, confidence=_NUM, reason=_STR, mahalanobis_sq=_NUM,
        track_id={"type": "integer"})),
    "/prediction": ("cyboracket.Prediction", _schema(
        "cyboracket.Prediction", trajectory_world=_VEC, crossings=_VEC, landing_world=_VEC, landing_t_s=_NUM,
        export_ok={"type": "boolean"}, export_reasons={"type": "array", "items": _STR})),
    "/plan": ("cyboracket.Plan", _schema("cyboracket.Plan", current=_OBJ, fallback=_OBJ)),
    "/swing/events": ("cyboracket.SwingEvent", _schema("cyboracket.SwingEvent", from_phase=_STR, to_phase=_STR, reason=_STR)),
    "/sonic/planner": ("cyboracket.PlannerMessage", _schema(
        "cyboracket.PlannerMessage", mode={"type": "integer"}, movement=_VEC, facing=_VEC, speed=_NUM, height=_NUM,
        vr_position=_VEC, vr_orientation=_VEC, frame_t_s=_NUM, latency_ms=_NUM)),
    "/sonic/g1_debug": ("cyboracket.G1Debug", _schema(
        "cyboracket.G1Debug", base_trans_target=_VEC, base_quat_target=_VEC, base_quat=_VEC, base_ang_vel=_VEC,
        body_q=_VEC, body_dq=_VEC, body_q_target=_VEC)),
    "/robot/state": ("cyboracket.RobotState", _schema(
        "cyboracket.RobotState", q_joints=_VEC, T_world_pelvis=_VEC, T_world_camera=_VEC)),
    "/metrics": ("cyboracket.LoopMetrics", _schema(
        "cyboracket.LoopMetrics", rates_hz=_OBJ, jitter_ms=_OBJ, latency_ms_median=_NUM, latency_ms_p99=_NUM, counters=_OBJ)),
    "/params": ("cyboracket.ParamChange", _schema("cyboracket.ParamChange", values=_OBJ, source=_STR)),
    "/trials": ("cyboracket.Trial", _schema(
        "cyboracket.Trial", index={"type": "integer"}, outcome=_STR, hit={"type": "boolean"},
        returned={"type": "boolean"}, reason={"type": ["string", "null"]}, launch=_OBJ)),
    "/session": ("cyboracket.SessionEvent", _schema("cyboracket.SessionEvent", event=_STR, state=_STR, detail=_STR)),
}  # fmt: skip


# The g1_debug fields a session records (SONIC's names): the pose estimator's inputs and what calibrate-executor fits.
G1_DEBUG_FIELDS = ("base_trans_target", "base_quat_target", "base_quat", "base_ang_vel", "body_q", "body_dq", "body_q_target")


def g1_debug_payload(state: dict) -> dict:
    """The recorded part of a g1_debug map (G1_DEBUG_FIELDS that it has)."""
    return {k: state[k] for k in G1_DEBUG_FIELDS if k in state}


class RecordingError(RuntimeError):
    """A recording that cannot be written or read (unknown channel, unreadable file)."""


def to_jsonable(value: Any) -> Any:
    """Numpy arrays and scalars to lists and floats; non-finite floats to None (JSON has no NaN)."""
    if isinstance(value, np.ndarray):
        return to_jsonable(value.tolist())
    if isinstance(value, dict):
        return {str(k): to_jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [to_jsonable(v) for v in value]
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    if isinstance(value, (int, np.integer)):
        return int(value)
    if isinstance(value, (float, np.floating)):
        f = float(value)
        return f if math.isfinite(f) else None
    if value is None or isinstance(value, str):
        return value
    if hasattr(value, "name") and hasattr(value, "value"):  # enums
        return str(value.name)
    return str(value)


def _compression():
    from mcap.writer import CompressionType

    try:
        import zstandard  # noqa: F401

        return CompressionType.ZSTD
    except ImportError:
        return CompressionType.NONE


class SessionRecorder:
    """Incremental MCAP writer of one session; thread-safe, idempotent ``close``.

    max_bytes: size limit of the file [bytes, > 0; None: default_max_bytes(), 500 MB unless
        $CYBORACKET_RECORDING_MAX_MB says otherwise]. Once the bytes on disk reach it, recording stops
        (later writes are dropped, one warning is logged) and the file is closed as a valid MCAP; the
        session itself goes on. The file may pass the limit by at most one chunk (256 KiB before
        compression, written at the next flush) plus the MCAP summary.
    """

    def __init__(self, path: str | Path, *, flush_interval_s: float = 1.0, start_wall_time_s: float | None = None,
                 metadata: dict[str, str] | None = None, max_bytes: int | None = None) -> None:  # fmt: skip
        from mcap.writer import Writer

        self.max_bytes = default_max_bytes() if max_bytes is None else int(max_bytes)
        if self.max_bytes <= 0:
            raise RecordingError(f"max_bytes must be positive, got {max_bytes!r}")
        self.limit_reached = False
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.flush_interval_s = flush_interval_s
        self.start_wall_time_s = time.time() if start_wall_time_s is None else start_wall_time_s
        self._lock = threading.Lock()
        # Owner-only (RECORDING_FILE_MODE) whatever the umask: a session holds camera frames and the robot's state.
        fd = os.open(self.path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, RECORDING_FILE_MODE)
        os.fchmod(fd, RECORDING_FILE_MODE)  # O_CREAT's mode does not apply to a file that already existed
        self._file = os.fdopen(fd, "wb")
        self._writer = Writer(self._file, compression=_compression(), chunk_size=256 * 1024)
        self._writer.start(profile="", library="cyboracket")
        self._channel_ids: dict[str, int] = {}
        for topic, (name, schema) in CHANNELS.items():
            sid = self._writer.register_schema(name=name, encoding="jsonschema", data=json.dumps(schema).encode())
            self._channel_ids[topic] = self._writer.register_channel(topic=topic, message_encoding="json", schema_id=sid)
        meta = {"start_wall_time_s": repr(self.start_wall_time_s), **(metadata or {})}
        self._writer.add_metadata("session", {str(k): str(v) for k, v in meta.items()})
        self._seq: dict[str, int] = {t: 0 for t in CHANNELS}
        self.counts: dict[str, int] = {t: 0 for t in CHANNELS}
        self._last_flush = time.monotonic()
        self._closed = False
        self.writer_errors = 0
        self.flush()

    @property
    def closed(self) -> bool:
        return self._closed

    def write(self, topic: str, t_s: float, payload: dict[str, Any]) -> None:
        """One message on a channel; ``payload`` gets ``t_s`` added and is JSON-encoded."""
        if topic not in self._channel_ids:
            raise RecordingError(f"unknown channel {topic!r}; channels: {', '.join(CHANNELS)}")
        data = json.dumps(to_jsonable({"t_s": float(t_s), **payload}), allow_nan=False).encode()
        log_ns = max(0, int(round((self.start_wall_time_s + float(t_s)) * 1e9)))
        with self._lock:
            if self._closed:
                return
            self._writer.add_message(channel_id=self._channel_ids[topic], log_time=log_ns, publish_time=log_ns,
                                     data=data, sequence=self._seq[topic])  # fmt: skip
            self._seq[topic] += 1
            self.counts[topic] += 1
            if time.monotonic() - self._last_flush >= self.flush_interval_s:
                self._flush_locked()
            size = self._file.tell()
        if size >= self.max_bytes:
            self._stop_at_limit(size)

    def _stop_at_limit(self, size: int) -> None:
        """Close the file at the size limit: a warning, never an exception (the session goes on unrecorded)."""
        with self._lock:
            if self.limit_reached:
                return
            self.limit_reached = True
        log.warning("recording %s reached its size limit (%d bytes >= %d): recording stopped, the session goes on "
                    "(raise it with $%s)", self.path, size, self.max_bytes, MAX_MB_ENV_VAR)  # fmt: skip
        self.close()

    def write_image(self, t_s: float, rgb: np.ndarray, *, frame_id: str = "head_camera", quality: int = 70) -> None:
        """A (downscaled) RGB image as foxglove.CompressedImage with base64 JPEG data."""
        import cv2

        ok, jpeg = cv2.imencode(".jpg", cv2.cvtColor(np.ascontiguousarray(rgb), cv2.COLOR_RGB2BGR),
                                [int(cv2.IMWRITE_JPEG_QUALITY), quality])  # fmt: skip
        if not ok:
            raise RecordingError("JPEG encoding of a camera image failed")
        stamp = self.start_wall_time_s + float(t_s)
        sec = int(math.floor(stamp))
        self.write("/camera/image", t_s, {"timestamp": {"sec": sec, "nsec": int((stamp - sec) * 1e9)},
                                         "frame_id": frame_id, "data": base64.b64encode(jpeg.tobytes()).decode(),
                                         "format": "jpeg"})  # fmt: skip

    def flush(self) -> None:
        with self._lock:
            if not self._closed:
                self._flush_locked()

    def _flush_locked(self) -> None:
        self._writer.flush()
        self._last_flush = time.monotonic()

    def close(self) -> None:
        """Write the summary and close the file."""
        with self._lock:
            if self._closed:
                return
            self._closed = True
            try:
                self._writer.finish()
            finally:
                self._file.close()
        log.info("recording %s closed (%d messages)", self.path, sum(self.counts.values()))


# --------------------------------------------------------------------------------------- reader
@dataclass(frozen=True)
class RecordedMessage:
    """One recorded message: channel, runtime time t_s [s], MCAP log time [ns], decoded JSON payload."""

    topic: str
    t_s: float
    log_time_ns: int
    data: dict[str, Any]


@dataclass(frozen=True)
class SwingEventRecord:
    """A swing phase transition at t_s [s]."""

    t_s: float
    from_phase: str
    to_phase: str
    reason: str


@dataclass(frozen=True)
class TrialRow:
    """One trial: decided at t_s [s]; outcome "return", "hit" or the miss reason; the launch it came from."""

    index: int
    t_s: float
    outcome: str
    hit: bool
    returned: bool
    miss_reason: str | None
    launch: dict[str, Any] | None


@dataclass
class SessionRecording:
    """A loaded session: ``channels[topic]`` holds that channel's messages in time order."""

    path: Path
    channels: dict[str, list[RecordedMessage]]
    schemas: dict[str, str]
    metadata: dict[str, str] = field(default_factory=dict)
    truncated: bool = False

    @property
    def topics(self) -> list[str]:
        return sorted(self.channels)

    def messages(self, topic: str) -> list[RecordedMessage]:
        """Messages of one channel (empty list for a channel with none); RecordingError if unknown."""
        if topic not in self.channels:
            raise RecordingError(f"no channel {topic!r} in {self.path}; channels: {', '.join(self.topics)}")
        return self.channels[topic]

    @property
    def time_range_s(self) -> tuple[float, float] | None:
        times = [m.t_s for msgs in self.channels.values() for m in (msgs[:1] + msgs[-1:])]
        return (min(times), max(times)) if times else None

    def swing_events(self) -> list[SwingEventRecord]:
        return [SwingEventRecord(m.t_s, str(m.data.get("from_phase")), str(m.data.get("to_phase")),
                                 str(m.data.get("reason", ""))) for m in self.channels.get("/swing/events", [])]  # fmt: skip

    def robot_state_at(self, t_s: float) -> RecordedMessage | None:
        """The /robot/state message nearest t_s (None when the channel is empty)."""
        msgs = self.channels.get("/robot/state", [])
        if not msgs:
            return None
        times = [m.t_s for m in msgs]
        i = bisect.bisect_left(times, t_s)
        candidates = [j for j in (i - 1, i) if 0 <= j < len(msgs)]
        return msgs[min(candidates, key=lambda j: abs(times[j] - t_s))]

    def joint_state_at(self, t_s: float) -> tuple[float, np.ndarray] | None:
        """(time of the nearest robot state [s], q_joints (29,) [rad]) or None."""
        m = self.robot_state_at(t_s)
        if m is None:
            return None
        return m.t_s, np.array([np.nan if v is None else v for v in m.data["q_joints"]], dtype=float)

    def trials(self) -> list[TrialRow]:
        rows = []
        for m in self.channels.get("/trials", []):
            d = m.data
            rows.append(TrialRow(index=int(d.get("index", len(rows))), t_s=m.t_s, outcome=str(d.get("outcome")),
                                 hit=bool(d.get("hit")), returned=bool(d.get("returned")), miss_reason=d.get("reason"),
                                 launch=d.get("launch")))  # fmt: skip
        return rows


def _message(topic: str, log_time: int, data: bytes) -> RecordedMessage | None:
    try:
        payload = json.loads(data)
    except (json.JSONDecodeError, UnicodeDecodeError):
        return None
    t = payload.get("t_s") if isinstance(payload, dict) else None
    return RecordedMessage(topic, float(t) if t is not None else math.nan, int(log_time), payload)


def _read_stream(path: Path, channels: dict[str, list[RecordedMessage]], schemas: dict[str, str],
                 metadata: dict[str, str]) -> bool:  # fmt: skip
    """Record-by-record read that tolerates a torn tail; returns True when the file ended early."""
    from mcap.reader import breakup_chunk
    from mcap.records import Channel, Chunk, DataEnd, Footer, Message, Metadata, Schema
    from mcap.stream_reader import StreamReader

    schema_names: dict[int, str] = {}
    topics: dict[int, str] = {}
    ended = False

    def handle(record) -> None:
        if isinstance(record, Schema):
            schema_names[record.id] = record.name
        elif isinstance(record, Channel):
            topics[record.id] = record.topic
            channels.setdefault(record.topic, [])
            schemas[record.topic] = schema_names.get(record.schema_id, "")
        elif isinstance(record, Message) and record.channel_id in topics:
            m = _message(topics[record.channel_id], record.log_time, record.data)
            if m is not None:
                channels[m.topic].append(m)
        elif isinstance(record, Metadata):
            metadata.update(record.metadata)

    with open(path, "rb") as f:
        try:
            for record in StreamReader(f, skip_magic=False).records:
                if isinstance(record, Chunk):
                    for inner in breakup_chunk(record):
                        handle(inner)
                elif isinstance(record, (DataEnd, Footer)):
                    ended = True
                    break
                else:
                    handle(record)
        # A torn tail raises whatever the cut hits (struct.error, McapError, a zstd error): stop there.
        except Exception as exc:  # noqa: BLE001
            log.warning("recording %s ends early (%s); read up to the last complete record", path, exc)
            return True
    return not ended


def load_session(path: str | Path) -> SessionRecording:
    """Read a session MCAP file (complete or cut short by a crash)."""
    path = Path(path)
    if not path.is_file():
        raise RecordingError(f"recording {path} not found")
    channels: dict[str, list[RecordedMessage]] = {}
    schemas: dict[str, str] = {}
    metadata: dict[str, str] = {}
    truncated = _read_stream(path, channels, schemas, metadata)
    if not channels and truncated:
        raise RecordingError(f"{path} holds no readable MCAP records")
    for msgs in channels.values():
        msgs.sort(key=lambda m: (m.log_time_ns, m.t_s))
    return SessionRecording(path=path, channels=channels, schemas=schemas, metadata=metadata, truncated=truncated)
