"""SONIC wire format: exact bytes against an independent construction, round trips, bad input."""
from __future__ import annotations

import json
import struct
import subprocess
import sys

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from pipeline.sonic.protocol import (
    HEADER_SIZE,
    CommandMessage,
    PlannerMessage,
    ProtocolError,
    decode_command,
    decode_planner,
    encode_command,
    encode_planner,
    pack_fields,
    unpack_message,
)


def _sonic_header(fields: list[tuple[str, str, int]]) -> bytes:
    """The header exactly as SONIC's _build_header writes it (compact JSON, NUL padded)."""
    text = (
        '{"v":1,"endian":"le","count":1,"fields":['
        + ",".join(f'{{"name":"{n}","dtype":"{d}","shape":[{s}]}}' for n, d, s in fields)
        + "]}"
    ).encode()
    return text + b"\x00" * (HEADER_SIZE - len(text))


def test_command_bytes_match_sonic_layout_exactly():
    expected = (
        b"command"
        + _sonic_header([("start", "u8", 1), ("stop", "u8", 1), ("planner", "u8", 1)])
        + b"\x01\x00\x01"
    )
    assert encode_command(CommandMessage(start=True, stop=False, planner=True)) == expected


def test_command_with_delta_heading_appends_f32_field():
    expected = (
        b"command"
        + _sonic_header([("start", "u8", 1), ("stop", "u8", 1), ("planner", "u8", 1), ("delta_heading", "f32", 1)])
        + b"\x00\x01\x00"
        + struct.pack("<f", 0.25)
    )
    assert encode_command(CommandMessage(False, True, False, delta_heading=0.25)) == expected


def test_planner_bytes_match_sonic_layout_exactly():
    vr_pos = [0.1, 0.2, -0.25, 0.3, -0.2, -0.1, 0.02, 0.0, 0.4]
    vr_quat = [1, 0, 0, 0, 0.7071, 0, 0.7071, 0, 0.9659, 0, 0, 0.2588]
    compliance = [0.5, 0.3, 0.0]
    msg = PlannerMessage(
        mode=2,
        movement=[0.6, 0.8, 0.0],
        facing=[1.0, 0.0, 0.0],
        speed=1.5,
        height=0.72,
        vr_position=vr_pos,
        vr_orientation=vr_quat,
        vr_compliance=compliance,
    )
    header = _sonic_header(
        [
            ("mode", "i32", 1),
            ("movement", "f32", 3),
            ("facing", "f32", 3),
            ("speed", "f32", 1),
            ("height", "f32", 1),
            ("vr_position", "f32", 9),
            ("vr_orientation", "f32", 12),
            ("vr_compliance", "f32", 3),
        ]
    )
    payload = (
        struct.pack("<i", 2)
        + struct.pack("<3f", 0.6, 0.8, 0.0)
        + struct.pack("<3f", 1.0, 0.0, 0.0)
        + struct.pack("<f", 1.5)
        + struct.pack("<f", 0.72)
        + struct.pack("<9f", *vr_pos)
        + struct.pack("<12f", *vr_quat)
        + struct.pack("<3f", *compliance)
    )
    data = encode_planner(msg)
    assert data == b"planner" + header + payload
    assert len(data) == len(b"planner") + 1280 + 4 * (1 + 3 + 3 + 1 + 1 + 9 + 12 + 3)


def test_planner_optional_fields_follow_sonic_client_order():
    msg = PlannerMessage(
        0, [0, 0, 0], [1, 0, 0], vr_position=np.zeros(9), upper_body_position=np.zeros(17),
        right_hand_joints=np.zeros(7), left_hand_joints=np.ones(7), upper_body_velocity=np.zeros(17),
    )
    data = encode_planner(msg)
    header = json.loads(data[len(b"planner") : len(b"planner") + HEADER_SIZE].rstrip(b"\x00"))
    names = [f["name"] for f in header["fields"]]
    assert names == [
        "mode", "movement", "facing", "speed", "height", "upper_body_position", "upper_body_velocity",
        "left_hand_joints", "right_hand_joints", "vr_position",
    ]


