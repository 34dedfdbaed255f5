"""Trained DRL policy files: numpy inference of the shared actor (no torch at runtime).

A policy is two files with one stem:

* ``<stem>.safetensors``: the actor MLP, tensors ``layers.<i>.weight`` (out, in) and
  ``layers.<i>.bias`` (out,), float32, ReLU between layers, sigmoid on the single output
  (P(join));
* ``<stem>.json``: the sidecar: ``format``, ``obs_version`` (one of
  ``platoonctl.core.observation.OBS_VERSIONS``: 1 = the paper's 11 fields, 2 = + v_e and the local
  mix), ``obs_dim``, ``obs_fields`` (version 2 files; checked against the version's fields),
  ``hidden`` sizes, the training args, the git sha and evaluation figures.

Callers build the observation of the policy's ``obs_version`` (``policy_observations``); an
observation of another width raises PolicyError ("context fields do not match").

``act`` is deterministic: join iff P(join) > ``join_threshold`` from the sidecar (0.5 when the
file has none, e.g. drl_v1; oracle-initialised policies store the threshold chosen on validation
sequences, see docs/training.md).  Any unreadable,
corrupted, mismatched or other-version file raises PolicyError (CLI: one line, exit 2).
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from platoonctl import atomic
from platoonctl.core.observation import (
    FIELDS_BY_VERSION,
    OBS_DIM,
    OBS_VERSION,
    OBS_VERSIONS,
    VE_HI_MS,
    VE_LO_MS,
    obs_dim,
)
from platoonctl.core.topology import Scheme
from platoonctl.errors import PolicyError
from platoonctl.policy.format import FORMAT, FORMAT_VERSION
from platoonctl.policy.trained_on import TrainedOn


class ObservationMismatch(PolicyError, ValueError):
    """An observation whose width does not match the policy's observation version."""


@dataclass(frozen=True)
class DRLPolicy:
    """Shared actor MLP.  ``weights[i]`` is (out, in), ``biases[i]`` (out,).  ``label``,
    ``path`` and ``identity`` are set by ``platoonctl.policy.base.resolve_policy``."""

    weights: tuple[NDArray[np.float32], ...]
    biases: tuple[NDArray[np.float32], ...]
    meta: dict[str, Any] = field(default_factory=dict)
    name: str = "drl"
    scheme: Scheme = Scheme.PS2  # the DRL acts under the hybrid (PS2) topology rules
    label: str = "drl"
    path: Path | None = None
    identity: str | None = None
    deterministic: bool = True  # act() thresholds P(join): a function of obs alone

    def __post_init__(self) -> None:
        check_shapes(self.weights, self.biases, obs_dim(self.obs_version))

    @property
    def obs_version(self) -> int:
        """Observation version the actor was trained on (sidecar ``obs_version``; 1 if absent)."""
        return int(self.meta.get("obs_version", 1))

    @property
    def trained_on(self) -> TrainedOn:
        """What the sidecar says the policy was trained on."""
        return TrainedOn.from_sidecar(self.meta)

    @property
    def obs_dim(self) -> int:
        return obs_dim(self.obs_version)

    def logits(self, obs: NDArray) -> NDArray[np.float32]:
        x = np.asarray(obs, dtype=np.float32)
        if x.ndim != 2 or x.shape[1] != self.obs_dim:
            width = x.shape[1] if x.ndim == 2 else None
            raise ObservationMismatch(
                f"policy: observation has {width} fields, the policy's context fields are "
                f"version {self.obs_version} ({self.obs_dim}: "
                f"{', '.join(FIELDS_BY_VERSION[self.obs_version][OBS_DIM:]) or 'none beyond the 11'})"
            )
        last = len(self.weights) - 1
        for i, (w, b) in enumerate(zip(self.weights, self.biases, strict=True)):
            x = x @ w.T + b
            if i < last:
                np.maximum(x, 0.0, out=x)
        return x[:, 0]

    def prob(self, obs: NDArray) -> NDArray[np.float32]:
        """P(join) of each row."""
        z = self.logits(obs)
        return (1.0 / (1.0 + np.exp(-z))).astype(np.float32)

    @property
    def threshold(self) -> float:
        """Deployment threshold on P(join) (sidecar ``join_threshold``; default 0.5)."""
        return float(self.meta.get("join_threshold", 0.5))

    def act(self, obs: NDArray) -> NDArray[np.int8]:
        """Deterministic action: 1 iff P(join) > threshold (compared as logits: exact).  With a
        per-v_e table (sidecar ``join_threshold_by_ve``, version-2 files) the threshold logit is
        interpolated at the row's v_e field (constant beyond the table's ends)."""
        z = self.logits(obs)
        table = self.meta.get("join_threshold_by_ve")
        if table and self.obs_version >= 2:
            v = VE_LO_MS + np.asarray(obs, dtype=np.float64)[:, OBS_DIM] * (VE_HI_MS - VE_LO_MS)
            return (z > np.interp(v, table["v_e"], table["logit"])).astype(np.int8)
        t = self.threshold
        return (z > np.log(t / (1.0 - t))).astype(np.int8)


