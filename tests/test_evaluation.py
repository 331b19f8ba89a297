"""A short closed-loop evaluation end to end, plus the statistics it reports."""
from __future__ import annotations

import json

import numpy as np
import pytest

from sim.evaluation import EvalConfig, EvaluationError, PerceptionConfig, measure_ball, wilson_interval


def test_wilson_interval_known_values():
    # 15/20 (the paper's 75 %): Wilson 95 % interval about 53.1 %-88.8 %.
    lo, hi = wilson_interval(15, 20)
    np.testing.assert_allclose([lo, hi], [0.5313, 0.8881], atol=1e-3)
    assert wilson_interval(0, 10)[0] == 0.0 and wilson_interval(10, 10)[1] == pytest.approx(1.0)
    np.testing.assert_allclose(wilson_interval(0, 10)[1], 0.2775, atol=1e-3)


def test_noisy_measurement_is_unbiased_and_hides_out_of_view_balls():
    rng = np.random.default_rng(0)
    T_world_camera = np.eye(4)
    T_world_camera[:3, :3] = np.array([[0, 0, 1], [-1, 0, 0], [0, -1, 0]])  # optical z along world +x
    T_world_camera[:3, 3] = [0, 0, 1.2]
    cfg = PerceptionConfig(mode="noisy", detection_prob=1.0)
    p_ball = np.array([4.0, 0.3, 1.4])
    samples = np.array([measure_ball(p_ball, T_world_camera, cfg, rng)[0] for _ in range(400)])
    np.testing.assert_allclose(samples.mean(axis=0), p_ball, atol=0.01)
    assert 0.01 < samples[:, 0].std() < 0.06  # about 3 cm depth noise at 4 m
    assert measure_ball(np.array([-3.0, 0.0, 1.2]), T_world_camera, cfg, rng) is None  # behind the camera
    assert measure_ball(np.array([0.2, 0.0, 1.2]), T_world_camera, cfg, rng) is None  # closer than 0.4 m


def test_config_rejects_unknown_perception():
    with pytest.raises(EvaluationError, match="truth"):
        EvalConfig(perception=PerceptionConfig(mode="psychic"))


@pytest.mark.slow
def test_five_trial_cli_evaluation_writes_outputs(tmp_path, capsys):
    from cyboracket_console.cli import main

    rc = main(["eval", "--trials", "5", "--seed", "1", "--preset", "standard", "--perception", "noisy",
               "--out", str(tmp_path), "--json"])  # fmt: skip
    assert rc == 0
    summary = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert summary["trials"] == 5
    assert 0 <= summary["returns"] <= summary["hits"] <= 5
    assert sum(summary["miss_reasons"].values()) == 5 - summary["returns"]
    assert summary["real_time_factor"] > 0
    lines = (tmp_path / "trials.jsonl").read_text().splitlines()
    assert len(lines) == 5 and "speed_mps" in json.loads(lines[0])
    assert (tmp_path / "summary.json").is_file() and (tmp_path / "outcomes.png").stat().st_size > 1000


def test_rendered_perception_needs_its_measurement_source():
    from sim.evaluation import EvalConfig, EvaluationError, PerceptionConfig, run_evaluation

    config = EvalConfig(trials=1, perception=PerceptionConfig(mode="rendered"))
    with pytest.raises(EvaluationError, match="measurement source"):
        run_evaluation(None, None, None, config, progress=False)


def test_rendered_cli_evaluation_sees_the_ball_only_through_its_camera(tmp_path, capsys):
    """One trial closed through rendered frames, detector, tracker and depth: measurements arrive."""
    from cyboracket_console.cli import main

    rc = main(["eval", "--trials", "1", "--seed", "3", "--preset", "easy", "--perception", "rendered",
               "--out", str(tmp_path), "--json"])  # fmt: skip
    assert rc == 0
    summary = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    trial = json.loads((tmp_path / "trials.jsonl").read_text().splitlines()[0])
    assert summary["trials"] == 1
    # The camera renders at 100 Hz for a flight of over a second: dozens of detections must get through.
    assert trial["measurements"] > 30, trial


def test_a_trials_noise_stream_depends_on_seed_and_index_only():
    from sim.evaluation import trial_rng

    first = trial_rng(0, 3).normal(size=4)
    trial_rng(0, 2).normal(size=1000)  # an earlier, longer trial does not shift trial 3's noise
    np.testing.assert_array_equal(trial_rng(0, 3).normal(size=4), first)
    assert not np.allclose(trial_rng(0, 4).normal(size=4), first)
    assert not np.allclose(trial_rng(1, 3).normal(size=4), first)
