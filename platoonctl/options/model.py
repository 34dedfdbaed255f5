"""The ``--model paper|sumo|FILE`` option shared by analyze, train, evaluate and experiment."""

from __future__ import annotations

import argparse
from typing import TYPE_CHECKING

if TYPE_CHECKING:  # the profile module (numpy) is imported when a profile is resolved
    from platoonctl.core.profile import ModelProfile


def model_name(text: str) -> str:
    """The value of a ``--model`` option: a built-in profile name or a file, never empty (an
    empty value once meant 'paper' and was recorded as model '')."""
    if not text.strip():
        raise argparse.ArgumentTypeError("empty; give paper, sumo or a profile JSON file")
    return text


def add_model_option(p: argparse.ArgumentParser | argparse._ArgumentGroup) -> None:
    p.add_argument(
        "--model", default="paper", metavar="paper|sumo|FILE", type=model_name,
        help="traffic model of capacity and G_h: 'paper' (the paper's laws, SPEC §6), 'sumo' "
        "(SUMO's own IDM/ACC/CACC for the bundled vTypes, linearised by platoonctl calibrate) "
        "or a profile JSON written by 'platoonctl calibrate' (docs/model.md)")


def profile_from(args: argparse.Namespace) -> ModelProfile:
    """The profile of ``--model`` (ProfileError, a ValueError: one line, exit 2)."""
    from platoonctl.core.profile import resolve_profile

    return resolve_profile(getattr(args, "model", "paper") or "paper")


def metric_profile(args: argparse.Namespace) -> ModelProfile | None:
    """None for the paper's analytic model (the exact code path of before), else the profile."""
    prof = profile_from(args)
    return None if prof.analytic else prof
