"""SONIC's packed ZMQ wire format: pure encode/decode of the `command` and `planner` topics.

One ZMQ frame per message, byte-compatible with SONIC's deploy (NVlabs/GR00T-WholeBodyControl,
``gear_sonic/utils/teleop/zmq/zmq_planner_sender.py`` and the deploy's
``ZMQPackedMessageSubscriber`` / ``ZMQManager``)::

    [topic bytes][1280-byte JSON header, NUL-padded][binary fields, little endian, C order]

* The topic is followed directly by the header (the deploy subscribes by prefix and strips it).
* The header is ``json.dumps(header, separators=(",", ":"))`` of
  ``{"v":1,"endian":"le","count":1,"fields":[{"name":..,"dtype":..,"shape":[..]},...]}``
  padded with NUL bytes to exactly 1280 bytes.
* Fields follow in header order; an optional field is "present" when its name is in the header.
* SONIC's own planner client orders fields ``mode, movement, facing, speed, height,
  upper_body_position, upper_body_velocity, left_hand_joints, right_hand_joints, vr_position,
  vr_orientation, vr_compliance``; we emit the same order so the bytes are identical.

No zmq import here: the bridge does the IO.
"""
from __future__ import annotations

import json
import math
import struct
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from functools import lru_cache
from typing import Any

import numpy as np

HEADER_SIZE = 1280
PROTOCOL_VERSION = 1
COMMAND_TOPIC = b"command"
PLANNER_TOPIC = b"planner"
POSE_TOPIC = b"pose"

# Wire dtype name -> little-endian numpy dtype.
WIRE_DTYPES: dict[str, np.dtype] = {
    "f32": np.dtype("<f4"),
    "f64": np.dtype("<f8"),
    "i32": np.dtype("<i4"),
    "i64": np.dtype("<i8"),
    "u8": np.dtype("u1"),
    "bool": np.dtype("?"),
}
_NUMPY_TO_WIRE = {np.dtype(v).newbyteorder("="): k for k, v in WIRE_DTYPES.items()}

_I32_MIN, _I32_MAX = -(2**31), 2**31 - 1


class ProtocolError(ValueError):
    """A SONIC message that cannot be built or parsed (bad header, shape, dtype, truncation)."""


@dataclass(frozen=True)
class FieldSpec:
    """One header entry: field name, wire dtype (one of WIRE_DTYPES) and shape."""

    name: str
    dtype: str
    shape: tuple[int, ...]

    @property
    def nbytes(self) -> int:
        return math.prod(self.shape) * WIRE_DTYPES[self.dtype].itemsize


# --------------------------------------------------------------------------------------------
# Generic packing
# --------------------------------------------------------------------------------------------


def _header_json(specs: tuple[FieldSpec, ...], version: int, count: int) -> bytes:
    header = {
        "v": version,
        "endian": "le",
        "count": count,
        "fields": [{"name": s.name, "dtype": s.dtype, "shape": list(s.shape)} for s in specs],
    }
    return json.dumps(header, separators=(",", ":")).encode("utf-8")


@lru_cache(maxsize=256)
def build_header(specs: tuple[FieldSpec, ...], version: int = PROTOCOL_VERSION, count: int = 1) -> bytes:
    """The 1280-byte NUL-padded JSON header for these fields (cached: layouts repeat every tick)."""
    for s in specs:
        if s.dtype not in WIRE_DTYPES:
            raise ProtocolError(f"unknown dtype {s.dtype!r} for field {s.name!r}; valid: {sorted(WIRE_DTYPES)}")
        if len(s.shape) == 0 or any((not isinstance(d, int)) or d < 0 for d in s.shape):
            raise ProtocolError(f"field {s.name!r} needs a shape of non-negative ints, got {s.shape!r}")
    raw = _header_json(specs, version, count)
    if len(raw) > HEADER_SIZE:
        raise ProtocolError(f"header too large: {len(raw)} > {HEADER_SIZE} bytes")
    return raw.ljust(HEADER_SIZE, b"\x00")


