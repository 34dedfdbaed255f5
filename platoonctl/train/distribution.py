"""The training (and benchmark) distribution of traffic contexts: per-sequence mix and v_e.  Pure.

A context is what a sequence is drawn under: the shares of CAV, CHV, AV, HV and the reference
speed v_e.  ``TrainDistribution.draw(rng, n)`` returns one (shares (n, 4), v_e (n,)) per sequence.

Mix kinds (``mix``):

* ``fixed``: the configured shares (``fixed`` = (P_CAV, P_CHV, P_AV, P_HV)) for every sequence;
* ``paper``: the paper's family P_CAV = P_CHV = p ~ U[p_range], P_AV = P_HV = 0.5 - p;
* ``dirichlet``: shares ~ Dirichlet(alpha, alpha, alpha, alpha) (alpha = 1: uniform on the simplex);
* ``general``: per sequence the paper's family with probability 1 - ``dirichlet_share``, else a
  Dirichlet mix (the generalist policy's training distribution);
* ``uniform``: the old ``random_penetration`` mode (P_CAV = P_CHV ~ U[0, 0.5]).

v_e: fixed (``v_e_range`` None: ``v_e``) or ~ U[v_e_range] snapped to a grid of
``v_e_step`` m/s (0 = continuous).  The grid lets the oracle (one v_e per call) label a batch in
a few calls.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from platoonctl.core.speeds import (
    V_E_TRAIN_RANGE_MS,
    V_E_TRAIN_STEP_MS,
    VeSpec,
)

MIX_KINDS = ("fixed", "paper", "dirichlet", "general", "uniform")


@dataclass(frozen=True)
class TrainDistribution:
    mix: str = "general"
    fixed: tuple[float, float, float, float] = (0.25, 0.25, 0.25, 0.25)
    p_range: tuple[float, float] = (0.05, 0.45)  # paper family P_CAV = P_CHV range
    dirichlet_alpha: float = 1.0
    dirichlet_share: float = 0.3  # general: share of sequences with a Dirichlet mix
    #: the v_e of the sequences: one speed, or U[lo, hi] on a grid (VeSpec checks it)
    ve: VeSpec = VeSpec(*V_E_TRAIN_RANGE_MS, V_E_TRAIN_STEP_MS)

    def __post_init__(self) -> None:
        if self.mix not in MIX_KINDS:
            raise ValueError(f"mix: must be one of {', '.join(MIX_KINDS)}, got {self.mix!r}")
        check_mix(self.fixed, "mix")
        lo, hi = (float(x) for x in self.p_range)
        if not (np.isfinite(lo) and np.isfinite(hi) and 0.0 <= lo <= hi <= 0.5):
            raise ValueError(f"p_range: need 0 <= lo <= hi <= 0.5, got {self.p_range!r}")
        if not (np.isfinite(self.dirichlet_alpha) and self.dirichlet_alpha > 0):
            raise ValueError(f"dirichlet_alpha: must be > 0, got {self.dirichlet_alpha!r}")
        if not 0.0 <= self.dirichlet_share <= 1.0:
            raise ValueError(f"dirichlet_share: must be in [0, 1], got {self.dirichlet_share!r}")
        if not isinstance(self.ve, VeSpec):
            raise ValueError(f"ve: need a VeSpec, got {self.ve!r}")

    def draw(self, rng: np.random.Generator, n: int) -> tuple[NDArray[np.float64], NDArray]:
        """(shares (n, 4), v_e (n,)) of n sequences."""
        return self.draw_mix(rng, n), self.draw_v(rng, n)

    def draw_mix(self, rng: np.random.Generator, n: int) -> NDArray[np.float64]:
        if self.mix == "fixed":
            return np.tile(np.asarray(self.fixed, dtype=np.float64), (n, 1))
        if self.mix == "uniform":
            return paper_family(rng.uniform(0.0, 0.5, size=n))
        fam = paper_family(rng.uniform(*self.p_range, size=n))
        if self.mix == "paper":
            return fam
        dir_ = rng.dirichlet(np.full(4, self.dirichlet_alpha), size=n)
        if self.mix == "dirichlet":
            return dir_
        pick = rng.random(n) < self.dirichlet_share
        return np.where(pick[:, None], dir_, fam)

    @property
    def ve_spec(self) -> VeSpec:
        return self.ve

    def draw_v(self, rng: np.random.Generator, n: int) -> NDArray[np.float64]:
        return self.ve.draw(rng, n)


def paper_family(p: NDArray[np.floating]) -> NDArray[np.float64]:
    p = np.asarray(p, dtype=np.float64)
    return np.stack([p, p, 0.5 - p, 0.5 - p], axis=-1)


def check_mix(shares: object, name: str = "mix") -> tuple[float, float, float, float]:
    """Four shares (CAV, CHV, AV, HV): finite, >= 0, summing to 1; ValueError naming the bad
    ones."""
    try:
        vals = [float(x) for x in shares]  # type: ignore[attr-defined]
    except (TypeError, ValueError):
        raise ValueError(f"{name}: need four numbers CAV,CHV,AV,HV, got {shares!r}") from None
    if len(vals) != 4:
        raise ValueError(f"{name}: need four shares CAV,CHV,AV,HV, got {len(vals)}")
    labels = ("CAV", "CHV", "AV", "HV")
    nan = [f"{k}={v}" for k, v in zip(labels, vals, strict=True) if not np.isfinite(v)]
    if nan:
        raise ValueError(f"{name}: shares must be finite numbers: {', '.join(nan)}")
    neg = [f"{k}={v:g}" for k, v in zip(labels, vals, strict=True) if v < 0]
    if neg:
        raise ValueError(f"{name}: shares must be >= 0: {', '.join(neg)}")
    total = sum(vals)
    if abs(total - 1.0) > 1e-6:
        raise ValueError(f"{name}: shares CAV,CHV,AV,HV = {','.join(f'{v:g}' for v in vals)} "
                         f"sum to {total:.6g}, not 1")
    return (vals[0], vals[1], vals[2], vals[3])


def parse_mix(text: str) -> tuple[float, float, float, float]:
    """``"0.4,0.2,0.2,0.2"`` -> shares (checked)."""
    parts = [x.strip() for x in text.split(",")]
    try:
        vals = [float(x) for x in parts]
    except ValueError:
        raise ValueError(f"mix: not four numbers CAV,CHV,AV,HV: {text!r}") from None
    return check_mix(vals)
