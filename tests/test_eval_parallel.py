"""Parallel evaluation: a trial's outcome depends on (seed, index) only, whatever the workers and the order;
results stream to trials.jsonl and an interrupted run is completed by --resume."""
from __future__ import annotations

import json

import pytest

from sim.evaluation import EvalConfig, PerceptionConfig
from sim.parallel import (
    EvalStore,
    InProcessBackend,
    ParallelEvalError,
    ProcessBackend,
    WorkerSetup,
    make_tasks,
    run_tasks,
    sample_launches,
)

SEED = 3
TRIALS = 4
SETUP = WorkerSetup(perception="noisy", seed=SEED)
CONFIG = EvalConfig(trials=TRIALS, seed=SEED, preset="standard", perception=PerceptionConfig(mode="noisy"))
# What a trial's outcome is: the referee's verdict, how long it ran in simulation, what the pipeline saw.
OUTCOME_KEYS = ("launch", "hit", "returned", "reason", "t_hit_s", "p_landing_world", "sim_time_s", "measurements")


def _outcomes(rows: list[dict]) -> dict[int, dict]:
    return {r["index"]: {k: r[k] for k in OUTCOME_KEYS} for r in rows}


@pytest.fixture(scope="module")
def reference_rows() -> dict[int, dict]:
    """The 4 trials in index order in one in-process worker (one world, executor and core for all)."""
    tasks = make_tasks(sample_launches(CONFIG), [()])
    rows, _ = run_tasks(InProcessBackend(), SETUP, CONFIG, tasks)
    return _outcomes(rows)


@pytest.mark.slow
def test_one_and_two_workers_give_the_same_trials_in_any_order(reference_rows):
    # Two spawned workers, the trials submitted in reverse order: each worker's history differs from the
    # reference's (trial 2 follows trial 3 or nothing instead of trial 1), so any state a worker carried
    # from one trial to the next would change an outcome.
    tasks = make_tasks(sample_launches(CONFIG), [()])[::-1]
    rows, _ = run_tasks(ProcessBackend(2), SETUP, CONFIG, tasks)
    assert sorted(r["index"] for r in rows) == list(range(TRIALS))
    assert _outcomes(rows) == reference_rows


@pytest.mark.slow
def test_parallel_trials_match_the_sequential_evaluation(reference_rows):
    # The sequential run_evaluation draws its launches from the same ball-machine stream and its noise from
    # trial_rng(seed, i): the parallel trials are the same trials (the first two here).
    from pipeline.core import PipelineCore
    from sim.evaluation import run_evaluation
    from sim.executor_params import make_executor
    from sim.scene import SceneConfig
    from sim.world import SimWorld

    world = SimWorld(SceneConfig())
    executor = make_executor("sonic", world)
    results, _ = run_evaluation(world, executor, PipelineCore.for_kinematics(executor.kin),
                                EvalConfig(trials=2, seed=SEED, perception=PerceptionConfig(mode="noisy")), progress=False)  # fmt: skip
    sequential = _outcomes([r.to_dict() for r in results])
    assert sequential == {i: reference_rows[i] for i in (0, 1)}


@pytest.mark.slow
def test_resume_completes_an_interrupted_run_with_the_same_trials(tmp_path, reference_rows):
    from cyboracket_console.cli import main

    out = tmp_path / "run"
    assert main(["eval", "--trials", "3", "--seed", str(SEED), "--workers", "1", "--out", str(out)]) == 0
    full = [json.loads(line) for line in (out / "trials.jsonl").read_text().splitlines()]
    assert _outcomes(full) == {i: reference_rows[i] for i in range(3)}
    # Interrupted after the first trial, in the middle of writing the second line.
    first = json.dumps(full[0])
    (out / "trials.jsonl").write_text(first + "\n" + json.dumps(full[1])[:40])
    assert main(["eval", "--resume", str(out), "--workers", "1"]) == 0
    resumed = [json.loads(line) for line in (out / "trials.jsonl").read_text().splitlines()]
    assert [r["index"] for r in resumed] == [0, 1, 2]
    assert _outcomes(resumed) == _outcomes(full)
    summary = json.loads((out / "summary.json").read_text())
    assert summary["trials"] == 3 and summary["hits"] == sum(r["hit"] for r in full)


def test_a_run_directory_is_not_overwritten_nor_resumed_with_other_settings(tmp_path):
    meta = {"trials": 4, "seed": 0, "preset": "standard"}
    store = EvalStore.create(tmp_path, meta, resume=False)
    store.append({"cell": 0, "index": 0, "hit": True})
    with pytest.raises(ParallelEvalError, match="--resume"):
        EvalStore.create(tmp_path, meta, resume=False)
    with pytest.raises(ParallelEvalError, match="seed"):
        EvalStore.create(tmp_path, {**meta, "seed": 1}, resume=True)
    assert set(EvalStore.create(tmp_path, meta, resume=True).done) == {(0, 0)}
    with pytest.raises(ParallelEvalError, match="run.json"):
        EvalStore.create(tmp_path / "elsewhere", meta, resume=True)


@pytest.mark.slow
def test_a_worker_that_cannot_start_is_an_error_not_a_hang(tmp_path):
    setup = WorkerSetup(g1_model=str(tmp_path / "missing_g1.xml"), perception="noisy")
    tasks = make_tasks(sample_launches(EvalConfig(trials=2, seed=0)), [()])
    with pytest.raises(ParallelEvalError, match="worker"):
        run_tasks(ProcessBackend(2), setup, CONFIG, tasks)


@pytest.mark.slow
def test_four_trials_on_a_local_ray_with_two_cpus(reference_rows):
    pytest.importorskip("ray")
    from sim.parallel import RayBackend

    tasks = make_tasks(sample_launches(CONFIG), [()])
    seen = []
    rows, _ = run_tasks(RayBackend(address=None, num_cpus=2), SETUP, CONFIG, tasks, on_result=seen.append)
    assert len(seen) == TRIALS  # streamed one by one as they completed
    assert _outcomes(rows) == reference_rows


def test_settings_every_worker_would_refuse_are_refused_before_any_starts(tmp_path, capsys):
    from cyboracket_console.cli import main

    assert main(["eval", "--executor", "ideal", "--executor-params", str(tmp_path / "p.json"), "--workers", "2"]) == 2
    assert "sonic executor only" in capsys.readouterr().err
    assert main(["eval", "--g1-model", str(tmp_path / "nope.xml"), "--workers", "2"]) == 2
    assert "not found" in capsys.readouterr().err
    assert main(["eval", "--resume", str(tmp_path / "never_ran")]) == 2