def _as_wire_array(name: str, dtype: str | None, values: Any) -> tuple[FieldSpec, bytes]:
    if dtype is None:
        arr = np.asarray(values)
        wire = _NUMPY_TO_WIRE.get(arr.dtype.newbyteorder("="))
        if wire is None:
            raise ProtocolError(
                f"field {name!r}: numpy dtype {arr.dtype} has no wire dtype; valid: {sorted(WIRE_DTYPES)}"
            )
        dtype = wire
    elif dtype not in WIRE_DTYPES:
        raise ProtocolError(f"unknown dtype {dtype!r} for field {name!r}; valid: {sorted(WIRE_DTYPES)}")
    arr = np.ascontiguousarray(values, dtype=WIRE_DTYPES[dtype])
    if arr.ndim == 0:
        arr = arr.reshape(1)
    return FieldSpec(name, dtype, tuple(int(d) for d in arr.shape)), arr.tobytes()


def pack_fields(
    topic: bytes,
    fields: Mapping[str, Any] | Iterable[tuple[str, str, Any]],
    *,
    version: int = PROTOCOL_VERSION,
) -> bytes:
    """Pack arrays into one SONIC message.

    fields: either a mapping name -> numpy array (wire dtype inferred from the array dtype, as
    SONIC's ``pack_pose_message`` does) or an iterable of (name, wire dtype, values) triples.
    Scalars become shape [1]. Order is preserved.
    """
    if not isinstance(topic, bytes | bytearray):
        raise ProtocolError(f"topic must be bytes, got {type(topic).__name__}")
    items = (
        ((name, None, value) for name, value in fields.items())
        if isinstance(fields, Mapping)
        else fields
    )
    specs: list[FieldSpec] = []
    blobs: list[bytes] = []
    for name, dtype, value in items:
        spec, blob = _as_wire_array(name, dtype, value)
        specs.append(spec)
        blobs.append(blob)
    return bytes(topic) + build_header(tuple(specs), version, 1) + b"".join(blobs)


def split_topic(data: bytes, topic: bytes | None = None) -> tuple[bytes, int]:
    """(topic, offset of the header). With ``topic`` given it must be the prefix; otherwise the
    topic is everything before the header's opening ``{``."""
    if topic is not None:
        if not data.startswith(topic):
            raise ProtocolError(f"message does not start with topic {topic!r} (got {bytes(data[:16])!r}...)")
        return bytes(topic), len(topic)
    brace = data.find(b"{", 0, 256)
    if brace < 0:
        raise ProtocolError("no JSON header found in the first 256 bytes (garbage or truncated message)")
    return bytes(data[:brace]), brace


def decode_header(header_block: bytes) -> tuple[dict, tuple[FieldSpec, ...], bool]:
    """Parse a 1280-byte header block -> (raw header dict, field specs, big_endian)."""
    if len(header_block) < HEADER_SIZE:
        raise ProtocolError(f"truncated header: {len(header_block)} < {HEADER_SIZE} bytes")
    header, specs, big_endian = _decode_header_cached(bytes(header_block[:HEADER_SIZE]))
    return dict(header), specs, big_endian


