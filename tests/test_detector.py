import os

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402
import pytest  # noqa: E402

from pipeline.perception.detector import DEFAULT_WEIGHTS, BallDetector, DetectorWeightsError  # noqa: E402
from pipeline.perception.detector_net import STRIDE, build_targets, decode_output  # noqa: E402
from pipeline.perception.onnx_detector import OnnxDetectorConfig, OnnxYoloDetector, decode_yolo_output  # noqa: E402
from pipeline.perception.task_filter import TaskFilter  # noqa: E402


# --- a minimal ONNX writer (the `onnx` package is not a dependency; torch.onnx.export needs it) ---
def _varint(n):
    out = b""
    while True:
        b, n = n & 0x7F, n >> 7
        out += bytes([b | (0x80 if n else 0)])
        if not n:
            return out


def _field(num, payload):  # length-delimited
    return _varint(num << 3 | 2) + _varint(len(payload)) + payload


def _int(num, n):
    return _varint(num << 3) + _varint(n)


def _s(x):
    return x.encode()


def _value_info(name, dims):
    shape = b"".join(_field(1, _int(1, d)) for d in dims)
    tensor_type = _int(1, 1) + _field(2, shape)  # elem_type FLOAT
    return _field(1, _s(name)) + _field(2, _field(1, tensor_type))


def _tensor(name, arr):
    arr = np.asarray(arr, np.float32)
    return b"".join(_int(1, d) for d in arr.shape) + _int(2, 1) + _field(8, _s(name)) + _field(9, arr.tobytes())


def _node(op, inputs, outputs, attrs=b""):
    return b"".join(_field(1, _s(i)) for i in inputs) + b"".join(_field(2, _s(o)) for o in outputs) + _field(4, _s(op)) + attrs


def make_yolo_onnx(path, head, in_hw=(64, 64)):
    """output0 = head + 0 * mean(images): an Ultralytics-layout (1, 4 + nc, N) head that reads its input."""
    keepdims0 = _field(5, _field(1, _s("keepdims")) + _int(3, 0) + _int(20, 2))
    graph = (
        _field(1, _node("ReduceMean", ["images"], ["m"], keepdims0))
        + _field(1, _node("Mul", ["m", "zero"], ["mz"]))
        + _field(1, _node("Add", ["head", "mz"], ["output0"]))
        + _field(2, _s("tiny_yolo"))
        + _field(5, _tensor("head", head))
        + _field(5, _tensor("zero", np.float32(0.0)))
        + _field(11, _value_info("images", (1, 3, *in_hw)))
        + _field(12, _value_info("output0", head.shape))
    )
    model = _int(1, 7) + _field(2, _s("test")) + _field(7, graph) + _field(8, _field(1, b"") + _int(2, 13))
    path.write_bytes(model)


def test_onnx_yolo_layout_class_selection_nms_and_letterbox(tmp_path):
    nc, n = 80, 4
    head = np.zeros((1, 4 + nc, n), np.float32)
    head[0, :4, 0] = (32, 24, 8, 8)
    head[0, 4 + 32, 0] = 0.9  # sports ball
    head[0, :4, 1] = (33, 24, 8, 8)
    head[0, 4 + 32, 1] = 0.6  # overlapping duplicate: suppressed by NMS
    head[0, :4, 2] = (10, 40, 6, 6)
    head[0, 4 + 0, 2] = 0.95  # a person: not our class
    head[0, :4, 3] = (50, 40, 4, 4)
    head[0, 4 + 32, 3] = 0.1  # below threshold
    path = tmp_path / "tiny.onnx"
    make_yolo_onnx(path, head)
    det = OnnxYoloDetector(path, OnnxDetectorConfig(class_id=32))
    assert det.input_size == (64, 64)
    rgb = np.zeros((64, 128, 3), np.uint8)  # letterboxed: scale 0.5, 16 px bands top and bottom
    dets = det.detect(rgb).detections
    assert len(dets) == 1
    np.testing.assert_allclose(dets[0].box, [56, 8, 72, 24])
    assert dets[0].confidence == pytest.approx(0.9)
    with pytest.raises(Exception, match="class_id"):
        decode_yolo_output(head, 90, 0.1)


