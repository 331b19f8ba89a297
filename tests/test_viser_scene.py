"""Console scene, panels and review: geometry of the drawn overlays, robot posture, swing-phase review of a session."""
from __future__ import annotations

import socket
import time
import warnings

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from cyboracket_console.runtime import commands as cmd
from cyboracket_console.viser_app.review import (
    PHASE_COLOURS, PhaseBand, SessionReview, adjacent_swing, phase_at, phase_bands, swing_rows, timeline_strip,
)  # fmt: skip
from cyboracket_console.viser_app.scene import SceneError, covariance_ellipsoid
from pipeline.frames import make_transform, quat_wxyz_to_matrix, rot_z
from tests.fakes_runtime import FakeRuntime


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _rotation(roll: float, pitch: float, yaw: float) -> np.ndarray:
    cr, sr, cp, sp = np.cos(roll), np.sin(roll), np.cos(pitch), np.sin(pitch)
    Rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    Ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    return rot_z(yaw) @ Ry @ Rx


# --- covariance ellipsoid -------------------------------------------------------------------
def test_ellipsoid_of_known_covariance():
    R_true = _rotation(0.3, -0.5, 1.1)
    sigmas = np.array([0.02, 0.05, 0.11])  # [m]
    P = R_true @ np.diag(sigmas**2) @ R_true.T
    for n in (1, 2, 3):
        radii, R = covariance_ellipsoid(P, n)
        np.testing.assert_allclose(radii, n * sigmas, rtol=1e-9)
        for i in range(3):  # each axis is a column of the true rotation, up to sign
            assert abs(abs(R[:, i] @ R_true[:, i]) - 1.0) < 1e-9
        assert np.linalg.det(R) == pytest.approx(1.0)


@settings(max_examples=60, deadline=None)
@given(st.lists(st.floats(-3, 3), min_size=9, max_size=9), st.sampled_from([1, 2, 3]))
def test_ellipsoid_surface_has_mahalanobis_n(entries, n):
    A = np.array(entries).reshape(3, 3)
    P = A @ A.T + 1e-4 * np.eye(3)
    radii, R = covariance_ellipsoid(P, n)
    rng = np.random.default_rng(0)
    u = rng.normal(size=(20, 3))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    points = (R @ (radii[:, None] * u.T)).T  # points on the drawn ellipsoid surface
    d2 = np.einsum("ij,jk,ik->i", points, np.linalg.inv(P), points)
    np.testing.assert_allclose(d2, n**2, rtol=1e-6)


def test_ellipsoid_rejects_bad_covariance():
    with pytest.raises(SceneError, match="positive semi-definite"):
        covariance_ellipsoid(np.diag([1.0, -0.5, 1.0]), 1)
    with pytest.raises(SceneError, match="finite"):
        covariance_ellipsoid(np.full((3, 3), np.nan), 1)
    with pytest.raises(SceneError, match="3, 3"):
        covariance_ellipsoid(np.eye(2), 1)


# --- scene from snapshots --------------------------------------------------------------------
@pytest.fixture(scope="module")
def display_model():
    from sim.scene import SceneConfig, build_scene

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        model, _ = build_scene(SceneConfig())
    return model


@pytest.fixture(scope="module")
def console(display_model, tmp_path_factory):
    from cyboracket_console.viser_app.app import ConsoleApp, ConsoleConfig

    rt = FakeRuntime(rate_hz=100.0)
    rt.start()
    tmp = tmp_path_factory.mktemp("console")
    app = ConsoleApp(rt, ConsoleConfig(port=_free_port(), params_dir=tmp / "params", sessions_dir=tmp / "sessions"),
                     mj_model=display_model)  # fmt: skip
    yield app, rt
    app.stop()
    rt.close()


def _wait_for(rt, predicate, timeout_s=5.0):
    deadline = time.time() + timeout_s
    while time.time() < deadline:
        snap = rt.snapshot()
        if predicate(snap):
            return snap
        time.sleep(0.02)
    raise AssertionError("condition not reached")


