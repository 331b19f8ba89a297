"""The `cyboracket` command line: one entry point, one module per subcommand."""
from __future__ import annotations

import argparse
import importlib
import logging
import sys
from collections.abc import Sequence

# Each module in cyboracket_console.commands exposes `register(subparsers)`, which adds its
# parser and sets `func(args) -> int`. Heavy imports happen inside `func`, so `--help` is fast.
COMMAND_MODULES = (
    "console",
    "run",
    "eval",
    "estimate",
    "detect",
    "train_detector",
    "sonic",
    "replay",
    "calibrate_executor",
)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="cyboracket",
        description="CyboRacket: perception-to-action stack and operator console for humanoid tennis.",
    )
    parser.add_argument("-v", "--verbose", action="count", default=0, help="more logging (-vv for debug)")
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in COMMAND_MODULES:
        module_name = f"cyboracket_console.commands.{name}"
        try:
            module = importlib.import_module(module_name)
        except ModuleNotFoundError as exc:
            if exc.name != module_name:
                raise
            continue
        module.register(subparsers)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    level = logging.WARNING - 10 * min(args.verbose, 2)
    logging.basicConfig(level=level, format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    return int(args.func(args) or 0)


if __name__ == "__main__":
    sys.exit(main())
