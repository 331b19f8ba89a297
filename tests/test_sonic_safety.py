"""Safety clamps: NaN becomes a hold, out-of-range speed/height/wrist/head/quaternions are clamped."""
from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from pipeline.sonic.protocol import PlannerMessage
from pipeline.sonic.safety import (
    READY_VR_ORIENTATION,
    READY_VR_POSITION,
    SafetyLimits,
    clamp_planner,
    safe_hold_message,
)

LIMITS = SafetyLimits()
HOLD = safe_hold_message((0.0, 1.0, 0.0))
QUATS = [1, 0, 0, 0] * 3


def _msg(**kw) -> PlannerMessage:
    base = dict(mode=2, movement=[1, 0, 0], facing=[1, 0, 0], speed=1.0, height=0.75,
                vr_position=list(READY_VR_POSITION), vr_orientation=QUATS, vr_compliance=[0.5, 0.5, 0.0])
    base.update(kw)
    return PlannerMessage(**base)


def test_valid_message_passes_untouched():
    msg = _msg()
    out, report = clamp_planner(msg, LIMITS, HOLD)
    assert out is msg and report.ok


@pytest.mark.parametrize(
    "bad",
    [
        {"speed": float("nan")},
        {"height": float("inf")},
        {"movement": [np.nan, 0, 0]},
        {"facing": [1, np.inf, 0]},
        {"vr_position": [0.1] * 8 + [np.nan]},
        {"vr_orientation": [np.nan] + [0] * 11},
        {"vr_compliance": [0.5, -np.inf, 0]},
        {"upper_body_position": [0.0] * 16 + [np.nan]},
        {"speed": 1e39},  # finite in float64, inf once on the f32 wire
    ],
)
def test_non_finite_values_are_replaced_by_the_hold(bad):
    with np.errstate(over="ignore"):
        out, report = clamp_planner(_msg(**bad), LIMITS, HOLD)
    assert out is HOLD and report.held
    assert any("non-finite" in r for r in report.reasons)


@pytest.mark.parametrize(
    ("bad", "reason"),
    [
        ({"mode": 7}, "not in allowed modes"),  # lying face down: a real SONIC mode, not for tennis
        ({"mode": -3}, "not in allowed modes"),
        ({"facing": [0, 0, 1]}, "facing has no planar direction"),
        ({"vr_orientation": [0] * 4 + [1, 0, 0, 0] * 2}, "degenerate quaternion"),
        ({"vr_position": None}, "without vr_position"),
    ],
)
def test_malformed_messages_are_replaced_by_the_hold(bad, reason):
    out, report = clamp_planner(_msg(**bad), LIMITS, HOLD)
    assert out is HOLD and report.held
    assert any(reason in r for r in report.reasons), report.reasons


@pytest.mark.parametrize(
    ("mode", "speed", "expected"),
    [(2, 3.0, 2.5), (1, 1.5, 0.8), (3, 6.0, 4.0), (2, -0.4, 0.0)],
)
def test_speed_is_clamped_per_mode_and_overall(mode, speed, expected):
    out, report = clamp_planner(_msg(mode=mode, speed=speed), LIMITS, HOLD)
    assert not report.held and report.clamped_fields == ("speed",)
    assert out.speed == pytest.approx(expected)


def test_default_sentinels_pass():
    out, report = clamp_planner(_msg(speed=-1.0, height=-1.0), LIMITS, HOLD)
    assert report.ok and out.speed == -1.0 and out.height == -1.0


@pytest.mark.parametrize(("height", "expected"), [(0.3, 0.5), (1.2, 0.85), (0.5, 0.5), (0.85, 0.85)])
def test_height_is_clamped_to_range(height, expected):
    out, report = clamp_planner(_msg(height=height), LIMITS, HOLD)
    assert out.height == pytest.approx(expected)
    assert report.clamped == (height not in (0.5, 0.85))


def test_wrist_and_head_are_clamped_onto_their_boxes():
    pos = np.array(READY_VR_POSITION).reshape(3, 3)
    pos[1] = [1.4, -1.2, 0.3]  # right wrist far out in front and to the right
    pos[2] = [0.0, 0.0, 0.9]  # head too high
    out, report = clamp_planner(_msg(vr_position=pos.ravel()), LIMITS, HOLD)
    assert report.clamped_fields == ("vr_position",)
    got = out.vr_position.reshape(3, 3).astype(float)
    np.testing.assert_allclose(got[0], pos[0], atol=1e-7)  # left wrist was inside: untouched
    np.testing.assert_allclose(got[1], [0.9, -0.9, 0.3], atol=1e-6)
    np.testing.assert_allclose(got[2], [0.0, 0.0, 0.6], atol=1e-6)


