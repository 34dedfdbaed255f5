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
    deferred: int = 0  # > 0 inside ``signals_deferred``: the handler notes, does not raise


def note_signal(signum: int | None) -> None:
    PendingSignal.signum = signum


def raise_pending() -> None:
    """Raise ``Interrupted`` for a signal that arrived but whose exception was swallowed."""
    if PendingSignal.signum is not None:
        raise Interrupted(PendingSignal.signum)



class signals_deferred:
    """Hold SIGINT/SIGTERM while a few statements that must happen together run (a progress row
    and the snapshot of the same iteration): the CLI's handler only notes a signal that arrives
    meanwhile, and it is raised when the block ends.  A flag, not a signal mask: Python runs
    handlers in the main thread whichever thread the kernel delivers to (torch's pool)."""

    def __enter__(self) -> None:
        PendingSignal.deferred += 1

    def __exit__(self, *_exc: object) -> None:
        PendingSignal.deferred -= 1
        if not PendingSignal.deferred:
            raise_pending()
