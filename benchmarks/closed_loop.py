"""Closed-loop benchmark: hit and return rates over many ball-machine trials in MuJoCo, with the real-time factor."""
from __future__ import annotations

import argparse
import json
import platform
import time

from pipeline.core import PipelineCore
from sim.evaluation import EvalConfig, PerceptionConfig, run_evaluation, write_outputs
from sim.executor_params import DEFAULT_EXECUTOR, EXECUTOR_KINDS, make_executor
from sim.world import SimWorld


def main(*, trials: int = 200, seed: int = 0, preset: str = "standard", perception: str = "noisy", out: str | None = None,
         executor: str = DEFAULT_EXECUTOR, executor_params: str | None = None, spin: str | None = None,
         court: str = "hard", surface_spread: bool = True) -> dict:  # fmt: skip
    t0 = time.perf_counter()
    world = SimWorld()
    ex = make_executor(executor, world, executor_params)
    pipeline = PipelineCore.for_kinematics(ex.kin)
    setup_s = time.perf_counter() - t0
    config = EvalConfig(trials=trials, seed=seed, preset=preset, perception=PerceptionConfig(mode=perception), executor=executor,
                        spin=spin, court=court, surface_spread=surface_spread)  # fmt: skip
    results, summary = run_evaluation(world, ex, pipeline, config, progress=True)
    if out:
        from pathlib import Path

        write_outputs(Path(out), results, summary, config)
    lo, hi = summary["hit_rate_ci95"]
    rlo, rhi = summary["return_rate_ci95"]
    print(f"machine: {platform.processor() or platform.machine()}, python {platform.python_version()}, G1 {world.info.g1_kind}")
    print(f"setup {setup_s:.1f} s; {trials} trials, preset {preset}, perception {perception}, seed {seed}, executor {summary['executor']}, "
          f"spin {spin or 'preset mix'}, court {court}{' (spread)' if surface_spread else ' (nominal)'}")
    print(f"hit rate    {summary['hit_rate']:.1%} (95% Wilson {lo:.1%}-{hi:.1%})")
    print(f"return rate {summary['return_rate']:.1%} (95% Wilson {rlo:.1%}-{rhi:.1%})")
    print(f"miss reasons {summary['miss_reasons']}")
    print(f"real-time factor {summary['real_time_factor']:.2f}x")
    for group in ("by_spin_class", "by_court"):
        for name, g in summary[group].items():
            print(f"  {group[3:]:10s} {name:8s} {g['trials']:4d} trials  hit {g['hit_rate']:.1%}  return {g['return_rate']:.1%}")
    print(json.dumps(summary))
    return summary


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
    a = parser.parse_args()
    main(trials=a.trials, seed=a.seed, preset=a.preset, perception=a.perception, out=a.out, executor=a.executor,
         executor_params=a.executor_params, spin=a.spin, court=a.court, surface_spread=not a.no_surface_spread)
