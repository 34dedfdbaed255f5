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
import errno
import importlib
import importlib.util
import os
import signal
import sys
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from platoonctl import __version__
from platoonctl.errors import Interrupted, PendingSignal, PlatoonctlError, note_signal

#: sub-command modules, in --help order; a module that does not exist yet is skipped
COMMAND_MODULES = (
    "platoonctl.commands.run",
    "platoonctl.commands.replay",
    "platoonctl.commands.plot",
    "platoonctl.commands.analyze",
    "platoonctl.commands.calibrate",
    "platoonctl.commands.train",
    "platoonctl.commands.evaluate",
    "platoonctl.commands.experiment",
    "platoonctl.commands.compare",
    "platoonctl.commands.scenarios",
)


#: characters after which a line of an options file needs shlex (quotes, escapes, comments)
_SHELL_CHARS = frozenset("'\"\\#")
#: how deep ``@FILE`` may name ``@FILE`` (a file that names itself is refused sooner)
OPTIONS_FILE_DEPTH = 8
#: most arguments the options files of one command line hold: argparse's parsing is
#: quadratic in the number of options (on the 2-core machine 16 000 arguments took 5.8 s,
#: 800 000 over 200 s), so a larger expansion is refused while the files are read (in linear
#: time) instead of parsed for minutes; a real options file holds tens of lines
OPTIONS_FILE_MAX_ARGS = 5000


class _HelpFormatter(argparse.ArgumentDefaultsHelpFormatter):
    """``(default: X)`` after an option's help, except where it says nothing or repeats the
    help: a None default (the help says what happens then), a flag's False, or a help that
    already names its default."""

    def _get_help_string(self, action: argparse.Action) -> str | None:
        text = action.help or ""
        if (action.default is None or isinstance(action, (argparse._StoreTrueAction,
                                                          argparse._StoreFalseAction))
                or "default" in text.lower()):
            return text
        return super()._get_help_string(action)


class _Parser(argparse.ArgumentParser):
    """One-line usage errors; sub-commands read ``@FILE`` arguments (one option or value per
    line, or ``--option value`` on one line split like a shell; blank lines and ``#``
    comments skipped), except where ``@`` starts an option's value (``--type-map @x.toml``).
    Options files are UTF-8 text, nest at most OPTIONS_FILE_DEPTH deep, never name one that
    is being read (a loop) and expand to at most OPTIONS_FILE_MAX_ARGS arguments."""

    def __init__(self, *args, **kwargs) -> None:
        kwargs.setdefault("fromfile_prefix_chars", "@")
        if kwargs.get("formatter_class") is argparse.ArgumentDefaultsHelpFormatter:
            kwargs["formatter_class"] = _HelpFormatter  # every command's, in one place
        super().__init__(*args, **kwargs)

    def error(self, message: str) -> None:  # argparse's own usage errors: one line, exit 2
        self.exit(2, f"{self.prog}: error: {message}\n")

    def convert_arg_line_to_args(self, arg_line: str) -> list[str]:
        import shlex

        if not _SHELL_CHARS.intersection(arg_line):  # the usual line: shlex would split alike
            return arg_line.split()
        try:
            return shlex.split(arg_line, comments=True)
        except ValueError as exc:
            self.error(f"options file: {arg_line.strip()!r}: {exc}")
            raise  # not reached: error() exits

    def _takes_value(self, opt: str) -> bool:
        """Does ``opt`` take a value in this parser or any sub-command below it? (A parent
        parser sees its sub-command's options too: ``experiment validate --type-map @x``.)"""
        act = self._option_string_actions.get(opt)
        if act is not None:
            return act.nargs != 0
        subs = self._subparsers._group_actions if self._subparsers else []
        return any(isinstance(p, _Parser) and p._takes_value(opt)
                   for a in subs for p in (a.choices or {}).values())

    def _read_args_from_files(self, arg_strings: list[str]) -> list[str]:
        return self._expand(arg_strings, (), [0])

    def _expand(self, arg_strings: list[str], stack: tuple[tuple[Path, str], ...],
                count: list[int]) -> list[str]:
        """``arg_strings`` with every ``@FILE`` replaced by its arguments (``stack``: the
        files being read, outermost first; ``count``: arguments so far)."""
        out: list[str] = []
        for k, arg in enumerate(arg_strings):
            # one rule for every command: an ``@`` word right after an option that takes a
            # value is that value (``--type-map @types.toml``, a type-map file), else a file
            if arg.startswith("@") and not (k and self._takes_value(arg_strings[k - 1])):
                me = (_identity(arg[1:]), arg[1:])
                out += self._expand(self._options_file(me, stack, count[0]), (*stack, me),
                                    count)
                continue
            out.append(arg)
            if stack:  # the command line itself is the shell's limit
                count[0] += 1
                if count[0] > OPTIONS_FILE_MAX_ARGS:
                    self._too_many(stack[-1][1])
        return out

    def _too_many(self, name: str) -> None:
        self.error(f"options file {name}: more than {OPTIONS_FILE_MAX_ARGS} arguments (an options file "
                   "holds one command's options, one per line)")

    def _options_file(self, me: tuple[Path, str], stack: tuple[tuple[Path, str], ...],
                      before: int) -> list[str]:
        """The arguments of one options file, read in one pass (no traceback on a loop, a
        binary or non-UTF-8 file; ``before``: arguments already read, so an oversized file
        stops being read at the limit)."""
        name = me[1]
        ids = [s[0] for s in stack]
        if me[0] in ids:
            chain = " -> ".join(n for _p, n in (*stack[ids.index(me[0]):], me))
            self.error(f"options file {stack[-1][1]}: @{name} is already being read ({chain}); "
                       "an options file cannot include itself")
        if len(stack) >= OPTIONS_FILE_DEPTH:
            self.error(f"options file {stack[-1][1]}: @{name} nests options files more than "
                       f"{OPTIONS_FILE_DEPTH} deep")
        try:
            data = Path(name).read_bytes()
        except OSError as err:
            self.error(f"options file {name}: {err.strerror or type(err).__name__}")
        if b"\0" in data:
            self.error(f"options file {name}: a binary file, not text (one option per line)")
        try:
            text = data.decode("utf-8")
        except UnicodeDecodeError as err:
            self.error(f"options file {name}: not UTF-8 text (byte 0x{data[err.start]:02x} at "
                       f"offset {err.start}); save it as UTF-8")
        args: list[str] = []
        for line in text.splitlines():
            args += self.convert_arg_line_to_args(line)
            if before + len(args) > OPTIONS_FILE_MAX_ARGS:
                self._too_many(name)
        return args


