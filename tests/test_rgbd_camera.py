import os

os.environ.setdefault("MUJOCO_GL", "egl")

import mujoco  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

from pipeline.frames import invert_transform  # noqa: E402
from pipeline.perception.depth import DepthEstimate, estimate_depth  # noqa: E402
from pipeline.perception.geometry import backproject_pixel, project_point  # noqa: E402
from sim.rgbd_camera import HeadRgbdCamera, RgbdCameraConfig, camera_pose_world  # noqa: E402

XML = """
<mujoco>
  <visual><global offwidth="640" offheight="480"/></visual>
  <worldbody>
    <light pos="0 0 10" dir="0 0 -1" directional="true"/>
    <geom type="plane" size="30 30 .1" rgba=".2 .3 .6 1"/>
    <geom name="wall" type="box" pos="25 0 3" size=".1 30 3" rgba=".5 .5 .5 1"/>
    <body name="ball" mocap="true" pos="{x} {y} {z}">
      <geom type="sphere" size=".0335" rgba=".8 1 .1 1" contype="0" conaffinity="0"/>
    </body>
    <geom name="robot_mesh_stand_in" type="box" group="2" pos="0.3 0 1.25" size=".05 .5 .5" rgba="1 0 0 1"/>
    <body pos="0 0 1.25" xyaxes="0 -1 0 0.1 0 1">
      <camera name="head_rgbd" fovy="58"/>
    </body>
  </worldbody>
</mujoco>
"""


QVGA = dict(width=424, height=240)  # the pixel regions below are for this resolution


def _render(p_ball, config=RgbdCameraConfig(**QVGA)):
    model = mujoco.MjModel.from_xml_string(XML.format(x=p_ball[0], y=p_ball[1], z=p_ball[2]))
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    cam = HeadRgbdCamera(model, "head_rgbd", config, seed=3)
    try:
        return cam.capture(data), cam
    finally:
        cam.close()


def _ball_mask_centroid(rgb):
    r, g, b = (rgb[..., i].astype(int) for i in range(3))
    mask = (g - b > 30) & (r - b > 20)  # yellow-green, whatever the shading
    ys, xs = np.nonzero(mask)
    return mask, (xs.mean() + 0.5, ys.mean() + 0.5)


@pytest.mark.parametrize("dist", [3.0, 5.0])
def test_ball_projects_and_backprojects_to_truth(dist):
    p_world = np.array([dist, 0.3, 1.0])
    frame, cam = _render(p_world)
    assert frame.rgb.shape == (240, 424, 3) and frame.depth_m.dtype == np.float32
    T = frame.metadata["T_world_camera"]
    p_cam_true = (invert_transform(T) @ np.append(p_world, 1.0))[:3]
    mask, (u, v) = _ball_mask_centroid(frame.rgb)
    assert mask.sum() >= 3  # the group-2 "robot mesh" right in front of the lens is hidden
    u_true, v_true = project_point(p_cam_true, frame.intrinsics)
    assert abs(u - u_true) < 0.6 and abs(v - v_true) < 0.6  # optical convention + fovy intrinsics
    r_px = frame.intrinsics.fx * 0.0335 / p_cam_true[2]
    est = estimate_depth(frame.depth_m, (u, v), r_px)
    assert isinstance(est, DepthEstimate)
    p_cam = backproject_pixel(u, v, est.z_m, frame.intrinsics)
    # Lateral error is set by the centroid (sub-pixel); range error by the D455 noise (3 % at 5 m per pixel).
    assert np.linalg.norm(p_cam[:2] - p_cam_true[:2]) < 0.02
    assert abs(p_cam[2] - p_cam_true[2]) < max(3 * est.sigma_z_m, 0.03)
    assert np.linalg.norm(p_cam - p_cam_true) < 0.08  # a few cm at 3-5 m


def test_depth_model_range_limits_and_noise_growth():
    frame, _ = _render(np.array([0.0, 0.0, -5.0]), RgbdCameraConfig(stereo_shadow=False, edge_hole_prob=0, dropout_prob=0, **QVGA))
    d = frame.depth_m
    ground = d[200:240, 150:270]  # ground a few metres ahead
    wall = d[95:105, 150:270]  # wall at 25 m is beyond max range 20 m
    assert np.all(wall == 0)
    assert np.mean(ground > 0) > 0.99
    close = _render(np.array([0.0, 0.0, -5.0]), RgbdCameraConfig(min_range_m=30.0, max_range_m=40.0, **QVGA))[0]
    assert np.all(close.depth_m == 0)  # nothing in [30, 40] m: all invalid


