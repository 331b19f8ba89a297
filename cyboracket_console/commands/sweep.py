"""`cyboracket sweep`: a paired grid of pipeline parameters over the same simulated trials."""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "sweep",
        help="run a grid of parameter values on the same trials; paired comparison against the first cell",
        description=(
            "Every cell of the grid (--set NAME=V1,V2,... per parameter, names as the console's sliders and "
            "PUT /api/params name them) runs the same trials (launches and noise of --seed). The table gives hit "
            "and return rates with 95%% Wilson intervals and, against the first cell, the paired difference and "
            "McNemar's exact p-value. DIR receives trials.jsonl (streamed), sweep.csv, sweep.json, sweep.png and "
            "best_params.json (the best cell as a parameter set: `cyboracket run --params-file`, or --save-best "
            "NAME puts it into the console's parameter sets)."
        ),
    )
    p.add_argument("--set", dest="sets", action="append", default=[], metavar="NAME=V1,V2,...",
                   help="one grid axis (repeat for more); the first value of each is the reference cell's")  # fmt: skip
    p.add_argument("--trials", type=int, default=40, help="trials per cell (default 40)")
    p.add_argument("--seed", type=int, default=0, help="seed of the ball machine and the perception noise")
    p.add_argument("--preset", default="standard", help="ball-machine preset: easy, standard, hard")
    p.add_argument("--perception", default="noisy", choices=("truth", "noisy", "rendered"), help="what the pipeline sees")
    p.add_argument("--executor", choices=("sonic", "ideal"), default="sonic", help="SONIC-faithful or ideal executor")
    p.add_argument("--executor-params", default=None, metavar="FILE", help="sonic executor parameters (calibrate-executor)")
    p.add_argument("--g1-model", default=None, help="G1 MJCF path (default: resolve env var / mjlab / embedded)")
    p.add_argument("--render-roi", type=int, default=224, metavar="PX",
                   help="rendered perception: side of the region the head camera renders while tracking [px]; 0: full frames (default 224)")  # fmt: skip
    p.add_argument("--max-trial-s", type=float, default=6.0, help="cut-off of one trial [s] of simulated time (default 6)")
    p.add_argument("--out", type=Path, default=None, metavar="DIR", help="the sweep's directory (required unless --resume)")
    p.add_argument("--resume", type=Path, default=None, metavar="DIR", help="complete an interrupted sweep in DIR")
    p.add_argument("--workers", type=int, default=None, metavar="N", help="worker processes (default: the cores available)")
    p.add_argument("--ray", nargs="?", const="", default=None, metavar="ADDRESS",
                   help="run on Ray: a local Ray (no ADDRESS) or a cluster ('auto', 'ray://HOST:10001')")  # fmt: skip
    p.add_argument("--save-best", default=None, metavar="NAME",
                   help="also save the best cell as parameter set NAME in --params-dir (the console lists it under Load)")  # fmt: skip
    p.add_argument("--params-dir", type=Path, default=Path("params"), help="the console's parameter-set folder (default params)")
    p.add_argument("--json", action="store_true", help="print sweep.json's content on the last line")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from sim.ball_machine import PRESETS
    from sim.evaluation import EvaluationError
    from sim.parallel import (EvalStore, ParallelEvalError, check_setup, eval_config_from_meta, make_backend, make_tasks,
                              run_tasks, sample_launches, worker_setup_from_meta)  # fmt: skip
    from sim.sweep import SweepError, analyse, best_cell, format_cell, format_table, grid_cells, parse_sets, write_sweep_outputs

    try:
        if args.resume is not None:
            try:
                meta = json.loads((args.resume / "run.json").read_text())
            except (OSError, json.JSONDecodeError) as exc:
                raise SweepError(f"cannot resume {args.resume}: {exc}") from None
            out_dir = args.resume
            cells = [tuple((n, v) for n, v in cell) for cell in meta["cells"]]
        else:
            if args.out is None:
                raise SweepError("--out DIR is required (or --resume DIR)")
            if args.preset not in PRESETS:
                raise SweepError(f"unknown preset {args.preset!r}; choose one of {sorted(PRESETS)}")
            cells = grid_cells(parse_sets(args.sets))
            meta = {"format": "cyboracket.sweep-run/1", "trials": args.trials, "seed": args.seed, "preset": args.preset,
                    "perception": args.perception, "executor": args.executor, "g1_model": args.g1_model,
                    "executor_params": args.executor_params, "max_trial_s": args.max_trial_s, "render_roi_px": args.render_roi,
                    "cells": [[list(pair) for pair in cell] for cell in cells]}  # fmt: skip
            out_dir = args.out
        config = eval_config_from_meta(meta)
        setup = worker_setup_from_meta(meta, config)
        check_setup(setup)
        backend = make_backend(args.workers, args.ray or None, args.ray is not None)
        store = EvalStore.create(out_dir, meta, resume=args.resume is not None)
    except (SweepError, EvaluationError, KeyError, TypeError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    tasks = make_tasks(sample_launches(config), cells)
    bar = tqdm(total=len(tasks), initial=len(store.done), desc=f"sweep {len(cells)} cells x {config.trials} trials")

    def on_result(row: dict) -> None:
        bar.update(1)

    try:
        run_tasks(backend, setup, config, tasks, store, on_result)
    except ParallelEvalError as exc:
        bar.close()
        print(f"error: {exc}; the finished trials are in {out_dir}: --resume {out_dir}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        bar.close()
        print(f"interrupted: {len(store.done)}/{len(tasks)} trials kept in {out_dir}; --resume {out_dir} completes it", file=sys.stderr)
        return 130
    bar.close()
    stats = analyse(store.done, cells)
    doc = write_sweep_outputs(out_dir, stats, {k: v for k, v in meta.items() if k != "cells"})
    print(format_table(stats), file=sys.stderr)
    best = best_cell(stats)
    print(f"best cell {best.cell}: {format_cell(best.params)} -> {out_dir / 'best_params.json'}", file=sys.stderr)
    if args.save_best:
        from cyboracket_console.params import write_param_file

        safe = "".join(ch for ch in args.save_best if ch.isalnum() or ch in "-_") or "sweep_best"  # as the console's Save
        args.params_dir.mkdir(parents=True, exist_ok=True)
        target = args.params_dir / f"{safe}.json"
        write_param_file(target, json.loads((out_dir / "best_params.json").read_text()))
        print(f"saved as parameter set {safe!r}: {target}", file=sys.stderr)
    if args.json:
        print(json.dumps(doc))
    return 0
