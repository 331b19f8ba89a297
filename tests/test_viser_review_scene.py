"""Review replays the whole scene: at the cursor the console draws the recorded ball, estimate, prediction and plan, not live ones."""
from __future__ import annotations

import socket

import numpy as np
import pytest

from cyboracket_console.runtime.recording import SessionRecorder, load_session
from cyboracket_console.viser_app.review import SessionReview
from cyboracket_console.viser_app.review_scene import RecordedScene, review_plot, with_cursor
from cyboracket_console.viser_app.scene import covariance_ellipsoid
from tests.fakes_runtime import FakeRuntime

P_DIAG = np.array([0.04, 0.03, 0.02]) ** 2  # recorded position variances [m^2]


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _plan(t_hit: float, base_x: float) -> dict:
    return {"t_plan_s": 0.0, "t_hit_s": t_hit, "valid": True, "is_fallback": False, "p_world_hit": [0.4, 0.3, 0.95],
            "v_world_hit": [-10.0, 0.0, 0.0], "p_world_base_des": [base_x, 0.9, 0.0], "psi_des_rad": 0.3,
            "base_height_m": 0.79, "racket_speed_mps": 8.0, "after_bounce": True, "mode": "APPROACH", "reasons": []}  # fmt: skip


def _session(path):
    """Two balls: launch at 0 s and at 3 s; measurements every 0.1 s, one of them gated; estimate, prediction, plan."""
    rec = SessionRecorder(path)
    T = np.eye(4)
    T[:3, 3] = [0.0, 0.0, 0.79]
    for ball, t0 in enumerate((0.0, 3.0)):
        rec.write("/session", t0, {"event": "launch", "state": "running", "detail": f"trial {ball}"})
        for k in range(10):
            t = t0 + 0.1 * (k + 1)
            p = [10.0 - k - 20.0 * ball, 0.1 * ball, 1.0]
            status = "gated" if k == 4 else "updated"
            rec.write("/perception/detection", t, {"frame_id": k, "p_world": p, "R_world": list(np.eye(3).ravel() * 1e-4),
                                                   "status": status, "frame_t_s": t})  # fmt: skip
            x = p + [-10.0, 0.0, 0.0]
            P = np.zeros((6, 6))
            P[:3, :3] = np.diag(P_DIAG)
            rec.write("/ekf/state", t, {"x": x, "P": P, "confidence": 0.9, "reason": status,
                                        "mahalanobis_sq": 20.0 if status == "gated" else 1.5, "track_id": ball})  # fmt: skip
            rec.write("/prediction", t, {"trajectory_world": [p, [0.5, 0.3, 0.95], [-1.0, 0.3, 0.5]], "crossings": [[0.5, 0.3, 0.95]],
                                         "landing_world": [-1.0, 0.3, 0.0], "landing_t_s": t + 1.0, "export_ok": True,
                                         "export_reasons": []})  # fmt: skip
            rec.write("/plan", t, {"current": _plan(t0 + 1.5 + 0.01 * k, 0.2 + ball), "fallback": None})
            rec.write("/robot/state", t, {"q_joints": [0.0] * 29, "T_world_pelvis": T, "T_world_camera": T})
        rec.write("/trials", t0 + 2.0, {"index": ball, "outcome": "return", "hit": True, "returned": True, "reason": None,
                                        "launch": None, "timed_out": False})  # fmt: skip
    rec.close()
    return load_session(path)


