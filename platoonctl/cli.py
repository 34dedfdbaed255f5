"""``platoonctl`` command line: one sub-command per module in ``platoonctl.commands``.

Each command module defines ``register(subparsers) -> None`` which adds its parser and sets
``func`` (called with the parsed namespace, returns an exit code).  Bad input raises
``PlatoonctlError`` or ``ValueError``: one line on stderr, exit code 2, no traceback.
"""

from __future__ import annotations

import argparse
import importlib
import importlib.util
import sys

from platoonctl.errors import PlatoonctlError

#: sub-command modules, in --help order; a module that does not exist yet is skipped
COMMAND_MODULES = (
    "platoonctl.commands.run",
    "platoonctl.commands.replay",
    "platoonctl.commands.analyze",
    "platoonctl.commands.train",
    "platoonctl.commands.evaluate",
    "platoonctl.commands.experiment",
    "platoonctl.commands.compare",
)


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # argparse's own usage errors: one line, exit 2
        self.exit(2, f"{self.prog}: error: {message}\n")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="platoonctl",
        description="Hybrid platooning of CAV, CHV, AV and HV in mixed traffic on SUMO.",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    for name in COMMAND_MODULES:
        if importlib.util.find_spec(name) is not None:
            importlib.import_module(name).register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if getattr(args, "func", None) is None:
        parser.print_help()
        return 2
    try:
        return int(args.func(args) or 0)
    except (PlatoonctlError, ValueError) as exc:
        msg = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        print(f"platoonctl {args.command}: error: {msg}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"platoonctl {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
