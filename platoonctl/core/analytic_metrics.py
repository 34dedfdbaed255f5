"""The analytic model's metrics of a platoon topology: capacity, G_h (string stability),
platoon statistics (SPEC §6) and the episode reward (SPEC §7) with its stability scale
(``stability_scale``: docs/spec.md, "Known departures").  The measures of a simulated
traffic state (TTCI, VT-Micro, speed SD) are in ``platoonctl.metrics``.

All functions work on a batch (E sequences) and return one value per sequence.  The pattern
shares P_j are shares of car-following *pairs* (N - 1 per sequence of N vehicles).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike, NDArray

from platoonctl.core.equilibrium import loose_spacings
from platoonctl.core.models import ModelParams, stability_terms
from platoonctl.core.speeds import V_E_DEFAULT_MS
from platoonctl.core.topology import Topology
from platoonctl.core.types import N_PATTERNS

if TYPE_CHECKING:
    from platoonctl.core.profile import ModelProfile


@dataclass(frozen=True)
class MetricConfig:
    """Reference speed and traffic model for capacity and G_h.

    ``profile`` None (or the analytic ``paper`` profile) is the paper's model computed from
    ``params``; any other profile (``platoonctl.core.profile``) gives each pattern's G_h term
    and equilibrium spacing from its table at v_e."""

    v_e: float = V_E_DEFAULT_MS  # reference (equilibrium) speed v_e [m/s]
    params: ModelParams = ModelParams()
    profile: ModelProfile | None = None

    def __post_init__(self) -> None:
        if not (np.isfinite(self.v_e) and 0 < self.v_e < self.params.idm.v0):
            raise ValueError(
                f"v_e (alias v_ref): must be in (0, v0={self.params.idm.v0}) m/s, got {self.v_e!r}"
            )
        if self.profile is not None and not self.profile.analytic:
            self.profile.check_speed(float(self.v_e))

    @property
    def calibrated(self) -> ModelProfile | None:
        """The profile whose tables are used (None: the paper's analytic model)."""
        p = self.profile
        return None if p is None or p.analytic else p

    def pair_spacing(self) -> NDArray[np.float64]:
        """Front-to-front equilibrium spacing of each pattern [m] (the capacity denominator's
        terms): v T_j + s0 + L in the paper's model, else the profile's."""
        prof = self.calibrated
        if prof is not None:
            return prof.spacings(self.v_e)
        p = self.params
        return self.v_e * p.headways() + p.s0 + p.length_m

    def loose_spacing(self, types: ArrayLike) -> NDArray[np.float64] | None:
        """The range check's spacings of a topology decided in one shot (PS1, PS2, none, the
        oracle): None in the paper's model (``build_topology``'s analytic ones at v_e), else the
        profile's road before any platoon forms, as SUMO measures it
        (``core.equilibrium.loose_spacings``)."""
        prof = self.calibrated
        return None if prof is None else loose_spacings(types, self.pair_spacing())

    def stability_scale(self, gh_base: ArrayLike) -> NDArray[np.float64]:
        """The reward's stability scale for baselines ``gh_base`` (``stability_scale``)."""
        return stability_scale(gh_base, self.terms(), calibrated=self.calibrated is not None)

    def terms(self) -> NDArray[np.float64]:
        """The G_h term of each pattern at v_e, shape (6,) (cached: the config is frozen)."""
        cached = self.__dict__.get("_terms")
        if cached is None:
            prof = self.calibrated
            cached = (stability_terms(self.v_e, self.params) if prof is None
                      else prof.terms(self.v_e))
            cached.flags.writeable = False
            object.__setattr__(self, "_terms", cached)
        return cached


def pattern_counts(pattern: NDArray[np.integer]) -> NDArray[np.int64]:
    """(E, N) patterns -> (E, 6) counts of following pairs per pattern (NO_PATTERN skipped)."""
    p = np.asarray(pattern)
    p = p[None, :] if p.ndim == 1 else p
    # six vectorised compare-and-count passes beat a masked bincount here
    counts = [np.count_nonzero(p == j, axis=1) for j in range(N_PATTERNS)]
    return np.stack(counts, axis=1).astype(np.int64).reshape(p.shape[0], N_PATTERNS)


def capacity_from_counts(counts: NDArray, cfg: MetricConfig) -> NDArray[np.float64]:
    """Lane capacity C = 3600 v / sum_j P_j (v T_j + s0 + L) [veh/h]."""
    counts = np.asarray(counts, dtype=np.float64)
    total = counts.sum(axis=-1)
    mean_spacing = (counts @ cfg.pair_spacing()) / np.maximum(total, 1.0)
    with np.errstate(divide="ignore"):  # no pairs (N < 2): NaN, not a warning
        return np.where(total > 0, 3600.0 * cfg.v_e / mean_spacing, np.nan)


def gh_from_counts(counts: NDArray, cfg: MetricConfig) -> NDArray[np.float64]:
    """Stability discriminant G_h = sum_j P_j term_j (> 0 string stable)."""
    counts = np.asarray(counts, dtype=np.float64)
    total = counts.sum(axis=-1)
    return np.where(total > 0, (counts @ cfg.terms()) / np.maximum(total, 1.0), np.nan)


@dataclass(frozen=True)
class PlatoonStats:
    n_platoons: NDArray[np.int64]  # platoons of size >= 2
    mean_size: NDArray[np.float64]  # 0 when there are none
    max_size: NDArray[np.int64]


def platoon_stats(topo: Topology) -> PlatoonStats:
    z = topo.z[None, :] if topo.z.ndim == 1 else topo.z
    size = topo.size[None, :] if topo.size.ndim == 1 else topo.size
    leaders = z == 1
    n = leaders.sum(axis=1)
    total = np.where(leaders, size, 0).sum(axis=1)
    mean = np.where(n > 0, total / np.maximum(n, 1), 0.0)
    return PlatoonStats(n.astype(np.int64), mean, size.max(axis=1, initial=0).astype(np.int64))


@dataclass(frozen=True)
class SequenceMetrics:
    capacity: NDArray[np.float64]  # [veh/h]
    gh: NDArray[np.float64]  # [-]
    n_platoons: NDArray[np.int64]
    mean_size: NDArray[np.float64]
    max_size: NDArray[np.int64]
    counts: NDArray[np.int64]  # (E, 6)

    def as_dict(self, i: int | None = None) -> dict[str, float]:
        keys = ("capacity", "gh", "n_platoons", "mean_size", "max_size")
        if i is None:
            return {k: float(np.mean(getattr(self, k))) for k in keys}
        return {k: float(getattr(self, k)[i]) for k in keys}


def sequence_metrics(topo: Topology, cfg: MetricConfig | None = None) -> SequenceMetrics:
    cfg = cfg or MetricConfig()
    counts = pattern_counts(topo.pattern)
    st = platoon_stats(topo)
    return SequenceMetrics(
        capacity_from_counts(counts, cfg),
        gh_from_counts(counts, cfg),
        st.n_platoons,
        st.mean_size,
        st.max_size,
        counts,
    )


def road_metrics(m: SequenceMetrics, lanes: int) -> SequenceMetrics:
    """A multi-lane road from the metrics of its lanes' sequences, ``lanes`` consecutive
    rows per road (rows e*lanes .. e*lanes+lanes-1 are road e's lanes).

    An approximation, stated as such (docs/core.md): capacity and G_h of the road are the
    *sums* over its lanes (the lanes are independent: no lane changes, no interaction between
    lanes); platoons are counted over all lanes, the mean size is the mean over the road's
    platoons, the max size the largest of any lane.  ``lanes`` = 1: ``m`` itself."""
    if lanes == 1:
        return m
    if lanes < 1 or len(m.capacity) % lanes:
        raise ValueError(f"lanes: {len(m.capacity)} sequences are not whole roads of "
                         f"{lanes} lanes")

    def per_road(x: NDArray) -> NDArray:
        return np.asarray(x).reshape(-1, lanes)

    npl = per_road(m.n_platoons)
    members = (per_road(m.mean_size) * npl).sum(axis=1)
    n = npl.sum(axis=1)
    return SequenceMetrics(per_road(m.capacity).sum(axis=1), per_road(m.gh).sum(axis=1),
                           n, np.where(n > 0, members / np.maximum(n, 1), 0.0),
                           per_road(m.max_size).max(axis=1),
                           m.counts.reshape(-1, lanes, m.counts.shape[-1]).sum(axis=1))


# --------------------------------------------------------------------------- reward


@dataclass(frozen=True)
class RewardConfig:
    """SPEC §7: r = w1 r_cap + w2 r_stab + w3 r_pen, baseline PS2 on the same sequence."""

    w_capacity: float = 0.5
    w_stability: float = 0.5
    w_penalty: float = 100.0
    penalty_threshold: float = 0.05  # capacity loss (fraction) beyond which r_pen = -1

    def __post_init__(self) -> None:
        for k in ("w_capacity", "w_stability", "w_penalty", "penalty_threshold"):
            v = getattr(self, k)
            if not (np.isfinite(v) and v >= 0):
                raise ValueError(f"{k}: must be finite and >= 0, got {v!r}")


#: the paper model's scale never falls below this share of its pattern scale (a guard where
#: the paper's |G_h(PS2)| vanishes; above it the paper's reward is unchanged bit for bit)
PAPER_SCALE_FLOOR = 0.1


def pattern_scale(terms: ArrayLike) -> NDArray[np.float64]:
    """Mean |G_h term| of the six patterns, ``terms`` (..., 6) -> (...): the size of one
    pattern's contribution to G_h at v_e, a property of the traffic model, not of a sequence."""
    return np.mean(np.abs(np.asarray(terms, dtype=np.float64)), axis=-1)


def stability_scale(gh_base: ArrayLike, terms: ArrayLike, *, calibrated: bool) -> NDArray[np.float64]:
    """The denominator of r_stab [same unit as G_h], one per sequence (broadcast with gh_base).

    * the paper's analytic model: |G_h(PS2)| of the sequence, the paper's own scale (bit for bit)
      wherever it is at least ``PAPER_SCALE_FLOOR`` x the pattern scale (every paper-family
      sequence at v_e 20-21.5 m/s), the floor where it nearly vanishes;
    * a calibrated profile (``sumo``, a user's): the pattern scale at v_e, the same for every
      sequence.  Under SUMO's laws the stable CACC/ACC patterns and the unstable IDM ones
      cancel: |G_h(PS2)| crosses zero near 21 m/s at mix-dependent speeds and the paper's ratio
      blows up (the objective of issue 26); the pattern scale stays 1.0-1.6 on 20-21.5 m/s, the
      size |G_h(PS2)| has where the paper's ratio works (0.9-1.5 at 20 m/s).

    ``terms`` is (6,) or one row per sequence (E, 6)."""
    g = np.abs(np.asarray(gh_base, dtype=np.float64))
    ps = pattern_scale(terms)
    if calibrated:
        return np.broadcast_to(ps, np.broadcast_shapes(g.shape, np.shape(ps))).copy()
    return np.maximum(g, PAPER_SCALE_FLOOR * ps)


@dataclass(frozen=True)
class RewardTerms:
    reward: NDArray[np.float64]
    r_capacity: NDArray[np.float64]  # [% of baseline capacity]
    r_stability: NDArray[np.float64]  # [% of the stability scale]
    r_penalty: NDArray[np.float64]  # 0 or -1


def reward_terms(
    capacity: NDArray, gh: NDArray, capacity_base: NDArray, gh_base: NDArray, cfg: RewardConfig,
    *, scale: ArrayLike,
) -> RewardTerms:
    """SPEC §7's reward; ``scale`` = ``stability_scale`` of the baseline (``MetricConfig
    .stability_scale(gh_base)``): r_stab = (G_h - G_h(PS2)) / scale x 100."""
    rel = (np.asarray(capacity) - capacity_base) / capacity_base
    r_cap = rel * 100.0
    r_stab = (np.asarray(gh) - gh_base) / np.asarray(scale) * 100.0
    r_pen = np.where(rel < -cfg.penalty_threshold, -1.0, 0.0)
    r = cfg.w_capacity * r_cap + cfg.w_stability * r_stab + cfg.w_penalty * r_pen
    return RewardTerms(r, r_cap, r_stab, r_pen)
