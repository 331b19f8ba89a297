import json
import os

os.environ.setdefault("MUJOCO_GL", "egl")

import cv2  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

from cyboracket_console.cli import main  # noqa: E402
from pipeline.perception.detector import DEFAULT_WEIGHTS  # noqa: E402


@pytest.fixture(scope="module")
def rendered(tmp_path_factory):
    from sim.detector_dataset import DatasetConfig, DetectorDatasetRenderer

    cfg = DatasetConfig(range_m=(4.0, 4.0), p_empty=0.0, p_occlusion=0.0, p_motion_blur=0.0, p_distractor=0.0)
    r = DetectorDatasetRenderer(cfg, seed=777)
    try:
        s = r.sample()
    finally:
        r.close()
    d = tmp_path_factory.mktemp("det")
    cv2.imwrite(str(d / "frame.png"), cv2.cvtColor(s.rgb, cv2.COLOR_RGB2BGR))
    np.save(d / "depth.npy", s.depth_m)
    return d, s


@pytest.mark.skipif(not DEFAULT_WEIGHTS.is_file(), reason="shipped weights not built")
def test_detect_json_with_depth_gives_box_and_camera_point(rendered, capsys):
    d, s = rendered
    i = s.intrinsics
    rc = main(["detect", "--rgb", str(d / "frame.png"), "--depth", str(d / "depth.npy"),
               "--intrinsics", str(i.fx), str(i.fy), str(i.cx), str(i.cy), "--json"])
    assert rc == 0
    out = json.loads(capsys.readouterr().out)
    assert len(out) >= 1
    best = max(out, key=lambda o: o["confidence"])
    np.testing.assert_allclose(best["box"], s.ball.box, atol=2.5)
    assert np.linalg.norm(np.array(best["p_camera"]) - s.ball.p_camera) < 0.15
    R = np.array(best["R"])
    assert R.shape == (3, 3) and np.all(np.linalg.eigvalsh(R) > 0)


@pytest.mark.skipif(not DEFAULT_WEIGHTS.is_file(), reason="shipped weights not built")
def test_detect_letterboxed_maps_boxes_back_to_the_original_image(rendered, capsys):
    d, s = rendered
    assert main(["detect", "--rgb", str(d / "frame.png"), "--letterbox", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert s.rgb.shape[:2] == (480, 848) and out  # the 848x480 frame was searched at 424x240
    best = max(out, key=lambda o: o["confidence"])
    np.testing.assert_allclose(best["box"], s.ball.box, atol=3.0)


def test_bad_inputs_exit_2(rendered, tmp_path, capsys):
    d, _ = rendered
    assert main(["detect", "--rgb", str(tmp_path / "missing.png"), "--json"]) == 2
    assert "cannot read colour image" in capsys.readouterr().err
    (tmp_path / "junk.png").write_bytes(b"not an image")
    assert main(["detect", "--rgb", str(tmp_path / "junk.png")]) == 2
    assert main(["detect", "--rgb", str(d / "frame.png"), "--depth", str(d / "depth.npy")]) == 2
    assert "--intrinsics" in capsys.readouterr().err
    (tmp_path / "bad.npy").write_bytes(b"garbage")
    assert main(["detect", "--rgb", str(d / "frame.png"), "--depth", str(tmp_path / "bad.npy"),
                 "--intrinsics", "200", "200", "212", "120"]) == 2


def test_train_detector_runs_a_couple_of_steps(tmp_path):
    out = tmp_path / "w.pt"
    rc = main(["train-detector", "--frames", "6", "--epochs", "1", "--batch", "4", "--max-steps", "2", "--out", str(out)])
    assert rc == 0 and out.is_file()
    side = json.loads(out.with_suffix(".json").read_text())
    assert side["dataset"]["seed"] == 1 and side["dataset"]["frames"] == 6 and side["training"]["steps"] == 2
    assert "val_recall" in side["metrics"]
    rc = main(["detect", "--rgb", str(tmp_path / "none.png"), "--weights", str(out)])
    assert rc == 2


def _digest(path):
    import hashlib

    return hashlib.sha256(path.read_bytes()).hexdigest() if path.is_file() else None


def test_train_detector_by_default_writes_a_new_file_in_the_working_directory(tmp_path, monkeypatch, capsys):
    """The issue's command, run from another directory: the shipped weights stay as they were."""
    shipped = DEFAULT_WEIGHTS, DEFAULT_WEIGHTS.with_suffix(".json")
    before = [_digest(p) for p in shipped]
    monkeypatch.chdir(tmp_path)
    rc = main(["train-detector", "--frames", "8", "--epochs", "1", "--max-steps", "2"])
    assert rc == 0
    assert [_digest(p) for p in shipped] == before
    written = sorted(tmp_path.glob("ball_detector_*.pt"))
    assert len(written) == 1 and written[0].with_suffix(".json").is_file()
    assert str(written[0]) in capsys.readouterr().out  # it says where it wrote


def test_default_destination_never_names_an_existing_file(tmp_path, monkeypatch):
    from cyboracket_console.commands.train_detector import weights_destination

    monkeypatch.chdir(tmp_path)
    first = weights_destination(None, False, now=1.8e9)
    assert first.parent == tmp_path and not first.exists()
    first.write_bytes(b"trained earlier in the same second")
    second = weights_destination(None, False, now=1.8e9)
    assert second != first and not second.exists() and second.suffix == ".pt"


def test_train_detector_refuses_the_shipped_path_without_the_flag(tmp_path, capsys):
    for target in (DEFAULT_WEIGHTS, DEFAULT_WEIGHTS.with_suffix(".json")):
        before = _digest(DEFAULT_WEIGHTS)
        assert main(["train-detector", "--frames", "8", "--epochs", "1", "--max-steps", "2", "--out", str(target)]) == 2
        assert "--replace-shipped" in capsys.readouterr().err
        assert _digest(DEFAULT_WEIGHTS) == before


def test_replace_shipped_names_the_shipped_weights():
    from cyboracket_console.commands.train_detector import weights_destination

    assert weights_destination(None, True) == DEFAULT_WEIGHTS.resolve()
    with pytest.raises(ValueError, match="drop --out"):
        weights_destination(DEFAULT_WEIGHTS.parent / "other.pt", True)
