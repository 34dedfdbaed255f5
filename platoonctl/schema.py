"""One schema check for the files platoonctl reads back: policy sidecars and weights, training
checkpoints and their settings.  Every command calls these before any work (``load_policy`` for
policies, ``train.resume.check_training_resumable`` for ``--resume``), so a malformed file is
one line (PolicyError / PlatoonctlError, exit 2) naming the file and the field, never a TypeError or a
size mismatch deep inside a run, and never a silent acceptance.

Checked: JSON types of every field platoonctl reads, shapes, ranges, finite values and sane
magnitudes (``MAX_ABS_WEIGHT``: a trained actor's weights are O(1); 1e38 is a corrupted or
hand-made file whose logits overflow), and for a resume the settings of the checkpointed run
(``args.json``, else the checkpoint's own copy, else a clear error).
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import Any

import numpy as np

from platoonctl.core.speeds import ve_spec_of_training
from platoonctl.errors import PlatoonctlError, PolicyError

#: largest |weight| accepted in a policy or checkpoint network (trained values are O(1..10))
MAX_ABS_WEIGHT = 1e4
#: largest hidden width / number of hidden layers a sidecar may describe
MAX_WIDTH = 4096
MAX_LAYERS = 16


def _is_int(x: object) -> bool:
    return isinstance(x, int) and not isinstance(x, bool)


def _is_num(x: object) -> bool:
    return isinstance(x, int | float) and not isinstance(x, bool)


def _tname(x: object) -> str:
    return {dict: "object", list: "list", str: "string", bool: "boolean", int: "integer",
            float: "number", type(None): "null"}.get(type(x), type(x).__name__)


# --------------------------------------------------------------------------- policy sidecar


def check_sidecar(side: object, where: Path | str) -> dict[str, Any]:
    """The parsed ``<stem>.json`` of a DRL policy is well-formed; returns it (a dict).

    PolicyError naming ``where`` and the field otherwise."""
    from platoonctl.core.observation import FIELDS_BY_VERSION, OBS_VERSIONS, obs_dim
    from platoonctl.policy.format import FORMAT, FORMAT_VERSION

    def bad(msg: str) -> PolicyError:
        return PolicyError(f"policy: {where}: {msg}")

    if not isinstance(side, dict) or side.get("format") != FORMAT:
        raise bad(f"not a platoonctl DRL policy (format != {FORMAT})")
    fv = side.get("format_version", FORMAT_VERSION)
    if not _is_int(fv) or fv != FORMAT_VERSION:
        raise bad(f"format_version {fv!r} is not {FORMAT_VERSION} (another platoonctl's file)")
    ver = side.get("obs_version")
    if not _is_int(ver) or ver not in OBS_VERSIONS:
        raise bad(f"unknown observation version {ver!r} "
                  f"(this platoonctl knows {', '.join(map(str, OBS_VERSIONS))})")
    if side.get("obs_dim") != obs_dim(ver) or isinstance(side.get("obs_dim"), bool):
        raise bad(f"obs_dim {side.get('obs_dim')!r} does not match observation version {ver} "
                  f"({obs_dim(ver)} fields)")
    fields = side.get("obs_fields")
    if fields is not None and (not isinstance(fields, list)
                               or list(fields) != list(FIELDS_BY_VERSION[ver])):
        raise bad(f"context fields {fields!r} do not match observation version {ver} "
                  f"({', '.join(FIELDS_BY_VERSION[ver])})")
    hidden = side.get("hidden", [])
    if (not isinstance(hidden, list) or len(hidden) > MAX_LAYERS
            or not all(_is_int(h) and 1 <= h <= MAX_WIDTH for h in hidden)):
        raise bad(f"hidden must be a list of at most {MAX_LAYERS} layer widths in "
                  f"[1, {MAX_WIDTH}], got {hidden!r}")
    if side.get("activation", "relu") != "relu":
        raise bad(f"activation {side.get('activation')!r} is not relu")
    for key in ("weights_file", "git_sha", "algo"):
        if key in side and not isinstance(side[key], str | type(None)):
            raise bad(f"{key} must be a string, got {_tname(side[key])}")
    thr = side.get("join_threshold", 0.5)
    if not _is_num(thr) or not 0.0 < thr < 1.0:
        raise bad(f"join_threshold must be in (0, 1), got {thr!r}")
    table = side.get("join_threshold_by_ve")
    if table is not None:
        try:
            tv = np.asarray(table["v_e"], dtype=np.float64)
            tz = np.asarray(table["logit"], dtype=np.float64)
            ok = (tv.ndim == 1 and tv.shape == tz.shape and len(tv) >= 1
                  and np.isfinite(tv).all() and np.isfinite(tz).all()
                  and (np.diff(tv) > 0).all() and ver >= 2)
        except (KeyError, TypeError, ValueError, IndexError):
            ok = False
        if not ok:
            raise bad("join_threshold_by_ve must hold increasing v_e and finite logit lists of "
                      "one length (observation version 2)")
    for key in ("training_args", "training", "model_profile"):
        if key in side and not isinstance(side[key], dict | type(None)):
            raise bad(f"{key} must be an object, got {_tname(side[key])}")
    prof = side.get("model_profile") or {}
    for key, types, what in (("name", str, "a string"), ("hash", str | type(None), "a string"),
                             ("analytic", bool, "true or false")):
        if key in prof and not isinstance(prof[key], types):
            raise bad(f"model_profile.{key} must be {what}, got {_tname(prof[key])}")
    targs = side.get("training_args") or {}
    rounds = targs.get("rounds")
    if rounds is not None and not (_is_int(rounds) and 1 <= rounds <= 1000):
        raise bad(f"training_args.rounds must be an integer in [1, 1000], got {rounds!r}")
    for one, rng_key in (("v_e", "v_e_range"), ("v_ref", "v_ref_range")):  # today's, older
        v = targs.get(one)
        if v is not None and not (_is_num(v) and math.isfinite(v) and v > 0):
            raise bad(f"training_args.{one} must be a positive speed [m/s], got {v!r}")
        rng = targs.get(rng_key)
        if rng is not None and not (isinstance(rng, list) and len(rng) == 2
                                    and all(_is_num(x) and math.isfinite(x) and x > 0
                                            for x in rng)
                                    and rng[0] <= rng[1]):
            raise bad(f"training_args.{rng_key} must be [lo, hi] with 0 < lo <= hi, "
                      f"got {rng!r}")
    return side


def check_weights(tensors: Mapping[str, Any], where: Path | str) -> None:
    """Every tensor of a policy's weights is a finite float array of sane magnitude."""
    for name, x in tensors.items():
        a = np.asarray(x)
        if a.dtype.kind != "f":
            raise PolicyError(f"policy: {where}: tensor {name} is {a.dtype}, not floating point")
        _check_values(name, a, where, PolicyError, "policy: ")