finite32 = st.floats(min_value=-1e6, max_value=1e6, allow_nan=False, width=32)


def _vec(n: int):
    return st.lists(finite32, min_size=n, max_size=n)


@settings(max_examples=60, deadline=None)
@given(
    mode=st.integers(min_value=-(2**31), max_value=2**31 - 1),
    movement=_vec(3),
    facing=_vec(3),
    speed=finite32,
    height=finite32,
    vr_position=st.none() | _vec(9),
    vr_orientation=st.none() | _vec(12),
    vr_compliance=st.none() | _vec(3),
    upper=st.none() | _vec(17),
    hand=st.none() | _vec(7),
)
def test_planner_round_trip_is_exact(mode, movement, facing, speed, height, vr_position, vr_orientation,
                                     vr_compliance, upper, hand):
    msg = PlannerMessage(
        mode, movement, facing, speed, height, vr_position, vr_orientation, vr_compliance,
        upper_body_position=upper, upper_body_velocity=upper, left_hand_joints=hand, right_hand_joints=hand,
    )
    decoded = decode_planner(encode_planner(msg))
    assert decoded == msg
    np.testing.assert_array_equal(decoded.movement, np.float32(movement))


@given(start=st.booleans(), stop=st.booleans(), planner=st.booleans(), delta=st.none() | finite32)
def test_command_round_trip(start, stop, planner, delta):
    msg = CommandMessage(start, stop, planner, delta)
    assert decode_command(encode_command(msg)) == msg


def test_generic_pack_unpack_keeps_dtypes_shapes_and_order():
    fields = {
        "joint_pos": np.arange(58, dtype=np.float64).reshape(2, 29),
        "frame_index": np.array([7, 8], dtype=np.int64),
        "catch_up": np.array([1], dtype=np.uint8),
        "flag": np.array([True, False]),
        "token": np.array([1.5, -2.0], dtype=np.float32),
        "mode": np.array([3], dtype=np.int32),
    }
    topic, out = unpack_message(pack_fields(b"pose", fields))
    assert topic == b"pose"
    assert list(out) == list(fields)
    for name, arr in fields.items():
        assert out[name].dtype == arr.dtype and out[name].shape == arr.shape
        np.testing.assert_array_equal(out[name], arr)


def test_pack_fields_with_explicit_dtypes_casts_values():
    data = pack_fields(b"planner", [("mode", "i32", [1]), ("movement", "f32", [1, 0, 0]), ("facing", "f32", [1, 0, 0])])
    msg = decode_planner(data)
    assert msg.mode == 1 and msg.speed == -1.0 and msg.height == -1.0  # SONIC's defaults when absent


def test_decoder_accepts_what_the_deploy_accepts():
    # f64 floats and [1, 9] VR shapes are decoded by SONIC's zmq_manager; so are we.
    data = pack_fields(
        b"planner",
        [
            ("mode", "i32", [2]),
            ("movement", "f64", [0.0, 1.0, 0.0]),
            ("facing", "f64", [0.0, 1.0, 0.0]),
            ("speed", "f64", [1.0]),
            ("vr_position", "f32", np.ones((1, 9))),
            ("something_new", "u8", [0, 1]),  # unknown fields are ignored
        ],
    )
    msg = decode_planner(data)
    assert msg.mode == 2 and msg.speed == 1.0 and msg.height == -1.0
    np.testing.assert_array_equal(msg.vr_position, np.ones(9))


def test_big_endian_header_is_honoured():
    header = json.dumps(
        {"v": 1, "endian": "be", "count": 1, "fields": [{"name": "x", "dtype": "f32", "shape": [2]}]},
        separators=(",", ":"),
    ).encode()
    data = b"t" + header.ljust(HEADER_SIZE, b"\x00") + struct.pack(">2f", 1.5, -3.0)
    _, out = unpack_message(data)
    np.testing.assert_array_equal(out["x"], [1.5, -3.0])


