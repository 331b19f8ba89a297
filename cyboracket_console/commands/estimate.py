"""`cyboracket estimate`: replay 3D ball measurements (JSONL) through the EKF and the prediction."""
from __future__ import annotations

import argparse
import dataclasses
import json
import math
import sys
from collections.abc import Iterator
from typing import Any, BinaryIO, TextIO

# A ball measurement lies within the camera's range of the robot; anything beyond a kilometre is a
# broken producer (1e308 overflows the filter's arithmetic to inf and then NaN).
MAX_ABS_POSITION_M = 1000.0
# A measurement covariance entry beyond this [m^2] (a sigma of 100 m) carries no information.
MAX_ABS_COVARIANCE_M2 = 1.0e4
# One measurement is ~100 bytes; a longer line is not one and is not read into memory whole.
MAX_LINE_BYTES = 64 * 1024
# The rollout allocates one sample per dt (10 ms): a long horizon is a memory bomb, not a prediction.
MAX_HORIZON_S = 10.0


class MeasurementLineError(ValueError):
    """One input line cannot be used; the message names the line."""


def _finite_float(text: str) -> float:
    """argparse type: a finite float (``nan`` and ``inf`` parse as floats but are no parameter)."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"must be a finite number, got {text!r}")
    return value


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "estimate",
        help="replay 3D measurements through the EKF and hit-plane prediction",
        description=(
            "Input: one JSON object per line (UTF-8), {\"t\": s, \"p\": [x, y, z] world m, \"R\": optional 3x3 m^2}. "
            "Output: one JSON object per input line with t, accepted, reason, p, v, spin (estimated spin w [rad/s], world), "
            "spin_rev_s (its magnitude [rev/s]), spin_probability, P_pos, bounces, crossings, landing. "
            "Exit status: 0 done, 1 a bad input line (or a diverged estimate), 2 bad parameters or files."
        ),
    )
    p.add_argument("--input", required=True, help="measurements JSONL file, or - for stdin")
    p.add_argument("--output", default="-", help="output JSONL file (default stdout); its folder must exist")
    p.add_argument("--hit-height", type=_finite_float, default=None, help="hit plane height z0 [m] (default 0.95)")
    p.add_argument("--k1", type=_finite_float, default=None, help="linear drag k1 [1/s], >= 0 (default 0)")
    p.add_argument("--k2", type=_finite_float, default=None, help="quadratic drag k2 [1/m], >= 0 (default 0.0186)")
    p.add_argument("--restitution", type=_finite_float, default=None, help="bounce restitution e, in (0, 1) (default 0.75)")
    p.add_argument("--bounce-friction", type=_finite_float, default=None,
                   help="sliding friction mu ball-court, >= 0 (default 0.6; 0 is the paper's frictionless bounce)")
    p.add_argument("--grip-ratio", type=_finite_float, default=None,
                   help="horizontal speed kept by a spinless ball that rolls off the bounce, in [0, 1] (default 0.6)")
    p.add_argument("--no-spin", action="store_true",
                   help="the paper's spinless model: no spin estimate (spin is reported as 0)")
    p.add_argument("--court-known", action="store_true",
                   help="the court's e and mu are the given ones: no court-spread covariance at the bounce "
                        "(default: any real court, e 0.73-0.81, mu 0.4-0.9)")
    p.add_argument("--horizon", type=_finite_float, default=None,
                   help=f"prediction horizon [s], in (0, {MAX_HORIZON_S:g}] (default 1.5)")
    p.add_argument("--skip-bad", action="store_true", help="skip malformed lines (counted on stderr) instead of failing")
    p.set_defaults(func=run)


def parse_measurement(line: str, line_no: int, last_t: float | None) -> tuple[float, list[float], list[list[float]] | None]:
    """Validate one JSONL line; raises MeasurementLineError naming the line."""
    try:
        obj = json.loads(line)
    except json.JSONDecodeError as exc:
        raise MeasurementLineError(f"line {line_no}: malformed JSON ({exc.msg})") from None
    except RecursionError:
        raise MeasurementLineError(f"line {line_no}: JSON nested too deeply") from None
    if not isinstance(obj, dict) or "t" not in obj or "p" not in obj:
        raise MeasurementLineError(f"line {line_no}: expected an object with keys 't' and 'p'")
    t, p, R = obj["t"], obj["p"], obj.get("R")
    if not _is_finite_number(t):
        raise MeasurementLineError(f"line {line_no}: 't' must be a finite number, got {_short(t)}")
    if last_t is not None and t < last_t:
        raise MeasurementLineError(f"line {line_no}: time goes backwards ({t} s after {last_t} s)")
    if not _is_vector(p, 3):
        raise MeasurementLineError(f"line {line_no}: 'p' must be 3 finite numbers, got {_short(p)}")
    if any(abs(c) > MAX_ABS_POSITION_M for c in p):
        raise MeasurementLineError(f"line {line_no}: 'p' = {_short(p)} is beyond {MAX_ABS_POSITION_M:g} m of the origin")
    if R is not None:
        if not (isinstance(R, list) and len(R) == 3 and all(_is_vector(r, 3) for r in R)):
            raise MeasurementLineError(f"line {line_no}: 'R' must be a 3x3 list of finite numbers")
        if any(abs(c) > MAX_ABS_COVARIANCE_M2 for r in R for c in r):
            raise MeasurementLineError(f"line {line_no}: 'R' has an entry beyond {MAX_ABS_COVARIANCE_M2:g} m^2")
        if not _is_symmetric_positive_definite(R):
            raise MeasurementLineError(f"line {line_no}: 'R' must be symmetric positive definite")
    return float(t), [float(c) for c in p], R


def _is_finite_number(value: Any) -> bool:
    if not isinstance(value, (int, float)) or isinstance(value, bool):
        return False
    try:
        return math.isfinite(value)  # an int beyond float range (10**400) raises here
    except OverflowError:
        return False


def _is_vector(value: Any, n: int) -> bool:
    return isinstance(value, list) and len(value) == n and all(_is_finite_number(c) for c in value)


def _is_symmetric_positive_definite(R: list[list[float]]) -> bool:
    import numpy as np

    M = np.array(R, dtype=float)
    if not np.allclose(M, M.T, rtol=1e-6, atol=1e-12):
        return False
    return bool(np.linalg.eigvalsh(M)[0] > 0.0)


def _short(value: Any, limit: int = 60) -> str:
    """repr of a bad value, cut so that a huge line does not come back whole in the message."""
    try:
        text = repr(value)
    except ValueError:  # an int with more digits than Python will print
        return "<an integer too large to print>"
    return text if len(text) <= limit else text[:limit] + "..."


def _lines(stream: BinaryIO) -> Iterator[tuple[int, str | MeasurementLineError]]:
    """Non-blank lines as (number, text), or (number, the error) for one that is no UTF-8 or too long."""
    line_no = 0
    while True:
        raw = stream.readline(MAX_LINE_BYTES + 1)
        if not raw:
            return
        line_no += 1
        if len(raw) > MAX_LINE_BYTES and not raw.endswith(b"\n"):
            while raw and not raw.endswith(b"\n"):  # drop the rest of the over-long line
                raw = stream.readline(MAX_LINE_BYTES)
            yield line_no, MeasurementLineError(f"line {line_no}: longer than {MAX_LINE_BYTES} bytes")
            continue
        try:
            text = raw.decode("utf-8")
        except UnicodeDecodeError as exc:
            yield line_no, MeasurementLineError(f"line {line_no}: not valid UTF-8 (byte {exc.start})")
            continue
        if text.strip():
            yield line_no, text


def run(args: argparse.Namespace) -> int:
    import numpy as np

    from pipeline.estimation.dynamics import BallModel
    from pipeline.estimation.ekf import BallFilter, EkfConfig
    from pipeline.estimation.prediction import PredictionConfig, rollout

    model_overrides = {
        k: v
        for k, v in (
            ("k1_per_s", args.k1), ("k2_per_m", args.k2), ("restitution", args.restitution),
            ("bounce_friction", args.bounce_friction), ("grip_ratio", args.grip_ratio),
        )
        if v is not None
    }
    pred_overrides = {k: v for k, v in (("hit_height_m", args.hit_height), ("horizon_s", args.horizon)) if v is not None}
    if args.horizon is not None and not 0.0 < args.horizon <= MAX_HORIZON_S:
        print(f"error: --horizon must lie in (0, {MAX_HORIZON_S:g}] s, got {args.horizon}", file=sys.stderr)
        return 2
    try:
        model = dataclasses.replace(BallModel(), **model_overrides)
        ekf_config = EkfConfig(model=model, spin=not args.no_spin)
        if args.court_known:
            ekf_config = dataclasses.replace(ekf_config, court=None)
        pred_config = dataclasses.replace(PredictionConfig(), **pred_overrides)
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    try:
        src: BinaryIO = sys.stdin.buffer if args.input == "-" else open(args.input, "rb")
    except OSError as exc:
        print(f"error: cannot read {args.input}: {exc.strerror}", file=sys.stderr)
        return 2
    try:
        out: TextIO = sys.stdout if args.output == "-" else open(args.output, "w", encoding="utf-8")
    except OSError as exc:
        if src is not sys.stdin.buffer:
            src.close()
        print(f"error: cannot write {args.output}: {exc.strerror}", file=sys.stderr)
        return 2
    filt = BallFilter(ekf_config)
    skipped = 0
    last_t: float | None = None
    try:
        for line_no, line in _lines(src):
            try:
                if isinstance(line, MeasurementLineError):
                    raise line
                t, p, R = parse_measurement(line, line_no, last_t)
                try:
                    with np.errstate(all="ignore"):  # a diverging track is detected below, not warned about
                        step = filt.step(t, np.array(p), None if R is None else np.array(R))
                        record = _record(t, step, model, pred_config, rollout)
                except (ArithmeticError, ValueError) as exc:  # overflow in the filter or the rollout
                    raise MeasurementLineError(f"line {line_no}: numerical failure ({exc})") from None
                text = _encode(line_no, record)
            except MeasurementLineError as exc:
                if filt.initialised and not _filter_is_finite(filt):
                    filt.reset()  # a diverged track must not poison the lines after it
                if not args.skip_bad:
                    print(f"error: {exc}", file=sys.stderr)
                    return 1
                skipped += 1
                print(f"skipped: {exc}", file=sys.stderr)
                continue
            last_t = t
            try:
                out.write(text)
            except OSError as exc:  # disk full, closed pipe
                print(f"error: cannot write {args.output}: {exc.strerror}", file=sys.stderr)
                return 2
    except OSError as exc:
        print(f"error: cannot read {args.input}: {exc.strerror}", file=sys.stderr)
        return 2
    finally:
        if src is not sys.stdin.buffer:
            src.close()
        if out is not sys.stdout:
            out.close()
    if skipped:
        print(f"skipped {skipped} bad line(s)", file=sys.stderr)
    return 0


def _filter_is_finite(filt) -> bool:
    import numpy as np

    est = filt.estimate()
    return est is None or bool(np.isfinite(est.x).all() and np.isfinite(est.P).all())


def _encode(line_no: int, record: dict) -> str:
    """One output line; strict JSON (no NaN/Infinity tokens): a non-finite estimate is an error."""
    try:
        return json.dumps(record, allow_nan=False) + "\n"
    except ValueError:
        raise MeasurementLineError(
            f"line {line_no}: the estimate became non-finite after this measurement (the track is dropped); "
            "check the times and positions around it"
        ) from None


def _record(t, step, model, pred_config, rollout_fn) -> dict:
    import numpy as np

    est = step.estimate
    record: dict[str, Any] = {"t": t, "accepted": bool(step.accepted), "reason": step.reason}
    if est is None:
        record.update(p=None, v=None, spin=None, spin_rev_s=None, spin_probability=None, P_pos=None, bounces=0,
                      crossings=[], landing=None)
        return record
    # The runtime's call (pipeline/core.py): the track's seen bounces make the crossings of the
    # post-bounce arc `after_bounce` and drop those past the playable bounce count.
    pred = rollout_fn(est.t_s, est.x, model, pred_config, bounces_so_far=est.bounces)
    record.update(
        p=est.p_world.tolist(),
        v=est.v_world.tolist(),
        spin=est.spin_world.tolist(),
        spin_rev_s=float(np.linalg.norm(est.spin_world)) / (2.0 * math.pi),
        spin_probability=float(est.spin_probability),
        P_pos=est.P_pos.tolist(),
        bounces=int(est.bounces),
        crossings=[
            {"t": c.t_s, "p": c.p_world.tolist(), "v": c.v_world.tolist(), "after_bounce": bool(c.after_bounce)}
            for c in pred.crossings
        ],
        landing=None if pred.landing is None else {"t": pred.landing.t_s, "p": pred.landing.p_world.tolist()},
    )
    return record
