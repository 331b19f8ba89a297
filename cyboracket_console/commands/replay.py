"""`cyboracket replay FILE`: step through a recorded session: per-channel summary, swing events, trials."""
from __future__ import annotations

import argparse
import json
from pathlib import Path


def register(subparsers) -> None:
    p = subparsers.add_parser("replay", help="summarise a recorded session (MCAP)", description=__doc__)
    p.add_argument("file", type=Path)
    p.add_argument("--channel", default=None, help="print every message of one channel (e.g. /swing/events)")
    p.add_argument("--json", action="store_true", help="machine-readable summary")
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
