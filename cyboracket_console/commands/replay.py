"""`cyboracket replay FILE`: summarise a recorded session, or ask what its balls would have done with other parameters.

Without --set: per-channel summary, swing events and trials (--channel prints one channel).
With --set NAME=VALUE ... (the registry's parameter names, as in the console's sliders):
  * default: the recorded measurements are replayed through estimator, prediction, planner and
    swing machine with the changed parameters, and per ball the plan (contact time and point,
    base goal, commit time) is compared with the one that was sent; works for real-robot sessions;
    the robot's motion is the recorded one (open loop).
  * --resimulate (simulated sessions): every recorded launch is flown again in MuJoCo, with the
    session's parameters and with the changes, on the same noise stream, and the referee's outcomes
    (hit / return / reason) are compared per ball with the paired difference over the session.
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path


def register(subparsers) -> None:
    p = subparsers.add_parser("replay", help="summarise a recorded session (MCAP)", description=__doc__)
    p.add_argument("file", type=Path)
    p.add_argument("--channel", default=None, help="print every message of one channel (e.g. /swing/events)")
    p.add_argument("--json", action="store_true", help="machine-readable summary (or what-if report)")
    p.add_argument("--set", action="append", default=[], metavar="NAME=VALUE", dest="settings",
                   help="what if: a changed parameter (repeatable; the registry's names, e.g. hit_height=1.1)")
    p.add_argument("--resimulate", action="store_true",
                   help="what if, simulated sessions: fly the recorded launches again and compare the outcomes")
    p.add_argument("--balls", type=int, default=None, help="what if: only the first N balls (default: all)")
    p.add_argument("--seed", type=int, default=None,
                   help="--resimulate: the simulation's seed (default: the recording's, else 0)")
    p.add_argument("--perception", choices=("truth", "noisy"), default=None,
                   help="--resimulate: perception mode (default: the recording's, else noisy)")
    p.add_argument("--executor", choices=("sonic", "ideal"), default=None,
                   help="--resimulate: executor (default: the recording's, else sonic)")
    p.set_defaults(func=replay)


def summarise(recording) -> dict:
    """Per-channel counts and time spans, swing events and trials of a SessionRecording."""
    channels = {}
    for topic in recording.topics:
        msgs = recording.channels[topic]
        channels[topic] = {"schema": recording.schemas.get(topic, ""), "count": len(msgs),
                           "t_first_s": msgs[0].t_s if msgs else None, "t_last_s": msgs[-1].t_s if msgs else None}  # fmt: skip
    return {
        "file": str(recording.path), "truncated": recording.truncated, "metadata": recording.metadata,
        "channels": channels,
        "swing_events": [{"t_s": e.t_s, "from": e.from_phase, "to": e.to_phase, "reason": e.reason}
                         for e in recording.swing_events()],
        "trials": [{"index": t.index, "t_s": t.t_s, "outcome": t.outcome, "hit": t.hit, "returned": t.returned,
                    "miss_reason": t.miss_reason} for t in recording.trials()],
    }  # fmt: skip


def replay(args: argparse.Namespace) -> int:
    from cyboracket_console.runtime.recording import RecordingError, load_session

    try:
        rec = load_session(args.file)
    except RecordingError as exc:
        print(f"error: {exc}")
        return 1
    if args.settings or args.resimulate:
        return what_if(args, rec)
    if args.channel is not None:
        try:
            msgs = rec.messages(args.channel)
        except RecordingError as exc:
            print(f"error: {exc}")
            return 2
        for m in msgs:
            data = {k: v for k, v in m.data.items() if k != "data"}  # images: skip the base64 payload
            print(json.dumps(data) if args.json else f"{m.t_s:9.3f}  {json.dumps(data)[:160]}")
        return 0
    summary = summarise(rec)
    if args.json:
        print(json.dumps(summary, indent=2))
        return 0
    print(f"{summary['file']}{'  (truncated: writer did not finish)' if rec.truncated else ''}")
    print(f"{'channel':<24} {'schema':<28} {'count':>7} {'t_first':>9} {'t_last':>9}")
    for topic, c in summary["channels"].items():
        t0 = "" if c["t_first_s"] is None else f"{c['t_first_s']:.3f}"
        t1 = "" if c["t_last_s"] is None else f"{c['t_last_s']:.3f}"
        print(f"{topic:<24} {c['schema']:<28} {c['count']:>7} {t0:>9} {t1:>9}")
    print("swing events:")
    for e in summary["swing_events"]:
        print(f"  {e['t_s']:9.3f}  {e['from']:>14} -> {e['to']:<14} {e['reason']}")
    print("trials:")
    for t in summary["trials"]:
        print(f"  {t['index']:>3}  t={t['t_s']:8.3f}  {t['outcome']}")
    return 0


def what_if(args: argparse.Namespace, rec) -> int:
    """The counterfactual replay: per-ball table (or --json report); 2 for a request that cannot run."""
    import dataclasses
    import sys

    from cyboracket_console.params import ParamError
    from cyboracket_console.whatif import WhatIfError, outcome_table, resimulate, session_setup
    from cyboracket_console.whatif_plans import plan_table, replay_plans

    try:
        from cyboracket_console.whatif import parse_settings

        changes = parse_settings(args.settings)
        if args.balls is not None and args.balls < 1:
            raise WhatIfError(f"--balls must be >= 1, got {args.balls}")
        if args.resimulate:
            _, recorded = session_setup(rec)
            from cyboracket_console.whatif import SimSetup

            setup = recorded or SimSetup()
            overrides = {k: v for k, v in (("seed", args.seed), ("perception", args.perception),
                                           ("executor", args.executor)) if v is not None}  # fmt: skip
            setup = dataclasses.replace(setup, **overrides)

            def progress(i, n, row):
                print(f"ball {i + 1}/{n}: {row.baseline['outcome']} -> {row.changed['outcome']}", file=sys.stderr, flush=True)

            report = resimulate(rec, changes, setup=setup, max_balls=args.balls, progress=progress)
            text = outcome_table(report)
        else:
            report = replay_plans(rec, changes, max_balls=args.balls)
            text = plan_table(report)
    except (WhatIfError, ParamError) as exc:
        print(f"error: {exc}")
        return 2
    print(report.to_json() if args.json else text)
    return 0
