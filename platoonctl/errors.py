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
