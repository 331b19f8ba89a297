import os

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402
import pytest  # noqa: E402
from hypothesis import given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

from pipeline.perception.acquisition import AcquisitionConfig, AcquisitionConfigError, active_cells, plan_search  # noqa: E402
from pipeline.perception.detector import DEFAULT_WEIGHTS, BallDetector  # noqa: E402
from pipeline.perception.task_filter import TaskFilter, tennis_colour_mask  # noqa: E402

H, W = 480, 848


def _covering_window(plan, u, v):
    return [w for w in plan.windows if w.x0 <= u < w.x0 + w.width and w.y0 <= v < w.y0 + w.height]


@settings(max_examples=60, deadline=None)
@given(st.lists(st.tuples(st.integers(0, W - 1), st.integers(0, H - 1)), min_size=1, max_size=12))
def test_every_candidate_pixel_is_searched_with_context(pixels):
    mask = np.zeros((H, W), bool)
    for u, v in pixels:
        mask[v, u] = True
    config = AcquisitionConfig()
    plan = plan_search(mask, config)
    assert not plan.dense
    for w in plan.windows:
        assert w.width % 8 == 0 and w.height % 8 == 0  # the net's input grid
        assert 0 <= w.x0 and w.x0 + w.width <= W and 0 <= w.y0 and w.y0 + w.height <= H  # no padding-only margins
    m = config.margin_px
    for u, v in pixels:
        wins = _covering_window(plan, u, v)
        assert wins, f"candidate pixel ({u}, {v}) not searched"
        # Some window holds the pixel with margin_px of context on every side the image allows.
        assert any(min(u - w.x0, w.x0 + w.width - 1 - u) >= min(m, u, W - 1 - u)
                   and min(v - w.y0, w.y0 + w.height - 1 - v) >= min(m, v, H - 1 - v) for w in wins)  # fmt: skip


def test_windows_are_runs_of_active_cells_and_a_busy_frame_is_searched_densely():
    config = AcquisitionConfig(cell_px=64, margin_px=16)
    mask = np.zeros((H, W), bool)
    assert plan_search(mask, config).windows == ()  # nothing tennis-coloured: nothing to search
    mask[100, 70] = mask[100, 130] = True  # two neighbouring cells of one cell row: one window
    mask[300, 700] = True  # far away: a second window
    plan = plan_search(mask, config)
    assert len(plan.windows) == 2 and plan.active_cells == 3
    assert plan.searched_px < 0.1 * H * W
    cells = active_cells(mask, 64)
    assert cells.shape == (8, 14) and cells[1, 1] and cells[1, 2] and cells[4, 10]
    busy = np.zeros((H, W), bool)
    busy[::8, ::8] = True  # texture of tennis-coloured speckles everywhere
    assert plan_search(busy, config).dense


def test_config_keeps_windows_on_the_net_grid():
    with pytest.raises(AcquisitionConfigError, match="multiple of 8"):
        AcquisitionConfig(cell_px=60)
    with pytest.raises(AcquisitionConfigError, match="dense_fraction"):
        AcquisitionConfig(dense_fraction=0.0)


@pytest.mark.skipif(not DEFAULT_WEIGHTS.is_file(), reason="shipped weights not built")
def test_colour_gated_acquisition_finds_what_the_native_full_frame_finds():
    from sim.detector_dataset import DatasetConfig, DetectorDatasetRenderer

    cfg = DatasetConfig(range_m=(3.0, 11.0), p_empty=0.0, p_occlusion=0.0, p_motion_blur=0.0)
    renderer = DetectorDatasetRenderer(cfg, seed=515151)  # seed unseen in training
    detector, task_filter = BallDetector(), TaskFilter()
    found_native = found_gated = 0
    try:
        for _ in range(6):
            s = renderer.sample()
            truth = np.array([(s.ball.box[0] + s.ball.box[2]) / 2, (s.ball.box[1] + s.ball.box[3]) / 2])
            mask = tennis_colour_mask(s.rgb, task_filter.config)
            gated = detector.detect_candidates(s.rgb, mask)
            assert gated.mode in ("colour", "native")
            for ds, counter in ((detector.detect_native(s.rgb), "native"), (gated, "gated")):
                acc = task_filter.filter(ds.detections, s.rgb, s.depth_m, s.intrinsics).accepted
                hit = any(np.hypot(*(np.array(d.center_uv) - truth)) < 3.0 for d in acc)
                found_native += hit and counter == "native"
                found_gated += hit and counter == "gated"
    finally:
        renderer.close()
    assert found_native >= 5
    assert found_gated >= found_native - 1  # windows see less context than the whole frame, nothing else differs


@pytest.mark.skipif(not DEFAULT_WEIGHTS.is_file(), reason="shipped weights not built")
def test_frame_without_tennis_colour_costs_no_search():
    rgb = np.zeros((H, W, 3), np.uint8)
    rgb[..., 2] = 200  # blue court everywhere
    rgb[200:210, 400:410] = (230, 230, 230)  # a white ball: not a tennis ball
    mask = tennis_colour_mask(rgb, TaskFilter().config)
    ds = BallDetector().detect_candidates(rgb, mask)
    assert not mask.any() and ds.mode == "none" and ds.detections == []
