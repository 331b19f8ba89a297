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
    "sweep",
    "estimate",
    "detect",
    "train_detector",
    "sonic",
    "replay",
    "calibrate_executor",
)


def package_version() -> str:
    """The installed distribution's version (pyproject.toml's), or "unknown" when run from a bare checkout."""
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("cyboracket-console")
    except PackageNotFoundError:
        return "unknown (not installed: pip install -e .)"


class DefaultsHelpFormatter(argparse.HelpFormatter):
    """Appends "(default: X)" to an option's help unless it says its default already or has none."""

    def _get_help_string(self, action: argparse.Action) -> str:
        text = action.help or ""
        default = action.default
        no_value = action.nargs == 0  # flags (store_true / store_false / count): the help says what they do
        if "default" in text or no_value or default is None or default is argparse.SUPPRESS or not action.option_strings:
            return text
        if isinstance(default, (list, tuple)) and not default:
            return text
        return text + " (default: %(default)s)"


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="cyboracket",
        description="CyboRacket: perception-to-action stack and operator console for humanoid tennis.",
    )
    parser.add_argument("--version", action="version", version=f"%(prog)s {package_version()}")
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
