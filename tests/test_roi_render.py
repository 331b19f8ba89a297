"""Region-of-interest rendering of the head camera: the region's pixels are the full frame's, and the D455
depth model gives the region the statistics it has in the full frame."""
from __future__ import annotations

import dataclasses

import mujoco
import numpy as np
import pytest

from pipeline.perception.geometry import d455_depth_sigma_m
from sim.rgbd_camera import CameraConfigError, HeadRgbdCamera, RgbdCameraConfig
from sim.scene import HEAD_CAMERA, SceneConfig
from sim.world import SimWorld

# A 24-bit depth buffer holds reverse-Z d ~ near / z in steps of 2^-24: at 18 m that is 2e-5 of z.
# Two rasterisations of one triangle under different (exactly equivalent) projections may round the
# interpolated depth one or two steps apart; 1e-4 of z is 5 steps, and 1000x below the D455's noise there.
DEPTH_BUFFER_REL_TOL = 1e-4


@pytest.fixture(scope="module")
def scene():
    world = SimWorld(SceneConfig())
    world.reset()
    T = world.head_camera_pose()
    p_ball = T[:3, :3] @ np.array([0.25, 0.08, 3.0]) + T[:3, 3]  # 3 m ahead, right of and below the centre
    world.set_ball(p_ball, np.zeros(3))
    mujoco.mj_forward(world.model, world.data)
    quiet = RgbdCameraConfig(depth_noise=False, dropout_prob=0.0, edge_hole_prob=0.0)  # the deterministic model
    cam = HeadRgbdCamera(world.model, HEAD_CAMERA, quiet, seed=0)
    K = cam.intrinsics
    u, v = K.fx * 0.25 / 3.0 + K.cx, K.fy * 0.08 / 3.0 + K.cy
    roi = (int(u) - 90, int(v) - 70, int(u) + 90, int(v) + 70)
    yield world, cam, roi, (u, v)
    cam.close()


def test_region_render_has_the_full_frames_pixels(scene):
    world, cam, (x0, y0, x1, y1), (u, v) = scene
    rgb_full, z_full = cam.render_raw(world.data)
    rgb_roi, z_roi = cam.render_raw(world.data, (x0, y0, x1, y1))
    assert rgb_roi.shape == (y1 - y0, x1 - x0, 3) and z_roi.shape == (y1 - y0, x1 - x0)
    ref_rgb, ref_z = rgb_full[y0:y1, x0:x1], z_full[y0:y1, x0:x1]
    assert np.abs(rgb_roi.astype(int) - ref_rgb).mean() <= 1.0 / 255.0
    # The ball is in the region (its yellow-green pixels at its projected centre) and the sky/court too.
    ball = rgb_roi[int(v) - y0, int(u) - x0].astype(int)
    assert ball[1] > ball[2] + 40, ball
    finite = np.isfinite(ref_z)
    assert np.array_equal(np.isfinite(z_roi), finite)
    assert np.all(np.abs(z_roi[finite] - ref_z[finite]) <= DEPTH_BUFFER_REL_TOL * ref_z[finite])
    assert ref_z[int(v) - y0, int(u) - x0] == pytest.approx(3.0 - 0.0335, abs=0.01)  # the ball's front, 3 m ahead


def test_region_capture_applies_the_depth_model_as_the_full_frame_does(scene):
    world, cam, roi, _ = scene
    x0, y0, x1, y1 = roi
    full = cam.capture(world.data)
    part = cam.capture(world.data, roi_px=roi)
    assert part.rgb.shape == full.rgb.shape and part.metadata["roi_px"] == roi
    inside = np.zeros(full.depth_m.shape, bool)
    inside[y0:y1, x0:x1] = True
    assert not part.depth_m[~inside].any() and not part.rgb[~inside].any()  # outside: black, no depth
    zf, zp = full.depth_m[inside], part.depth_m[inside]
    # Without noise the model is deterministic: the same range cuts and the same stereo shadow (the ball's
    # shadow on the court to its left needs the pixels up to max_shadow_px right of each one).
    assert np.array_equal(zf > 0, zp > 0)
    valid = zf > 0
    assert np.all(np.abs(zp[valid] - zf[valid]) <= DEPTH_BUFFER_REL_TOL * zf[valid])
    _, z_true = cam.render_raw(world.data)
    shadow = (z_true[inside] >= cam.config.min_range_m) & (z_true[inside] <= cam.config.max_range_m) & ~valid
    assert shadow.sum() > 5  # the test region does hold a stereo shadow


def test_region_depth_noise_has_the_d455_statistics(scene):
    world, cam, roi, _ = scene
    x0, y0, x1, y1 = roi
    noisy = HeadRgbdCamera(world.model, HEAD_CAMERA, dataclasses.replace(cam.config, depth_noise=True), seed=4)
    try:
        _, z_true = noisy.render_raw(world.data)
        z = z_true[y0:y1, x0:x1].astype(float)
        for frame in (noisy.capture(world.data, roi_px=roi), noisy.capture(world.data)):
            zn = frame.depth_m[y0:y1, x0:x1].astype(float)
            ok = zn > 0
            resid = (zn[ok] - z[ok]) / d455_depth_sigma_m(z[ok], focal_px=cam.config.stereo_focal_px)
            assert ok.sum() > 10_000
            assert abs(resid.mean()) < 0.05 and 0.95 < resid.std() < 1.05
    finally:
        noisy.close()


def test_region_outside_the_image_is_refused(scene):
    world, cam, _, _ = scene
    with pytest.raises(CameraConfigError, match="not inside"):
        cam.capture(world.data, roi_px=(800, 10, 900, 100))
    with pytest.raises(CameraConfigError, match="not inside"):
        cam.render_raw(world.data, (50, 50, 50, 80))


def test_roi_around_stays_inside_the_image():
    from sim.rendered_perception import roi_around

    assert roi_around((400.0, 240.0), 224, 848, 480) == (288, 128, 512, 352)
    assert roi_around((5.0, 470.0), 224, 848, 480) == (0, 256, 224, 480)  # shifted in, same size
    assert roi_around((100.0, 100.0), 600, 848, 480) == (0, 0, 600, 480)  # cut to the image height


class _Tracker:
    def __init__(self, centre):
        self.centre = centre

    def predict(self, t_s):
        return self.centre


class _Frontend:
    """Stands in for PerceptionFrontend: only its track prediction matters to the camera."""

    def __init__(self, centre):
        self.tracker = _Tracker(centre)

    def reset(self):
        pass


def test_rendered_perception_renders_the_region_of_its_track_and_the_full_frame_without_one(scene):
    from sim.rendered_perception import RenderedPerception, RenderedPerceptionConfig

    world, _, _, (u, v) = scene
    frontend = _Frontend((u, v))
    source = RenderedPerception(world, RenderedPerceptionConfig(roi_px=160, exposure_s=0.0), frontend=frontend, seed=1)
    try:
        frame = source._capture()
        x0, y0, x1, y1 = frame.metadata["roi_px"]
        assert (x1 - x0, y1 - y0) == (160, 160) and abs((x0 + x1) / 2 - u) <= 1 and abs((y0 + y1) / 2 - v) <= 1
        assert frame.rgb[int(v), int(u)].any() and not frame.rgb[5, 5].any()  # the ball rendered, the corner not
        frontend.tracker.centre = None  # acquiring: everything
        frame = source._capture()
        assert "roi_px" not in frame.metadata and frame.rgb[5, 5].any()
        assert (source.frames, source.roi_frames) == (2, 1)
    finally:
        source.close()