def check_shapes(weights: tuple[NDArray, ...], biases: tuple[NDArray, ...],
                 n_in: int = OBS_DIM) -> None:
    if not weights or len(weights) != len(biases):
        raise PolicyError("policy: need matching, non-empty weight and bias lists")
    for i, (w, b) in enumerate(zip(weights, biases, strict=True)):
        if w.ndim != 2 or w.shape[1] != n_in or b.shape != (w.shape[0],):
            raise PolicyError(
                f"policy: layer {i}: weight {w.shape} / bias {b.shape} do not fit input {n_in}"
            )
        n_in = w.shape[0]
    if n_in != 1:
        raise PolicyError(f"policy: the last layer must have 1 output (P(join)), has {n_in}")


def paths(path: str | Path) -> tuple[Path, Path]:
    """(weights, sidecar) for a path given as either file or the common stem."""
    p = Path(path)
    stem = p.with_suffix("") if p.suffix in (".safetensors", ".json") else p
    # append, not with_suffix: stems may contain dots (drl_v1_ve20.87)
    return stem.with_name(stem.name + ".safetensors"), stem.with_name(stem.name + ".json")


def save_policy(
    path: str | Path, weights: list[NDArray], biases: list[NDArray], meta: dict[str, Any]
) -> Path:
    """Write ``<stem>.safetensors`` + ``<stem>.json`` atomically; returns the weights path."""
    from safetensors.numpy import save

    w = tuple(np.ascontiguousarray(x, dtype=np.float32) for x in weights)
    b = tuple(np.ascontiguousarray(x, dtype=np.float32) for x in biases)
    by_dim = {obs_dim(v): v for v in OBS_VERSIONS}
    version = int(meta.get("obs_version", by_dim.get(int(w[0].shape[1]), OBS_VERSION)))
    check_shapes(w, b, obs_dim(version))
    wpath, jpath = paths(path)
    wpath.parent.mkdir(parents=True, exist_ok=True)
    tensors = {f"layers.{i}.weight": x for i, x in enumerate(w)}
    tensors |= {f"layers.{i}.bias": x for i, x in enumerate(b)}
    side = {
        "format": FORMAT,
        "format_version": FORMAT_VERSION,
        "obs_version": version,
        "obs_dim": obs_dim(version),
        "obs_fields": list(FIELDS_BY_VERSION[version]),
        "hidden": [int(x.shape[0]) for x in w[:-1]],
        "activation": "relu",
        "output": "sigmoid P(join); act = P(join) > join_threshold (default 0.5)",
        "weights_file": wpath.name,
        **{k: v for k, v in meta.items() if k != "obs_version"},
    }
    atomic.write_bytes(wpath, save(tensors, metadata={"format": FORMAT}))
    atomic.write_json(jpath, side, default=str)
    return wpath


def update_sidecar(path: str | Path, key: str, value: Any) -> None:
    """Set one top-level key of a policy's JSON sidecar (e.g. evaluation figures)."""
    _, jpath = paths(path)
    side = json.loads(jpath.read_text())
    side[key] = value
    atomic.write_json(jpath, side, default=str)


def read_sidecar(jpath: Path) -> Any:
    """The parsed sidecar JSON of a policy; PolicyError (one line) if missing or unreadable."""
    try:
        return json.loads(jpath.read_text())
    except FileNotFoundError:
        raise PolicyError(f"policy: {jpath}: sidecar JSON not found") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise PolicyError(f"policy: {jpath}: unreadable sidecar ({exc})") from None


def load_policy(path: str | Path) -> DRLPolicy:
    """Load a policy (path to the .safetensors, the .json or their stem)."""
    wpath, jpath = paths(path)
    side = read_sidecar(jpath)
    from platoonctl.schema import check_sidecar, check_weights

    side = check_sidecar(side, jpath)  # types, ranges, versions: one line naming the field
    try:
        from safetensors.numpy import load

        tensors = load(wpath.read_bytes())
    except FileNotFoundError:
        raise PolicyError(f"policy: {wpath}: weights file not found") from None
    except Exception as exc:  # safetensors raises its own error types on corruption
        raise PolicyError(f"policy: {wpath}: corrupted weights ({exc})") from None
    check_weights(tensors, wpath)  # finite, float, sane magnitudes (names the tensor)
    n = len(side.get("hidden", [])) + 1
    try:
        w = tuple(tensors[f"layers.{i}.weight"].astype(np.float32) for i in range(n))
        b = tuple(tensors[f"layers.{i}.bias"].astype(np.float32) for i in range(n))
    except KeyError as exc:
        raise PolicyError(f"policy: {wpath}: missing tensor {exc}") from None
    if len(tensors) != 2 * n:
        raise PolicyError(f"policy: {wpath}: {len(tensors)} tensors, sidecar describes {2 * n}")
    if [x.shape[:1] for x in w[:-1]] != [(h,) for h in side.get("hidden", [])]:
        raise PolicyError(f"policy: {wpath}: layer sizes do not match the sidecar's hidden")
    try:
        return DRLPolicy(w, b, side)
    except PolicyError as exc:
        raise PolicyError(f"policy: {wpath}: {str(exc).removeprefix('policy: ')}") from None