def _check_values(name: str, a: np.ndarray, where: Path | str, err: type[Exception],
                  prefix: str) -> None:
    if a.size == 0:
        return
    a64 = a.astype(np.float64, copy=False)
    if not np.isfinite(a64).all():
        raise err(f"{prefix}{where}: tensor {name} holds non-finite values (NaN or inf)")
    peak = float(np.abs(a64).max())
    if peak > MAX_ABS_WEIGHT:
        raise err(f"{prefix}{where}: tensor {name} has |value| up to {peak:.3g}, beyond the sane "
                  f"bound {MAX_ABS_WEIGHT:g} (a corrupted or hand-edited file)")


# --------------------------------------------------------------------------- checkpoints


def _tensors(obj: object, path: str = "") -> Iterator[tuple[str, Any]]:
    """(dotted name, tensor) of every torch tensor nested in dicts / lists."""
    if hasattr(obj, "detach") and hasattr(obj, "shape"):
        yield path, obj
    elif isinstance(obj, Mapping):
        for k, v in obj.items():
            yield from _tensors(v, f"{path}.{k}" if path else str(k))
    elif isinstance(obj, list | tuple):
        for i, v in enumerate(obj):
            yield from _tensors(v, f"{path}.{i}")


def _actor_of(ck: Mapping[str, Any]) -> Mapping[str, Any] | None:
    a = ck.get("actor")
    if a is None and isinstance(ck.get("trainer"), Mapping):
        a = ck["trainer"].get("actor")
    return a if isinstance(a, Mapping) else None


def check_checkpoint(ck: Mapping[str, Any], path: Path) -> None:
    """Types, ranges and finite, sane values of a training checkpoint (PlatoonctlError)."""

    def bad(msg: str) -> PlatoonctlError:
        return PlatoonctlError(f"resume: {path}: {msg}")

    it = ck.get("iteration")
    if not _is_int(it) or it < 0:
        raise bad(f"iteration must be a non-negative integer, got {it!r}")
    for key in ("wall_s", "best_wall_s"):
        v = ck.get(key, 0.0)
        if not (_is_num(v) and math.isfinite(v) and v >= 0):
            raise bad(f"{key} must be a non-negative number of seconds, got {v!r}")
    br = ck.get("best_reward", -math.inf)
    if not _is_num(br) or math.isnan(br) or br == math.inf:
        raise bad(f"best_reward must be a number (or -inf before the first validation), "
                  f"got {br!r}")
    bi = ck.get("best_iteration", -1)
    if not _is_int(bi) or not -1 <= bi <= it:
        raise bad(f"best_iteration must be an integer in [-1, {it}], got {bi!r}")
    for key in ("actor", "critic", "opt", "trainer", "best_actor"):
        if key in ck and not isinstance(ck[key], Mapping):
            raise bad(f"{key} must be a state dict, got {_tname(ck[key])}")
    holder = ck.get("trainer") if isinstance(ck.get("trainer"), Mapping) else ck
    rng = holder.get("np_rng")
    if rng is not None:
        try:
            ok = isinstance(json.loads(rng), dict)
        except (TypeError, ValueError):
            ok = False
        if not ok:
            raise bad("np_rng is not a saved numpy generator state")
    actor = _actor_of(ck)
    if actor is None:
        raise bad("no actor network in the checkpoint")
    for name, t in _tensors(ck):
        if not t.dtype.is_floating_point:
            continue
        a = t.detach().cpu().numpy()
        net = name.split(".")[0] if not name.startswith("trainer.") else name.split(".")[1]
        if net in ("actor", "critic", "best_actor", "actor_t", "critic_t"):
            _check_values(name, a, path, PlatoonctlError, "resume: ")
        elif not np.isfinite(a.astype(np.float64, copy=False)).all():
            raise bad(f"tensor {name} holds non-finite values (NaN or inf)")


