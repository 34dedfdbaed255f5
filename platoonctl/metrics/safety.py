"""Safety and per-sample aggregate metrics (SPEC §8.3-8.4), numpy only.

Vehicles are given in road order along the last axis, index 0 = the front of the road (the
leader), and ``pos_m`` is each vehicle's front-bumper position along the road [m].

TTCI (inverse time to collision, the paper's formula):
    TTCI_i = (v_i - v_{i-1}) / (x_{i-1} - x_i)   if v_i > v_{i-1}, else 0;   TTCI_0 = 0,
with x_{i-1} - x_i the *front-to-front* spacing, as in the paper.  ``spacing="gap"`` uses the
bumper gap x_{i-1} - x_i - length_{i-1} instead (closer to the usual TTC definition; off by
default so numbers compare with the paper).  The spacing is floored at ``min_spacing_m`` so an
overlap (a collision, reported separately from SUMO's collision output) gives a large finite value
instead of inf / a negative number.
"""

from __future__ import annotations

from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from platoonctl.metrics.vtmicro import VTMicroModel, default_model, rates_matrix

Spacing = Literal["front", "gap"]

#: VT-Micro outputs that sample_metrics aggregates (HC and CO stay available per vehicle)
_AGGREGATED = ("fuel_mL_s", "co2_mg_s", "nox_mg_s")


def ttci(
    pos_m: ArrayLike,
    speed_mps: ArrayLike,
    length_m: ArrayLike = 5.0,
    spacing: Spacing = "front",
    min_spacing_m: float = 0.1,
) -> NDArray[np.float64]:
    """TTCI of every vehicle [1/s], same shape as ``pos_m`` (last axis = vehicles, front first).

    ``length_m`` (scalar or per vehicle) is used only with ``spacing="gap"``.
    """
    if spacing not in ("front", "gap"):
        raise ValueError(f"spacing: must be 'front' or 'gap', got {spacing!r}")
    if not (np.isfinite(min_spacing_m) and min_spacing_m > 0):
        raise ValueError(f"min_spacing_m: must be > 0, got {min_spacing_m!r}")
    x = np.asarray(pos_m, dtype=np.float64)
    v = np.asarray(speed_mps, dtype=np.float64)
    if x.shape != v.shape:
        raise ValueError(f"speed_mps: shape {v.shape} differs from pos_m {x.shape}")
    out = np.zeros(x.shape, dtype=np.float64)
    if x.ndim == 0 or x.shape[-1] < 2:
        return out
    d = x[..., :-1] - x[..., 1:]  # x_{i-1} - x_i for i = 1..N-1
    if spacing == "gap":
        length = np.broadcast_to(np.asarray(length_m, dtype=np.float64), x.shape)
        d = d - length[..., :-1]
    dv = v[..., 1:] - v[..., :-1]  # v_i - v_{i-1}: > 0 when closing in
    out[..., 1:] = np.where(dv > 0, dv / np.maximum(d, min_spacing_m), 0.0)
    return out


def speed_sd(speed_mps: ArrayLike) -> NDArray[np.float64] | float:
    """Population standard deviation (ddof = 0) of the speeds over the last axis [m/s]."""
    v = np.asarray(speed_mps, dtype=np.float64)
    if v.shape[-1:] == (0,):
        return _scalar(np.full(v.shape[:-1], np.nan))
    return _scalar(v.std(axis=-1))


def _scalar(x: NDArray) -> NDArray[np.float64] | float:
    return float(x) if np.ndim(x) == 0 else x


def sample_metrics(
    pos_m: ArrayLike,
    speed_mps: ArrayLike,
    accel_mps2: ArrayLike,
    length_m: ArrayLike = 5.0,
    spacing: Spacing = "front",
    model: VTMicroModel | None = None,
) -> dict[str, float | NDArray[np.float64]]:
    """Aggregates of one sample (1-D inputs -> floats) or of many samples ((T, N) -> (T,) arrays).

    Keys: ``n_vehicles``; ``ttci_mean`` (over the N - 1 followers; the leader has no TTCI; 0 for
    N = 1) and ``ttci_max`` [1/s]; ``speed_mean``, ``speed_sd`` [m/s]; ``fuel_mL_s_mean`` /
    ``_total``, ``co2_mg_s_*``, ``nox_mg_s_*`` (mean per vehicle and sum over vehicles);
    ``vtmicro_clamped`` (vehicles whose (v, a) lay outside the VT-Micro envelope).
    Means of an empty sample are NaN.  Runs every simulation step, so it avoids temporaries:
    about 35 us for 100 vehicles (tools/bench_metrics.py).
    """
    m = model or default_model()
    x = np.asarray(pos_m, dtype=np.float64)
    v = np.asarray(speed_mps, dtype=np.float64)
    a = np.asarray(accel_mps2, dtype=np.float64)
    if x.ndim == 0:
        raise ValueError("pos_m: needs a vehicle axis")
    if a.shape != v.shape:
        raise ValueError(f"accel_mps2: shape {a.shape} differs from speed_mps {v.shape}")
    if x.shape != v.shape:
        raise ValueError(f"speed_mps: shape {v.shape} differs from pos_m {x.shape}")
    lead, n = x.shape[:-1], x.shape[-1]
    if n == 0:
        nan, zero = np.full(lead, np.nan), np.zeros(lead)
        out = dict.fromkeys(("ttci_mean", "ttci_max", "speed_mean", "speed_sd"), nan)
        out.update(n_vehicles=zero, vtmicro_clamped=zero)
        for key in _AGGREGATED:
            out.update({f"{key}_mean": nan, f"{key}_total": zero})
        return {k: _scalar(val) for k, val in out.items()}

    t = ttci(x, v, length_m, spacing)
    env = m.envelope
    vc = np.clip(v, 0.0, env.speed_max_mps)
    ac = np.clip(a, env.accel_min_mps2, env.accel_max_0_mps2 - env.accel_max_slope_per_s * vc)
    clamped = np.count_nonzero((vc != v) | (ac != a), axis=-1)
    rates = rates_matrix(vc.reshape(-1), ac.reshape(-1), m)  # (P, prod(lead) * n)
    totals = rates.reshape(len(m.keys), -1, n).sum(axis=-1).reshape(len(m.keys), *lead)
    vmean = v.mean(axis=-1)
    dev = v - vmean[..., None]
    out = {
        "n_vehicles": float(n) if not lead else np.full(lead, float(n)),
        "ttci_mean": t.sum(axis=-1) / max(n - 1, 1),
        "ttci_max": t.max(axis=-1),
        "speed_mean": vmean,
        # population SD; einsum avoids the temporaries of np.std (this runs every step)
        "speed_sd": np.sqrt(np.einsum("...i,...i->...", dev, dev) / n),
        "vtmicro_clamped": np.asarray(clamped, dtype=np.float64),
    }
    for p, key in enumerate(m.keys):
        if key in _AGGREGATED:
            out[f"{key}_mean"] = totals[p] / n
            out[f"{key}_total"] = totals[p]
    return {k: _scalar(val) for k, val in out.items()}
