"""Random vehicle sequences: types drawn i.i.d. along the road with given penetrations (SPEC §2)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from platoonctl.core.types import N_TYPES


@dataclass(frozen=True)
class Penetration:
    """Shares of CAV, CHV, AV, HV; must be >= 0 and sum to 1."""

    cav: float = 0.25
    chv: float = 0.25
    av: float = 0.25
    hv: float = 0.25

    def __post_init__(self) -> None:
        for k in ("cav", "chv", "av", "hv"):
            v = getattr(self, k)
            if not (np.isfinite(v) and v >= 0):
                raise ValueError(f"p_{k}: penetration must be finite and >= 0, got {v!r}")
        total = self.cav + self.chv + self.av + self.hv
        if abs(total - 1.0) > 1e-9:
            raise ValueError(
                f"penetrations: p_cav + p_chv + p_av + p_hv must be 1, got {total:.6g}"
            )

    @classmethod
    def paper(cls, p_cav: float) -> Penetration:
        """The paper's family: P_CAV = P_CHV = p, P_AV = P_HV = 0.5 - p."""
        if not (0 <= p_cav <= 0.5):
            raise ValueError(f"p_cav: must be in [0, 0.5] for the paper's family, got {p_cav!r}")
        return cls(p_cav, p_cav, 0.5 - p_cav, 0.5 - p_cav)

    def as_array(self) -> NDArray[np.float64]:
        return np.array([self.cav, self.chv, self.av, self.hv])


def sample_types(
    rng: np.random.Generator, n_seq: int, n_veh: int, pen: Penetration | NDArray
) -> NDArray[np.int8]:
    """(n_seq, n_veh) i.i.d. type codes.  ``pen`` is a Penetration or an (n_seq, 4) array of
    per-sequence shares (rows summing to 1)."""
    if n_seq < 1 or n_veh < 1:
        raise ValueError(f"n: need at least one sequence of one vehicle, got {n_seq}x{n_veh}")
    p = pen.as_array() if isinstance(pen, Penetration) else np.asarray(pen, dtype=np.float64)
    if p.shape not in ((N_TYPES,), (n_seq, N_TYPES)):
        raise ValueError(f"pen: expected 4 shares or shape ({n_seq}, 4), got {p.shape}")
    if not (np.isfinite(p).all() and (p >= 0).all() and np.allclose(p.sum(axis=-1), 1.0)):
        raise ValueError("pen: penetrations must be >= 0 and sum to 1 in every row")
    if p.ndim == 1:
        return rng.choice(N_TYPES, size=(n_seq, n_veh), p=p).astype(np.int8)
    cdf = np.cumsum(p, axis=1)
    u = rng.random((n_seq, n_veh))
    return (u[:, :, None] > cdf[:, None, :-1]).sum(axis=2).astype(np.int8)