def test_scene_follows_snapshot(console):
    app, rt = console
    rt.submit(cmd.Launch(p_world=(18.0, 0.3, 1.0), v_world=(-15.0, 0.0, 2.5)))
    snap = _wait_for(rt, lambda s: s.ball is not None and s.plans.current is not None and s.prediction is not None)
    app.scene.update(snap)
    sc = app.scene
    np.testing.assert_allclose(sc.estimate.position, snap.ball.p_world, atol=1e-6)
    radii, R = covariance_ellipsoid(snap.ball.P_pos, 2)
    # drawn magnified by the display scale (shown in the Display panel), never a silent distortion
    np.testing.assert_allclose(sc.ellipsoids[2].scale, radii * sc.ellipsoid_scale, rtol=1e-6)
    np.testing.assert_allclose(sc.last_sigma_m, covariance_ellipsoid(snap.ball.P_pos, 1)[0], rtol=1e-9)
    np.testing.assert_allclose(quat_wxyz_to_matrix(sc.ellipsoids[2].wxyz), R, atol=1e-6)
    assert sc.hit_plane.visible and sc.hit_plane.position[2] == pytest.approx(snap.prediction.hit_height_m)
    assert sc.hit_plane_outline.visible  # the outline at z0 reads on the court where the translucent fill does not
    np.testing.assert_allclose(sc.hit_plane_outline.points[..., 2], snap.prediction.hit_height_m, atol=1e-6)
    # footprint: drawn around the planned base position, with the heading arrow pointing along psi_des
    plan = snap.plans.current
    corners = sc.footprint.points.reshape(-1, 3)
    np.testing.assert_allclose(corners.mean(axis=0)[:2], plan.p_world_base_des[:2], atol=1e-5)
    arrow = sc.heading.points[0]
    direction = (arrow[1] - arrow[0])[:2]
    assert np.arctan2(direction[1], direction[0]) == pytest.approx(plan.psi_des_rad, abs=1e-5)
    # the fallback ghost is drawn elsewhere, in the fallback colour
    fb = sc.fallback_footprint.points.reshape(-1, 3).mean(axis=0)
    np.testing.assert_allclose(fb[:2], snap.plans.fallback.p_world_base_des[:2], atol=1e-5)
    assert tuple(sc.fallback_footprint.colors[0, 0]) == sc.style.fallback
    # trajectory: consecutive segments join up, and end where the prediction ends
    segs = sc.trajectory.points
    np.testing.assert_allclose(segs[1:, 0], segs[:-1, 1], atol=1e-5)
    np.testing.assert_allclose(segs[-1, 1], snap.prediction.trajectory_world[-1], atol=1e-4)
    # head camera frustum at the camera pose; targets as frames
    np.testing.assert_allclose(sc.frustum.position, snap.robot.T_world_camera[:3, 3], atol=1e-6)
    np.testing.assert_allclose(sc.targets["right_wrist"].position, snap.targets.T_world_right_wrist[:3, 3], atol=1e-6)
    sc.set_sigma_visible(3, False)
    app.scene.update(snap)
    assert not sc.ellipsoids[3].visible and sc.ellipsoids[1].visible
    sc.set_sigma_visible(3, True)


def test_robot_layer_places_pelvis_and_moves_arm(console):
    import mujoco

    layer = console[0].scene.robot
    T = make_transform(rot_z(0.7), np.array([1.5, -2.0, 0.75]))
    q = np.zeros(29)
    layer.set_state(q, T, None)
    pelvis = mujoco.mj_name2id(layer.model, mujoco.mjtObj.mjOBJ_BODY, "pelvis")
    np.testing.assert_allclose(layer.data.xpos[pelvis], T[:3, 3], atol=1e-9)
    np.testing.assert_allclose(layer.data.xmat[pelvis].reshape(3, 3), T[:3, :3], atol=1e-9)
    wrist = mujoco.mj_name2id(layer.model, mujoco.mjtObj.mjOBJ_BODY, "right_wrist_yaw_link")
    before = layer.data.xpos[wrist].copy()
    q[layer.model.joint("right_elbow_joint").qposadr[0] - 7] = 1.0  # hinge joints follow the 7 free-joint qpos
    layer.set_state(q, T, None)
    moved = np.linalg.norm(layer.data.xpos[wrist] - before)
    elbow = mujoco.mj_name2id(layer.model, mujoco.mjtObj.mjOBJ_BODY, "right_elbow_link")
    radius = np.linalg.norm(before - layer.data.xpos[elbow])
    # a 1 rad elbow rotation moves the wrist along a chord 2 r sin(1/2) of its circle (wrist offset from the axis <= r)
    assert 0.1 * radius < moved <= 2 * radius * np.sin(0.5) + 1e-9
    with pytest.raises(SceneError, match="29"):
        layer.set_state(np.zeros(12), T, None)


