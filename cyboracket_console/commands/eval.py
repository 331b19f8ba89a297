"""`cyboracket eval`: batch closed-loop evaluation in MuJoCo (ball machine, perception, pipeline, SONIC stand-in, referee)."""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "eval",
        help="run N simulated trials and report hit/return rates with 95%% Wilson intervals",
        description=(
            "Each trial launches a ball from the ball machine; the pipeline sees only its perception "
            "(--perception truth: the true ball; noisy: D455-like measurements of it; rendered: head-camera "
            "frames rendered in MuJoCo through the detector and the depth pipeline), streams SONIC planner bytes "
            "to the simulated whole-body executor, and the referee decides hit / return / miss reason. "
            "The rates go to stderr; with --out DIR, DIR receives trials.jsonl, summary.json and outcomes.png."
        ),
    )
    p.add_argument("--trials", type=int, default=20, help="number of trials (default 20)")
    p.add_argument("--seed", type=int, default=0, help="seed of the ball machine and the perception noise")
    p.add_argument("--preset", default="standard", help="ball-machine preset: easy, standard, hard")
    p.add_argument("--spin", default=None, choices=("flat", "topspin", "slice", "mixed"),
                   help="ball-machine spin: flat, topspin, slice (20-60 rev/s) or mixed (thirds); default: the preset's mix")
    p.add_argument("--court", default="hard", choices=("hard", "clay", "grass"),
                   help="court the balls bounce on; each launch draws e and mu inside its range (default hard)")
    p.add_argument("--no-surface-spread", action="store_true", help="bounce on the court's middle e and mu, no per-launch draw")
    p.add_argument("--perception", default="noisy", choices=("truth", "noisy", "rendered"),
                   help="what the pipeline sees: the true ball, a D455-like measurement of it, or rendered frames through the detector")  # fmt: skip
    p.add_argument("--out", type=Path, default=None, metavar="DIR",
                   help="write trials.jsonl, summary.json and outcomes.png here (default: nothing written)")
    p.add_argument("--g1-model", default=None, help="G1 MJCF path (default: resolve env var / mjlab / embedded)")
    p.add_argument("--executor", choices=("sonic", "ideal"), default="sonic",
                   help="SONIC-faithful executor (default) or the ideal one (the planner's own model, an upper bound)")
    p.add_argument("--executor-params", default=None, metavar="FILE", help="sonic executor parameters (calibrate-executor)")
    p.add_argument("--json", action="store_true", help="print the summary as JSON on the last line")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from sim.ball_machine import PRESETS
    from pipeline.core import PipelineCore
    from sim.evaluation import EvalConfig, EvaluationError, PerceptionConfig, run_evaluation, write_outputs
    from sim.executor_params import ExecutorParamsError, make_executor
    from sim.scene import SceneConfig
    from sim.world import SimWorld

    if args.preset not in PRESETS:
        print(f"error: unknown preset {args.preset!r}; choose one of {sorted(PRESETS)}", file=sys.stderr)
        return 2
    try:
        config = EvalConfig(trials=args.trials, seed=args.seed, preset=args.preset,
                            perception=PerceptionConfig(mode=args.perception), executor=args.executor,
                            spin=args.spin, court=args.court, surface_spread=not args.no_surface_spread)  # fmt: skip
        world = SimWorld(SceneConfig(g1_mjcf=args.g1_model))
        executor = make_executor(args.executor, world, args.executor_params)
    except (EvaluationError, ExecutorParamsError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    pipeline = PipelineCore.for_kinematics(executor.kin)
    source = None
    if args.perception == "rendered":
        from sim.rendered_perception import RenderedPerception

        # The core's own front end: what is evaluated is what the console runs on frames.
        source = RenderedPerception(world, frontend=pipeline.frontend, seed=args.seed)
    try:
        results, summary = run_evaluation(world, executor, pipeline, config, progress=True, source=source)
    finally:
        if source is not None:
            source.close()
    if args.out is not None:
        write_outputs(args.out, results, summary, config)
    lo, hi = summary["hit_rate_ci95"]
    rlo, rhi = summary["return_rate_ci95"]
    print(f"executor    {summary['executor']}", file=sys.stderr)
    print(f"hit rate    {summary['hit_rate']:.1%}  (95% CI {lo:.1%}-{hi:.1%})  {summary['hits']}/{summary['trials']}", file=sys.stderr)
    print(f"return rate {summary['return_rate']:.1%}  (95% CI {rlo:.1%}-{rhi:.1%})  {summary['returns']}/{summary['trials']}", file=sys.stderr)
    print(f"misses      {summary['miss_reasons']}", file=sys.stderr)
    print(f"real-time factor {summary['real_time_factor']:.2f}x", file=sys.stderr)
    for group in ("by_spin_class", "by_court"):
        for name, g in summary[group].items():
            print(f"  {group[3:]:10s} {name:8s} hit {g['hit_rate']:.1%}  return {g['return_rate']:.1%}  ({g['trials']} trials)",
                  file=sys.stderr)  # fmt: skip
    if args.json:
        print(json.dumps(summary))
    return 0
