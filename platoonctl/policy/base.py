"""Policy protocol shared by the SUMO controller and evaluation, plus the built-in rules.

A policy decides, for the rows of connected (C) vehicles, whether each joins the platoon
ahead (1) or not (0), from the 11-dim observations of SPEC §7 (platoonctl.core.observation).

Built-ins (``BUILTIN_POLICIES``):
- ``ps1``: every C vehicle joins, topology scheme PS1 (no H bridging);
- ``ps2``: every C vehicle joins, scheme PS2 (hybrid platooning, H bridging by Table 2);
- ``none``: nobody joins, so there are no platoons at all (baseline).

Shipped trained policies are named too (``SHIPPED_POLICIES``).  ``drl`` names the generalist
(every mix, v_e 20-21.5 m/s, observation version 2; docs/training.md §6-§7) of the model profile
that describes the dynamics it will run under (``DRL_BY_DYNAMICS``): ``drl-paper``
(``policies/drl_paper.safetensors``, trained on the paper's analytic model) under
``--dynamics paper`` / ``--model paper``, ``drl-sumo`` (``policies/drl_sumo.safetensors``,
trained on the profile calibrated from SUMO's own laws) under ``--dynamics sumo`` or a calibrated
profile.  ``drl-general`` is the first generalist (paper model, kept for old results);
``drl-v1`` is ``policies/drl_v1.safetensors``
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


def v_e_grid(policy: object) -> tuple[float, float] | None:
    """(lowest v_e, step) [m/s] of the grid a context-reading policy was trained on (its
    sidecar's ``training_args``: core.speeds.ve_spec_of_training), or None (one speed,
    continuous or unknown).

    The SUMO controller tells such a policy the measured mean speed on this grid: the values
    it was trained on, and a round whose inputs repeat exactly can then be skipped."""
    meta = getattr(policy, "meta", None)
    ta = meta.get("training_args") if isinstance(meta, dict) else None
    if not isinstance(ta, dict):
        return None
    from platoonctl.core.speeds import ve_spec_of_training

    spec = ve_spec_of_training(ta)
    grid = None if spec is None else spec.grid()
    return None if grid is None else (grid[0], grid[2])


#: the shipped policies' folder (platoonctl.resources: a checkout's policies/ or the installed
#: package's copy, whatever the working directory)
POLICY_DIR = policies_dir()
#: names of the shipped trained policies -> file in POLICY_DIR
SHIPPED_POLICIES = {
    "drl-paper": "drl_paper.safetensors",  # generalist on the paper's analytic model
    "drl-sumo": "drl_sumo.safetensors",  # generalist on the profile of SUMO's own laws
    "drl-general": "drl_general.safetensors",  # the first generalist (issue 11; paper model)
    "drl-v1": "drl_v1.safetensors",  # PPO-CTDE at v_e = 20 m/s, 25 % each (the old "drl")
    "drl-ve20.87": "drl_v1_ve20.87.safetensors",
    "drl-v2-ve20.87": "drl_v2_ve20.87.safetensors",  # oracle BC + validated threshold
}


#: every name of a shipped policy: ``drl`` stands for DRL_BY_DYNAMICS[the run's dynamics]
SHIPPED_NAMES = ("drl", *SHIPPED_POLICIES)
#: the dynamics a model profile describes -> the generalist trained on it
DRL_BY_DYNAMICS = {"paper": "drl-paper", "sumo": "drl-sumo"}
#: ``drl`` where nothing says which dynamics will run: SUMO's own (run's default)
DEFAULT_DYNAMICS = "sumo"


def shipped_name(spec: str, dynamics: str | None = None) -> str:
    """The shipped policy a name stands for: ``drl`` -> the generalist of ``dynamics`` ("paper"
    or "sumo"; a profile's family, ``profile_dynamics``); every other name is itself."""
    if spec != "drl":
        return spec
    d = dynamics or DEFAULT_DYNAMICS
    if d not in DRL_BY_DYNAMICS:
        raise PolicyError(f"policy: drl: no shipped generalist for dynamics {d!r} (expected "
                          f"{', '.join(DRL_BY_DYNAMICS)})")
    return DRL_BY_DYNAMICS[d]


def profile_dynamics(profile: object) -> str:
    """The dynamics a model profile (a ModelProfile or a sidecar's ``model_profile`` record)
    describes: the analytic paper model -> "paper", a profile calibrated from SUMO -> "sumo".
    A policy trained before profiles existed (no record) was trained on the paper's model."""
    if profile is None:
        return "paper"
    analytic = (profile.get("analytic", True) if isinstance(profile, dict)
                else getattr(profile, "analytic", True))
    return "paper" if analytic else "sumo"


def dynamics_warning(meta: dict, dynamics: str, label: str) -> str | None:
    """A warning when a trained policy runs under dynamics its model profile does not describe
    (its decisions were optimised for other car-following laws)."""
    trained = profile_dynamics(meta.get("model_profile"))
    if trained == dynamics:
        return None
    name = (meta.get("model_profile") or {}).get("name", "paper")
    return (f"policy {label} was trained on model profile {name!r} ({trained} dynamics) but "
            f"runs under {dynamics} dynamics: its decisions were optimised for other laws "
            f"(the matching generalist is {DRL_BY_DYNAMICS.get(dynamics, '?')})")


def policy_used(spec: str, dynamics: str, policy: object) -> dict | None:
    """Which trained policy a run used (``drl`` resolved by the dynamics) and the model profile
    it was trained on, for the run's summary; None for a built-in rule."""
    meta = getattr(policy, "meta", None)
    if meta is None:
        return None
    prof = meta.get("model_profile") or {"name": "paper", "analytic": True}
    given = spec if spec in SHIPPED_NAMES else Path(spec).name
    trained = profile_dynamics(meta.get("model_profile"))
    return {"name": shipped_name(spec, dynamics) if spec in SHIPPED_NAMES else given,
            "given": given, "weights_file": meta.get("weights_file"),
            "model_profile": prof.get("name", "paper"), "model_profile_hash": prof.get("hash"),
            "trained_for_dynamics": trained, "matches_dynamics": trained == dynamics}


def shipped_policy_path(name: str, dynamics: str | None = None) -> Path:
    """Path of a shipped policy by name; PolicyError if it is not installed here."""
    name = shipped_name(name, dynamics)
    path = POLICY_DIR / SHIPPED_POLICIES[name]
    if not path.is_file():
        raise PolicyError(f"policy: {name}: shipped policy file {path} is not installed")
    return path


def trained_policy_path(spec: str | Path, dynamics: str | None = None) -> Path:
    """The file of a trained policy named as in ``run --policy``: a shipped name (drl, ...,
    found in POLICY_DIR whatever the working directory; ``drl`` by ``dynamics``) or a path
    (stem, .safetensors or .json).  A built-in rule (ps1, ps2, none) is no trained policy:
    PolicyError."""
    s = str(spec)
    if s in SHIPPED_NAMES:
        return shipped_policy_path(s, dynamics)
    if s in BUILTIN_POLICIES:
        raise PolicyError(f"policy: {s} is a built-in rule, not a trained policy (give "
                          f"{', '.join(SHIPPED_NAMES)} or a policy file)")
    return Path(s)


def resolve_policy(spec: str, dynamics: str | None = None) -> Policy:
    """A built-in name (ps1, ps2, none), a shipped policy name (drl, ...; ``drl`` is the
    generalist of ``dynamics``) or a policy file."""
    if spec in BUILTIN_POLICIES:
        return BUILTIN_POLICIES[spec]
    if spec in SHIPPED_NAMES:
        return load_policy_file(shipped_policy_path(spec, dynamics))
    looks_like_path = any(c in spec for c in "/\\.") or Path(spec).exists()
    if not looks_like_path:
        raise PolicyError(
            f"policy: unknown policy {spec!r} (expected "
            f"{', '.join([*BUILTIN_POLICIES, *SHIPPED_NAMES])} or a file)"
        )
    return load_policy_file(spec)