def test_targets_decode_back_to_the_box():
    box = np.array([37.3, 20.1, 41.9, 24.7])
    heat, reg, mask = build_targets([box], [], (16, 16))
    out = np.full((5, 16, 16), -10.0)
    out[0] = np.where(heat >= 1, 5.0, -10.0)
    out[1:] = reg
    boxes, scores = decode_output(out, 0.5)
    np.testing.assert_allclose(boxes[0], box, atol=1e-5)
    assert STRIDE == 4


def _constant_net(logit):
    """A BallDetectorNet whose heatmap logit is ``logit`` everywhere (head weights zeroed)."""
    import torch

    from pipeline.perception.detector_net import BallDetectorNet

    net = BallDetectorNet()
    with torch.no_grad():
        net.head.weight.zero_()
        net.head.bias.zero_()
        net.head.bias[0] = logit
    return net.eval()


def test_rescore_views_averages_the_window_logit_with_four_crop_views():
    from pipeline.perception.detector import DetectorConfig

    rgb = np.zeros((120, 160, 3), np.uint8)
    boxes = np.array([[40.0, 40.0, 50.0, 50.0], [0.0, 0.0, 6.0, 6.0]])  # one box on the image corner (padded crops)
    scores = np.array([0.9, 0.3])
    rescored = BallDetector(weights=_constant_net(-1.0)).rescore_views(rgb, boxes, scores)
    expected = 1 / (1 + np.exp(-(np.log(scores / (1 - scores)) - 4.0) / 5))
    np.testing.assert_allclose(rescored, expected, rtol=1e-5)
    off = BallDetector(DetectorConfig(rescore_crop_px=0), weights=_constant_net(-1.0))
    np.testing.assert_allclose(off.rescore_views(rgb, boxes, scores), scores)
    with pytest.raises(ValueError, match="multiples of 8"):
        BallDetector(DetectorConfig(rescore_crop_px=60), weights=_constant_net(-1.0))


def test_detect_candidates_reports_rescored_confidences_in_descending_order():
    rgb = np.zeros((192, 256, 3), np.uint8)
    rgb[80:88, 80:88] = (200, 230, 60)  # a tennis-coloured patch in one 64 px cell: one search window
    mask = np.zeros(rgb.shape[:2], bool)
    mask[80:88, 80:88] = True
    ds = BallDetector(weights=_constant_net(0.0)).detect_candidates(rgb, mask)
    assert ds.mode == "colour" and ds.detections
    conf = [d.confidence for d in ds.detections]
    np.testing.assert_allclose(conf, 0.5, atol=1e-6)  # every view scores logit 0
    assert conf == sorted(conf, reverse=True)


def test_missing_weights_error_is_clear(tmp_path):
    with pytest.raises(DetectorWeightsError, match="train-detector"):
        BallDetector(weights=tmp_path / "none.pt")


@pytest.mark.skipif(not DEFAULT_WEIGHTS.is_file(), reason="shipped weights not built")
def test_shipped_detector_finds_ball_at_5m_in_fresh_render():
    from sim.detector_dataset import DatasetConfig, DetectorDatasetRenderer

    cfg = DatasetConfig(range_m=(5.0, 5.0), p_empty=0.0, p_occlusion=0.0, p_motion_blur=0.0, p_distractor=0.5)
    renderer = DetectorDatasetRenderer(cfg, seed=424242)  # seed unseen in training
    detector, task_filter = BallDetector(), TaskFilter()
    hits = 0
    try:
        for _ in range(5):
            s = renderer.sample()
            assert s.ball is not None
            truth = ((s.ball.box[0] + s.ball.box[2]) / 2, (s.ball.box[1] + s.ball.box[3]) / 2)
            acc = task_filter.filter(detector.detect(s.rgb).detections, s.rgb, s.depth_m, s.intrinsics).accepted
            hits += any(np.hypot(d.center_uv[0] - truth[0], d.center_uv[1] - truth[1]) < 3.0 for d in acc)
    finally:
        renderer.close()
    assert hits >= 4


