"""VT-Micro fuel and emission rates (Ahn et al. 2002; SPEC §8.4).

MOE = exp(sum_{i,j=0..3} K[i][j] v^i a^j) with v in km/h and a in km/h/s; K = L for a >= 0 and
M for a < 0.  Coefficients: platoonctl/data/vt_micro_coefficients.json.

Clamp (the polynomial extrapolates badly outside the measured envelope): speed is clipped to
[0, 120] km/h and acceleration to [-9, +3] m/s^2 (SPEED_CLAMP_KMH, ACCEL_CLAMP_MPS2) before
evaluation.  Vectorised: all pollutants and both regimes in one matrix product.
"""

from __future__ import annotations

import json
from functools import lru_cache
from importlib import resources

import numpy as np
from numpy.typing import ArrayLike, NDArray

SPEED_CLAMP_KMH = (0.0, 120.0)
ACCEL_CLAMP_MPS2 = (-9.0, 3.0)
#: output name -> (json key, scale from the json unit to the output unit)
OUTPUTS = {"fuel_mL_s": ("fuel", 1000.0), "co2_mg_s": ("CO2", 1.0), "nox_mg_s": ("NOx", 1.0)}


@lru_cache(maxsize=1)
def _coefficients() -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """(K (4, 2*P*4) stacked [L, M] per output, log scale (P,))."""
    raw = json.loads(
        resources.files("platoonctl.data").joinpath("vt_micro_coefficients.json").read_text()
    )
    blocks = []
    for key, _scale in OUTPUTS.values():
        for regime in ("L", "M"):
            blocks.append(np.asarray(raw[key][regime], dtype=np.float64))  # [i speed][j accel]
    K = np.concatenate(blocks, axis=1)  # (4 speed powers, n_blocks * 4 accel powers)
    log_scale = np.log([s for _k, s in OUTPUTS.values()])
    return K, log_scale, np.array([0.0])


def vtmicro_rates(speed_mps: ArrayLike, accel_mps2: ArrayLike) -> dict[str, NDArray[np.float64]]:
    """Per-vehicle rates: fuel [mL/s], CO2 [mg/s], NOx [mg/s], same shape as the inputs."""
    v = np.asarray(speed_mps, dtype=np.float64)
    a = np.asarray(accel_mps2, dtype=np.float64)
    shape = np.broadcast(v, a).shape
    v = np.clip(np.broadcast_to(v, shape).ravel() * 3.6, *SPEED_CLAMP_KMH)
    a_mps2 = np.clip(np.broadcast_to(a, shape).ravel(), *ACCEL_CLAMP_MPS2)
    a = a_mps2 * 3.6
    K, log_scale, _ = _coefficients()
    n = v.size
    V = np.stack([np.ones(n), v, v * v, v * v * v], axis=1)  # (n, 4)
    A = np.stack([np.ones(n), a, a * a, a * a * a], axis=1)  # (n, 4)
    nb = K.shape[1] // 4
    poly = ((V @ K).reshape(n, nb, 4) * A[:, None, :]).sum(axis=2)  # (n, outputs*2)
    poly = poly.reshape(n, len(OUTPUTS), 2)
    pick = np.where(a_mps2 >= 0, 0, 1)
    sel = np.take_along_axis(poly, pick[:, None, None].repeat(len(OUTPUTS), 1), axis=2)[..., 0]
    rates = np.exp(sel + log_scale[None, :])
    return {name: rates[:, k].reshape(shape) for k, name in enumerate(OUTPUTS)}