class _SteppedRuntime:
    """A runtime whose snapshot changes only when the test says: the scene thread's input, under control."""

    def __init__(self, snap) -> None:
        self.snap = snap

    def snapshot(self):
        return self.snap

    def submit(self, command) -> None:
        pass


def test_console_thread_draws_every_snapshot_once_in_order(console, monkeypatch):
    """The scene thread draws each new snapshot exactly once, in sequence order, and never a stale one twice.

    (Its wall-clock rate depends on the machine: benchmarks/console_load.py prints it.)
    """
    import dataclasses

    app, rt = console
    stepped = _SteppedRuntime(dataclasses.replace(rt.snapshot(), seq=10_000))
    drawn: list[int] = []
    real_update = app.scene.update
    monkeypatch.setattr(app.scene, "update", lambda snap, **kw: (drawn.append(snap.seq), real_update(snap, **kw)))
    monkeypatch.setattr(app, "runtime", stepped)
    app.start()
    try:
        for seq in range(10_000, 10_020):
            stepped.snap = dataclasses.replace(stepped.snap, seq=seq)
            deadline = time.time() + 30.0  # generous: the machine may be loaded; no rate is asserted
            while app.scene.last_seq != seq:
                assert time.time() < deadline, f"snapshot {seq} never drawn (last {app.scene.last_seq})"
                time.sleep(0.005)
        frames = app.frames_drawn
        deadline = time.time() + 30.0
        while app.frames_drawn < frames + 5:  # the thread keeps ticking with nothing new to draw
            assert time.time() < deadline
            time.sleep(0.01)
    finally:
        app.stop_drawing()
    assert drawn == list(range(10_000, 10_020)) and app.draw_errors == 0


def test_panels_submit_commands_only_for_user_events(console):
    app, rt = console
    n = len(rt.submitted)
    slider = app.params_panel.sliders["hit_height"]
    slider.value = 1.2  # a programmatic sync (client None) must not echo back as a command
    assert len(rt.submitted) == n
    app.launch_panel.speed.value = 20.0
    launch = app.launch_panel.manual_launch()
    assert launch.speed_mps == 20.0 and launch.azimuth_deg == app.launch_panel.azimuth.value
    path = app.params_panel.save_set("trial set")
    assert path.name == "trialset.json"
    values = app.params_panel.load_set("trialset")
    assert isinstance(rt.submitted[-1], cmd.SetParams) and rt.submitted[-1].values == values


def test_param_slider_follows_outside_changes_but_not_a_stale_runtime_value(console, monkeypatch):
    """Under load the runtime reports the old value for a while after an edit: that must not revert it."""
    import dataclasses

    import cyboracket_console.viser_app.panels as panels

    from cyboracket_console.params import DEFAULT_REGISTRY

    app, rt = console
    # A panel of its own, so the console's drawing thread cannot update it meanwhile.
    panel = panels.ParamsPanel(app.server.gui, lambda c: None, DEFAULT_REGISTRY, app.config.params_dir)
    monkeypatch.setattr(panels, "USER_EDIT_HOLD_S", 0.0)  # no grace time: only the change test protects
    snap = rt.snapshot()
    base = dict(snap.params)
    panel.update(dataclasses.replace(snap, params=base))
    slider = panel.sliders["hit_height"]
    assert slider.value == pytest.approx(base["hit_height"])
    slider.value = base["hit_height"] + 0.05  # the operator's edit, not yet applied by the runtime
    for _ in range(3):
        panel.update(dataclasses.replace(snap, params=base))  # stale value, unchanged since last seen
    assert slider.value == pytest.approx(base["hit_height"] + 0.05)
    moved = dict(base, hit_height=base["hit_height"] - 0.1)  # changed elsewhere (API, reset, loaded set)
    panel.update(dataclasses.replace(snap, params=moved))
    assert slider.value == pytest.approx(moved["hit_height"])


# --- review ---------------------------------------------------------------------------------
class _Ev:
    def __init__(self, t_s, to_phase):
        self.t_s, self.to_phase = t_s, to_phase


class _Trial:
    def __init__(self, t_s, outcome, miss_reason=None):
        self.t_s, self.outcome, self.miss_reason = t_s, outcome, miss_reason


