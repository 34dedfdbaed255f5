"""What a trained policy was trained on, read from its sidecar (policy/drl.py's JSON): the leaf
the Policy contract (policy/base.py) and the DRL loader (policy/drl.py) both import."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from platoonctl.core.speeds import VeSpec, ve_spec_of_training


@dataclass(frozen=True)
class TrainedOn:
    """What a trained policy was trained on, as its sidecar records it."""

    model_profile: str  # name of the model profile ("paper" for files from before profiles)
    model_profile_hash: str | None
    dynamics: str  # the dynamics that profile describes: "paper" or "sumo"
    #: the v_e it was trained on: one speed or a range on a grid (training_args), if recorded
    v_e: VeSpec | None
    mix: str | None  # training_args.mix ("general" for the generalists), if recorded
    rounds: int | None  # decision rounds K of its episodes, if recorded

    @classmethod
    def from_sidecar(cls, side: dict[str, Any]) -> TrainedOn:
        prof = side.get("model_profile") or {"name": "paper", "analytic": True}
        ta = side.get("training_args")
        ta = ta if isinstance(ta, dict) else {}
        mix = ta.get("mix")
        return cls(model_profile=str(prof.get("name", "paper")),
                   model_profile_hash=prof.get("hash"),
                   dynamics=profile_dynamics(side.get("model_profile")),
                   v_e=_ve_spec(side), mix=None if mix is None else str(mix),
                   rounds=_rounds(side))


def _ve_spec(side: dict[str, Any]) -> VeSpec | None:
    """The first section (training_args, training, then the top level) that records a v_e."""
    for d in (side.get("training_args"), side.get("training"), side):
        if isinstance(d, dict) and (spec := ve_spec_of_training(d)) is not None:
            return spec
    return None


def _rounds(side: dict[str, Any]) -> int | None:
    for d in (side.get("training_args", {}), side, side.get("env", {})):
        if isinstance(d, dict) and isinstance(d.get("rounds"), int) and d["rounds"] >= 1:
            return int(d["rounds"])
    return None


def profile_dynamics(profile: object) -> str:
    """The dynamics a model profile (a ModelProfile or a sidecar's ``model_profile`` record)
    describes: the analytic paper model -> "paper", a profile calibrated from SUMO -> "sumo".
    A policy trained before profiles existed (no record) was trained on the paper's model."""
    if profile is None:
        return "paper"
    analytic = (profile.get("analytic", True) if isinstance(profile, dict)
                else getattr(profile, "analytic", True))
    return "paper" if analytic else "sumo"
