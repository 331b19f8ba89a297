import numpy as np

from pipeline.perception.depth import DepthEstimate, NoDepth, estimate_depth
from pipeline.perception.geometry import d455_depth_sigma_m


def test_ignores_background_pixels_inside_the_box():
    rng = np.random.default_rng(0)
    depth = np.full((60, 60), 14.0, np.float32)  # background wall at 14 m
    yy, xx = np.mgrid[0:60, 0:60] + 0.5
    disc = (xx - 30) ** 2 + (yy - 30) ** 2 <= 4.0**2
    depth[disc] = 5.0 + rng.normal(0, d455_depth_sigma_m(5.0), disc.sum())
    depth[(rng.random((60, 60)) < 0.2)] = 0.0  # holes
    est = estimate_depth(depth, (30.0, 30.0), 4.0)  # square window includes the wall in its corners
    assert isinstance(est, DepthEstimate)
    # Ball surface at 5 m plus the surface-to-centre offset; the wall (14 m) must not pull it.
    assert abs(est.z_m - (5.0 + 0.0223)) < 0.05
    assert 0.005 <= est.sigma_z_m < 0.2


def test_reports_no_depth_when_all_samples_invalid_or_too_close():
    depth = np.zeros((20, 20), np.float32)
    depth[8:12, 8:12] = 0.2  # nearer than the D455 minimum range
    est = estimate_depth(depth, (10.0, 10.0), 2.0)
    assert isinstance(est, NoDepth) and est.reason == "no_valid_samples"
    assert isinstance(estimate_depth(depth, (-50.0, 10.0), 2.0), NoDepth)


def test_sigma_grows_with_range():
    near = estimate_depth(np.full((9, 9), 2.0, np.float32), (4.5, 4.5), 3.0)
    far = estimate_depth(np.full((9, 9), 8.0, np.float32), (4.5, 4.5), 3.0)
    assert far.sigma_z_m > 4 * near.sigma_z_m


def _far_ball_window(z_ball, z_wall, ball_px, rng, drop_ball=True):
    """A depth window around a ball of ``ball_px`` diameter at z_ball in front of a wall at z_wall."""
    depth = (z_wall + rng.normal(0, d455_depth_sigma_m(z_wall), (15, 15))).astype(np.float32)
    yy, xx = np.mgrid[0:15, 0:15] + 0.5
    disc = (xx - 7.5) ** 2 + (yy - 7.5) ** 2 <= (ball_px / 2) ** 2
    depth[disc] = 0.0 if drop_ball else z_ball
    return depth


def test_far_ball_without_its_depth_pixels_uses_the_box_range_not_the_wall():
    from pipeline.perception.depth import BALL_DIAMETER_M, box_range

    rng = np.random.default_rng(1)
    f = 227.3  # 424-px-wide D455 colour stream
    for z_true in (9.0, 11.0, 14.0):
        d_true = f * BALL_DIAMETER_M / z_true
        depth = _far_ball_window(z_true, 18.0, d_true, rng)
        naive = estimate_depth(depth, (7.5, 7.5), d_true / 2)
        assert isinstance(naive, DepthEstimate) and naive.z_m > 17.0  # the ungated estimate is the wall
        for d_obs in (d_true - 0.3, d_true, d_true + 0.3):  # the detector's diameter error is ~0.3 px rms
            est = estimate_depth(depth, (7.5, 7.5), d_obs / 2, diameter_px=d_obs, focal_px=f)
            assert isinstance(est, DepthEstimate) and est.source == "box" and est.n_valid == 0
            assert abs(est.z_m - z_true) <= 3 * est.sigma_z_m  # honest: the truth within 3 sigma
            assert (est.z_m, est.sigma_z_m) == box_range(d_obs, f)
            assert est.sigma_z_m > 10 * d455_depth_sigma_m(z_true) / 2  # and far less certain than stereo


def test_gate_keeps_the_ball_pixels_and_drops_background_and_foreground():
    rng = np.random.default_rng(2)
    f, z_true = 227.3, 5.0
    d = f * 0.067 / z_true  # 3 px
    depth = _far_ball_window(z_true, 9.0, d, rng, drop_ball=False)
    depth[0:3, :] = 1.0  # something near (a racket) in the top rows of the window
    gated = estimate_depth(depth, (7.5, 7.5), 7.0, diameter_px=d, focal_px=f)  # a wide window reaching both
    assert isinstance(gated, DepthEstimate) and gated.source == "stereo"
    assert abs(gated.z_m - (z_true + 0.0223)) < 0.05
    ungated = estimate_depth(depth, (7.5, 7.5), 7.0)
    assert abs(ungated.z_m - 1.0) < 0.1  # the nearest-mode search alone locks on the foreground