SWING_EVENTS = [_Ev(1.0, "APPROACH"), _Ev(1.5, "COCK"), _Ev(1.8, "CONTACT"), _Ev(2.0, "FOLLOW_THROUGH"),
                _Ev(2.2, "RECOVER"), _Ev(2.6, "READY"), _Ev(4.0, "APPROACH"), _Ev(4.4, "COCK"), _Ev(4.7, "CONTACT"),
                _Ev(4.9, "FOLLOW_THROUGH"), _Ev(5.1, "RECOVER"), _Ev(5.5, "READY")]  # fmt: skip


def test_phase_bands_cover_the_session_without_gaps():
    bands = phase_bands(SWING_EVENTS, (0.0, 6.0))
    assert bands[0] == PhaseBand(0.0, 1.0, "READY") and bands[-1] == PhaseBand(5.5, 6.0, "READY")
    for a, b in zip(bands, bands[1:]):
        assert a.t_end_s == b.t_start_s
    assert phase_at(bands, 1.9) == "CONTACT" and phase_at(bands, 3.0) == "READY"


def test_swing_rows_join_trials_and_jump():
    bands = phase_bands(SWING_EVENTS, (0.0, 6.0))
    rows = swing_rows(bands, [_Trial(2.9, "return"), _Trial(5.9, "late", "late")])
    assert [(r.t_start_s, r.t_contact_s, r.t_end_s) for r in rows] == [(1.5, 1.8, 2.6), (4.4, 4.7, 5.5)]
    assert [r.outcome for r in rows] == ["return", "late"] and rows[1].miss_reason == "late"
    assert adjacent_swing(rows, 0.0, +1) == 1.5 and adjacent_swing(rows, 1.5, +1) == 4.4
    assert adjacent_swing(rows, 4.4, +1) is None and adjacent_swing(rows, 4.4, -1) == 1.5


def test_timeline_strip_colours():
    bands = phase_bands(SWING_EVENTS, (0.0, 6.0))
    img = timeline_strip(bands, (0.0, 6.0), cursor_t_s=3.0, width=600, height=10)
    assert img.shape == (10, 600, 3)
    assert tuple(img[5, 190]) == PHASE_COLOURS["CONTACT"]  # t = 1.9 s
    assert tuple(img[5, 160]) == PHASE_COLOURS["COCK"]  # t = 1.6 s
    assert tuple(img[5, 300]) == (255, 255, 255)  # cursor


def _record_session(path):
    """A two-swing session: pelvis x = 0.05 k [m] and q[0] = 0.01 k [rad] at t = 0.1 k [s], an EKF ball flying -x."""
    from cyboracket_console.runtime.recording import SessionRecorder

    rec = SessionRecorder(path)
    for ev, prev in zip(SWING_EVENTS, [_Ev(0, "READY")] + SWING_EVENTS):
        rec.write("/swing/events", ev.t_s, {"from_phase": prev.to_phase, "to_phase": ev.to_phase, "reason": "test"})
    for k in range(61):
        t = 0.1 * k
        q = np.zeros(29)
        q[0] = 0.01 * k
        T = make_transform(rot_z(0.0), np.array([0.05 * k, 0.0, 0.79]))
        rec.write("/robot/state", t, {"q_joints": q.tolist(), "T_world_pelvis": T.tolist(), "T_world_camera": T.tolist()})
        rec.write("/ekf/state", t, {"x": [10.0 - t, 0.0, 1.0, -5.0, 0.0, 0.0], "P": np.eye(6).tolist()})
    rec.write("/trials", 2.9, {"index": 0, "outcome": "return", "hit": True, "returned": True, "reason": None})
    rec.write("/trials", 5.9, {"index": 1, "outcome": "net", "hit": True, "returned": False, "reason": "net"})
    rec.close()
    return path


def test_review_of_recorded_session(tmp_path, console):
    path = _record_session(tmp_path / "session_review.mcap")
    review = SessionReview.load(path)
    assert review.t_range_s == pytest.approx((0.0, 6.0))
    assert [r.outcome for r in review.swings] == ["return", "net"]
    q, T = review.posture_at(2.0)
    assert q[0] == pytest.approx(0.2) and T[0, 3] == pytest.approx(1.0)
    np.testing.assert_allclose(review.ball_at(2.0), [8.0, 0.0, 1.0])

    panel = console[0].review_panel
    panel.open(review)
    panel.next.on_click  # the button exists; its callback queues an action that tick() applies
    panel._actions.put(("jump", +1))
    panel.tick(0.0)
    assert panel.t_s == pytest.approx(1.5)
    np.testing.assert_allclose(panel.robot_layer.data.qpos[:3], [0.75, 0.0, 0.79], atol=1e-9)
    panel._actions.put(("speed", "2x"))
    panel._actions.put(("toggle",))
    panel.tick(0.5)
    assert panel.playing and panel.t_s == pytest.approx(2.5)
    assert "| 1 | 1.50 | 1.80 | return |" in panel.table.content


