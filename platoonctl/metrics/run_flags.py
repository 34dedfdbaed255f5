"""Safety flags of a run: near-contact gaps, standstills in moving traffic, a law overridden
for safety (docs/metrics.md, "Safety flags").  Pure numpy over the run's time series.

A run is *flagged* when any of these holds; the flag never changes a number of the run, it
says that a number (a gap of millimetres, a string that stood still, a law the vehicle could
not follow) is there, so a grid cell that contains such a run is read with that in mind.

- ``close_gap``: a sample whose smallest bumper-to-bumper gap is below
  ``max(CLOSE_GAP_FACTOR x the smallest minGap of the run's vehicles, CLOSE_GAP_FLOOR_M)``
  (SUMO's own models keep minGap at a standstill; half of it is a near contact).
- ``standstill``: a vehicle halting (at most ``STANDSTILL_SPEED_MPS``) while the front
  vehicle of the road drives at least ``MOVING_FRONT_MPS`` (the traffic ahead flows: nothing
  in the scenario asks anyone to stop), for at least ``STANDSTILL_HOLD_S`` without a break.
- ``law_override`` (paper dynamics only): the Appendix B law asked for braking beyond the
  vehicle's emergencyDecel, or for a speed above the safe speed behind its leader, in more
  than ``OVERRIDE_SHARE`` of the law's vehicle-steps.  The clip at +accel is reported
  (``accel_clipped_share``) but not flagged: a vehicle accelerating from a standstill to its
  desired speed meets it for tens of seconds in any healthy run.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

#: near contact: below this share of the smallest minGap of the run's vehicles [-]
CLOSE_GAP_FACTOR = 0.5
#: ... and never a threshold below this [m] (a vType with minGap 0 still gets one)
CLOSE_GAP_FLOOR_M = 0.1
#: "stands still" (halts): at most this speed [m/s]; SUMO's own halting threshold (the
#: lane-area detector's default speedThreshold, 5 km/h): a string crawling at 0.2 m/s behind a
#: front at 20 m/s has collapsed as much as one at 0
STANDSTILL_SPEED_MPS = 1.39
#: "the traffic ahead flows": the front vehicle of the road at least this fast [m/s]
MOVING_FRONT_MPS = 5.0
#: a standstill counts from this duration without a break [s]
STANDSTILL_HOLD_S = 5.0
#: flag the law's safety overrides above this share of its vehicle-steps [-]
OVERRIDE_SHARE = 1e-3


@dataclass(frozen=True)
class FlagThresholds:
    """The documented thresholds (module constants) as one record, for summary.json."""

    close_gap_factor: float = CLOSE_GAP_FACTOR
    close_gap_floor_m: float = CLOSE_GAP_FLOOR_M
    standstill_speed_mps: float = STANDSTILL_SPEED_MPS
    moving_front_mps: float = MOVING_FRONT_MPS
    standstill_hold_s: float = STANDSTILL_HOLD_S
    override_share: float = OVERRIDE_SHARE

    def __post_init__(self) -> None:
        for k, v in asdict(self).items():
            if not (np.isfinite(v) and v >= 0):
                raise ValueError(f"{k}: must be a finite number >= 0, got {v!r}")

    def close_gap_m(self, min_gap_m: float | None) -> float:
        """The close-gap threshold for a run whose smallest vType minGap is ``min_gap_m``
        (None: unknown, the floor alone) [m]."""
        base = 0.0 if min_gap_m is None or not np.isfinite(min_gap_m) else min_gap_m
        return max(self.close_gap_factor * base, self.close_gap_floor_m)


def episodes(t: ArrayLike, cond: ArrayLike, dt: float) -> tuple[NDArray, NDArray]:
    """(start times, durations) of the maximal runs of consecutive samples where ``cond``
    holds; each sample stands for ``dt`` seconds (a run of k samples lasts k dt) [s]."""
    t = np.asarray(t, dtype=np.float64)
    c = np.asarray(cond, dtype=bool)
    if t.shape != c.shape or t.ndim != 1:
        raise ValueError(f"cond: shape {c.shape} differs from t {t.shape} (need 1-D)")
    if not c.any():
        return np.zeros(0), np.zeros(0)
    edge = np.diff(np.concatenate(([0], c.view(np.int8), [0])))
    first, stop = np.flatnonzero(edge == 1), np.flatnonzero(edge == -1) - 1
    return t[first], t[stop] - t[first] + dt


def close_gap(t: ArrayLike, gap_min: ArrayLike, threshold_m: float, dt: float) -> dict:
    """Samples whose smallest bumper gap is below ``threshold_m`` (NaN gaps: no pair)."""
    g = np.asarray(gap_min, dtype=np.float64)
    below = np.where(np.isnan(g), False, g < threshold_m)
    starts, dur = episodes(t, below, dt)
    fin = g[np.isfinite(g)]
    return {"threshold_m": float(threshold_m),
            "min_gap_m": float(fin.min()) if fin.size else None,
            "samples": int(np.count_nonzero(below)), "episodes": int(starts.size),
            "seconds": float(np.round(dur.sum(), 6)),
            "first_s": float(starts[0]) if starts.size else None,
            "flagged": bool(starts.size)}


def standstill(t: ArrayLike, speed_min: ArrayLike, front_speed: ArrayLike, dt: float,
               th: FlagThresholds | None = None) -> dict:
    """Episodes of a standing vehicle behind a moving front (``FlagThresholds``); only those
    of at least ``standstill_hold_s`` count."""
    th = th or FlagThresholds()
    vmin = np.asarray(speed_min, dtype=np.float64)
    front = np.asarray(front_speed, dtype=np.float64)
    with np.errstate(invalid="ignore"):
        cond = (vmin <= th.standstill_speed_mps) & (front >= th.moving_front_mps)
    starts, dur = episodes(t, cond, dt)
    keep = dur >= th.standstill_hold_s - 1e-9
    starts, dur = starts[keep], dur[keep]
    return {"episodes": int(starts.size), "seconds": float(np.round(dur.sum(), 6)),
            "longest_s": float(np.round(dur.max(), 6)) if dur.size else 0.0,
            "first_s": float(starts[0]) if starts.size else None,
            "starts_s": [float(x) for x in starts[:10]], "flagged": bool(starts.size)}


def law_override(n_law_steps: int, n_brake_clipped: int, n_safety_capped: int,
                 n_clipped: int, th: FlagThresholds | None = None) -> dict | None:
    """The paper law's safety overrides as a share of its vehicle-steps (None: no step was
    driven by the law, e.g. the sumo dynamics)."""
    th = th or FlagThresholds()
    if n_law_steps <= 0:
        return None
    over = n_brake_clipped + n_safety_capped
    share = over / n_law_steps
    return {"law_steps": int(n_law_steps), "brake_clipped": int(n_brake_clipped),
            "safety_capped": int(n_safety_capped), "override_share": float(share),
            "accel_clipped_share": float(n_clipped / n_law_steps),
            "threshold_share": th.override_share, "flagged": bool(share > th.override_share)}


def flag_names(parts: dict[str, dict | None]) -> list[str]:
    """The names of the flagged parts, in the order given."""
    return [k for k, v in parts.items() if v is not None and v.get("flagged")]