@lru_cache(maxsize=64)  # a stream repeats a handful of layouts; JSON parsing dominates decoding
def _decode_header_cached(header_block: bytes) -> tuple[dict, tuple[FieldSpec, ...], bool]:
    nul = header_block.find(b"\x00", 0, HEADER_SIZE)
    text = header_block[: HEADER_SIZE if nul < 0 else nul]
    try:
        header = json.loads(text.decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ProtocolError(f"bad header: not valid JSON ({exc})") from None
    if not isinstance(header, dict) or not isinstance(header.get("fields"), list):
        raise ProtocolError("bad header: expected an object with a 'fields' list")
    endian = header.get("endian", "le") or "le"
    if endian not in ("le", "be"):
        raise ProtocolError(f"bad header: endian must be 'le' or 'be', got {endian!r}")
    specs = []
    for i, f in enumerate(header["fields"]):
        if not isinstance(f, dict) or not isinstance(f.get("name"), str):
            raise ProtocolError(f"bad header: field #{i} has no name")
        dtype = f.get("dtype")
        if dtype not in WIRE_DTYPES:
            raise ProtocolError(f"unknown dtype {dtype!r} for field {f['name']!r}; valid: {sorted(WIRE_DTYPES)}")
        shape = f.get("shape")
        if (
            not isinstance(shape, list)
            or len(shape) == 0
            or not all(isinstance(d, int) and not isinstance(d, bool) and d >= 0 for d in shape)
        ):
            raise ProtocolError(f"bad header: field {f['name']!r} has invalid shape {shape!r}")
        specs.append(FieldSpec(f["name"], dtype, tuple(shape)))
    return header, tuple(specs), endian == "be"


def unpack_message(data: bytes, *, topic: bytes | None = None) -> tuple[bytes, dict[str, np.ndarray]]:
    """Parse one message -> (topic, {name: array}) in header order.

    Arrays are read-only views into ``data``, in native byte order when the header says 'le'.
    Bytes after the last field are ignored, as SONIC's deploy does.
    """
    data = bytes(data) if not isinstance(data, bytes) else data
    found_topic, offset = split_topic(data, topic)
    _, specs, big_endian = decode_header(data[offset : offset + HEADER_SIZE])
    pos = offset + HEADER_SIZE
    out: dict[str, np.ndarray] = {}
    for spec in specs:
        n = spec.nbytes
        if pos + n > len(data):
            raise ProtocolError(
                f"truncated message: field {spec.name!r} needs {n} bytes at offset {pos}, "
                f"message has {len(data)}"
            )
        dt = WIRE_DTYPES[spec.dtype]
        if big_endian:
            dt = dt.newbyteorder(">")
        out[spec.name] = np.frombuffer(data, dtype=dt, count=n // dt.itemsize, offset=pos).reshape(spec.shape)
        pos += n
    return found_topic, out


# --------------------------------------------------------------------------------------------
# Typed messages
# --------------------------------------------------------------------------------------------


def _f32(value: float) -> float:
    """Round to what the wire carries (f32), so decode(encode(m)) == m exactly."""
    with np.errstate(over="ignore"):
        return float(np.float32(value))


def _f32_vector(name: str, values: Any, size: int) -> np.ndarray:
    with np.errstate(over="ignore", invalid="ignore"):
        try:
            arr = np.array(values, dtype="<f4").reshape(-1)
        except (TypeError, ValueError) as exc:
            raise ProtocolError(f"{name} must be {size} numbers: {exc}") from None
    if arr.size != size:
        raise ProtocolError(f"{name} must have {size} values, got shape {np.shape(values)}")
    arr.flags.writeable = False
    return arr


@dataclass(frozen=True)
class CommandMessage:
    """The `command` topic: start/stop pulses (OR-accumulated by the deploy) and the mode switch.

    start: start control; stop: stop control; planner: True = planner mode, False = streamed pose
    delta_heading: optional yaw offset relative to the heading command [rad] (f32 on the wire)
    """

    start: bool
    stop: bool
    planner: bool
    delta_heading: float | None = None

    def __post_init__(self) -> None:
        for name in ("start", "stop", "planner"):
            object.__setattr__(self, name, bool(getattr(self, name)))
        if self.delta_heading is not None:
            object.__setattr__(self, "delta_heading", _f32(self.delta_heading))


# Optional planner fields in SONIC's client order, with their element counts.
PLANNER_OPTIONAL_FIELDS: tuple[tuple[str, int], ...] = (
    ("upper_body_position", 17),
    ("upper_body_velocity", 17),
    ("left_hand_joints", 7),
    ("right_hand_joints", 7),
    ("vr_position", 9),
    ("vr_orientation", 12),
    ("vr_compliance", 3),
)
_OPTIONAL_SIZES = dict(PLANNER_OPTIONAL_FIELDS)


@dataclass(frozen=True, eq=False)
class PlannerMessage:
    """The `planner` topic: locomotion command plus optional VR 3-point upper-body targets.

    mode: SONIC locomotion mode (i32; 0 IDLE, 1 SLOW_WALK, 2 WALK, 3 RUN, ...)
    movement: planar movement direction (3,), planner frame x fwd / y left / z up [-]
    facing: facing direction (3,), same frame [-]
    speed: planar speed [m/s]; -1 = the mode's default
    height: base height [m]; -1 = SONIC's default (0.78874 m)
    vr_position: left wrist xyz, right wrist xyz, head xyz in the pelvis frame (9,) [m]
    vr_orientation: the same three as quaternions wxyz (12,) [-]
    vr_compliance: left arm, right arm, head (3,) [-]
    upper_body_position / upper_body_velocity: 17 upper-body joint targets [rad], [rad/s]
    left_hand_joints / right_hand_joints: 7 Dex3 hand joints [rad]

    Float values are stored rounded to float32 (what the wire carries); arrays are read-only.
    Non-finite values are representable on purpose: safety.clamp_planner decides what to do.
    """

    mode: int
    movement: np.ndarray
    facing: np.ndarray
    speed: float = -1.0
    height: float = -1.0
    vr_position: np.ndarray | None = None
    vr_orientation: np.ndarray | None = None
    vr_compliance: np.ndarray | None = None
    upper_body_position: np.ndarray | None = None
    upper_body_velocity: np.ndarray | None = None
    left_hand_joints: np.ndarray | None = None
    right_hand_joints: np.ndarray | None = None
    _layout: tuple[bool, ...] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        mode = self.mode
        if isinstance(mode, bool) or not isinstance(mode, int | np.integer):
            raise ProtocolError(f"mode must be an int, got {mode!r}")
        if not _I32_MIN <= int(mode) <= _I32_MAX:
            raise ProtocolError(f"mode {mode} does not fit in i32")
        object.__setattr__(self, "mode", int(mode))
        object.__setattr__(self, "movement", _f32_vector("movement", self.movement, 3))
        object.__setattr__(self, "facing", _f32_vector("facing", self.facing, 3))
        object.__setattr__(self, "speed", _f32(self.speed))
        object.__setattr__(self, "height", _f32(self.height))
        layout = []
        for name, size in PLANNER_OPTIONAL_FIELDS:
            value = getattr(self, name)
            if value is not None:
                object.__setattr__(self, name, _f32_vector(name, value, size))
            layout.append(value is not None)
        object.__setattr__(self, "_layout", tuple(layout))

    @property
    def has_vr(self) -> bool:
        """True when the VR 3-point targets are sent (SONIC then tracks them with the upper body)."""
        return self.vr_position is not None

    def arrays(self) -> dict[str, np.ndarray]:
        """All array fields present, by wire name (movement, facing and the optional ones)."""
        out = {"movement": self.movement, "facing": self.facing}
        for name, _ in PLANNER_OPTIONAL_FIELDS:
            value = getattr(self, name)
            if value is not None:
                out[name] = value
        return out

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, PlannerMessage):
            return NotImplemented
        if (self.mode, self.speed, self.height, self._layout) != (
            other.mode,
            other.speed,
            other.height,
            other._layout,
        ):
            return False
        a, b = self.arrays(), other.arrays()
        return all(np.array_equal(a[k], b[k]) for k in a)

    __hash__ = None  # type: ignore[assignment]


_PLANNER_REQUIRED_SPECS = (
    FieldSpec("mode", "i32", (1,)),
    FieldSpec("movement", "f32", (3,)),
    FieldSpec("facing", "f32", (3,)),
    FieldSpec("speed", "f32", (1,)),
    FieldSpec("height", "f32", (1,)),
)
_MODE = struct.Struct("<i")
_SPEED_HEIGHT = struct.Struct("<ff")


@lru_cache(maxsize=128)
def _planner_header(layout: tuple[bool, ...]) -> bytes:
    specs = list(_PLANNER_REQUIRED_SPECS)
    for present, (name, size) in zip(layout, PLANNER_OPTIONAL_FIELDS):
        if present:
            specs.append(FieldSpec(name, "f32", (size,)))
    return build_header(tuple(specs))


def encode_planner(msg: PlannerMessage, topic: bytes = PLANNER_TOPIC) -> bytes:
    """Bytes of one `planner` message, identical to SONIC's ``build_planner_message``."""
    parts = [
        topic,
        _planner_header(msg._layout),
        _MODE.pack(msg.mode),
        msg.movement.tobytes(),
        msg.facing.tobytes(),
        _SPEED_HEIGHT.pack(msg.speed, msg.height),
    ]
    for present, (name, _) in zip(msg._layout, PLANNER_OPTIONAL_FIELDS):
        if present:
            parts.append(getattr(msg, name).tobytes())
    return b"".join(parts)


@lru_cache(maxsize=4)
def _command_header(with_delta_heading: bool) -> bytes:
    specs = [FieldSpec("start", "u8", (1,)), FieldSpec("stop", "u8", (1,)), FieldSpec("planner", "u8", (1,))]
    if with_delta_heading:
        specs.append(FieldSpec("delta_heading", "f32", (1,)))
    return build_header(tuple(specs))


def encode_command(msg: CommandMessage, topic: bytes = COMMAND_TOPIC) -> bytes:
    """Bytes of one `command` message, identical to SONIC's ``build_command_message``."""
    payload = bytes((int(msg.start), int(msg.stop), int(msg.planner)))
    if msg.delta_heading is not None:
        payload += struct.pack("<f", msg.delta_heading)
    return topic + _command_header(msg.delta_heading is not None) + payload


def _flag(fields: dict[str, np.ndarray], name: str) -> bool:
    arr = fields[name]
    if arr.dtype.kind not in "biu":
        raise ProtocolError(f"command field {name!r} must be u8, bool or i32, got {arr.dtype}")
    if arr.size < 1:
        raise ProtocolError(f"command field {name!r} is empty")
    return bool(arr.reshape(-1)[0] != 0)


def decode_command(data: bytes, *, topic: bytes = COMMAND_TOPIC) -> CommandMessage:
    """Parse a `command` message (start/stop/planner required, as in the deploy)."""
    _, fields = unpack_message(data, topic=topic)
    missing = [n for n in ("start", "stop", "planner") if n not in fields]
    if missing:
        raise ProtocolError(f"command message missing fields {missing} (need: start, stop, planner)")
    delta = fields.get("delta_heading")
    if delta is not None and (delta.dtype.kind != "f" or delta.size != 1):
        raise ProtocolError(f"delta_heading must be one float, got {delta.dtype} shape {delta.shape}")
    return CommandMessage(
        start=_flag(fields, "start"),
        stop=_flag(fields, "stop"),
        planner=_flag(fields, "planner"),
        delta_heading=None if delta is None else float(delta.reshape(-1)[0]),
    )


def _float_field(fields: dict[str, np.ndarray], name: str, size: int) -> np.ndarray:
    arr = fields[name]
    if arr.dtype.kind != "f":
        raise ProtocolError(f"planner field {name!r} must be f32 or f64, got {arr.dtype}")
    if arr.size != size:
        raise ProtocolError(f"planner field {name!r} must have {size} values, got shape {arr.shape}")
    return arr.reshape(size)


def decode_planner(data: bytes, *, topic: bytes = PLANNER_TOPIC) -> PlannerMessage:
    """Parse a `planner` message. mode, movement and facing are required (as in the deploy);
    speed/height default to -1; optional fields are present when named in the header."""
    _, fields = unpack_message(data, topic=topic)
    missing = [n for n in ("mode", "movement", "facing") if n not in fields]
    if missing:
        raise ProtocolError(f"planner message missing required fields {missing}")
    mode = fields["mode"]
    if mode.dtype.kind not in "iu" or mode.size != 1:
        raise ProtocolError(f"planner field 'mode' must be one i32, got {mode.dtype} shape {mode.shape}")
    kwargs: dict[str, Any] = {
        "mode": int(mode.reshape(-1)[0]),
        "movement": _float_field(fields, "movement", 3),
        "facing": _float_field(fields, "facing", 3),
    }
    for name in ("speed", "height"):
        if name in fields:
            kwargs[name] = float(_float_field(fields, name, 1)[0])
    for name, size in PLANNER_OPTIONAL_FIELDS:
        if name in fields:
            kwargs[name] = _float_field(fields, name, size)
    return PlannerMessage(**kwargs)
