"""The stepping legs inside the SONIC-faithful executor: planted feet in MuJoCo, the head camera on the gait's pelvis,
footsteps for display, the fall monitor's latch."""
from __future__ import annotations

import numpy as np
import pytest

from pipeline.sonic.protocol import PlannerMessage, encode_planner

SIDES = ("left", "right")


@pytest.fixture(scope="module")
def walked():
    """Walk the executor forward (WALK, 1 m/s) until the pelvis has covered 3 m; record MuJoCo's own ankle poses."""
    from sim.sonic_executor import SonicExecutor
    from sim.world import SimWorld

    world = SimWorld()
    ex = SonicExecutor(world)
    ex.reset()
    body = {s: world.model.body(f"{s}_ankle_roll_link").id for s in SIDES}
    msg = encode_planner(PlannerMessage(mode=2, movement=np.array([1.0, 0.0, 0.0]), facing=np.array([1.0, 0.0, 0.0]), speed=1.0))
    rows = []
    x0 = world.base_pose()[0, 3]
    while world.base_pose()[0, 3] - x0 < 3.0:
        assert world.t_s < 8.0, "the executor did not walk 3 m in 8 s"
        ex.receive(msg, world.t_s)
        for _ in range(10):
            world.step(1, pre_step=ex.pre_step)
            st = ex.gait_state
            rows.append((world.t_s, st.stance, {s: world.data.xpos[body[s]].copy() for s in SIDES},
                         world.base_pose(), world.head_camera_pose(), ex.footsteps()))  # fmt: skip
    return ex, world, rows


def test_planted_foot_slips_less_than_1cm_while_the_pelvis_walks_3m_in_mujoco(walked):
    _, _, rows = walked
    anchors = {s: None for s in SIDES}
    worst, stances = 0.0, 0
    for _, stance, feet, _, _, _ in rows:
        for side in SIDES:
            if stance not in ("double", side):
                anchors[side] = None
                continue
            if anchors[side] is None:
                anchors[side] = feet[side]
                stances += 1
            worst = max(worst, float(np.linalg.norm(feet[side] - anchors[side])))
    assert stances >= 8  # it really stepped, feet alternating
    assert worst < 0.01, worst


def test_the_legs_step_asymmetrically_and_the_head_camera_rides_on_the_pelvis(walked):
    ex, world, rows = walked
    q = world.joint_q()
    # Stepping: the two hip pitches differ (the stand-in's squat kept them equal).
    assert abs(q[0] - q[6]) > 1e-3
    # The camera's pose in the pelvis frame is the head's fixed mount (waist held): its world motion is the pelvis's.
    rel = [np.linalg.inv(T_pelvis) @ T_cam for *_, T_pelvis, T_cam, _ in rows[-500:]]
    assert np.ptp([r[2, 3] for r in rel]) < 0.01
    z_cam = np.array([T_cam[2, 3] for *_, T_cam, _ in rows[-1500:]])
    z_pelvis = np.array([T_pelvis[2, 3] for *_, T_pelvis, _, _ in rows[-1500:]])
    assert np.ptp(z_pelvis) > 1e-3  # the pelvis moves vertically while walking, and the camera with it
    assert np.corrcoef(z_cam, z_pelvis)[0, 1] > 0.9


def test_footsteps_report_the_planted_feet_where_mujoco_has_them(walked):
    _, _, rows = walked
    _, stance, feet, _, _, steps = rows[-1]
    planted = {side: np.array(p) for side, p, _ in steps["planted"]}
    assert set(planted) == ({"left", "right"} if stance == "double" else {stance})
    for side, p in planted.items():
        assert np.linalg.norm(p - feet[side]) < 0.01
    assert len(steps["planned"]) >= 1


def test_standing_still_is_not_a_fall_and_the_latch_resets():
    from sim.sonic_executor import SonicExecutor
    from sim.world import SimWorld

    world = SimWorld()
    ex = SonicExecutor(world)
    ex.reset()
    world.step(1000, pre_step=ex.pre_step)
    assert not ex.fell and ex.fall_time_s is None
    assert ex.feasibility_state is not None and ex.feasibility_state.zmp_distance_m < 0.0  # ZMP inside the feet


def test_the_sim_backend_reports_one_fall_event_per_fall():
    from cyboracket_console.runtime.backends import SimBackend, SimBackendConfig

    b = SimBackend(SimBackendConfig(perception="truth"))
    try:
        b.advance_to(b.now_s() + 0.05)
        assert not [e for e in b.poll_events() if e["event"] == "fall"]  # standing: no fall
        mon = b.executor.monitor
        mon.fell, mon.fall_time_s = True, b.now_s()  # what the monitor latches when the ZMP stays outside
        b.advance_to(b.now_s() + 0.02)
        b.advance_to(b.now_s() + 0.02)
        falls = [e for e in b.poll_events() if e["event"] == "fall"]
        assert len(falls) == 1 and falls[0]["t_s"] == pytest.approx(mon.fall_time_s)
    finally:
        b.close()


def test_the_executor_reaches_vr_targets_with_its_own_ik_not_the_pipelines(monkeypatch):
    """The simulator must not share the pipeline's assumptions: its arm/waist IK is sim.sonic_kinematics's."""
    from pipeline.kinematics.g1 import G1Kinematics
    from sim.sonic_executor import SonicExecutor
    from sim.world import SimWorld

    def forbidden(*args, **kwargs):
        raise AssertionError("the executor used the pipeline's IK")

    world = SimWorld()
    ex = SonicExecutor(world)
    monkeypatch.setattr(G1Kinematics, "solve_arm_ik", forbidden)
    ex.reset()
    wrist = np.array([0.35, -0.3, 0.15])
    msg = PlannerMessage(mode=0, movement=np.zeros(3), facing=np.array([1.0, 0.0, 0.0]),
                         vr_position=np.array([0.25, 0.2, 0.1, *wrist, 0.05, 0.0, 0.45]),
                         vr_orientation=np.tile([1.0, 0.0, 0.0, 0.0], 3))  # fmt: skip
    for _ in range(100):
        ex.receive(encode_planner(msg), world.t_s)
        world.step(10, pre_step=ex.pre_step)
    # Where MuJoCo has the right wrist point (right_wrist_yaw_link + SONIC's offset), in the pelvis frame.
    T_pelvis = world.base_pose()
    T_wrist = world.body_pose(world.model.body("right_wrist_yaw_link").id)
    p = np.linalg.inv(T_pelvis) @ T_wrist @ np.array([0.18, 0.025, 0.0, 1.0])
    assert np.linalg.norm(p[:3] - wrist) < 0.03, p[:3]


def test_the_sim_backend_exposes_the_footsteps_for_the_viewer():
    from cyboracket_console.runtime.backends import SimBackend, SimBackendConfig

    b = SimBackend(SimBackendConfig(perception="truth"))
    try:
        b.advance_to(b.now_s() + 0.01)
        steps = b.footsteps()
        assert {side for side, _, _ in steps["planted"]} == {"left", "right"}  # standing: both feet down
        for side, p, _ in steps["planted"]:
            p_mj = b.world.data.xpos[b.world.model.body(f"{side}_ankle_roll_link").id]
            assert np.linalg.norm(np.array(p) - p_mj) < 0.01
    finally:
        b.close()
