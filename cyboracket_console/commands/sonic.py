"""`cyboracket sonic`: send planner commands to SONIC's deploy and listen to its g1_debug state."""
from __future__ import annotations

import argparse
import json
import math
import sys
import textwrap
import time
from pathlib import Path

VR_FILE_HELP = textwrap.dedent(
    """\
    --vr-file JSON format (VR 3-point targets, SONIC's field names, pelvis frame):
      {
        "vr_position":    [lx, ly, lz, rx, ry, rz, hx, hy, hz],   # left wrist, right wrist, head [m]
        "vr_orientation": [lw, lx, ly, lz, rw, rx, ry, rz, hw, hx, hy, hz],  # quaternions wxyz
        "vr_compliance":  [left_arm, right_arm, head]             # optional, e.g. [0.5, 0.5, 0.0]
      }
    vr_position is required; vr_orientation and vr_compliance are optional (SONIC uses its
    defaults when absent)."""
)

MODE_NAMES = {"IDLE": 0, "SLOW_WALK": 1, "WALK": 2, "RUN": 3}
MAX_SONIC_MODE = 26  # 0-26: SONIC's locomotion modes (SONIC_INTERFACE.md)


class CliInputError(ValueError):
    """Bad command-line input; reported on stderr with exit status 2."""


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "sonic",
        help="talk to SONIC's deploy over ZMQ (send planner commands, listen to g1_debug)",
        description="Talk to SONIC's deploy (--input-type zmq_manager) over ZMQ.",
    )
    sub = parser.add_subparsers(dest="sonic_command", metavar="ACTION", required=True)

    send = sub.add_parser(
        "send",
        help="bind the planner PUB socket, send start, then N planner messages",
        description="Bind SONIC's command/planner PUB socket, send start (planner mode), then "
        "N planner messages at a fixed rate, clamped by the bridge's safety limits.",
        epilog=VR_FILE_HELP,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    send.add_argument("--endpoint", default="tcp://*:5556", help="endpoint to bind (default %(default)s)")
    send.add_argument(
        "--mode", default="IDLE", help=f"locomotion mode: an int or one of {', '.join(MODE_NAMES)} (default IDLE)"
    )
    send.add_argument("--movement", nargs=3, type=float, default=[0.0, 0.0, 0.0], metavar=("X", "Y", "Z"),
                      help="movement direction, planner frame (default 0 0 0)")
    send.add_argument("--facing", nargs=3, type=float, default=[1.0, 0.0, 0.0], metavar=("X", "Y", "Z"),
                      help="facing direction, planner frame (default 1 0 0)")
    send.add_argument("--speed", type=float, default=-1.0, help="speed [m/s]; -1 = mode default")
    send.add_argument("--height", type=float, default=-1.0, help="base height [m]; -1 = SONIC default")
    send.add_argument("--vr-file", type=Path, default=None, help="JSON file with VR 3-point targets (see below)")
    send.add_argument("--rate", type=float, default=50.0, help="send rate [Hz] (default %(default)s)")
    send.add_argument("--count", type=int, default=50, help="number of planner messages (default %(default)s)")
    send.add_argument("--no-start", action="store_true", help="do not send the start command first")
    send.add_argument("--wait", type=float, default=0.5,
                      help="seconds to wait after binding so subscribers can connect (default %(default)s)")
    send.set_defaults(func=run_send)

    listen = sub.add_parser(
        "listen",
        help="subscribe to SONIC's g1_debug state and print it",
        description="Subscribe to SONIC's g1_debug robot state (msgpack) and print it.",
    )
    listen.add_argument("--endpoint", default="tcp://localhost:5557", help="endpoint to connect (default %(default)s)")
    listen.add_argument("--count", type=int, default=10, help="states to print (default %(default)s)")
    listen.add_argument("--timeout", type=float, default=5.0, help="give up after this many seconds (default %(default)s)")
    listen.add_argument("--json", action="store_true", help="print each raw state map as one JSON line")
    listen.set_defaults(func=run_listen)


def _finite(values, name: str) -> list[float]:
    values = [float(v) for v in values]
    if not all(math.isfinite(v) for v in values):
        raise CliInputError(f"{name} must be finite numbers, got {values}")
    return values


def _parse_mode(text: str) -> int:
    if text.upper() in MODE_NAMES:
        return MODE_NAMES[text.upper()]
    try:
        mode = int(text)
    except ValueError:
        raise CliInputError(f"--mode must be an int or one of {', '.join(MODE_NAMES)}, got {text!r}") from None
    if not 0 <= mode <= MAX_SONIC_MODE:
        raise CliInputError(f"--mode {mode} is not a SONIC locomotion mode (0-{MAX_SONIC_MODE})")
    return mode


def _load_vr_file(path: Path) -> dict[str, list[float]]:
    try:
        data = json.loads(path.read_text())
    except OSError as exc:
        raise CliInputError(f"cannot read --vr-file {path}: {exc}") from None
    except json.JSONDecodeError as exc:
        raise CliInputError(f"--vr-file {path} is not valid JSON: {exc}") from None
    if not isinstance(data, dict) or "vr_position" not in data:
        raise CliInputError(f"--vr-file {path} must be an object with at least 'vr_position'")
    unknown = set(data) - {"vr_position", "vr_orientation", "vr_compliance"}
    if unknown:
        raise CliInputError(f"--vr-file {path}: unknown keys {sorted(unknown)}")
    sizes = {"vr_position": 9, "vr_orientation": 12, "vr_compliance": 3}
    out = {}
    for key, values in data.items():
        if not isinstance(values, list) or len(values) != sizes[key]:
            raise CliInputError(f"--vr-file {path}: {key} must be a list of {sizes[key]} numbers")
        try:
            out[key] = _finite(values, key)
        except (TypeError, ValueError) as exc:
            raise CliInputError(f"--vr-file {path}: {key}: {exc}") from None
    return out


def _build_message(args: argparse.Namespace):
    from pipeline.sonic.protocol import PlannerMessage

    if args.count < 1:
        raise CliInputError(f"--count must be >= 1, got {args.count}")
    if not (math.isfinite(args.rate) and 2.0 <= args.rate <= 1000.0):
        raise CliInputError(f"--rate must be in [2, 1000] Hz (SONIC times out after 1 s), got {args.rate}")
    if not (math.isfinite(args.wait) and args.wait >= 0.0):
        raise CliInputError(f"--wait must be >= 0, got {args.wait}")
    vr = _load_vr_file(args.vr_file) if args.vr_file is not None else {}
    return PlannerMessage(
        mode=_parse_mode(args.mode),
        movement=_finite(args.movement, "--movement"),
        facing=_finite(args.facing, "--facing"),
        speed=_finite([args.speed], "--speed")[0],
        height=_finite([args.height], "--height")[0],
        **vr,
    )


def run_send(args: argparse.Namespace) -> int:
    from pipeline.sonic.bridge import BridgeConfig, BridgeError, SonicBridge
    from pipeline.sonic.protocol import CommandMessage, ProtocolError

    try:
        msg = _build_message(args)
    except (CliInputError, ProtocolError) as exc:
        print(f"cyboracket sonic send: error: {exc}", file=sys.stderr)
        return 2
    try:
        bridge = SonicBridge(BridgeConfig(endpoint=args.endpoint, rate_hz=args.rate))
    except (BridgeError, ValueError) as exc:
        print(f"cyboracket sonic send: error: {exc}", file=sys.stderr)
        return 2
    clamped = held = 0
    reasons: list[str] = []
    with bridge:
        time.sleep(args.wait)  # ZMQ slow joiner: let the deploy's SUB sockets connect first
        if not args.no_start:
            bridge.send_command(CommandMessage(start=True, stop=False, planner=True))
        period = 1.0 / args.rate
        t0 = next_t = time.monotonic()
        for _ in range(args.count):
            report = bridge.publish_now(msg)
            clamped += report.clamped
            held += report.held
            if not report.ok and not reasons:
                reasons = list(report.reasons)
            next_t += period
            time.sleep(max(0.0, next_t - time.monotonic()))
        elapsed = time.monotonic() - t0
        stats = bridge.stats()
    print(
        f"sent {stats.sent} planner messages to {bridge.endpoint} in {elapsed:.2f} s "
        f"({stats.sent / elapsed:.1f} Hz), start command {'skipped' if args.no_start else 'sent'}; "
        f"clamped {clamped}, held {held}"
    )
    for reason in reasons:
        print(f"  safety: {reason}")
    return 0


def _summary(state) -> str:
    fmt = lambda a: "[" + ", ".join(f"{v:+.3f}" for v in a) + "]"  # noqa: E731
    return (
        f"t={state.t_s:.3f}s index={state.raw.get('index', '?')} base_quat={fmt(state.base_quat_wxyz)} "
        f"base_ang_vel={fmt(state.base_ang_vel)} body_q[:6]={fmt(state.body_q[:6])} "
        f"|body_dq|max={float(abs(state.body_dq).max()):.3f}"
    )


def run_listen(args: argparse.Namespace) -> int:
    from pipeline.sonic.state import StateSubscriber

    if args.count < 1 or not (math.isfinite(args.timeout) and args.timeout > 0):
        print("cyboracket sonic listen: error: --count must be >= 1 and --timeout > 0", file=sys.stderr)
        return 2
    try:
        subscriber = StateSubscriber(args.endpoint)
    except Exception as exc:  # zmq.ZMQError on a malformed endpoint
        print(f"cyboracket sonic listen: error: cannot connect to {args.endpoint!r}: {exc}", file=sys.stderr)
        return 2
    printed = 0
    deadline = time.monotonic() + args.timeout
    with subscriber:
        while printed < args.count:
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                break
            state = subscriber.wait_for_state(remaining, newer_than=subscriber.received)
            if state is None:
                continue
            if args.json:
                print(json.dumps({"t_s": state.t_s, **state.raw}, default=str), flush=True)
            else:
                print(_summary(state), flush=True)
            printed += 1
        errors = subscriber.decode_errors
    if printed < args.count:
        print(
            f"cyboracket sonic listen: received {printed} of {args.count} states from {args.endpoint} "
            f"within {args.timeout:.1f} s ({errors} undecodable)",
            file=sys.stderr,
        )
        return 1
    return 0