@pytest.fixture
def planner_bytes() -> bytes:
    return encode_planner(PlannerMessage(1, [1, 0, 0], [1, 0, 0], 0.5, 0.7, vr_position=np.zeros(9)))


def test_truncated_payload_raises(planner_bytes):
    with pytest.raises(ProtocolError, match="truncated"):
        decode_planner(planner_bytes[:-1])


def test_truncated_header_raises(planner_bytes):
    with pytest.raises(ProtocolError, match="truncated header"):
        decode_planner(planner_bytes[:500])


def test_garbage_raises():
    with pytest.raises(ProtocolError):
        unpack_message(bytes(range(200)) * 10)
    with pytest.raises(ProtocolError, match="topic"):
        decode_planner(b"garbage" * 300)


def test_wrong_topic_raises(planner_bytes):
    with pytest.raises(ProtocolError, match="topic"):
        decode_command(planner_bytes)


def test_bad_json_header_raises():
    with pytest.raises(ProtocolError, match="bad header"):
        unpack_message(b"planner{not json" + b"\x00" * HEADER_SIZE)


def test_unknown_dtype_raises():
    header = b'{"v":1,"endian":"le","count":1,"fields":[{"name":"mode","dtype":"f16","shape":[1]}]}'
    with pytest.raises(ProtocolError, match="unknown dtype 'f16'"):
        unpack_message(b"planner" + header.ljust(HEADER_SIZE, b"\x00") + b"\x00\x00")
    with pytest.raises(ProtocolError, match="unknown dtype"):
        pack_fields(b"x", [("a", "f16", [1.0])])
    with pytest.raises(ProtocolError, match="no wire dtype"):
        pack_fields(b"x", {"a": np.zeros(2, dtype=np.complex64)})


def test_wrong_shapes_raise():
    with pytest.raises(ProtocolError, match="vr_position must have 9 values"):
        PlannerMessage(0, [0, 0, 0], [1, 0, 0], vr_position=np.zeros(8))
    with pytest.raises(ProtocolError, match="movement must have 3"):
        PlannerMessage(0, [0, 0], [1, 0, 0])
    data = pack_fields(b"planner", [("mode", "i32", [0]), ("movement", "f32", [0, 0, 0]),
                                    ("facing", "f32", [1, 0, 0]), ("vr_position", "f32", np.zeros(8))])
    with pytest.raises(ProtocolError, match="'vr_position' must have 9 values"):
        decode_planner(data)


def test_missing_required_fields_raise():
    with pytest.raises(ProtocolError, match="missing required fields"):
        decode_planner(pack_fields(b"planner", [("mode", "i32", [0]), ("movement", "f32", [0, 0, 0])]))
    with pytest.raises(ProtocolError, match="need: start, stop, planner"):
        decode_command(pack_fields(b"command", [("start", "u8", [1])]))


def test_header_overflow_is_refused():
    fields = [(f"field_with_a_rather_long_name_{i:03d}", "f32", [0.0]) for i in range(40)]
    with pytest.raises(ProtocolError, match="header too large"):
        pack_fields(b"x", fields)


def test_mode_must_be_an_i32_int():
    with pytest.raises(ProtocolError, match="i32"):
        PlannerMessage(2**31, [0, 0, 0], [1, 0, 0])
    with pytest.raises(ProtocolError, match="int"):
        PlannerMessage(1.5, [0, 0, 0], [1, 0, 0])


def test_core_modules_import_no_io_libraries():
    code = (
        "import sys, pipeline.sonic.protocol, pipeline.sonic.mapping, pipeline.sonic.safety; "
        "bad = [m for m in ('zmq', 'msgpack', 'viser', 'fastapi', 'mujoco') if m in sys.modules]; "
        "assert not bad, bad"
    )
    subprocess.run([sys.executable, "-c", code], check=True, timeout=60)