def test_backend_panel_builds_the_switch_command(console):
    from cyboracket_console.viser_app import panels

    app, rt = console
    sent = []
    panel = panels.BackendPanel(app.server.gui, sent.append, backend="sim", sonic_host="localhost",
                                command_port=5556, state_port=5557)  # fmt: skip
    panel.kind.value = "real G1 (SONIC)"
    panel.host.value = "192.168.123.164"
    panel.state_port.value = 6557
    panel._on_switch()
    assert sent == [cmd.SwitchBackend(kind="g1", sonic_host="192.168.123.164", planner_port=5556, state_port=6557)]
    panel.host.value = "not a host"
    panel._on_switch()
    assert len(sent) == 1 and "Refused" in panel.message.content


def _click(button):
    """Run a viser button's callbacks as a browser click would (an event with a client)."""
    from viser._gui_handles import GuiEvent

    for cb in list(button._impl.update_cb):
        cb(GuiEvent(client_id=1, client=object(), target=button))


def test_review_is_an_explicit_mode_that_gives_the_live_robot_back(tmp_path, console):
    """#19: after Load session the scene drew the recording forever (new tabs, E-STOP, live swings)."""
    import mujoco

    app, rt = console
    layer, panel = app.scene.robot, app.review_panel
    pelvis = mujoco.mj_name2id(layer.model, mujoco.mjtObj.mjOBJ_BODY, "pelvis")
    review = SessionReview.load(_record_session(tmp_path / "session_mode.mcap"))
    live_pelvis = lambda: rt.snapshot().robot.T_world_pelvis[:3, 3]  # noqa: E731
    rt.submit(cmd.Stop(reason="test"))  # earlier tests launched balls: start from a stopped session
    _wait_for(rt, lambda s: s.state.value in ("idle", "stopped"))

    def enter_review():
        panel.open(review)
        panel._actions.put(("jump", +1))  # the first swing starts at 1.5 s: recorded pelvis at x = 0.75 m
        app.draw_once()
        assert panel.active and panel.banner.visible and panel.back_to_live.visible
        assert "REVIEW MODE" in panel.banner.content and "session_mode.mcap" in panel.banner.content
        np.testing.assert_allclose(layer.data.xpos[pelvis], [0.75, 0.0, 0.79], atol=1e-6)

    # 1. the operator's "Back to live"
    enter_review()
    _click(panel.back_to_live)
    app.draw_once()
    assert not panel.active and not panel.banner.visible and not panel.back_to_live.visible
    assert panel.last_exit_reason == "operator" and panel.slider.disabled
    np.testing.assert_allclose(layer.data.xpos[pelvis], live_pelvis(), atol=1e-6)

    # 2. an E-STOP during review ends it: the live robot is drawn again
    enter_review()
    rt.submit(cmd.EStop(reason="test"))
    _wait_for(rt, lambda s: s.state.value == "estopped")
    app.draw_once()
    assert not panel.active and panel.last_exit_reason == "E-STOP" and not panel.banner.visible
    np.testing.assert_allclose(layer.data.xpos[pelvis], live_pelvis(), atol=1e-6)
    # a session already latched in E-STOP can still be reviewed (what happened before it?)
    enter_review()
    app.draw_once()
    assert panel.active and "estopped" in panel.banner.content
    _click(panel.exit_button)
    app.draw_once()
    assert not panel.active
    rt.submit(cmd.ClearEStop())
    _wait_for(rt, lambda s: s.state.value == "stopped")

    # 3. a live swing ends review
    enter_review()
    rt.submit(cmd.Start())
    rt.submit(cmd.Launch(p_world=(12.0, 0.0, 1.0), v_world=(-14.0, 0.0, 2.0)))
    _wait_for(rt, lambda s: s.state.value == "running" and s.swing.phase == "COCK", timeout_s=15.0)
    app.draw_once()
    assert not panel.active and "swing" in panel.last_exit_reason
    np.testing.assert_allclose(layer.data.xpos[pelvis], live_pelvis(), atol=1e-6)
    rt.submit(cmd.Stop(reason="test"))
    _wait_for(rt, lambda s: s.state.value == "stopped")


