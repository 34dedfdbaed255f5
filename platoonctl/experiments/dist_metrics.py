"""Discriminating metrics of one disturbance run (pure numpy on the run's own tables).

The paper's metrics are fleet averages whose peaks fall in the first seconds after the
leader brakes, where the leader and its first followers dominate and every strategy
coincides.  So, besides the paper's peaks (read from the run's summary.json), each run gets:

- ``peak``: max over t >= t0 (disturbance start) of the fleet series;
- ``int``: the fleet series integrated over the recovery window [t0, end of run] (trapezoid,
  unit x s: TTCI [-], speed SD [m], fuel [mL per vehicle], CO2/NOx [mg per vehicle]);
- both for all vehicles and with the leader and its first k followers excluded (``x``);
- string amplification: for follower i, A_i = max_{t>=t0} |v_i - v_i,pre| / same of vehicle 1
  (v_i,pre: its mean speed over the PRE_S seconds before t0); A_i > 1 = the dip grew on its
  way down the string (string instability as measured);
- the settled flow: what the string carries just before the disturbance (``settled_flow``),
  the measured counterpart of the analytic capacity.

Per-vehicle TTCI and VT-Micro rates come from ``platoonctl.metrics`` (the recorder's
functions) applied to the wide speed/position tables at the run's sample interval;
accelerations there are backward differences of the sampled speeds.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from platoonctl.metrics.safety import ttci
from platoonctl.metrics.vtmicro import default_model, vtmicro_rates

#: fleet series: (key, label, unit of the integral)
QUANTITIES = (
    ("ttci_mean", "average TTCI", "1/s", "-"),
    ("ttci_max", "maximum TTCI", "1/s", "-"),
    ("speed_sd", "speed SD", "m/s", "m"),
    ("fuel_mL_s_mean", "average fuel", "mL/s", "mL"),
    ("co2_mg_s_mean", "average CO2", "mg/s", "mg"),
    ("nox_mg_s_mean", "average NOx", "mg/s", "mg"),
)
PRE_S = 30.0  # window before the disturbance for each vehicle's reference speed [s]
SETTLE_S = 10.0  # window before the disturbance of the settled flow [s]
LENGTH_M = 5.0  # vehicle length [m] (ModelParams().length_m; TTCI uses front spacing)


def read_wide(run_dir: Path) -> tuple[NDArray, NDArray, NDArray]:
    """(t (m,), speeds (m, n), positions (m, n)), vehicles in road order, front first."""
    import pandas as pd

    sp = pd.read_parquet(Path(run_dir) / "speeds.parquet")
    po = pd.read_parquet(Path(run_dir) / "positions.parquet")
    ids = [c for c in sp.columns if c != "t"]
    return (sp["t"].to_numpy(np.float64), sp[ids].to_numpy(np.float64),
            po[ids].to_numpy(np.float64))


def fleet_series(t: NDArray, V: NDArray, P: NDArray, first: int = 0) -> dict[str, NDArray]:
    """Fleet series over vehicles ``first``..n-1 (TTCI still against each one's predecessor)."""
    dt = np.diff(t, prepend=t[0] - (t[1] - t[0] if t.size > 1 else 1.0))
    A = np.diff(V, axis=0, prepend=V[:1]) / dt[:, None]
    A[0] = 0.0
    tt = ttci(P, V)[:, first:]
    rates = vtmicro_rates(V[:, first:], A[:, first:], default_model())
    Vs = V[:, first:]
    return {
        "ttci_mean": tt.mean(axis=1), "ttci_max": tt.max(axis=1), "speed_sd": Vs.std(axis=1),
        "fuel_mL_s_mean": rates["fuel_mL_s"].mean(axis=1),
        "co2_mg_s_mean": rates["co2_mg_s"].mean(axis=1),
        "nox_mg_s_mean": rates["nox_mg_s"].mean(axis=1),
    }


def peak(t: NDArray, y: NDArray, t0: float) -> float:
    sel = (t >= t0) & np.isfinite(y)
    return float(y[sel].max()) if sel.any() else float("nan")


def integral(t: NDArray, y: NDArray, t0: float, t1: float | None = None) -> float:
    """Trapezoid integral of y over [t0, t1] (t1 None = the end of the series)."""
    sel = (t >= t0) & (t <= (t1 if t1 is not None else np.inf)) & np.isfinite(y)
    if sel.sum() < 2:
        return float("nan")
    ts, ys = t[sel], y[sel]
    return float(np.sum(0.5 * (ys[1:] + ys[:-1]) * np.diff(ts)))


def amplification(t: NDArray, V: NDArray, t0: float) -> NDArray:
    """A_i for followers i = 1..n-1: max |v_i - v_i,pre| after t0 over that of vehicle 1."""
    pre = (t >= t0 - PRE_S) & (t < t0)
    post = t >= t0
    if not pre.any() or not post.any() or V.shape[1] < 2:
        return np.full(max(V.shape[1] - 1, 0), np.nan)
    ref = V[pre].mean(axis=0)
    dv = np.abs(V[post] - ref).max(axis=0)[1:]
    return dv / dv[0] if dv[0] > 0 else np.full(dv.shape, np.nan)


def recovery_to_noise(t: NDArray, dev_max: NDArray, t0: float, back_s: float,
                      tol: float, hold_s: float = 10.0) -> tuple[float | None, float]:
    """Recovery with noisy drivers: seconds from t0 until max |v - v_e| stays within the band
    it had before the disturbance (max over [t0 - 60 s, t0), at least ``tol``) for hold_s,
    searched from the leader's return; None = not within the run.  -> (time, band)."""
    pre = (t >= t0 - 60.0) & (t < t0)
    band = max(tol, float(np.nanmax(dev_max[pre])) if pre.any() else tol)
    ok = dev_max <= band + 1e-9
    bad_t = np.where(ok, np.inf, t)
    next_bad = np.minimum.accumulate(bad_t[::-1])[::-1]
    cand = (t >= back_s - 1e-9) & ok & (np.minimum(next_bad, t[-1] + 1e-9) - t >= hold_s)
    idx = np.flatnonzero(cand)
    return (float(round(t[idx[0]] - t0, 6)) if idx.size else None), band


def settled_flow_of(t: NDArray, V: NDArray, P: NDArray, t0: float,
                    window_s: float = SETTLE_S) -> float:
    """The flow the settled string carries before the disturbance [veh/h]: 3600 x mean speed /
    mean front-to-front spacing of the followers (the leader excluded) over the last
    ``window_s`` before t0 (the capacity branch of the fundamental diagram at that speed).
    ``V``, ``P``: (m, n) speeds and positions, vehicles in road order, front first."""
    sel = (t >= t0 - window_s) & (t < t0)
    if not sel.any() or V.shape[1] < 3:
        return float("nan")
    sp = P[sel][:, :-1] - P[sel][:, 1:]  # front to back columns
    return float(3600.0 * np.nanmean(V[sel][:, 1:]) / np.nanmean(sp))


def settled_flow(run_dir: Path, t0: float, window_s: float = SETTLE_S) -> float:
    """``settled_flow_of`` a run directory's wide tables."""
    t, V, P = read_wide(run_dir)
    return settled_flow_of(t, V, P, t0, window_s)


def run_metrics(run_dir: Path, ts: dict[str, NDArray], t0: float, k: int) -> dict[str, Any]:
    """Peaks and integrals (all vehicles / leader + k followers excluded), amplification and
    the settled flow (``settled_flow``, [veh/h]).

    ``ts``: the run's timeseries (all-vehicle fleet series at the sample interval).
    """
    t_ts = ts["t"]
    out: dict[str, Any] = {"peak": {}, "int": {}, "peak_x": {}, "int_x": {}}
    for key, *_ in QUANTITIES:
        if key in ts:
            out["peak"][key] = peak(t_ts, ts[key], t0)
            out["int"][key] = integral(t_ts, ts[key], t0)
    if not (Path(run_dir) / "speeds.parquet").is_file():
        return out | {"amplification": []}
    t, V, P = read_wide(run_dir)
    first = min(k + 1, max(V.shape[1] - 1, 0))
    ser = fleet_series(t, V, P, first)
    for key, *_ in QUANTITIES:
        out["peak_x"][key] = peak(t, ser[key], t0)
        out["int_x"][key] = integral(t, ser[key], t0)
    amp = amplification(t, V, t0)
    out["amplification"] = [None if not np.isfinite(a) else float(f"{a:.5g}") for a in amp]
    fin = amp[np.isfinite(amp)]
    out["amp_tail"] = float(fin[-1]) if fin.size else float("nan")
    out["amp_max"] = float(fin.max()) if fin.size else float("nan")
    out["settled_flow"] = settled_flow_of(t, V, P, t0)
    return out


# --------------------------------------------------------------------------- task results
# (a grid point's task results, one per replication: read by the tables and the predictions)


def by_rep(rs: list[dict[str, Any]]) -> list[dict[str, Any]]:
    return sorted(rs, key=lambda r: r["rep"])


def values(rs: list[dict[str, Any]], family: str, col: str) -> list[float]:
    """One value per replication (in replication order); NaN where missing."""
    out = []
    for r in by_rep(rs):
        if family == "peak":
            v = r["peaks"].get(col)
        elif family == "string":
            v = r["metrics"].get(col) if col.startswith("amp") else r.get(col)
        else:
            v = r["metrics"].get(family, {}).get(col)
        out.append(float("nan") if v is None else float(v))
    return out