def actor_layout(actor: Mapping[str, Any]) -> tuple[int, list[int]]:
    """(inputs, hidden widths) of an actor MLP state dict (``net.<i>.weight`` tensors)."""
    ws = sorted(((k, v) for k, v in actor.items() if k.endswith("weight")
                 and getattr(v, "ndim", 0) == 2),
                key=lambda kv: [int(p) if p.isdigit() else p for p in kv[0].split(".")])
    if not ws:
        return 0, []
    return int(ws[0][1].shape[1]), [int(w.shape[0]) for _, w in ws[:-1]]


def saved_settings(d: Path, ck: Mapping[str, Any]) -> tuple[dict[str, Any], str]:
    """The settings of the checkpointed run in ``d``: its args.json, else the checkpoint's own
    copy (``args_json``) -> (settings, where they came from); a clear error if neither."""
    p = Path(d) / "args.json"
    if p.exists():
        try:
            saved = json.loads(p.read_text())
        except (OSError, UnicodeDecodeError, ValueError) as exc:
            raise PlatoonctlError(f"resume: {p}: unreadable settings ({exc})") from None
        if not isinstance(saved, dict):
            raise PlatoonctlError(f"resume: {p}: the settings must be a JSON object, got a "
                                  f"{_tname(saved)}")
        return saved, str(p)
    copy = ck.get("args_json")
    if isinstance(copy, str):
        try:
            saved = json.loads(copy)
        except ValueError:
            saved = None
        if isinstance(saved, dict):
            return saved, f"the copy in {Path(d) / 'checkpoint.pt'}"
    raise PlatoonctlError(f"resume: {p} is missing and the checkpoint holds no copy of its "
                          "settings (written by an older platoonctl); restore args.json to "
                          "resume, or start a new training without --resume")


def check_same_settings(saved: Mapping[str, Any], args: object, where: Path | str) -> None:
    """The settings ``args`` (a trainer's Args) equal the ``saved`` ones of the run being
    resumed, except the resumable ones (ValueError naming those that differ)."""
    import dataclasses

    from platoonctl.policy.format import RESUMABLE

    now = json.loads(json.dumps(dataclasses.asdict(args), default=str))  # type: ignore[arg-type]
    diff = [k for k, v in now.items() if k not in RESUMABLE and k in saved and saved[k] != v]
    if diff:
        raise ValueError(f"resume: settings differ from the checkpointed run: {', '.join(diff)} "
                         f"(see {where})")


def check_resume_settings(d: Path, ck: Mapping[str, Any], args: object) -> None:
    """The resumed run's settings (``args``, a trainer's Args) equal the checkpointed run's,
    except the resumable ones, and the checkpoint's actor has the shape they ask for."""

    from platoonctl.core.observation import obs_dim

    saved, where = saved_settings(d, ck)
    check_same_settings(saved, args, where)
    actor = _actor_of(ck)
    hidden = getattr(args, "hidden", None)
    if actor is not None and _is_int(hidden):
        n_in, widths = actor_layout(actor)
        want_in = obs_dim(int(getattr(args, "obs_version", 1)))
        if n_in != want_in or any(w != hidden for w in widths):
            raise ValueError(
                f"resume: {Path(d) / 'checkpoint.pt'}: its actor has {n_in} inputs and hidden "
                f"widths {widths}, these settings ask for {want_in} inputs and --hidden {hidden}")


# --------------------------------------------------------------------------- warnings


def training_range_warnings(meta: Mapping[str, Any], v_values: list[float],
                            name: str) -> list[str]:
    """Legal but suspicious: reference speeds outside the v_e range the policy was trained on
    (sidecar ``training_args``: core.speeds.ve_spec_of_training)."""
    spec = ve_spec_of_training(meta.get("training_args") or {})
    if spec is None:
        return []
    lo, hi = spec.bounds
    out = sorted({float(v) for v in v_values if v < lo - 1e-9 or v > hi + 1e-9})
    if not out:
        return []
    trained = f"{lo:g} m/s" if lo == hi else f"{lo:g}-{hi:g} m/s"
    return [f"v_e {', '.join(f'{v:g}' for v in out)} m/s is outside the v_e policy {name} was "
            f"trained on ({trained}): its decisions there are an extrapolation"]
