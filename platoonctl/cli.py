"""``platoonctl`` command line: one sub-command per module in ``platoonctl.commands``.

Each command module defines ``register(subparsers) -> None`` which adds its parser and sets
``func`` (called with the parsed namespace, returns an exit code).  Bad input raises
``PlatoonctlError``, ``ValueError`` or ``OSError``: one line on stderr, exit code 2, no
traceback.  SIGINT and SIGTERM raise ``Interrupted`` in every command (each flushes its outputs:
checkpoint, summary with complete=false): one line, exit 130 / 143.  See docs/errors.md.
"""

from __future__ import annotations

import _thread
import argparse
import importlib
import importlib.util
import os
import signal
import sys
import threading
from collections.abc import Iterator
from contextlib import contextmanager

from platoonctl import __version__
from platoonctl.errors import Interrupted, PlatoonctlError, note_signal

#: sub-command modules, in --help order; a module that does not exist yet is skipped
COMMAND_MODULES = (
    "platoonctl.commands.run",
    "platoonctl.commands.replay",
    "platoonctl.commands.analyze",
    "platoonctl.commands.calibrate",
    "platoonctl.commands.train",
    "platoonctl.commands.evaluate",
    "platoonctl.commands.experiment",
    "platoonctl.commands.compare",
    "platoonctl.commands.scenarios",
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
    parser.add_argument("--version", action="version", version=f"platoonctl {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    for name in COMMAND_MODULES:
        if importlib.util.find_spec(name) is not None:
            importlib.import_module(name).register(sub)
    return parser


@contextmanager
def _signals_interrupt() -> Iterator[None]:
    """SIGINT and SIGTERM both raise Interrupted(signum) while a command runs."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def handler(signum: int, _frame: object) -> None:
        note_signal(signum)  # kept in case the exception is swallowed (errors.raise_pending)
        raise Interrupted(signum)

    old_hook = sys.unraisablehook

    def unraisable(u: object) -> None:
        # a signal landing in a weakref callback or __del__ (e.g. the import lock's) has its
        # exception swallowed there: deliver the signal again, once that code has returned
        exc = getattr(u, "exc_value", None)
        if isinstance(exc, Interrupted):  # from another thread: not inside this callback
            threading.Timer(0.01, _thread.interrupt_main, (exc.signum,)).start()
        else:
            old_hook(u)  # type: ignore[arg-type]

    old = {s: signal.signal(s, handler) for s in (signal.SIGINT, signal.SIGTERM)}
    sys.unraisablehook = unraisable
    note_signal(None)
    try:
        yield
    finally:
        note_signal(None)
        sys.unraisablehook = old_hook
        for s, h in old.items():
            signal.signal(s, h)


def _kept(exc: BaseException) -> str:
    kept = getattr(exc, "kept", None)
    return f"; partial outputs kept in {kept}/ (complete=false)" if kept else ""


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if getattr(args, "func", None) is None:
        parser.print_help()
        return 2
    try:
        with _signals_interrupt():
            return int(args.func(args) or 0)
    except BrokenPipeError:  # `platoonctl ... | head`: the reader left; not an error of ours
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())  # no second EPIPE when Python flushes at exit
        return 128 + signal.SIGPIPE
    except (PlatoonctlError, ValueError, OSError) as exc:
        text = str(exc).strip()
        msg = " ".join(text.split()) if text else type(exc).__name__
        print(f"platoonctl {args.command}: error: {msg}{_kept(exc)}", file=sys.stderr)
        return 2
    except KeyboardInterrupt as exc:
        code = exc.exit_code if isinstance(exc, Interrupted) else 130
        how = f" by {exc.signame}" if isinstance(exc, Interrupted) else ""
        detail = getattr(exc, "detail", "")
        print(f"platoonctl {args.command}: interrupted{how}{detail}{_kept(exc)}",
              file=sys.stderr)
        return code


if __name__ == "__main__":
    sys.exit(main())
