"""Shared pieces of the experiments: policy names, config helpers, file hashes, outputs."""

from __future__ import annotations

import hashlib
import json
import platform
import subprocess
import sys
from dataclasses import asdict, is_dataclass
from enum import Enum
from functools import lru_cache
from pathlib import Path
from typing import Any

import numpy as np

from platoonctl import atomic
from platoonctl.core import MetricConfig, TopologyConfig

#: evaluation order and plot style of the strategies
POLICIES = ("drl", "ps2", "ps1", "oracle")
LABELS = {"drl": "DRL", "ps2": "PS2", "ps1": "PS1", "oracle": "oracle", "none": "no control"}
COLORS = {
    "drl": "tab:red", "ps2": "tab:blue", "ps1": "tab:green", "oracle": "black", "none": "tab:gray",
}
STYLES = {"drl": "-", "ps2": "--", "ps1": "-.", "oracle": ":", "none": ":"}

DEFAULT_POLICY = "drl"  # the shipped generalist (platoonctl.policy.base.SHIPPED_POLICIES)


def parse_list(text: str, allowed: tuple[str, ...] | None = None, field: str = "list") -> list[str]:
    items = [s.strip().lower() for s in str(text).split(",") if s.strip()]
    if not items:
        raise ValueError(f"{field}: empty")
    if allowed is not None:
        bad = [s for s in items if s not in allowed]
        if bad:
            raise ValueError(f"{field}: unknown {bad[0]!r} (choose from {', '.join(allowed)})")
    return items


def parse_floats(text: str, field: str) -> list[float]:
    try:
        return [float(s) for s in str(text).split(",") if s.strip()]
    except ValueError as exc:
        raise ValueError(f"{field}: expected comma-separated numbers, got {text!r}") from exc


def find_policy(spec: str | Path | None, dynamics: str | None = None) -> Path | None:
    """The DRL policy file, loaded once here (a broken file fails before any worker): as given
    (a shipped name such as ``drl``, a file or the stem of X.safetensors + X.json), else the
    shipped default ``drl``; ``drl`` is the generalist of ``dynamics`` (drl-paper / drl-sumo),
    found in the package whatever the working directory; None if the default is not
    installed.  A built-in rule (ps1, ps2, none) is no policy file: PolicyError."""
    from platoonctl.errors import PolicyError
    from platoonctl.policy.base import resolve_policy, trained_policy_path

    if spec is None:
        try:
            return find_policy(DEFAULT_POLICY, dynamics)
        except PolicyError:
            return None
    trained_policy_path(spec, dynamics)  # refuses a built-in rule with one line
    path = resolve_policy(spec, dynamics).path
    assert path is not None  # a trained policy always comes from a file
    return path.resolve()


def drl_policy(requested: tuple[str, ...] | list[str], spec: str | Path | None,
               dynamics: str | None = None) -> tuple[tuple[str, ...], list[str], str | None]:
    """(the requested strategies that can run, one note per dropped one, the DRL policy file
    or None): ``drl`` needs its file (``find_policy``), ``oracle`` its module."""
    from platoonctl.experiments import bridge

    kept, notes, pfile = [], [], None
    for p in requested:
        ok, why = bridge.available(p) if p == "drl" else (True, "")
        if ok and p == "drl":
            pfile = find_policy(spec, dynamics)
            ok, why = pfile is not None, "no policy file (give --policy FILE)"
        if ok:
            kept.append(p)
        else:
            notes.append(f"skipped {p}: {why}")
    return tuple(kept), notes, str(pfile) if pfile is not None else None