def test_default_launch_is_a_playable_standard_ball(console):
    """#19: the old default (18 m/s, 12 deg from x = 23.5 m) bounced at x = 8.9 m, 4 cm over the net: no_valid_plan."""
    from pipeline.court import Court
    from pipeline.estimation.dynamics import BallModel
    from sim.ball_machine import PRESETS, first_bounce

    from cyboracket_console.viser_app.panels import LaunchPanel

    launch = LaunchPanel(console[0].server.gui, lambda c: None).manual_launch()  # as built, before any edit
    el, az = np.radians(launch.elevation_deg), np.radians(launch.azimuth_deg)
    v0 = launch.speed_mps * np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])
    p_bounce, net_clearance_m = first_bounce(np.array(launch.origin_world), v0, BallModel(), Court())
    standard = PRESETS["standard"]
    # a ball the standard ball machine could have thrown: from its machine box, at its speeds ...
    for value, (lo, hi) in zip(launch.origin_world, (standard.x_m, standard.y_m, standard.z_m)):
        assert lo <= value <= hi
    assert standard.speed_mps[0] <= launch.speed_mps <= standard.speed_mps[1]
    # ... clearing the net by its margin and bouncing in the middle of its bounce range, towards the robot
    assert net_clearance_m >= standard.net_clearance_m
    assert p_bounce is not None and abs(p_bounce[0] - np.mean(standard.bounce_x_m)) < 0.25
    assert abs(p_bounce[1]) <= standard.lateral_band_m


def test_session_buttons_follow_the_state(console):
    """#19: Start stayed enabled while paused, beside Resume; only what applies is enabled."""
    import dataclasses

    from cyboracket_console.runtime.snapshot import SessionState
    from cyboracket_console.viser_app.panels import SessionPanel

    app, rt = console
    panel = SessionPanel(app.server.gui, lambda c: None)  # its own panel: the drawing thread cannot touch it
    snap = rt.snapshot()
    expect = {  # state: (start enabled, pause/resume enabled, its label, release e-stop enabled)
        SessionState.IDLE: (True, False, "Pause", False), SessionState.RUNNING: (False, True, "Pause", False),
        SessionState.PAUSED: (False, True, "Resume", False), SessionState.STOPPED: (True, False, "Pause", False),
        SessionState.ESTOPPED: (False, False, "Pause", True),
    }  # fmt: skip
    for state, (start, pause, label, clear) in expect.items():
        panel.update(dataclasses.replace(snap, state=state))
        assert (not panel.start.disabled, not panel.pause.disabled, panel.pause.label, not panel.clear.disabled) == (
            start, pause, label, clear), state  # fmt: skip
        assert not panel.estop.disabled and not panel.stop.disabled


def test_backend_panel_names_the_g1_model_and_disables_what_does_not_apply(console, monkeypatch, tmp_path):
    """#19: the panel said "resolved (env, mjlab or embedded)", never which model runs."""
    import os

    from cyboracket_console.viser_app import panels

    app, rt = console
    # CI sets $CYBORACKET_G1_MJCF: that file is the one the resolution order picks, and the panel names it
    env_path = os.environ.get("CYBORACKET_G1_MJCF")
    if env_path:
        assert str(os.path.realpath(env_path)) in app.backend_panel.model.content
        assert "CYBORACKET_G1_MJCF" in app.backend_panel.model.content
    monkeypatch.delenv("CYBORACKET_G1_MJCF", raising=False)
    monkeypatch.setattr("sim.g1_model.find_mjlab_g1", lambda: None)  # no mjlab: the embedded model runs
    assert "embedded primitive" in panels.describe_g1_model(None)
    missing = tmp_path / "nope.xml"
    assert "not found" in panels.describe_g1_model(str(missing)) and str(missing) in panels.describe_g1_model(str(missing))
    panel = panels.BackendPanel(app.server.gui, lambda c: None, backend="sim", sonic_host="localhost",
                                command_port=5556, state_port=5557,
                                g1_model_description=panels.describe_g1_model(None))  # fmt: skip
    assert "embedded primitive" in panel.model.content
    # simulation chosen and running: the SONIC fields and switching to the same backend do not apply
    assert panel.host.disabled and panel.state_port.disabled and panel.switch.disabled and not panel.time_mode.disabled
    panel.kind.value = "real G1 (SONIC)"
    assert not panel.host.disabled and not panel.command_port.disabled and not panel.switch.disabled
