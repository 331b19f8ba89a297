"""`cyboracket estimate`: replay 3D ball measurements (JSONL) through the EKF and the prediction."""
from __future__ import annotations

import argparse
import dataclasses
import json
import math
import sys
from collections.abc import Iterator
from typing import Any, TextIO


class MeasurementLineError(ValueError):
    """One input line cannot be used; the message names the line."""


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "estimate",
        help="replay 3D measurements through the EKF and hit-plane prediction",
        description=(
            "Input: one JSON object per line, {\"t\": s, \"p\": [x, y, z] world m, \"R\": optional 3x3 m^2}. "
            "Output: one JSON object per input line with t, accepted, p, v, P_pos, crossings, landing."
        ),
    )
    p.add_argument("--input", required=True, help="measurements JSONL file, or - for stdin")
    p.add_argument("--output", default="-", help="output JSONL file (default stdout)")
    p.add_argument("--hit-height", type=float, default=None, help="hit plane height z0 [m]")
    p.add_argument("--k1", type=float, default=None, help="linear drag k1 [1/s]")
    p.add_argument("--k2", type=float, default=None, help="quadratic drag k2 [1/m]")
    p.add_argument("--restitution", type=float, default=None, help="bounce restitution e")
    p.add_argument("--horizon", type=float, default=None, help="prediction horizon [s]")
    p.add_argument("--skip-bad", action="store_true", help="skip malformed lines (counted on stderr) instead of failing")
    p.set_defaults(func=run)


def parse_measurement(line: str, line_no: int, last_t: float | None) -> tuple[float, list[float], list[list[float]] | None]:
    """Validate one JSONL line; raises MeasurementLineError naming the line."""
    try:
        obj = json.loads(line)
    except json.JSONDecodeError as exc:
        raise MeasurementLineError(f"line {line_no}: malformed JSON ({exc.msg})") from None
    if not isinstance(obj, dict) or "t" not in obj or "p" not in obj:
        raise MeasurementLineError(f"line {line_no}: expected an object with keys 't' and 'p'")
    t, p, R = obj["t"], obj["p"], obj.get("R")
    if not isinstance(t, (int, float)) or isinstance(t, bool) or not math.isfinite(t):
        raise MeasurementLineError(f"line {line_no}: 't' must be a finite number, got {t!r}")
    if last_t is not None and t < last_t:
        raise MeasurementLineError(f"line {line_no}: time goes backwards ({t} s after {last_t} s)")
    if not _is_vector(p, 3):
        raise MeasurementLineError(f"line {line_no}: 'p' must be 3 finite numbers, got {p!r}")
    if R is not None and not (isinstance(R, list) and len(R) == 3 and all(_is_vector(r, 3) for r in R)):
        raise MeasurementLineError(f"line {line_no}: 'R' must be a 3x3 list of finite numbers")
    return float(t), [float(c) for c in p], R


def _is_vector(value: Any, n: int) -> bool:
    return (
        isinstance(value, list)
        and len(value) == n
        and all(isinstance(c, (int, float)) and not isinstance(c, bool) and math.isfinite(c) for c in value)
    )


def _lines(stream: TextIO) -> Iterator[tuple[int, str]]:
    for i, line in enumerate(stream, start=1):
        if line.strip():
            yield i, line


def run(args: argparse.Namespace) -> int:
    import numpy as np

    from pipeline.estimation.dynamics import BallModel
    from pipeline.estimation.ekf import BallFilter, EkfConfig
    from pipeline.estimation.prediction import PredictionConfig, rollout

    model_overrides = {k: v for k, v in (("k1_per_s", args.k1), ("k2_per_m", args.k2), ("restitution", args.restitution)) if v is not None}
    pred_overrides = {k: v for k, v in (("hit_height_m", args.hit_height), ("horizon_s", args.horizon)) if v is not None}
    try:
        model = dataclasses.replace(BallModel(), **model_overrides)
        ekf_config = EkfConfig(model=model)
        pred_config = dataclasses.replace(PredictionConfig(), **pred_overrides)
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    try:
        src = sys.stdin if args.input == "-" else open(args.input, encoding="utf-8")
    except OSError as exc:
        print(f"error: cannot read {args.input}: {exc.strerror}", file=sys.stderr)
        return 2
    out = sys.stdout if args.output == "-" else open(args.output, "w", encoding="utf-8")
    filt = BallFilter(ekf_config)
    skipped = 0
    last_t: float | None = None
    try:
        for line_no, line in _lines(src):
            try:
                t, p, R = parse_measurement(line, line_no, last_t)
            except MeasurementLineError as exc:
                if not args.skip_bad:
                    print(f"error: {exc}", file=sys.stderr)
                    return 1
                skipped += 1
                print(f"skipped: {exc}", file=sys.stderr)
                continue
            last_t = t
            step = filt.step(t, np.array(p), None if R is None else np.array(R))
            out.write(json.dumps(_record(t, step, model, pred_config, rollout)) + "\n")
    finally:
        if src is not sys.stdin:
            src.close()
        if out is not sys.stdout:
            out.close()
    if skipped:
        print(f"skipped {skipped} bad line(s)", file=sys.stderr)
    return 0


def _record(t, step, model, pred_config, rollout_fn) -> dict:
    est = step.estimate
    record: dict[str, Any] = {"t": t, "accepted": bool(step.accepted), "reason": step.reason}
    if est is None:
        record.update(p=None, v=None, P_pos=None, crossings=[], landing=None)
        return record
    pred = rollout_fn(est.t_s, est.x, model, pred_config)
    record.update(
        p=est.p_world.tolist(),
        v=est.v_world.tolist(),
        P_pos=est.P_pos.tolist(),
        crossings=[
            {"t": c.t_s, "p": c.p_world.tolist(), "v": c.v_world.tolist(), "after_bounce": c.after_bounce}
            for c in pred.crossings
        ],
        landing=None if pred.landing is None else {"t": pred.landing.t_s, "p": pred.landing.p_world.tolist()},
    )
    return record
