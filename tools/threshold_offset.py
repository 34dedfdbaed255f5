"""A trained policy with its deployment thresholds shifted by a logit offset (same weights).

    python tools/threshold_offset.py POLICY OUT_STEM --offset -2 [--note TEXT]

Every threshold the policy deploys with moves by ``--offset`` logits: the global
``join_threshold`` (P -> sigmoid(logit(P) + offset)) and each logit of
``join_threshold_by_ve``.  A negative offset joins more (towards PS2: every eligible vehicle
joins as the offset goes to -inf), a positive one leaves more.  The weights are copied as they
are; the sidecar records ``threshold_offset`` (the offset and the source's identity), so a
result keyed by the policy's content never mixes the two.  Used to choose a policy's
thresholds on a SUMO selection stream (docs/training.md §7.4).
"""

from __future__ import annotations

import argparse
import math
import shutil
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from platoonctl import atomic  # noqa: E402
from platoonctl.policy.drl import load_policy, paths, read_sidecar  # noqa: E402
from platoonctl.policy.identity import policy_identity  # noqa: E402


def shifted(side: dict, offset: float) -> dict:
    """The sidecar with every deployment threshold moved by ``offset`` logits."""
    out = dict(side)
    t = float(side.get("join_threshold", 0.5))
    z = math.log(t / (1.0 - t)) + offset
    out["join_threshold"] = 1.0 / (1.0 + math.exp(-z))
    table = side.get("join_threshold_by_ve")
    if table:
        out["join_threshold_by_ve"] = {**table,
                                       "logit": [float(x) + offset for x in table["logit"]]}
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("policy", help="the source policy (.safetensors, .json or their stem)")
    ap.add_argument("out", help="the new policy's stem (OUT.safetensors + OUT.json)")
    ap.add_argument("--offset", type=float, required=True, help="logit offset [-]")
    ap.add_argument("--note", default="", help="why (recorded in the sidecar)")
    a = ap.parse_args(argv)
    if not math.isfinite(a.offset):
        print("threshold_offset: --offset must be finite", file=sys.stderr)
        return 2
    load_policy(a.policy)  # a bad source fails here, in one line
    src_w, src_j = paths(a.policy)
    dst_w, dst_j = paths(a.out)
    side = shifted(read_sidecar(src_j), a.offset)
    side["weights_file"] = dst_w.name
    side["threshold_offset"] = {"offset_logit": a.offset, "source": src_w.name,
                                "source_identity": policy_identity(src_w), "note": a.note}
    dst_w.parent.mkdir(parents=True, exist_ok=True)
    tmp = dst_w.with_name(dst_w.name + ".tmp")
    shutil.copyfile(src_w, tmp)
    tmp.replace(dst_w)
    atomic.write_json(dst_j, side, default=str)
    load_policy(a.out)  # what was written loads
    print(f"wrote {dst_w} + {dst_j.name} (thresholds {a.offset:+g} logits)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
