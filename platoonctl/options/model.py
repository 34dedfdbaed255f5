"""The ``--model paper|sumo|FILE`` option shared by analyze, train, evaluate and experiment."""

from __future__ import annotations

import argparse

from platoonctl.core.profile import ModelProfile, resolve_profile


def add_model_option(p: argparse.ArgumentParser | argparse._ArgumentGroup) -> None:
    p.add_argument(
        "--model", default="paper", metavar="paper|sumo|FILE",
        help="traffic model of capacity and G_h: 'paper' (the paper's laws, SPEC §6), 'sumo' "
        "(SUMO's own IDM/ACC/CACC for the bundled vTypes, linearised by platoonctl calibrate) "
        "or a profile JSON written by 'platoonctl calibrate' (docs/model.md)")


def profile_from(args: argparse.Namespace) -> ModelProfile:
    """The profile of ``--model`` (ProfileError, a ValueError: one line, exit 2)."""
    return resolve_profile(getattr(args, "model", "paper") or "paper")


def metric_profile(args: argparse.Namespace) -> ModelProfile | None:
    """None for the paper's analytic model (the exact code path of before), else the profile."""
    prof = profile_from(args)
    return None if prof.analytic else prof
