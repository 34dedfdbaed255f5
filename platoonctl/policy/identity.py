"""A trained policy's identity: one hash of its whole content, however the policy is named.

``policy_identity(spec)`` is the only place that decides when two policies are "the same" for a
cache or a run identity (experiments' cache keys and SUMO run directories, the report's tables,
``evaluate``'s records).  It covers

* the weights file's bytes (``<stem>.safetensors``), and
* the whole JSON sidecar (``<stem>.json``), canonicalised (parsed, then dumped with sorted keys
  and no whitespace), so the deployment thresholds, the observation version, the training
  settings and anything a later sidecar records (e.g. a ``model_profile`` with its hash) are
  part of it without this function knowing about them.

Only the keys that ``evaluate --record`` writes *about* the policy (``RECORD_KEYS``: evaluation
figures, never read when acting) are left out: recording an evaluation does not make the policy
another one, and a record that names the identity of the policy it evaluated stays true.

The same policy given as a shipped name (``drl``), as ``X.safetensors``, as ``X.json`` or as the
stem ``X`` has the same identity; changing only a threshold in the sidecar, or only the weights,
gives another.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path
from typing import Any

from platoonctl.errors import PolicyError

#: version of the identity recipe (part of the hash: a new recipe never matches an old one)
IDENTITY_VERSION = 1
#: sidecar keys written by ``evaluate --record``: results about the policy, not the policy
RECORD_KEYS = frozenset({"evaluation", "evaluation_sweep"})


def canonical_sidecar(side: dict[str, Any]) -> bytes:
    """The sidecar's content as canonical JSON (sorted keys, no whitespace, RECORD_KEYS out)."""
    body = {k: v for k, v in side.items() if k not in RECORD_KEYS}
    return json.dumps(body, sort_keys=True, separators=(",", ":"), ensure_ascii=True,
                      allow_nan=True).encode()


def policy_identity(spec: str | Path) -> str:
    """SHA-256 (hex) of a trained policy's whole content: its weights and its sidecar.

    ``spec``: a shipped name (``drl``, ``drl-v1``, ...), ``X.safetensors``, ``X.json`` or ``X``.
    PolicyError (one line) if either file is missing or the sidecar is not a JSON object."""
    from platoonctl.policy.drl import paths, read_sidecar
    from platoonctl.policy.shipped import SHIPPED_NAMES, shipped_policy_path

    wpath, jpath = paths(shipped_policy_path(str(spec)) if str(spec) in SHIPPED_NAMES
                         else Path(spec))
    side = read_sidecar(jpath)
    if not isinstance(side, dict):
        raise PolicyError(f"policy: {jpath}: the sidecar is a JSON {type(side).__name__}, "
                          "not an object")
    h = hashlib.sha256()
    h.update(f"platoonctl-policy-identity-v{IDENTITY_VERSION}\n".encode())
    h.update(hashlib.sha256(canonical_sidecar(side)).digest())
    try:
        with open(wpath, "rb") as f:
            w = hashlib.sha256()
            for chunk in iter(lambda: f.read(1 << 20), b""):
                w.update(chunk)
    except FileNotFoundError:
        raise PolicyError(f"policy: {wpath}: weights file not found") from None
    except OSError as exc:
        raise PolicyError(f"policy: {wpath}: cannot read ({exc.strerror})") from None
    h.update(w.digest())
    return h.hexdigest()
