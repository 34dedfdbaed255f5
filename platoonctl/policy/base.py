"""Policy protocol shared by the SUMO controller and evaluation, plus the built-in rules.

A policy decides, for the rows of connected (C) vehicles, whether each joins the platoon
ahead (1) or not (0), from the 11-dim observations of SPEC §7 (platoonctl.core.observation).

Built-ins (``BUILTIN_POLICIES``):
- ``ps1``: every C vehicle joins, topology scheme PS1 (no H bridging);
- ``ps2``: every C vehicle joins, scheme PS2 (hybrid platooning, H bridging by Table 2);
- ``none``: nobody joins, so there are no platoons at all (baseline).

``oracle`` (``platoonctl.policy.oracle``) is the centralised upper reference of a SUMO run:
each control round the exact optimum of the objective on the whole measured lane sequence,
under the model profile of the run's dynamics (or ``run --model``); it decides on the sequence,
not on observations, so only the SUMO controller's oracle round runs it.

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

Every policy carries the same description (the ``Policy`` protocol): ``name`` (its kind),
``label`` (what tables and summaries print), ``scheme``, ``obs_version``, ``deterministic``,
``path`` and ``identity`` (the file and content hash it came from) and ``trained_on`` (what
its sidecar says it was trained on); the last three are None for the built-ins.  Callers read
these attributes; a foreign object (a test's or a plugin's policy) is completed once by
``as_policy``.

``resolve_policy`` is the one resolver from a name or file to a Policy (a trained file through
``platoonctl.policy.drl.load_policy``; every failure a one-line PolicyError, exit 2).
"""

from __future__ import annotations

import sys
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, Protocol, runtime_checkable

import numpy as np
from numpy.typing import NDArray

from platoonctl.core.observation import OBS_DIM
from platoonctl.core.topology import Scheme
from platoonctl.errors import PolicyError
from platoonctl.policy.shipped import (  # noqa: F401 (re-exported: the contract's names)
    DEFAULT_DYNAMICS,
    DRL_BY_DYNAMICS,
    POLICY_DIR,
    SHIPPED_NAMES,
    SHIPPED_POLICIES,
    shipped_name,
    shipped_policy_path,
)
from platoonctl.policy.trained_on import TrainedOn, profile_dynamics  # noqa: F401 (re-exported)


@runtime_checkable
class Policy(Protocol):
    name: str  # the kind: "ps1", "ps2", "none", "drl", ...
    label: str  # what tables and summaries print ("ps2", "drl-sumo", "x.safetensors", ...)
    scheme: Scheme  # topology scheme the actions are applied with
    obs_version: int  # observation version act() reads (built-ins: 1, they ignore it)
    # act() is a deterministic function of obs (the controller skips a round whose inputs
    # repeat the last one's); a policy that is not has ``deterministic = False``
    deterministic: bool
    path: Path | None  # the weights file it was loaded from; None for a built-in
    identity: str | None  # platoonctl.policy.identity of that file; None for a built-in
    trained_on: TrainedOn | None  # None for a built-in

    def act(self, obs: NDArray[np.float32]) -> NDArray[np.int8]:
        """(n, 11) float32 observations of C vehicles -> (n,) actions in {0, 1}."""
        ...


@dataclass(frozen=True)
class ConstantPolicy:
    """Every C vehicle takes the same action (PS1 / PS2 / none)."""

    name: str
    scheme: Scheme
    action: int
    obs_version: int = 1
    deterministic: bool = True
    path: None = None
    identity: None = None
    trained_on: None = None

    @property
    def label(self) -> str:
        return self.name

    def act(self, obs: NDArray[np.float32]) -> NDArray[np.int8]:
        obs = np.asarray(obs)
        if obs.ndim != 2 or obs.shape[1] < OBS_DIM:  # any version: the fields are ignored
            raise ValueError(f"obs: expected shape (n, >= {OBS_DIM}), got {obs.shape}")
        return np.full(obs.shape[0], self.action, dtype=np.int8)


@dataclass(frozen=True)
class ForeignPolicy:
    """A policy object made elsewhere (a test's, a plugin's) completed to the Policy contract:
    what it does not say takes the defaults of a deterministic, version-1, PS2 rule."""

    inner: Any
    name: str
    label: str
    scheme: Scheme
    obs_version: int
    deterministic: bool
    path: Path | None = None
    identity: str | None = None
    trained_on: TrainedOn | None = None

    def act(self, obs: NDArray[np.float32]) -> NDArray[np.int8]:
        return self.inner.act(obs)

    def __getattr__(self, attr: str) -> Any:  # anything else the object offers (e.g. meta)
        return getattr(self.inner, attr)