def _identity(name: str) -> Path:
    """One name per file however it is spelled (``a.txt``, ``./a.txt``, a symlink)."""
    try:
        return Path(name).resolve()
    except (OSError, RuntimeError):
        return Path(os.path.abspath(name))


def _wanted(argv: list[str] | None) -> tuple[str, ...]:
    """The command modules ``argv`` needs: only its command's (the others' imports cost
    start-up: numpy, SUMO's types, ...), none for a bare ``--version``, every one for the
    top-level help, a missing or an unknown command (argparse lists them all)."""
    if argv is None:
        return COMMAND_MODULES
    first = next((k for k, a in enumerate(argv) if not a.startswith("-")), len(argv))
    if {"-h", "--help"} & set(argv[:first]):
        return COMMAND_MODULES
    if first == len(argv):
        return () if "--version" in argv else COMMAND_MODULES
    mod = f"platoonctl.commands.{argv[first]}"
    return (mod,) if mod in COMMAND_MODULES else COMMAND_MODULES


def build_parser(argv: list[str] | None = None) -> argparse.ArgumentParser:
    """The parser; with ``argv``, only the sub-commands that parsing ``argv`` needs."""
    parser = _Parser(
        prog="platoonctl", fromfile_prefix_chars=None,
        description="Hybrid platooning of CAV, CHV, AV and HV in mixed traffic on SUMO. "
        "Every COMMAND also reads its options from a file: platoonctl COMMAND @options.txt "
        "(one option per line).",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    parser.add_argument("--version", action="version", version=f"platoonctl {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    for name in _wanted(argv):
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
        if not PendingSignal.deferred:  # else raised at the end of errors.signals_deferred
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


class _PathLoop(RuntimeError):
    """Stands for pathlib's RuntimeError on a symlink loop (Python < 3.13; later an OSError)."""


def _as_path_loop(exc: RuntimeError) -> RuntimeError:
    if str(exc).startswith("Symlink loop"):  # Path.resolve(): a path that cannot be resolved
        return _PathLoop(f"cannot resolve {str(exc).removeprefix('Symlink loop from ')} "
                         "(a symlink loop)")
    return exc


_DISK_ERRNOS = (errno.ENOSPC, errno.EROFS, errno.EDQUOT, errno.EFBIG)


def _disk_message(exc: OSError, args: argparse.Namespace) -> str:
    """A full or read-only disk: say so and name the file, else the folder being written."""
    why = exc.strerror or os.strerror(exc.errno or 0)
    where = exc.filename or getattr(exc, "kept", None) or getattr(args, "out", None)
    return f"cannot write {where}: {why}" if where else why


def _kept(exc: BaseException, args: argparse.Namespace | None = None) -> str:
    kept = getattr(exc, "kept", None)
    if kept:
        return f"; partial outputs kept in {kept}/ (complete=false)"
    disk = isinstance(exc, OSError) and exc.errno in _DISK_ERRNOS
    if args is not None and args.command == "experiment" and (
            disk or isinstance(exc, KeyboardInterrupt)):
        cache = Path(str(getattr(args, "out", "") or ".")) / "cache"
        n = len(list(cache.glob("*.json"))) if cache.is_dir() else 0
        if n:
            return f"; {n} finished task(s) kept in {cache}/ (a rerun reuses them)"
    return ""


def _parse(parser: argparse.ArgumentParser, argv: list[str]) -> argparse.Namespace:
    """``parser.parse_args(argv)``, but an unknown option is the sub-command's error
    (``platoonctl run: error: unrecognized arguments: ...``): argparse leaves the extras to
    the top-level parser, whose message would not name the command."""
    args, extra = parser.parse_known_args(argv)
    if extra:
        owner = parser  # the innermost (sub-)command the arguments chose
        while True:
            sub = next((a for a in owner._actions
                        if isinstance(a, argparse._SubParsersAction)), None)
            name = getattr(args, sub.dest, None) if sub is not None and sub.dest else None
            if sub is None or name not in sub.choices:
                break
            owner = sub.choices[name]
        owner.error(f"unrecognized arguments: {' '.join(extra)}")
    return args


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    parser = build_parser(argv)
    args = _parse(parser, argv)
    if getattr(args, "func", None) is None:
        parser.print_help()
        return 2
    global _last_command
    _last_command = args.command
    try:
        try:
            with _signals_interrupt():
                return int(args.func(args) or 0)
        except RuntimeError as exc:
            loop = _as_path_loop(exc)
            if loop is exc:
                raise
            raise loop from None
        finally:
            od = sys.modules.get("platoonctl.outdir")
            if od is not None:  # experiment --out locks end with the command
                od.release_folder_locks()
    except BrokenPipeError:  # `platoonctl ... | head`: the reader left; not an error of ours
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())  # no second EPIPE when Python flushes at exit
        return 128 + signal.SIGPIPE
    except (PlatoonctlError, ValueError, OSError, _PathLoop) as exc:
        text = str(exc).strip()
        msg = " ".join(text.split()) if text else type(exc).__name__
        if isinstance(exc, OSError) and exc.errno in _DISK_ERRNOS:
            msg = _disk_message(exc, args)
        print(f"platoonctl {args.command}: error: {msg}{_kept(exc, args)}", file=sys.stderr)
        return 2
    except KeyboardInterrupt as exc:
        code = exc.exit_code if isinstance(exc, Interrupted) else 130
        how = f" by {exc.signame}" if isinstance(exc, Interrupted) else ""
        detail = getattr(exc, "detail", "")
        print(f"platoonctl {args.command}: interrupted{how}{detail}{_kept(exc, args)}",
              file=sys.stderr)
        return code


#: the command main() last ran (script() decides on a quick exit by it)
_last_command: str | None = None
#: commands whose process may end without the interpreter's teardown (see _quick_exit)
QUICK_EXIT_COMMANDS = frozenset({"run"})
#: exit codes of a stop by SIGINT / SIGTERM: every command then ends without the teardown,
#: which after training took 3-4 s on the 2-core machine (torch's finalisation; 1.0 s with
#: the quick exit), past the 2 s a stop may take (issue 27); everything kept was written
#: atomically before the CLI's line
INTERRUPTED_CODES = frozenset({128 + signal.SIGINT, 128 + signal.SIGTERM})


def _quick_exit(code: int) -> None:
    """End the process now without the interpreter's teardown: with numpy, libsumo (and
    traci, sumolib) and pyarrow loaded, finalizing their modules costs ~30 ms, more than
    bare SUMO's whole run of a small scenario.  Everything a normal exit does that matters
    still happens: the atexit handlers run and Python's and C's stdio buffers are flushed
    (libc ``exit``: SUMO's C++ static destructors run too).  Returns (a normal exit follows)
    when another non-daemon thread is alive, a flush fails (e.g. a closed pipe: the normal
    exit reports it as today), libc cannot be reached, or a profiler or tracer is active
    (``python -m cProfile``, a debugger, coverage: they write their results after the entry
    point returns)."""
    import atexit
    import ctypes

    if sys.getprofile() is not None or sys.gettrace() is not None:
        return
    if any(t is not threading.main_thread() and t.is_alive() and not t.daemon
           for t in threading.enumerate()):
        return
    try:
        for stream in (sys.stdout, sys.stderr):
            if stream is not None:
                stream.flush()
        libc_exit = ctypes.CDLL(None).exit
    except (OSError, ValueError, AttributeError):
        return
    atexit._run_exitfuncs()
    try:
        for stream in (sys.stdout, sys.stderr):
            if stream is not None:
                stream.flush()
    except (OSError, ValueError):
        return
    libc_exit.argtypes = [ctypes.c_int]
    libc_exit(code & 0xFF)


def script() -> None:
    """The entry point of ``python -m platoonctl`` and the ``platoonctl`` console script:
    ``main()``, then the exit (quick for the commands of QUICK_EXIT_COMMANDS and after a
    stop by a signal)."""
    code = main()
    if _last_command in QUICK_EXIT_COMMANDS or code in INTERRUPTED_CODES:
        _quick_exit(code)
    sys.exit(code)


if __name__ == "__main__":
    script()