def file_sha256(path: str | Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def jsonable(obj: Any) -> Any:
    if is_dataclass(obj) and not isinstance(obj, type):
        return jsonable(asdict(obj))
    if isinstance(obj, Enum):
        return obj.value
    if isinstance(obj, dict):
        return {str(k): jsonable(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [jsonable(v) for v in obj]
    if isinstance(obj, Path):
        return str(obj)
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    return obj


def topo_dict(cfg: TopologyConfig) -> dict[str, Any]:
    return {
        "scheme": cfg.scheme.value, "l_max": cfg.l_max, "comm_range_m": cfg.comm_range_m,
        "bridging": cfg.bridging.value,
    }


def topo_from(d: dict[str, Any], scheme: str | None = None) -> TopologyConfig:
    d = dict(d)
    if scheme is not None:
        d["scheme"] = scheme
    return TopologyConfig(**d)


def metric_from(v_e: float, model: str = "paper") -> MetricConfig:
    """The metric config at v_e under the ``--model`` profile (paper: the analytic path)."""
    return MetricConfig(v_e=float(v_e), profile=model_profile(model))


def model_profile(model: str = "paper") -> Any:
    """The profile of ``--model`` (None for the paper's analytic model); loaded once per
    process and file version (workers call this per task)."""
    if model == "paper":
        return None
    p = Path(model)
    stamp = p.stat().st_mtime_ns if model != "sumo" and p.is_file() else 0
    return _profile(model, stamp)


@lru_cache(maxsize=8)
def _profile(model: str, _stamp: int) -> Any:
    from platoonctl.core.profile import resolve_profile

    return resolve_profile(model)


def model_dynamics(model: str = "paper") -> str:
    """The dynamics ``--model`` describes ("paper" or "sumo"): which generalist ``drl`` is."""
    prof = model_profile(model)
    return "paper" if prof is None or prof.analytic else "sumo"


def model_identity(model: str = "paper") -> dict[str, Any]:
    """What a task key records of the model: nothing for the paper (keys stay as they were),
    else the profile's spelling and content hash (a changed profile is a new result)."""
    prof = model_profile(model)
    return {} if prof is None else {"model": model, "model_sha256": prof.hash}


def environment() -> dict[str, Any]:
    """Provenance saved next to every result: versions and the git commit."""
    try:
        commit = subprocess.run(
            ["git", "rev-parse", "HEAD"], capture_output=True, text=True, timeout=5,
            cwd=Path(__file__).resolve().parent,
        ).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        commit = ""
    return {
        "python": sys.version.split()[0], "numpy": np.__version__,
        "platform": platform.platform(), "git_commit": commit,
    }


def write_json(path: Path, obj: Any) -> None:
    atomic.write_json(path, jsonable(obj), allow_nan=True)


def save_fig(fig: Any, path: Path) -> Path:
    """Save a matplotlib figure atomically (the experiments' dpi and tight box) and close it."""
    import matplotlib.pyplot as plt

    path = Path(path)
    atomic.save_figure(fig, path, dpi=110, bbox_inches="tight")
    plt.close(fig)
    return path


def write_csv(df: Any, path: Path) -> Path:
    path = Path(path)
    atomic.write_csv(path, df, index=False)
    return path


def pyplot() -> Any:
    """matplotlib.pyplot with the non-interactive backend (headless machines, workers)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


# --------------------------------------------------------------------------- result identity


def package_root() -> Path:
    """The platoonctl package directory (for code fingerprints)."""
    return Path(__file__).resolve().parents[1]


def code_sha256(parts: tuple[str, ...]) -> str:
    """Content hash of the platoonctl source that computes a result.

    ``parts`` are paths relative to the package: a directory means every ``*.py`` under it
    (sorted), a file itself.  Part of every cache key and SUMO run identity, so a change in the
    code that produced a result makes it a new result instead of a stale hit.
    """
    root = package_root()
    h = hashlib.sha256()
    for part in parts:
        p = root / part
        files = sorted(p.rglob("*.py")) if p.is_dir() else [p]
        for f in files:
            h.update(str(f.relative_to(root)).encode())
            h.update(file_sha256(f).encode())
    return h.hexdigest()


#: source behind every analytic (non-SUMO) result: part of those experiments' cache keys
ANALYTIC_CODE = ("core", "policy", "train", "metrics", "experiments/generalization.py",
                 "experiments/bridge.py")


def sumo_versions() -> dict[str, str]:
    """Installed SUMO distribution versions (package metadata: no libsumo import here)."""
    from importlib import metadata

    out = {}
    for dist in ("eclipse-sumo", "libsumo"):
        try:
            out[dist] = metadata.version(dist)
        except metadata.PackageNotFoundError:
            out[dist] = "not installed"
    return out


def identity_key(identity: dict[str, Any]) -> str:
    """Short SHA-256 of a canonical JSON identity (sorted keys)."""
    blob = json.dumps(jsonable(identity), sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(blob.encode()).hexdigest()[:16]
