"""Safety metrics of the paper (SPEC §8.3), per sample, vectorised over vehicles.

Vehicles are given in road order, index 0 = front.  TTCI_i = (v_i - v_{i-1}) / (x_{i-1} - x_i)
when v_i > v_{i-1} (closing in on the vehicle ahead), else 0; x is the front-bumper position, so
the denominator is the front-to-front distance, as in the paper's formula.  The front vehicle
has TTCI 0.  Unit 1/s.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray


def ttci(pos_front_m: ArrayLike, speed: ArrayLike) -> NDArray[np.float64]:
    """Inverse time to collision of every vehicle [1/s] (0 when not closing in)."""
    x = np.asarray(pos_front_m, dtype=np.float64)
    v = np.asarray(speed, dtype=np.float64)
    out = np.zeros(x.shape)
    if x.shape[-1] < 2:
        return out
    dv = v[..., 1:] - v[..., :-1]
    dx = x[..., :-1] - x[..., 1:]
    closing = dv > 0
    out[..., 1:] = np.where(closing, dv / np.where(dx > 1e-9, dx, 1e-9), 0.0)
    return out


def speed_sd(speed: ArrayLike) -> NDArray[np.float64] | float:
    """Standard deviation of speed over vehicles (population SD, last axis) [m/s]."""
    return np.std(np.asarray(speed, dtype=np.float64), axis=-1)
