"""Counterfactual credit from the analytic model: each agent's exact marginal effect.  Pure numpy.

Why (docs/oracle.md, "Method").  Only C followers have decision-dependent patterns, and a C
vehicle's pattern depends only on whether *it* joined (PA/PH, else CA/CH behind a C vehicle, A/H
behind an H vehicle); whether it *can* join does not depend on anybody else (without l_max).  So
flipping agent i's decision, the others fixed, changes the pair-spacing sum D by exactly
``dD_i = v_e (T_out - T_in)`` and the stability sum S by ``dS_i = term_out - term_in``, and the
episode reward of the flipped joint action is a closed form of (D +- dD_i, S +- dS_i).  That gives
every agent its own counterfactual (COMA-style) advantage

    A_i = r(a) - sum_a' pi(a' | o_i) r(a_-i, a')  =  (1 - pi(a_i | o_i)) (r(a) - r(a_-i, 1 - a_i))

from one topology per round, instead of one shared reward for ~500 agents (the centralized
critic is the exact model).  With l_max (greedy splits couple the decisions) or faults the flip
is first order (the split and the integrity rule are not re-run): documented as approximate.

The constraint.  The training objective replaces the reward's -100 cliff at 5 % capacity loss by
a hinge with a margin, ``-hinge_weight * max(0, loss% - 100 (threshold - margin))``: a step
gives no marginal signal to a single agent unless it alone crosses the cliff, a hinge gives every
leaving agent of an over-budget sequence a proportional push back, and the margin keeps the
deployed policy below the cliff on unseen sequences (the per-sequence capacity loss of a local
policy varies by a few tenths of a percent with the draw).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import NDArray

from platoonctl.core.analytic_metrics import RewardConfig, pattern_counts, stability_scale
from platoonctl.core.equilibrium import loose_spacings
from platoonctl.core.models import ModelParams
from platoonctl.core.profile import ModelProfile, is_paper
from platoonctl.core.topology import Topology, TopologyConfig, build_topology
from platoonctl.core.types import IS_CONNECTED, PATTERN_TABLE
from platoonctl.train.env import spacing_rows, terms_rows


@dataclass(frozen=True)
class Objective:
    """The training objective: SPEC §7's terms with the cliff as a hinge below a margin."""

    reward: RewardConfig = RewardConfig()
    margin: float = 0.005  # capacity-loss margin below the penalty threshold (fraction)
    hinge_weight: float = 20.0  # points per %-point of capacity loss beyond threshold - margin

    def __post_init__(self) -> None:
        if not 0.0 <= self.margin < self.reward.penalty_threshold:
            raise ValueError(f"margin: must be in [0, penalty_threshold), got {self.margin!r}")
        if not (np.isfinite(self.hinge_weight) and self.hinge_weight >= 0):
            raise ValueError(f"hinge_weight: must be >= 0, got {self.hinge_weight!r}")

    def value(self, cap: NDArray, gh: NDArray, cap_base: NDArray, gh_base: NDArray,
              scale: NDArray) -> NDArray:
        """``scale``: the reward's stability scale of each row (``stability_scale``)."""
        rc = self.reward
        r_cap = (cap - cap_base) / cap_base * 100.0
        r_stab = (gh - gh_base) / scale * 100.0
        over = np.maximum(0.0, -r_cap - 100.0 * (rc.penalty_threshold - self.margin))
        return rc.w_capacity * r_cap + rc.w_stability * r_stab - self.hinge_weight * over


@dataclass(frozen=True)
class FlipModel:
    """Per vehicle (E, N): can it join at all (CTV, structure, range), and how much D and S grow
    when it stays out instead of joining; per row: v_e, pairs, the G_h terms and pair spacings."""

    eligible: NDArray[np.bool_]
    dD: NDArray[np.float64]
    dS: NDArray[np.float64]
    v: NDArray[np.float64]
    spacing: NDArray[np.float64]  # (E, 6)
    terms: NDArray[np.float64]  # (E, 6)
    calibrated: bool = False  # a calibrated profile (its stability scale: ``stability_scale``)


def flip_model(types: NDArray[np.int8], v: NDArray[np.float64], topo_cfg: TopologyConfig,
               params: ModelParams, spacing_m: NDArray | None = None,
               profile: ModelProfile | None = None) -> FlipModel:
    """``spacing_m``: the range check's spacings (the env's at reset); None = the analytic ones
    at v[0] in the paper's model, the road before any platoon forms under a calibrated profile
    (``core.equilibrium``: whether a vehicle can join is then the same in every round)."""
    t = np.asarray(types, dtype=np.int8)
    v = np.asarray(v, dtype=np.float64)
    terms = terms_rows(v, params, profile)
    spacing = spacing_rows(v, params, profile)
    if spacing_m is None and not is_paper(profile):
        spacing_m = loose_spacings(t, spacing)
    free = build_topology(t, None, replace(topo_cfg, l_max=None), spacing_m=spacing_m,
                          v_e=float(v[0]), headways_s=params.headways())
    prev_c = np.zeros(t.shape, dtype=np.int8)
    prev_c[:, 1:] = IS_CONNECTED[t[:, :-1]]
    out_p = PATTERN_TABLE[t, 0, prev_c]
    in_p = PATTERN_TABLE[t, 1, prev_c]
    rows = np.arange(len(t))[:, None]
    elig = free.joined & IS_CONNECTED[t]
    if is_paper(profile):  # the paper's spacing differs between patterns by v (T_out - T_in)
        hw = params.headways()
        dD = np.where(elig, v[:, None] * (hw[out_p] - hw[in_p]), 0.0)
    else:
        dD = np.where(elig, spacing[rows, out_p] - spacing[rows, in_p], 0.0)
    dS = np.where(elig, terms[rows, out_p] - terms[rows, in_p], 0.0)
    return FlipModel(elig, dD, dS, v, spacing, terms, calibrated=not is_paper(profile))


def flip_values(fm: FlipModel, topo: Topology, cap_base: NDArray, gh_base: NDArray,
                obj: Objective) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """(objective of the topology (E,), objective if each vehicle alone flips its decision
    (E, N); equal to the first where a vehicle's decision cannot matter)."""
    counts = pattern_counts(topo.pattern).astype(np.float64)
    pairs = np.maximum(counts.sum(axis=1), 1.0)
    D = (counts * fm.spacing).sum(axis=1)
    S = (counts * fm.terms).sum(axis=1)
    v = fm.v
    cap_b, gh_b = np.asarray(cap_base)[:, None], np.asarray(gh_base)[:, None]
    scale = stability_scale(gh_base, fm.terms, calibrated=fm.calibrated)
    now = obj.value(3600.0 * v * pairs / D, S / pairs, cap_base, gh_base, scale)
    sign = np.where(topo.joined, 1.0, -1.0)  # joined -> stays out: D, S grow
    D2 = D[:, None] + sign * fm.dD
    S2 = S[:, None] + sign * fm.dS
    flip = obj.value(3600.0 * v[:, None] * pairs[:, None] / D2, S2 / pairs[:, None], cap_b, gh_b,
                     scale[:, None])
    return now, np.where(fm.eligible, flip, now[:, None])