def test_rate_and_latency_schedule():
    model = mujoco.MjModel.from_xml_string(XML.format(x=3, y=0, z=1))
    data = mujoco.MjData(model)
    cam = HeadRgbdCamera(model, config=RgbdCameraConfig(rate_hz=100.0, latency_s=0.02, **QVGA))
    frames = []
    try:
        for k in range(50):  # 0.1 s at 2 ms
            data.time = k * 0.002
            mujoco.mj_forward(model, data)
            for f in cam.step(data):
                frames.append((data.time, f))
    finally:
        cam.close()
    t_caps = np.array([f.t_s for _, f in frames])
    np.testing.assert_allclose(np.diff(t_caps), 0.01, atol=1e-9)
    assert len(frames) == 8  # captures at 0..0.07 s become available by 0.098 s
    assert all(t_avail >= f.t_s + 0.02 - 1e-9 for t_avail, f in frames)


def test_stereo_shadow_is_the_disparity_gap_left_of_a_near_object():
    from pipeline.perception.geometry import D455_BASELINE_M
    from sim.rgbd_camera import stereo_shadow_mask

    fx, z_far, z_near, edge = 300.0, 10.0, 2.0, 200
    z = np.full((4, 424), z_far, np.float32)
    z[:, edge:] = z_near  # a near object covering everything right of column 200
    shadow = stereo_shadow_mask(z, fx, max_shadow_px=24)
    gap = fx * D455_BASELINE_M * (1 / z_near - 1 / z_far)  # 11.4 px of background the right imager cannot see
    cols = np.flatnonzero(shadow[0])
    assert np.all(shadow == shadow[0])  # the same on every row
    assert cols.max() == edge - 1 and not shadow[:, edge:].any()  # only background, only left of the object
    assert abs(cols.size - (gap - 0.5)) <= 1.0
    capped = stereo_shadow_mask(np.where(z == z_near, np.float32(0.5), z), fx, max_shadow_px=24)
    assert np.flatnonzero(capped[0]).size == 24  # a very near object: the shadow is capped


def test_sky_has_no_depth_and_colour_and_depth_come_from_one_pass():
    p_world = np.array([4.0, 0.2, 1.0])
    model = mujoco.MjModel.from_xml_string(XML.format(x=p_world[0], y=p_world[1], z=p_world[2]))
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    cam = HeadRgbdCamera(model, "head_rgbd", RgbdCameraConfig(**QVGA))
    try:
        rgb, depth = cam.render_raw(data)
        T = camera_pose_world(data, cam.camera_id)
    finally:
        cam.close()
    p_cam = (invert_transform(T) @ np.append(p_world, 1.0))[:3]
    u, v = project_point(p_cam, cam.intrinsics)
    # The ball's centre pixel: planar depth of the near surface (Z - r, to first order), yellow-green colour.
    assert abs(depth[int(v), int(u)] - (p_cam[2] - 0.0335)) < 0.01
    assert rgb[int(v), int(u), 1] > rgb[int(v), int(u), 2] + 30
    assert np.isinf(depth[0]).all()  # the top row sees only sky (the wall at 25 m is 6 m high): no return
    assert np.isfinite(depth[-1]).all() and (depth[-1] < 10).all()  # the bottom row sees the ground a few metres ahead


def test_stereo_shadow_matches_its_definition_on_rows_with_and_without_objects():
    from pipeline.perception.geometry import D455_BASELINE_M
    from sim.rgbd_camera import stereo_shadow_mask

    rng = np.random.default_rng(4)
    fx, max_px = 450.0, 24
    z = np.full((40, 200), 12.0, np.float32) + rng.uniform(0, 0.05, (40, 200)).astype(np.float32)  # smooth background
    for _ in range(6):  # near boxes on some rows only
        r0, c0 = rng.integers(0, 35), rng.integers(0, 190)
        z[r0 : r0 + 5, c0 : c0 + rng.integers(2, 10)] = rng.uniform(0.6, 6.0)
    disp = fx * D455_BASELINE_M / z.astype(float)
    brute = np.zeros_like(z, bool)  # j is hidden when some k in 1..max_px has disp[j + k] - k > disp[j] + 0.5
    for k in range(1, max_px + 1):
        brute[:, :-k] |= disp[:, k:] - k > disp[:, :-k] + 0.5
    mask = stereo_shadow_mask(z, fx, max_px)
    np.testing.assert_array_equal(mask, brute)
    assert mask.any() and not mask.all(axis=1).any()


def test_gaussian_field_windows_are_unit_normal_and_change_every_frame():
    from sim.rgbd_camera import GaussianField

    field = GaussianField(120, 200, np.random.default_rng(0))
    a, b = field.window(), field.window()
    assert a.shape == b.shape == (120, 200)
    for w in (a, b):
        assert abs(float(w.mean())) < 0.02 and abs(float(w.std()) - 1.0) < 0.02
    assert abs(float(np.corrcoef(a.ravel(), b.ravel())[0, 1])) < 0.05  # another offset: other noise on each pixel
