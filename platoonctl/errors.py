"""User-facing errors: the CLI prints their message on one line and exits with code 2."""

from __future__ import annotations


class PlatoonctlError(Exception):
    """Bad input (file, option value, scenario, policy file).  Message is one line."""


class ScenarioError(PlatoonctlError):
    """A sumocfg, net or route file is missing, malformed or lacks what platoonctl needs."""


class PolicyError(PlatoonctlError):
    """A policy name is unknown or a policy file is unreadable or of another version."""


class Interrupted(KeyboardInterrupt):
    """SIGINT or SIGTERM arrived: outputs are flushed (checkpoint, complete=false) on the way
    out; the CLI exits with 128 + the signal number (130 for SIGINT, 143 for SIGTERM).

    A KeyboardInterrupt, so every ``except KeyboardInterrupt`` cleanup also runs on SIGTERM."""

    def __init__(self, signum: int = 2) -> None:
        super().__init__(signum)
        self.signum = int(signum)

    @property
    def signame(self) -> str:
        import signal

        try:
            return signal.Signals(self.signum).name
        except ValueError:
            return f"signal {self.signum}"

    @property
    def exit_code(self) -> int:
        return 128 + self.signum


class PendingSignal:
    """The signal a handler raised ``Interrupted`` for, until the command ends.

    Python drops an exception raised where it cannot propagate (a ``__del__``, a weakref or gc
    callback, code that swallows BaseException); long loops call ``raise_pending`` between their
    units of work so an interruption is never lost.  Process-wide by nature, as signals are."""

    signum: int | None = None


def note_signal(signum: int | None) -> None:
    PendingSignal.signum = signum


def raise_pending() -> None:
    """Raise ``Interrupted`` for a signal that arrived but whose exception was swallowed."""
    if PendingSignal.signum is not None:
        raise Interrupted(PendingSignal.signum)
