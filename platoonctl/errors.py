"""User-facing errors: the CLI prints their message on one line and exits with code 2."""

from __future__ import annotations


class PlatoonctlError(Exception):
    """Bad input (file, option value, scenario, policy file).  Message is one line."""


class ScenarioError(PlatoonctlError):
    """A sumocfg, net or route file is missing, malformed or lacks what platoonctl needs."""


class PolicyError(PlatoonctlError):
    """A policy name is unknown or a policy file is unreadable or of another version."""
