"""Policy protocol shared by the SUMO controller and evaluation, plus the built-in rules.

A policy decides, for the rows of connected (C) vehicles, whether each joins the platoon
ahead (1) or not (0), from the 11-dim observations of SPEC §7 (platoonctl.core.observation).

Built-ins (``BUILTIN_POLICIES``):
- ``ps1``: every C vehicle joins, topology scheme PS1 (no H bridging);
- ``ps2``: every C vehicle joins, scheme PS2 (hybrid platooning, H bridging by Table 2);
- ``none``: nobody joins, so there are no platoons at all (baseline).

Shipped trained policies are named too (``SHIPPED_POLICIES``): ``drl`` (= ``drl-general``) is
``policies/drl_general.safetensors``, the generalist trained over mixes and v_e 20-21.5 m/s with
observation version 2 (docs/training.md §6); ``drl-v1`` is ``policies/drl_v1.safetensors``
(PPO-CTDE trained at v_e = 20 m/s, the old default), ``drl-ve20.87`` the one
trained at the v_e where PS2's G_h equals the paper's -2.15, ``drl-v2-ve20.87`` its
oracle-initialised successor (docs/training.md §5).

A trained policy file is loaded by ``load_policy_file``, which defers to
``platoonctl.policy.load_policy(path)`` (the DRL loader) and turns every failure into
PolicyError (one line on the CLI, exit 2).
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass
from pathlib import Path
from typing import Protocol, runtime_checkable

import numpy as np
from numpy.typing import NDArray

from platoonctl.core.observation import OBS_DIM
from platoonctl.core.topology import Scheme
from platoonctl.errors import PolicyError
from platoonctl.resources import policies_dir


@runtime_checkable
class Policy(Protocol):
    name: str
    scheme: Scheme  # topology scheme the actions are applied with
    # act() is a deterministic function of obs (the controller skips a round whose inputs
    # repeat the last one's); a policy that is not sets ``deterministic = False``

    def act(self, obs: NDArray[np.float32]) -> NDArray[np.int8]:
        """(n, 11) float32 observations of C vehicles -> (n,) actions in {0, 1}."""
        ...


@dataclass(frozen=True)
class ConstantPolicy:
    """Every C vehicle takes the same action (PS1 / PS2 / none)."""

    name: str
    scheme: Scheme
    action: int

    def act(self, obs: NDArray[np.float32]) -> NDArray[np.int8]:
        obs = np.asarray(obs)
        if obs.ndim != 2 or obs.shape[1] < OBS_DIM:  # any version: the fields are ignored
            raise ValueError(f"obs: expected shape (n, >= {OBS_DIM}), got {obs.shape}")
        return np.full(obs.shape[0], self.action, dtype=np.int8)


BUILTIN_POLICIES: dict[str, Policy] = {
    "ps1": ConstantPolicy("ps1", Scheme.PS1, 1),
    "ps2": ConstantPolicy("ps2", Scheme.PS2, 1),
    "none": ConstantPolicy("none", Scheme.PS2, 0),
}


def load_policy_file(path: str | Path) -> Policy:
    """Load a trained policy file through ``platoonctl.policy.load_policy``; PolicyError on any
    failure (no loader installed, unreadable file, wrong format or version)."""
    p = Path(path)
    if not p.is_file():
        raise PolicyError(f"policy: {path}: no such file")
    try:
        with p.open("rb") as f:
            f.read(1)
    except OSError as exc:
        raise PolicyError(f"policy: {path}: cannot read ({exc.strerror})") from None
    loader = getattr(importlib.import_module("platoonctl.policy"), "load_policy", None)
    if loader is None:
        raise PolicyError(f"policy: {path}: loading policy files is not available in this build")
    try:
        pol = loader(p)
    except PolicyError:
        raise
    except Exception as exc:  # a broken file must not give a traceback
        raise PolicyError(f"policy: {path}: not a valid policy file ({exc})") from None
    if not callable(getattr(pol, "act", None)):
        raise PolicyError(f"policy: {path}: loaded object has no act(obs) method")
    return pol


#: the shipped policies' folder (platoonctl.resources: a checkout's policies/ or the installed
#: package's copy, whatever the working directory)
POLICY_DIR = policies_dir()
#: names of the shipped trained policies -> file in POLICY_DIR
SHIPPED_POLICIES = {
    "drl": "drl_general.safetensors",  # the generalist (issue 11): every mix, v_e 20-21.5
    "drl-general": "drl_general.safetensors",
    "drl-v1": "drl_v1.safetensors",  # PPO-CTDE at v_e = 20 m/s, 25 % each (the old "drl")
    "drl-ve20.87": "drl_v1_ve20.87.safetensors",
    "drl-v2-ve20.87": "drl_v2_ve20.87.safetensors",  # oracle BC + validated threshold
}


def shipped_policy_path(name: str) -> Path:
    """Path of a shipped policy by name; PolicyError if it is not installed here."""
    path = POLICY_DIR / SHIPPED_POLICIES[name]
    if not path.is_file():
        raise PolicyError(f"policy: {name}: shipped policy file {path} is not installed")
    return path


def trained_policy_path(spec: str | Path) -> Path:
    """The file of a trained policy named as in ``run --policy``: a shipped name (drl, ...,
    found in POLICY_DIR whatever the working directory) or a path (stem, .safetensors or .json).
    A built-in rule (ps1, ps2, none) is no trained policy: PolicyError."""
    s = str(spec)
    if s in SHIPPED_POLICIES:
        return shipped_policy_path(s)
    if s in BUILTIN_POLICIES:
        raise PolicyError(f"policy: {s} is a built-in rule, not a trained policy (give "
                          f"{', '.join(SHIPPED_POLICIES)} or a policy file)")
    return Path(s)


def resolve_policy(spec: str) -> Policy:
    """A built-in name (ps1, ps2, none), a shipped policy name (drl, ...) or a policy file."""
    if spec in BUILTIN_POLICIES:
        return BUILTIN_POLICIES[spec]
    if spec in SHIPPED_POLICIES:
        return load_policy_file(shipped_policy_path(spec))
    looks_like_path = any(c in spec for c in "/\\.") or Path(spec).exists()
    if not looks_like_path:
        raise PolicyError(
            f"policy: unknown policy {spec!r} (expected "
            f"{', '.join([*BUILTIN_POLICIES, *SHIPPED_POLICIES])} or a file)"
        )
    return load_policy_file(spec)