def test_non_unit_quaternions_are_normalised():
    q = np.array([2.0, 0, 0, 0, 0, 0.5, 0, 0, 1, 0, 0, 0])
    out, report = clamp_planner(_msg(vr_orientation=q), LIMITS, HOLD)
    assert report.clamped_fields == ("vr_orientation",)
    np.testing.assert_allclose(np.linalg.norm(out.vr_orientation.reshape(3, 4), axis=1), 1.0, atol=1e-6)
    np.testing.assert_allclose(out.vr_orientation[4:8], [0, 1, 0, 0], atol=1e-6)


def test_directions_are_made_planar_units_and_compliance_clamped():
    out, report = clamp_planner(_msg(facing=[0, 2, 0.3], movement=[3, 0, 0], vr_compliance=[0.9, -0.1, 0.2]),
                                LIMITS, HOLD)
    assert set(report.clamped_fields) == {"facing", "movement", "vr_compliance"}
    np.testing.assert_allclose(out.facing, [0, 1, 0], atol=1e-7)
    np.testing.assert_allclose(out.movement, [1, 0, 0], atol=1e-7)
    np.testing.assert_allclose(out.vr_compliance, [0.5, 0.0, 0.2], atol=1e-7)


def test_safe_hold_is_idle_facing_and_ready_posture():
    hold = safe_hold_message(np.array([0.0, -3.0, 1.0]))
    assert hold.mode == 0 and hold.speed == -1.0 and hold.height == -1.0
    np.testing.assert_array_equal(hold.movement, [0, 0, 0])
    np.testing.assert_allclose(hold.facing, [0, -1, 0], atol=1e-7)
    np.testing.assert_allclose(np.linalg.norm(hold.vr_orientation.reshape(3, 4), axis=1), 1.0, atol=1e-6)
    np.testing.assert_allclose(hold.vr_orientation, READY_VR_ORIENTATION, atol=1e-6)
    # The hold itself must pass the default limits unchanged (ready posture inside the boxes).
    out, report = clamp_planner(hold, LIMITS, HOLD)
    assert report.ok and out is hold


def test_safe_hold_with_degenerate_facing_faces_forward():
    np.testing.assert_allclose(safe_hold_message((0.0, 0.0, 0.0)).facing, [1, 0, 0])
    np.testing.assert_allclose(safe_hold_message((np.nan, 0.0, 0.0)).facing, [1, 0, 0])


def test_limits_reject_inverted_ranges():
    with pytest.raises(ValueError, match="min_height_m"):
        SafetyLimits(min_height_m=0.9, max_height_m=0.5)
    with pytest.raises(ValueError, match="wrist box"):
        SafetyLimits(wrist_box_lo_m=(0.5, -0.9, -0.6), wrist_box_hi_m=(0.2, 0.9, 0.9))


big = st.floats(-20.0, 20.0, allow_nan=False, width=32)


@settings(max_examples=80, deadline=None)
@given(
    mode=st.sampled_from([1, 2, 3]),
    speed=big,
    height=big,
    pos=st.lists(big, min_size=9, max_size=9),
    quat=st.lists(st.floats(0.5, 2.0, width=32), min_size=12, max_size=12),
)
def test_any_finite_input_ends_inside_the_envelope(mode, speed, height, pos, quat):
    out, report = clamp_planner(_msg(mode=mode, speed=speed, height=height, vr_position=pos, vr_orientation=quat),
                                LIMITS, HOLD)
    assert not report.held
    eps = 1e-6
    assert out.speed == -1.0 or 0.0 <= out.speed <= LIMITS.speed_cap_mps(mode) + eps
    assert out.height == -1.0 or LIMITS.min_height_m - eps <= out.height <= LIMITS.max_height_m + eps
    p = out.vr_position.reshape(3, 3)
    for row, lo, hi in zip(p, (LIMITS.wrist_box_lo_m, LIMITS.wrist_box_lo_m, LIMITS.head_box_lo_m),
                           (LIMITS.wrist_box_hi_m, LIMITS.wrist_box_hi_m, LIMITS.head_box_hi_m)):
        assert np.all(row >= np.array(lo) - eps) and np.all(row <= np.array(hi) + eps)
    np.testing.assert_allclose(np.linalg.norm(out.vr_orientation.reshape(3, 4), axis=1), 1.0, atol=1e-3)