@pytest.mark.skipif(not DEFAULT_WEIGHTS.is_file(), reason="shipped weights not built")
def test_shipped_detector_acquires_balls_at_8_to_11m_without_a_track():
    from pipeline.perception.task_filter import tennis_colour_mask
    from sim.detector_dataset import DatasetConfig, DetectorDatasetRenderer

    cfg = DatasetConfig(range_m=(8.0, 11.0), p_empty=0.0, p_occlusion=0.0, p_motion_blur=0.0, p_distractor=0.5)
    renderer = DetectorDatasetRenderer(cfg, seed=515151)  # seed unseen in training and validation
    detector, task_filter = BallDetector(), TaskFilter()
    hits = 0
    try:
        for _ in range(6):
            s = renderer.sample()
            truth = ((s.ball.box[0] + s.ball.box[2]) / 2, (s.ball.box[1] + s.ball.box[3]) / 2)
            ds = detector.detect_candidates(s.rgb, tennis_colour_mask(s.rgb, task_filter.config))
            acc = task_filter.filter(ds.detections, s.rgb, s.depth_m, s.intrinsics).accepted
            hits += any(np.hypot(d.center_uv[0] - truth[0], d.center_uv[1] - truth[1]) < 3.0 for d in acc)
    finally:
        renderer.close()
    assert hits >= 5


@pytest.mark.skipif(not DEFAULT_WEIGHTS.is_file(), reason="shipped weights not built")
def test_frontend_tracks_a_moving_ball_and_measures_it_in_the_world():
    import mujoco

    from pipeline.perception.frontend import PerceptionFrontend
    from sim.rgbd_camera import HeadRgbdCamera
    from tests.test_rgbd_camera import XML

    model = mujoco.MjModel.from_xml_string(XML.format(x=6, y=0, z=1))
    data = mujoco.MjData(model)
    cam = HeadRgbdCamera(model, "head_rgbd", seed=5)
    frontend = PerceptionFrontend()
    results, truths = [], []
    try:
        for k in range(8):  # ball flying towards the camera at 15 m/s, 100 Hz
            data.time = 0.01 * k
            p = np.array([6.0 - 0.15 * k, 0.2, 1.1])
            data.mocap_pos[0] = p
            mujoco.mj_forward(model, data)
            frame = cam.capture(data)
            results.append(frontend.process(frame, frame.metadata["T_world_camera"]))
            truths.append(p)
    finally:
        cam.close()
    assert results[0].mode == "colour" and all(r.mode == "crop" for r in results[2:])
    ids = {r.tracked.track_id for r in results if r.tracked is not None}
    assert len(ids) == 1
    meas = [(r.measurement, p) for r, p in zip(results, truths) if r.measurement is not None]
    assert len(meas) >= 6
    for m, p in meas:
        err = m.p_world - p
        # within 3 sigma of the reported covariance (plus 2 cm of model slack)
        assert np.sqrt(err @ np.linalg.solve(m.R_world + 4e-4 * np.eye(3), err)) < 3.0
        assert np.linalg.norm(err) < 0.12


def test_ball_behind_a_grown_clutter_box_is_labelled_occluded():
    """A clutter box grown beyond its compiled size must hide the ball from the label's ray test too."""
    import mujoco

    from pipeline.frames import matrix_to_quat_wxyz
    from sim.detector_dataset import DatasetConfig, DetectorDatasetRenderer, camera_rotation

    renderer = DetectorDatasetRenderer(DatasetConfig(p_empty=0.0), seed=5)
    try:
        renderer.sample()
        T = np.eye(4)
        T[:3, :3], T[:3, 3] = camera_rotation(0.0, 0.0, 0.0), [0.0, 0.0, 1.3]
        renderer._place("camera_rig", T[:3, 3], matrix_to_quat_wxyz(T[:3, :3]))
        for i in range(8):
            renderer._place(f"clutter{i}", np.array([0.0, 0.0, -50.0]))
        # The ray to the ball passes 1 m beside the box centre: inside the grown box, outside the compiled one.
        renderer._resize_box("clutter0", np.array([0.2, 1.4, 1.2]))
        renderer._place("clutter0", np.array([5.0, 1.0, 1.3]), np.array([1.0, 0.0, 0.0, 0.0]))
        p_ball = np.array([10.0, 0.0, 1.3])
        renderer._place("ball", p_ball)
        mujoco.mj_forward(renderer.model, renderer.data)
        assert renderer._label("ball", p_ball, T, 0.0, "tennis").center_occluded
        renderer._place("clutter0", np.array([5.0, 3.0, 1.3]))  # moved aside: the ball is in plain view
        mujoco.mj_forward(renderer.model, renderer.data)
        assert not renderer._label("ball", p_ball, T, 0.0, "tennis").center_occluded
    finally:
        renderer.close()