def test_gate_without_fallback_reports_inconsistent_depth():
    from pipeline.perception.depth import DepthConfig

    cfg = DepthConfig(box_fallback=False)
    depth = _far_ball_window(3.8, 9.0, 4.0, np.random.default_rng(3))  # ball pixels lost, wall 5 m behind
    est = estimate_depth(depth, (7.5, 7.5), 3.0, cfg, diameter_px=4.0, focal_px=227.3)  # window reaching the wall
    assert isinstance(est, NoDepth) and est.reason == "inconsistent_with_box"
    depth = _far_ball_window(14.0, 16.0, 1.1, np.random.default_rng(3), drop_ball=False)
    est = estimate_depth(depth, (7.5, 7.5), 0.55, cfg, diameter_px=1.1, focal_px=227.3)
    assert isinstance(est, NoDepth) and est.reason == "beyond_stereo_range"
    depth = _far_ball_window(9.0, 11.0, 1.7, np.random.default_rng(4))  # 1.7 px ball lost, wall only 2 m behind
    est = estimate_depth(depth, (7.5, 7.5), 0.85, cfg, diameter_px=1.7, focal_px=227.3)
    assert isinstance(est, NoDepth) and est.reason == "not_in_front"  # the wall passes the gate but not the ring test


WALL_XML = """
<mujoco>
  <visual><global offwidth="640" offheight="480"/></visual>
  <worldbody>
    <light pos="0 0 10" dir="0 0 -1" directional="true"/>
    <geom type="plane" size="30 30 .1" rgba=".2 .3 .6 1"/>
    <geom name="wall" type="box" pos="{wall} 0 3" size=".1 30 3" rgba=".45 .4 .4 1"/>
    <body name="ball" mocap="true" pos="{x} {y} {z}">
      <geom type="sphere" size=".0335" rgba=".8 1 .1 1" contype="0" conaffinity="0"/>
    </body>
    <body pos="0 0 1.25" xyaxes="0 -1 0 0.05 0 1">
      <camera name="head_rgbd" fovy="{fovy}"/>
    </body>
  </worldbody>
</mujoco>
"""


def test_rendered_far_ball_in_front_of_a_wall_has_an_honest_range():
    """The wall (in the D455's range) fills the window around a 1-2 px ball: the range error stays within 3 sigma."""
    import os

    os.environ.setdefault("MUJOCO_GL", "egl")
    import mujoco

    from pipeline.frames import invert_transform
    from pipeline.perception.frontend import PerceptionFrontend
    from pipeline.perception.geometry import CameraIntrinsics
    from sim.rgbd_camera import HeadRgbdCamera, RgbdCameraConfig

    fovy = float(np.rad2deg(CameraIntrinsics.d455(424, 240).vfov_rad))
    frontend = PerceptionFrontend()
    measured = 0
    for k, dist in enumerate((7.0, 9.0, 11.0, 13.0)):
        p_world = np.array([dist, 0.25, 1.15])
        model = mujoco.MjModel.from_xml_string(WALL_XML.format(wall=16.0, x=p_world[0], y=p_world[1], z=p_world[2], fovy=fovy))
        data = mujoco.MjData(model)
        mujoco.mj_forward(model, data)
        cam = HeadRgbdCamera(model, "head_rgbd", RgbdCameraConfig(width=424, height=240), seed=k)
        try:
            frame = cam.capture(data)
        finally:
            cam.close()
        T = frame.metadata["T_world_camera"]
        z_true = (invert_transform(T) @ np.append(p_world, 1.0))[2]
        frontend.reset()
        m = frontend.process(frame, T).measurement
        if m is None:
            continue
        measured += 1
        z, sigma_z = m.uvz[2], m.sigma_uvz[2]
        assert abs(z - z_true) <= 3 * sigma_z, (dist, z, sigma_z, m.depth_source)
        assert np.linalg.norm(m.p_world - p_world) < 3 * np.sqrt(np.trace(m.R_world))
    assert measured >= 3