def as_policy(obj: Any) -> Policy:
    """``obj`` itself when it is one of platoonctl's policies, else ``obj`` completed to the
    Policy contract (the one place that reads an unknown object's optional attributes)."""
    if isinstance(obj, ConstantPolicy | ForeignPolicy):
        return obj
    drl = sys.modules.get("platoonctl.policy.drl")  # not imported: obj is no DRLPolicy
    if drl is not None and isinstance(obj, drl.DRLPolicy):
        return obj
    if is_oracle(obj):
        return obj
    if not callable(getattr(obj, "act", None)):
        raise PolicyError(f"policy: {obj!r} has no act(obs) method")
    name = str(getattr(obj, "name", "policy"))
    trained = getattr(obj, "trained_on", None)
    meta = getattr(obj, "meta", None)  # a wrapper that carries a policy's sidecar
    if trained is None and isinstance(meta, dict) and meta:
        trained = TrainedOn.from_sidecar(meta)
    return ForeignPolicy(obj, name, str(getattr(obj, "label", name)),
                         Scheme(getattr(obj, "scheme", None) or Scheme.PS2),
                         int(getattr(obj, "obs_version", 1)),
                         bool(getattr(obj, "deterministic", True)),
                         getattr(obj, "path", None), getattr(obj, "identity", None), trained)


#: the SUMO oracle's name (``platoonctl.policy.oracle``, imported only when it is asked for:
#: with the core's solver and the profiles it would add ~0.1 s to every run's start)
ORACLE = "oracle"


def is_oracle(obj: object) -> bool:
    """Whether ``obj`` is the SUMO oracle (``platoonctl.policy.oracle.SequenceOracle``)."""
    mod = sys.modules.get("platoonctl.policy.oracle")  # not imported: obj is no oracle
    return mod is not None and isinstance(obj, mod.SequenceOracle)


BUILTIN_POLICIES: dict[str, Policy] = {
    "ps1": ConstantPolicy("ps1", Scheme.PS1, 1),
    "ps2": ConstantPolicy("ps2", Scheme.PS2, 1),
    "none": ConstantPolicy("none", Scheme.PS2, 0),
}


def _load_file(path: Path, label: str) -> Policy:
    """A trained policy file as a Policy labelled ``label``; PolicyError on any failure
    (unreadable file, wrong format or version)."""
    from platoonctl.policy.drl import load_policy
    from platoonctl.policy.identity import policy_identity

    if not path.is_file():
        # both phrasings: run said "no such file", evaluate "not found"
        raise PolicyError(f"policy: {path}: no such file (weights or sidecar not found)")
    try:
        with path.open("rb") as f:
            f.read(1)
    except OSError as exc:
        raise PolicyError(f"policy: {path}: cannot read ({exc.strerror})") from None
    try:
        pol = load_policy(path)
    except PolicyError:
        raise
    except Exception as exc:  # a broken file must not give a traceback
        raise PolicyError(f"policy: {path}: not a valid policy file ({exc})") from None
    from platoonctl.policy.drl import paths

    weights = paths(path)[0]
    return replace(pol, label=label, path=weights, identity=policy_identity(weights))


def v_e_grid(policy: Policy) -> tuple[float, float] | None:
    """(lowest v_e, step) [m/s] of the grid a context-reading policy was trained on (its
    sidecar's ``training_args``: core.speeds.ve_spec_of_training), or None (one speed,
    continuous or unknown).

    The SUMO controller tells such a policy its v_e on this grid (``core.speeds.OperatingSpeed``): the values
    it was trained on, and a round whose inputs repeat exactly can then be skipped."""
    spec = policy.trained_on.v_e if policy.trained_on is not None else None
    grid = None if spec is None else spec.grid()
    return None if grid is None else (grid[0], grid[2])


def dynamics_warning(trained: TrainedOn | dict[str, Any] | None, dynamics: str,
                     label: str) -> str | None:
    """A warning when a trained policy (``trained``: its ``trained_on`` or its sidecar; None
    for a built-in) runs under dynamics its model profile does not describe (its decisions
    were optimised for other car-following laws)."""
    if isinstance(trained, dict):
        trained = TrainedOn.from_sidecar(trained)
    if trained is None or trained.dynamics == dynamics:
        return None
    return (f"policy {label} was trained on model profile {trained.model_profile!r} "
            f"({trained.dynamics} dynamics) but runs under {dynamics} dynamics: its decisions "
            f"were optimised for other laws (the matching generalist is "
            f"{DRL_BY_DYNAMICS.get(dynamics, '?')})")


