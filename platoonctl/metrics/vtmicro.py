"""VT-Micro fuel and emission rates (SPEC §8.4), vectorised over vehicles (numpy only).

MOE = exp( sum_{i,j=0..3} K_ij s^i a^j ), K = L when a >= 0, K = M when a < 0, with s in km/h and
a in km/h/s (the SI inputs are multiplied by 3.6).  Coefficients: Ahn, Rakha, Trani, Van Aerde
(2002), composite light-duty vehicle, shipped in ``platoonctl/data/vt_micro_coefficients.json``
(its ``provenance`` and ``validity`` fields say how far each table was checked).

The polynomial was fitted inside the ORNL test envelope (0-120 km/h, -1.5 to 3.7 m/s^2, the
maximum acceleration falling with speed) and explodes outside it: at 20 m/s it gives 0.71 mL/s
at -1.5 m/s^2 but 4.8 mL/s at -3 and 10^4 mL/s at -5, so SUMO's emergency braking (-9 m/s^2)
must not reach it.  Inputs are therefore clamped to :class:`Envelope` (documented in
docs/metrics.md); :func:`clamp_to_envelope` returns the mask of clamped samples so callers can
report how often it happened.

Speed: the exponents of every pollutant and both regimes come from one small matrix product of
the (2 * n_pollutants, 16) coefficients with the 16 monomials s^i a^j of each vehicle, then the
regime is picked per vehicle.  tools/bench_metrics.py times it against a naive Python loop, a
numpy double sum and a Horner form (which was 3-7x slower in numpy, see ``_horner_exponents``).
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from functools import lru_cache
from importlib import resources
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike, NDArray

KMH_PER_MPS = 3.6

#: output key -> (table name in the JSON, factor from the JSON's unit to the key's unit)
OUTPUTS: dict[str, tuple[str, float]] = {
    "fuel_mL_s": ("fuel", 1000.0),  # L/s -> mL/s
    "co2_mg_s": ("CO2", 1.0),
    "nox_mg_s": ("NOx", 1.0),
    "hc_mg_s": ("HC", 1.0),
    "co_mg_s": ("CO", 1.0),
}


@dataclass(frozen=True)
class Envelope:
    """Input clamp [SI].  Acceleration upper bound a_max(v) = accel_max_0 - accel_max_slope * v.

    Defaults: speed 0-120 km/h; deceleration down to -1.5 m/s^2 (the ORNL fitting range; below it
    the M table's rate grows again without bound); acceleration up to 3.7 m/s^2 at standstill
    falling linearly to 0.5 m/s^2 at 120 km/h (the fitted data's feasible envelope; the table
    overestimates about 2x at 72 km/h and +2 m/s^2).
    """

    speed_max_mps: float = 120.0 / KMH_PER_MPS
    accel_min_mps2: float = -1.5
    accel_max_0_mps2: float = 3.7
    accel_max_slope_per_s: float = (3.7 - 0.5) / (120.0 / KMH_PER_MPS)

    def __post_init__(self) -> None:
        if not (np.isfinite(self.speed_max_mps) and self.speed_max_mps > 0):
            raise ValueError(f"speed_max_mps: must be > 0, got {self.speed_max_mps!r}")
        if not (np.isfinite(self.accel_min_mps2) and self.accel_min_mps2 < 0):
            raise ValueError(f"accel_min_mps2: must be < 0, got {self.accel_min_mps2!r}")
        if not (np.isfinite(self.accel_max_0_mps2) and self.accel_max_0_mps2 > 0):
            raise ValueError(f"accel_max_0_mps2: must be > 0, got {self.accel_max_0_mps2!r}")
        if not (np.isfinite(self.accel_max_slope_per_s) and self.accel_max_slope_per_s >= 0):
            raise ValueError(
                f"accel_max_slope_per_s: must be >= 0, got {self.accel_max_slope_per_s!r}"
            )
        if self.accel_max(self.speed_max_mps) < 0:
            raise ValueError("accel_max_slope_per_s: a_max must stay >= 0 up to speed_max_mps")

    def accel_max(self, speed_mps: ArrayLike) -> NDArray[np.float64]:
        return self.accel_max_0_mps2 - self.accel_max_slope_per_s * np.asarray(speed_mps)


@dataclass(frozen=True)
class VTMicroModel:
    """Coefficient tensor and envelope.  ``coef[2*p + r, i, j]``: pollutant p (``keys`` order),
    regime r (0 = L for a >= 0, 1 = M for a < 0), speed power i, acceleration power j."""

    keys: tuple[str, ...]
    coef: NDArray[np.float64] = field(repr=False)
    scale: NDArray[np.float64] = field(repr=False)  # per pollutant, JSON unit -> key unit
    envelope: Envelope = Envelope()
    coef16: NDArray[np.float64] = field(init=False, repr=False)  # coef as (2P, 16), row-major i, j

    def __post_init__(self) -> None:
        if self.coef.shape != (2 * len(self.keys), 4, 4):
            raise ValueError(
                f"coef: expected shape {(2 * len(self.keys), 4, 4)}, got {self.coef.shape}"
            )
        c16 = np.ascontiguousarray(self.coef.reshape(-1, 16))
        c16.setflags(write=False)
        object.__setattr__(self, "coef16", c16)


def _parse_coefficients(doc: dict, envelope: Envelope) -> VTMicroModel:
    keys, tables, scales = [], [], []
    for key, (name, factor) in OUTPUTS.items():
        if name not in doc:
            raise ValueError(f"vt_micro coefficients: table {name!r} missing")
        for regime in ("L", "M"):
            k = np.asarray(doc[name][regime], dtype=np.float64)
            if k.shape != (4, 4) or not np.all(np.isfinite(k)):
                raise ValueError(
                    f"vt_micro coefficients: {name}.{regime} must be a finite 4x4 table"
                )
            tables.append(k)
        keys.append(key)
        scales.append(factor)
    coef = np.stack(tables)
    coef.setflags(write=False)
    scale = np.asarray(scales)
    scale.setflags(write=False)
    return VTMicroModel(tuple(keys), coef, scale, envelope)


def load_vtmicro(path: str | Path | None = None, envelope: Envelope | None = None) -> VTMicroModel:
    """Load the coefficients (default: the packaged JSON)."""
    if path is None:
        text = resources.files("platoonctl.data").joinpath("vt_micro_coefficients.json").read_text()
    else:
        text = Path(path).read_text()
    return _parse_coefficients(json.loads(text), envelope or Envelope())


@lru_cache(maxsize=1)
def default_model() -> VTMicroModel:
    """The packaged coefficients with the default envelope (parsed once per process)."""
    return load_vtmicro()


def clamp_to_envelope(
    speed_mps: ArrayLike, accel_mps2: ArrayLike, envelope: Envelope | None = None
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.bool_]]:
    """Clamp (v, a) into the envelope: returns (v, a, clamped) with clamped True where changed.

    NaN inputs stay NaN (and give NaN rates) rather than being silently clamped.
    """
    env = envelope or Envelope()
    v = np.asarray(speed_mps, dtype=np.float64)
    a = np.asarray(accel_mps2, dtype=np.float64)
    vc, ac = _clamp(v, a, env)
    clamped = (vc != v) | (ac != a)
    clamped &= ~(np.isnan(v) | np.isnan(a))
    return vc, ac, clamped


def _clamp(v: NDArray, a: NDArray, env: Envelope) -> tuple[NDArray, NDArray]:
    """The clamp of :func:`clamp_to_envelope` without the mask (the hot path discards it)."""
    vc = np.clip(v, 0.0, env.speed_max_mps)
    return vc, np.clip(a, env.accel_min_mps2, env.accel_max(vc))


def _horner_exponents(s: NDArray, a: NDArray, coef: NDArray) -> NDArray[np.float64]:
    """Horner evaluation of sum_ij K_ij s^i a^j for every table: (T, 4, 4) x (N,) -> (T, N).

    Kept as the documented alternative (tools/bench_metrics.py times it): fewer flops than the
    monomial product below but ~3x (N = 100) to ~7x (N = 1000) slower in numpy because every
    step is a separate (T, 4, N) temporary.
    """
    k = coef[:, :, :, None]  # (T, 4, 4, 1) broadcast against a (N,)
    c = ((k[:, :, 3] * a + k[:, :, 2]) * a + k[:, :, 1]) * a + k[:, :, 0]  # (T, 4, N)
    return ((c[:, 3] * s + c[:, 2]) * s + c[:, 1]) * s + c[:, 0]


def _monomials(s: NDArray, a: NDArray) -> NDArray[np.float64]:
    """(N,) x (N,) -> (16, N) rows s^i a^j in row-major (i, j) order, matching coef.reshape(-1, 16)."""
    n = s.shape[0]
    sp = np.empty((4, n))
    ap = np.empty((4, n))
    sp[0] = 1.0
    sp[1] = s
    np.multiply(s, s, out=sp[2])
    np.multiply(sp[2], s, out=sp[3])
    ap[0] = 1.0
    ap[1] = a
    np.multiply(a, a, out=ap[2])
    np.multiply(ap[2], a, out=ap[3])
    return (sp[:, None, :] * ap[None, :, :]).reshape(16, n)


#: vehicles per block: keeps the (16, B) monomials and (2P, B) exponents in cache; measured
#: 4x faster than one pass over 200 000 elements (tools/bench_metrics.py --n 200000)
BLOCK = 2048


def _rates_block(v_mps: NDArray, a_mps2: NDArray, model: VTMicroModel, out: NDArray) -> None:
    ak = a_mps2 * KMH_PER_MPS
    e = model.coef16 @ _monomials(v_mps * KMH_PER_MPS, ak)  # (2P, B): rows alternate L, M
    e = np.where(ak >= 0, e[0::2], e[1::2])
    np.exp(e, out=e)
    np.multiply(e, model.scale[:, None], out=out)


def rates_matrix(
    v_mps: NDArray[np.float64], a_mps2: NDArray[np.float64], model: VTMicroModel
) -> NDArray[np.float64]:
    """Hot path: 1-D (N,) inputs ALREADY clamped -> (n_pollutants, N) rates in ``model.keys`` order.

    All 2 * P exponents (every pollutant, both regimes) come from one (2P, 16) @ (16, N) product;
    the regime is then picked per vehicle.  This is the fastest numpy form measured (see
    tools/bench_metrics.py); long inputs are processed in blocks of BLOCK vehicles.
    """
    n = v_mps.shape[0]
    out = np.empty((len(model.keys), n))
    for i in range(0, n, BLOCK):
        _rates_block(v_mps[i : i + BLOCK], a_mps2[i : i + BLOCK], model, out[:, i : i + BLOCK])
    return out


def vtmicro_rates(
    speed_mps: ArrayLike, accel_mps2: ArrayLike, model: VTMicroModel | None = None
) -> dict[str, NDArray[np.float64]]:
    """Instantaneous VT-Micro rates of each vehicle.

    ``speed_mps`` [m/s] and ``accel_mps2`` [m/s^2] are broadcast together (any shape); both are
    clamped to ``model.envelope`` first.  Returns arrays of that shape: ``fuel_mL_s`` [mL/s],
    ``co2_mg_s``, ``nox_mg_s``, ``hc_mg_s``, ``co_mg_s`` [mg/s].
    """
    m = model or default_model()
    v, a = _clamp(np.asarray(speed_mps, dtype=np.float64),
                  np.asarray(accel_mps2, dtype=np.float64), m.envelope)
    v, a = np.broadcast_arrays(v, a)
    shape = v.shape
    r = rates_matrix(v.reshape(-1), a.reshape(-1), m)
    return {key: r[p].reshape(shape) for p, key in enumerate(m.keys)}


def vtmicro_rates_naive(
    speed_mps: float, accel_mps2: float, model: VTMicroModel | None = None
) -> dict[str, float]:
    """One vehicle, plain Python double sum: the reference the vectorised form is tested against."""
    import math

    m = model or default_model()
    v, a, _ = clamp_to_envelope(speed_mps, accel_mps2, m.envelope)
    s, ak = float(v) * KMH_PER_MPS, float(a) * KMH_PER_MPS
    r = 0 if ak >= 0 else 1
    out = {}
    for p, key in enumerate(m.keys):
        k = m.coef[2 * p + r]
        e = sum(float(k[i, j]) * s**i * ak**j for i in range(4) for j in range(4))
        out[key] = math.exp(e) * float(m.scale[p])
    return out
