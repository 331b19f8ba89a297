import numpy as np

from pipeline.perception.detection import Detection
from pipeline.perception.tracker import BallTracker2D, TrackerConfig

DT = 0.01


def _det(u, v, size=6.0, conf=0.9):
    return Detection(box=np.array([u - size / 2, v - size / 2, u + size / 2, v + size / 2]), confidence=conf)


def test_bridges_three_missed_frames_then_reassociates():
    tr = BallTracker2D(TrackerConfig(max_missed_frames=5))
    v_px_s = np.array([400.0, -100.0])  # 4 px/frame right, 1 up
    obs = None
    for k in range(6):
        obs = tr.update(k * DT, [_det(*(np.array([100.0, 120.0]) + v_px_s * k * DT))])
    tid = obs.track_id
    for k in range(6, 9):  # three frames without a detection
        obs = tr.update(k * DT, [])
        assert obs is not None and obs.extrapolated and obs.track_id == tid
        truth = np.array([100.0, 120.0]) + v_px_s * k * DT
        np.testing.assert_allclose(obs.center_uv, truth, atol=1.0)  # constant-velocity extrapolation
    obs = tr.update(9 * DT, [_det(*(np.array([100.0, 120.0]) + v_px_s * 9 * DT))])
    assert not obs.extrapolated and obs.track_id == tid and obs.missed_frames == 0


def test_resets_after_a_longer_gap_and_starts_a_new_track():
    tr = BallTracker2D(TrackerConfig(max_missed_frames=3))
    for k in range(4):
        obs = tr.update(k * DT, [_det(100 + 3 * k, 100)])
    tid = obs.track_id
    for k in range(4, 7):
        assert tr.update(k * DT, []).extrapolated
    assert tr.update(7 * DT, []) is None  # fourth miss: gap exceeds the bridge, track dropped
    assert not tr.active
    obs = tr.update(8 * DT, [_det(300, 50)])
    assert obs.track_id != tid and not obs.extrapolated


def test_rejects_detection_against_motion_direction_and_far_outlier():
    tr = BallTracker2D()
    for k in range(5):
        tr.update(k * DT, [_det(100 + 5 * k, 100)])  # moving +u at 5 px/frame
    # Candidates: one behind the ball (wrong direction), one far away; the right one is ahead.
    behind, far, ahead = _det(110, 100), _det(300, 200), _det(125, 100)
    obs = tr.update(5 * DT, [behind, far])
    assert obs.extrapolated
    obs = tr.update(6 * DT, [behind, far, ahead])
    assert not obs.extrapolated and abs(obs.center_uv[0] - 125) < 3.0


def test_camera_rotation_warp_keeps_the_track_on_a_ball_the_head_turns_to_follow():
    from pipeline.perception.geometry import CameraIntrinsics

    K = CameraIntrinsics.d455().K
    # A static ball seen by a camera that pans 1 deg per frame about its vertical (optical y) axis.
    p_world = np.array([0.4, 0.05, 12.0])
    tracker = BallTracker2D(TrackerConfig(gate_px=4.0, gate_size_factor=0.0, gate_speed_factor=0.0))
    R_prev = None
    for k in range(8):
        a = np.deg2rad(1.0 * k)
        R_wc = np.array([[np.cos(a), 0.0, np.sin(a)], [0.0, 1.0, 0.0], [-np.sin(a), 0.0, np.cos(a)]])
        q = K @ (R_wc.T @ p_world)
        u, v = q[:2] / q[2]
        if R_prev is not None:
            tracker.warp(K @ (R_wc.T @ R_prev) @ np.linalg.inv(K))
        obs = tracker.update(0.01 * k, [_det(u, v)])
        R_prev = R_wc
        # The ball moves ~7 px per frame in the image; a 4 px gate holds only because the warp predicts it.
        assert obs is not None and not obs.extrapolated and obs.track_id == 1
        assert np.hypot(obs.center_uv[0] - u, obs.center_uv[1] - v) < 1.0
