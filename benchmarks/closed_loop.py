"""Closed-loop benchmark: hit and return rates over many ball-machine trials in MuJoCo, with the real-time factor."""
from __future__ import annotations

import argparse
import json
import platform
import time

from pipeline.config import pipeline_config_for_executor
from pipeline.core import PipelineCore
from pipeline.planning.executor_model import ExecutorModel, executor_model_for, executor_model_of
from sim.ball_machine import BallMachine
from sim.evaluation import EvalConfig, PerceptionConfig, run_evaluation, run_trial, summarize, trial_rng, write_outputs
from sim.executor_params import DEFAULT_EXECUTOR, EXECUTOR_KINDS, make_executor
from sim.world import SimWorld


def main(*, trials: int = 200, seed: int = 0, preset: str = "standard", perception: str = "noisy", out: str | None = None,
         executor: str = DEFAULT_EXECUTOR, executor_params: str | None = None, spin: str | None = None,
         court: str = "hard", surface_spread: bool = True, end_on_fall: bool = False, plan_for: str = "auto",
         stream: str | None = None) -> dict:  # fmt: skip
    t0 = time.perf_counter()
    world = SimWorld()
    ex = make_executor(executor, world, executor_params)
    model = planner_model(executor, executor_params, plan_for)
    pipeline = PipelineCore.for_kinematics(ex.kin, pipeline_config_for_executor(model))
    setup_s = time.perf_counter() - t0
    config = EvalConfig(trials=trials, seed=seed, preset=preset, perception=PerceptionConfig(mode=perception), executor=executor,
                        spin=spin, court=court, surface_spread=surface_spread, end_on_fall=end_on_fall)  # fmt: skip
    if stream:
        results, summary = _run_streaming(world, ex, pipeline, config, stream)
    else:
        results, summary = run_evaluation(world, ex, pipeline, config, progress=True)
    if out:
        from pathlib import Path

        write_outputs(Path(out), results, summary, config)
    lo, hi = summary["hit_rate_ci95"]
    rlo, rhi = summary["return_rate_ci95"]
    print(f"machine: {platform.processor() or platform.machine()}, python {platform.python_version()}, G1 {world.info.g1_kind}")
    print(f"setup {setup_s:.1f} s; {trials} trials, preset {preset}, perception {perception}, seed {seed}, executor {summary['executor']}, "
          f"spin {spin or 'preset mix'}, court {court}{' (spread)' if surface_spread else ' (nominal)'}, "
          f"planner's executor model {model.name}")
    print(f"hit rate    {summary['hit_rate']:.1%} (95% Wilson {lo:.1%}-{hi:.1%})")
    print(f"return rate {summary['return_rate']:.1%} (95% Wilson {rlo:.1%}-{rhi:.1%})")
    print(f"miss reasons {summary['miss_reasons']}; falls {summary['falls']} of {trials} (end on fall: {end_on_fall})")
    print(f"real-time factor {summary['real_time_factor']:.2f}x")
    for group in ("by_spin_class", "by_court"):
        for name, g in summary[group].items():
            print(f"  {group[3:]:10s} {name:8s} {g['trials']:4d} trials  hit {g['hit_rate']:.1%}  return {g['return_rate']:.1%}")
    print(json.dumps(summary))
    return summary


def _run_streaming(world, ex, pipeline, config: EvalConfig, path: str):
    """run_evaluation's trials (the same launches and per-trial generators), each appended to ``path`` as a JSON line
    the moment it ends, so that an interrupted run keeps the trials it finished."""
    machine = BallMachine(config.preset, config.seed, model=world.config.ball.model, court=world.config.court)
    results = []
    wall0 = time.perf_counter()
    with open(path, "w") as f:
        for i in range(config.trials):
            res = run_trial(world, ex, pipeline, machine.sample(), config, trial_rng(config.seed, i), index=i)
            results.append(res)
            f.write(json.dumps(res.to_dict()) + "\n")
            f.flush()
    summary = summarize(results, time.perf_counter() - wall0)
    summary["executor"] = getattr(ex, "kind", config.executor)
    return results, summary


def planner_model(executor: str, executor_params: str | None, plan_for: str) -> ExecutorModel:
    """The executor model the planner is given: the running executor's calibration ("auto": the parameter file
    when one is loaded, else the executor kind's measured model), or a named one ("sonic", "ideal", a .json)."""
    return executor_model_for(plan_for) if plan_for != "auto" else executor_model_of(executor, executor_params)


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--trials", type=int, default=200)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--preset", default="standard")
    parser.add_argument("--perception", default="noisy", choices=("truth", "noisy"))
    parser.add_argument("--out", default=None)
    parser.add_argument("--executor", default=DEFAULT_EXECUTOR, choices=EXECUTOR_KINDS,
                        help="sonic (SONIC-faithful, default) or ideal (the planner's own model, an upper bound)")
    parser.add_argument("--executor-params", default=None, help="sonic executor parameter file (calibrate-executor)")
    parser.add_argument("--spin", default=None, choices=("flat", "topspin", "slice", "mixed"),
                        help="ball-machine spin mode (default: the preset's own mix)")
    parser.add_argument("--court", default="hard", choices=("hard", "clay", "grass"), help="court profile (default hard)")
    parser.add_argument("--no-surface-spread", action="store_true", help="bounce on the court's middle e and mu (no per-launch draw)")
    parser.add_argument("--end-on-fall", action="store_true", help="a fall of the executor ends the trial (outcome fell)")
    parser.add_argument("--plan-for", default="auto",
                        help="the planner's executor model: auto (the executor's calibration), sonic, ideal or a .json file")
    parser.add_argument("--stream", default=None, help="append each finished trial to this JSONL file as it ends")
    a = parser.parse_args()
    main(trials=a.trials, seed=a.seed, preset=a.preset, perception=a.perception, out=a.out, executor=a.executor,
         executor_params=a.executor_params, spin=a.spin, court=a.court, surface_spread=not a.no_surface_spread,
         end_on_fall=a.end_on_fall, plan_for=a.plan_for, stream=a.stream)