def oracle_warning(policy: Policy, dynamics: str) -> str | None:
    """A warning when the oracle optimises the objective of a model profile that does not
    describe the dynamics that run (``run --model`` of the other family)."""
    if not is_oracle(policy):
        return None
    rec = policy.profile
    family = "paper" if rec.analytic else "sumo"
    if family == dynamics:
        return None
    return (f"policy oracle optimises the objective of model profile {rec.name!r} ({family} "
            f"dynamics) but runs under {dynamics} dynamics: its optimum is of other laws")


def given_name(spec: str | Path) -> str:
    """A policy as given, as summaries print it: a name, or a path's file name."""
    return Path(str(spec)).name


def policy_stem(spec: str | Path) -> str:
    """A policy as given, as run directory names hold it: ``given_name`` without the file
    suffix."""
    return given_name(spec).removesuffix(".safetensors").removesuffix(".json")


def policy_label(spec: str | Path, dynamics: str | None = None) -> str:
    """What tables and summaries print for a policy: a built-in's name, a shipped name with
    ``drl`` resolved by the dynamics (drl-sumo / drl-paper), or the file name as given."""
    s = str(spec)
    return shipped_name(s, dynamics) if s in SHIPPED_NAMES else given_name(s)


def policy_used(policy: Policy, given: str, dynamics: str) -> dict | None:
    """Which trained policy a run used (``drl`` resolved by the dynamics) and the model profile
    it was trained on, for the run's summary; None for a built-in rule."""
    t = policy.trained_on
    if t is None:
        return None
    from platoonctl.policy.drl import DRLPolicy

    weights = policy.meta.get("weights_file") if isinstance(policy, DRLPolicy) else None
    return {"name": policy.label, "given": given_name(given), "weights_file": weights,
            "model_profile": t.model_profile, "model_profile_hash": t.model_profile_hash,
            "trained_for_dynamics": t.dynamics, "matches_dynamics": t.dynamics == dynamics}


def trained_policy_path(spec: str | Path, dynamics: str | None = None) -> Path:
    """The file of a trained policy named as in ``run --policy``: a shipped name (drl, ...,
    found in POLICY_DIR whatever the working directory; ``drl`` by ``dynamics``) or a path
    (stem, .safetensors or .json).  A built-in rule (ps1, ps2, none) is no trained policy:
    PolicyError."""
    s = str(spec)
    if s in SHIPPED_NAMES:
        return shipped_policy_path(s, dynamics)
    if s in BUILTIN_POLICIES or s == ORACLE:
        raise PolicyError(f"policy: {s} is a built-in rule, not a trained policy (give "
                          f"{', '.join(SHIPPED_NAMES)} or a policy file)")
    return Path(s)


def resolve_policy(spec: str | Path, dynamics: str | None = None,
                   model: str | None = None) -> Policy:
    """The one resolver: a built-in name (ps1, ps2, none), ``oracle`` (under the model profile
    ``model``, default the one of ``dynamics``), a shipped policy name (drl, ...; ``drl`` is the
    generalist of ``dynamics``) or a policy file (.safetensors, .json or their stem) -> a Policy
    labelled by ``policy_label``.  ``model`` with any other policy: PolicyError (only the
    oracle reads a model profile)."""
    s = str(spec)
    if s == ORACLE:
        from platoonctl.policy.oracle import oracle_policy

        return oracle_policy(dynamics, model)
    if model is not None:
        raise PolicyError(f"--model: only --policy oracle reads a model profile (policy {s!r} "
                          "decides without one: a trained policy carries the profile it was "
                          "trained on)")
    if s in BUILTIN_POLICIES:
        return BUILTIN_POLICIES[s]
    label = policy_label(s, dynamics)
    if s in SHIPPED_NAMES:
        return _load_file(shipped_policy_path(s, dynamics), label)
    looks_like_path = any(c in s for c in "/\\.") or Path(s).exists()
    if not looks_like_path:
        raise PolicyError(
            f"policy: unknown policy {s!r} (expected "
            f"{', '.join([*BUILTIN_POLICIES, ORACLE, *SHIPPED_NAMES])} or a file)"
        )
    from platoonctl.policy.drl import paths

    p = Path(s)
    if not p.is_file() and paths(p)[0].is_file():  # the stem of X.safetensors + X.json
        p = paths(p)[0]
    return _load_file(p, label)