def test_the_scene_at_a_recorded_instant_is_the_recorded_one(tmp_path):
    rec = _session(tmp_path / "s.mcap")
    live = FakeRuntime().snapshot()
    snap = RecordedScene(rec).snapshot_at(3.65, live)  # the second ball, after its 6th measurement
    # measurements: only the second ball's, up to the cursor; the gated one drawn as rejected
    assert len(snap.ball.measured_world) == 5 and len(snap.ball.rejected_world) == 1
    assert np.all(snap.ball.measured_world[:, 0] < -5.0)  # none of the first ball's (x = 1..10 m)
    np.testing.assert_allclose(snap.ball.p_world, [-15.0, 0.1, 1.0])  # the estimate recorded at 3.6 s (k = 5)
    np.testing.assert_allclose(np.diag(snap.ball.P_pos), P_DIAG)
    np.testing.assert_allclose(snap.prediction.landing_world, [-1.0, 0.3, 0.0])
    assert snap.prediction.hit_height_m == pytest.approx(0.95)  # the defaults: the recording changed nothing
    np.testing.assert_allclose(snap.plans.current.p_world_base_des, [1.2, 0.9, 0.0])
    assert snap.stats.trials == 1  # the second ball is not decided yet at 3.65 s
    # between balls (after the first ball's outcome, before the second launch) nothing stale is drawn
    idle = RecordedScene(rec).snapshot_at(2.9, live)
    assert idle.prediction is None and idle.ball.p_world is None and idle.plans.current is None


def test_review_draws_the_recorded_overlays_not_the_live_ones(tmp_path):
    from cyboracket_console.viser_app.app import ConsoleApp, ConsoleConfig

    rec = _session(tmp_path / "s.mcap")
    rt = FakeRuntime()
    app = ConsoleApp(rt, ConsoleConfig(port=_free_port()))
    try:
        panel = app.review_panel
        panel.open(SessionReview(rec))
        panel.t_s = 0.55
        panel._show()
        app.draw_once(0.0)
        sc = app.scene
        np.testing.assert_allclose(sc.estimate.position, [6.0, 0.0, 1.0])  # the estimate recorded at 0.5 s (k = 4)
        radii, _ = covariance_ellipsoid(np.diag(P_DIAG), 1)
        np.testing.assert_allclose(sorted(sc.ellipsoids[1].scale), sorted(radii * sc.ellipsoid_scale), rtol=1e-6)
        np.testing.assert_allclose(sc.footprint.points.reshape(-1, 3).mean(axis=0)[:2], [0.2, 0.9], atol=1e-5)
        assert sc.hit_plane.visible and not sc.outcome_label.visible
        assert panel.plot.image.shape[0] > 100  # the plot under the strip
        panel.exit("operator")
        app.draw_once(0.0)  # back to live: the fake runtime has no ball, so no estimate is drawn
        assert sc.estimate.position[2] < -50
    finally:
        app.stop()


def test_plot_marks_gated_points_against_the_gate(tmp_path):
    rec = _session(tmp_path / "s.mcap")
    scene = RecordedScene(rec)
    s = scene.series(0.997)
    assert s["gate"] == pytest.approx(13.93, abs=0.01)
    sigma = s["sigma_cm"][np.isfinite(s["sigma_cm"])]
    assert len(sigma) == 20 and np.isnan(s["sigma_cm"]).sum() == 1  # one break: between the two balls
    np.testing.assert_allclose(sigma, 1e2 * np.sqrt(P_DIAG.sum()))  # sqrt(tr P_pos) of every recorded step  # chi-square, 3 dof, 99.7 %
    assert s["gated"].sum() == 2 and np.all(s["d2"][s["gated"]] > s["gate"])
    # the plan error is measured against each ball's final plan: zero at its last plan, 90 ms at its first
    assert s["dt_hit_ms"][9] == pytest.approx(0.0, abs=1e-6) and s["dt_hit_ms"][0] == pytest.approx(-90.0, abs=1e-6)
    img, axis_x = review_plot(scene, (0.0, 5.0))
    assert img.ndim == 3 and img.shape[2] == 3 and 0.0 < axis_x[0] < axis_x[1] < 1.0
    cursor = with_cursor(img, axis_x, (0.0, 5.0), 2.5)
    assert (cursor == 255).all(axis=2).any() and not np.array_equal(cursor, img)
