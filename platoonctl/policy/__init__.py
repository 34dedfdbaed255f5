"""Join/leave policies.  ``platoonctl.policy.base`` holds the protocol and the built-ins;
``platoonctl.policy.drl`` the trained (DRL) policy files."""

from __future__ import annotations

from pathlib import Path
from typing import Any


def load_policy(path: str | Path) -> Any:
    """Load a trained policy file (safetensors + JSON sidecar); PolicyError if it is not one."""
    from platoonctl.policy.drl import load_policy as _load

    return _load(path)
