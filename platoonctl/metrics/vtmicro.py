"""VT-Micro fuel and emission rates (Ahn et al. 2002; SPEC §8.4).

MOE = exp(sum_{i,j=0..3} K[i][j] v^i a^j) with v in km/h and a in km/h/s; K = L for a >= 0 and
M for a < 0.  Coefficients: platoonctl/data/vt_micro_coefficients.json.

Clamp (the polynomial extrapolates badly outside the measured envelope): speed is clipped to
[0, 120] km/h and acceleration to [-2, +2] m/s^2 (SPEED_CLAMP_KMH, ACCEL_CLAMP_MPS2) before
evaluation.  Vectorised elementwise (Horner), each element evaluated in its own regime only.
"""

from __future__ import annotations

import json
from functools import lru_cache
from importlib import resources

import numpy as np
from numpy.typing import ArrayLike, NDArray

SPEED_CLAMP_KMH = (0.0, 120.0)
ACCEL_CLAMP_MPS2 = (-2.0, 2.0)
#: output name -> (json key, scale from the json unit to the output unit)
OUTPUTS = {"fuel_mL_s": ("fuel", 1000.0), "co2_mg_s": ("CO2", 1.0), "nox_mg_s": ("NOx", 1.0)}


@lru_cache(maxsize=1)
def _coefficients() -> tuple[tuple[NDArray[np.float64], NDArray[np.float64]], ...]:
    """Per output (OUTPUTS order): (L, M), each K[i speed power][j accel power] (4, 4), with
    the unit scale folded into K[0][0] (a constant factor on the rate)."""
    raw = json.loads(
        resources.files("platoonctl.data").joinpath("vt_micro_coefficients.json").read_text()
    )
    out = []
    for key, scale in OUTPUTS.values():
        pair = []
        for regime in ("L", "M"):
            K = np.asarray(raw[key][regime], dtype=np.float64).copy()
            K[0, 0] += np.log(scale)
            pair.append(K)
        out.append((pair[0], pair[1]))
    return tuple(out)


def _log_rate(K: NDArray[np.float64], v: NDArray[np.float64], a: NDArray[np.float64]
              ) -> NDArray[np.float64]:
    """sum_ij K[i][j] v^i a^j by Horner in a of Horner-in-v coefficients (elementwise: no
    BLAS, whose threading makes tall-skinny matrix products slow on a busy machine)."""
    acc = None
    for j in (3, 2, 1, 0):
        c = K[3, j] * v
        c += K[2, j]
        c *= v
        c += K[1, j]
        c *= v
        c += K[0, j]
        if acc is None:
            acc = c
        else:
            acc *= a
            acc += c
    return acc


_BLOCK = 16384  # elements per pass: keeps the Horner temporaries in cache


def vtmicro_matrix(speed_mps: NDArray[np.float64], accel_mps2: NDArray[np.float64]
                   ) -> NDArray[np.float64]:
    """(n,) speeds [m/s] and accelerations [m/s^2] -> (n, 3) rates in OUTPUTS order."""
    v = np.asarray(speed_mps, dtype=np.float64).ravel()
    a = np.asarray(accel_mps2, dtype=np.float64).ravel()
    if v.size <= _BLOCK:
        return _matrix(v, a)
    return np.concatenate([_matrix(v[s:s + _BLOCK], a[s:s + _BLOCK])
                           for s in range(0, v.size, _BLOCK)])


def _matrix(speed_mps: NDArray[np.float64], accel_mps2: NDArray[np.float64]
            ) -> NDArray[np.float64]:
    a_mps2 = np.clip(accel_mps2, *ACCEL_CLAMP_MPS2)
    v = np.clip(speed_mps, SPEED_CLAMP_KMH[0] / 3.6, SPEED_CLAMP_KMH[1] / 3.6) * 3.6
    a = a_mps2 * 3.6
    pos = a_mps2 >= 0  # L regime; M for decelerations
    out = np.empty((v.size, len(OUTPUTS)))
    n_pos = int(np.count_nonzero(pos))
    for k, (L, M) in enumerate(_coefficients()):
        # both regimes on the whole block and a select: cheaper than boolean gathers
        if n_pos == v.size:
            out[:, k] = _log_rate(L, v, a)
        elif n_pos == 0:
            out[:, k] = _log_rate(M, v, a)
        else:
            out[:, k] = np.where(pos, _log_rate(L, v, a), _log_rate(M, v, a))
    return np.exp(out, out=out)


def vtmicro_rates(speed_mps: ArrayLike, accel_mps2: ArrayLike) -> dict[str, NDArray[np.float64]]:
    """Per-vehicle rates: fuel [mL/s], CO2 [mg/s], NOx [mg/s], same shape as the inputs."""
    v, a = np.broadcast_arrays(np.asarray(speed_mps, dtype=np.float64),
                               np.asarray(accel_mps2, dtype=np.float64))
    rates = vtmicro_matrix(v, a)
    return {name: rates[:, k].reshape(v.shape) for k, name in enumerate(OUTPUTS)}
