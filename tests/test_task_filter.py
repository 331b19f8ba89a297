import numpy as np

from pipeline.perception.detection import Detection
from pipeline.perception.geometry import CameraIntrinsics
from pipeline.perception.task_filter import TaskFilter

INTR = CameraIntrinsics(fx=216.0, fy=216.0, cx=212.0, cy=120.0, width=424, height=240)


def _scene(ball_rgb, z_ball=3.0):
    rgb = np.full((240, 424, 3), (40, 90, 160), np.uint8)  # blue court
    depth = np.full((240, 424), 12.0, np.float32)
    r = INTR.fx * 0.0335 / z_ball  # ~2.4 px radius at 3 m
    yy, xx = np.mgrid[0:240, 0:424] + 0.5
    disc = (xx - 200) ** 2 + (yy - 100) ** 2 <= r**2
    rgb[disc] = ball_rgb
    depth[disc] = z_ball
    box = np.array([200 - r, 100 - r, 200 + r, 100 + r])
    return rgb, depth, Detection(box=box, confidence=0.9)


def test_accepts_tennis_ball_and_rejects_red_ball_of_same_size():
    f = TaskFilter()
    rgb, depth, det = _scene((205, 240, 40))
    assert f.filter([det], rgb, depth, INTR).accepted == [det]
    rgb, depth, det = _scene((210, 30, 30))
    res = f.filter([det], rgb, depth, INTR)
    assert res.accepted == [] and res.rejected[0][1] == "colour"
    assert f.rejections["colour"] == 1


def test_rejects_implausible_scale_for_its_depth():
    f = TaskFilter()
    rgb, depth, _ = _scene((205, 240, 40))
    # A 30 px box at 3 m (a ball there is ~5 px): something much bigger than a tennis ball.
    big = Detection(box=np.array([185.0, 85.0, 215.0, 115.0]), confidence=0.9)
    depth[85:115, 185:215] = 3.0
    rgb[85:115, 185:215] = (205, 240, 40)
    assert f.filter([big], rgb, depth, INTR).rejected[0][1] == "scale"


def test_rejects_elongated_and_low_confidence_boxes():
    f = TaskFilter()
    rgb, depth, det = _scene((205, 240, 40))
    thin = Detection(box=np.array([190.0, 98.0, 210.0, 102.0]), confidence=0.9)
    weak = Detection(box=det.box, confidence=0.05)
    res = f.filter([thin, weak], rgb, depth, INTR)
    assert [r for _, r in res.rejected] == ["aspect", "confidence"]


def test_colour_mask_is_the_hsv_gate_in_degrees_and_unit_ranges():
    import cv2

    from pipeline.perception.task_filter import TaskFilterConfig, tennis_colour_mask

    config = TaskFilterConfig()
    rgb = np.random.default_rng(0).integers(0, 256, (200, 300, 3), dtype=np.uint8)
    hsv = cv2.cvtColor(rgb, cv2.COLOR_RGB2HSV_FULL).astype(float)
    hue_deg = hsv[..., 0] * 360.0 / 256.0
    expected = ((hue_deg >= config.hue_range_deg[0]) & (hue_deg <= config.hue_range_deg[1])
                & (hsv[..., 1] / 255 >= config.min_saturation) & (hsv[..., 2] / 255 >= config.min_value))  # fmt: skip
    mask = tennis_colour_mask(rgb, config)
    np.testing.assert_array_equal(mask, expected)
    assert 0.05 < mask.mean() < 0.4  # a fifth of random colours are tennis yellow-green
    assert tennis_colour_mask(np.array([[[205, 240, 40], [210, 30, 30]]], np.uint8), config).tolist() == [[True, False]]


def test_ball_partly_behind_a_near_pole_keeps_its_scale_but_a_tiny_blob_on_a_near_object_does_not():
    f = TaskFilter()
    rgb, depth, det = _scene((205, 240, 40), z_ball=6.0)  # 2.4 px ball at 6 m
    depth[:, :199] = 1.0  # a pole at 1 m covers the window's left half: a ball there would be 14 px
    assert f.filter([det], rgb, depth, INTR).accepted == [det]
    depth[:, :] = 1.0  # everything in the window at 1 m: no depth where a 2.4 px ball could be
    assert f.filter([det], rgb, depth, INTR).rejected[0][1] == "scale"


def test_ball_behind_a_near_pole_in_its_stereo_shadow_is_not_refuted_by_the_poles_depth():
    f = TaskFilter()
    rgb, depth, det = _scene((205, 240, 40), z_ball=6.0)  # 2.4 px ball at 6 m
    depth[:, 201:] = 1.0  # a pole at 1 m over the ball's right edge (a ball there would be 14 px) ...
    rgb[:, 201:] = (90, 90, 90)
    depth[:, :201] = 0.0  # ... whose stereo shadow covers the ball's visible pixels: none has depth
    assert f.filter([det], rgb, depth, INTR).accepted == [det]
    depth[:, 195:201] = 1.0  # the near depth on the ball's own pixels: a blob far smaller than a ball there
    assert f.filter([det], rgb, depth, INTR).rejected[0][1] == "scale"


def test_dimly_lit_tennis_ball_passes_the_colour_gate_but_a_dim_red_ball_does_not():
    f = TaskFilter()
    rgb, depth, det = _scene((25, 30, 8))  # tennis yellow-green in deep shade: HSV value 0.12, saturation 0.73
    assert f.filter([det], rgb, depth, INTR).accepted == [det]
    rgb, depth, det = _scene((30, 6, 6))
    assert f.filter([det], rgb, depth, INTR).rejected[0][1] == "colour"


def test_acquisition_gate_rejects_a_no_track_detection_that_the_tracked_crop_gate_passes():
    from dataclasses import replace

    import pytest

    from pipeline.perception.task_filter import ACQUISITION_MODES, TaskFilterConfig

    config = TaskFilterConfig(min_confidence=0.45, acquisition_min_confidence=0.6)
    f = TaskFilter(config)
    rgb, depth, det = _scene((205, 240, 40))
    between = replace(det, confidence=0.5)  # above the crop gate, below the acquisition gate
    for mode in ACQUISITION_MODES:
        res = f.filter([between], rgb, depth, INTR, mode=mode)
        assert res.accepted == [] and res.rejected == [(between, "confidence")]
    assert f.filter([between], rgb, depth, INTR, mode="crop").accepted == [between]
    # without an explicit mode the gate follows the source BallDetector writes ("net-<mode>")
    assert f.filter([replace(between, source="net-colour")], rgb, depth, INTR).rejected[0][1] == "confidence"
    assert len(f.filter([replace(between, source="net-crop")], rgb, depth, INTR).accepted) == 1
    assert len(f.filter([between], rgb, depth, INTR).accepted) == 1  # unknown mode: the tracked gate
    strong = replace(det, confidence=0.65)
    assert f.filter([strong], rgb, depth, INTR, mode="colour").accepted == [strong]
    assert f.rejections["confidence"] == len(ACQUISITION_MODES) + 1
    for bad in (-0.1, 1.5, float("nan"), True, "0.5"):
        with pytest.raises(ValueError, match="acquisition_min_confidence"):
            TaskFilterConfig(acquisition_min_confidence=bad)
