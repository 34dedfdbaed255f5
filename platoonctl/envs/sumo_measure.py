"""The measured reward of one decision round (issue 26's measure, per window).  Pure numpy.

Issue 26 (``experiments/dist_reward.py``) scores a whole run against PS2 on the same type order
and SUMO seed: m = w_cap ΔF + w_stab (−ΔSD) [%], ΔF the change of the followers' flow
(3600 × mean speed / mean front-to-front spacing, the leader excluded) and ΔSD that of the
time-integrated speed SD over the vehicles behind the leader and its first k followers.  The
env splits the same measure over its K decision windows [t_k, t_k + round_s]:

* capacity part of round k: w_cap × ΔF_k / K, ΔF_k the flow change in window k;
* stability part: w_stab × −100 (S_k − S_k^PS2) / S^PS2, S_k the integrated SD in window k
  and S^PS2 PS2's integral over all K windows (0 when PS2's is below 1e-6 m·s/s: nothing to
  compare).  As in issue 26 the SD is integrated from the disturbance's start on (a run
  without one: from the first decision; ``SumoEnvConfig.sd_from_disturbance`` False: always
  from the first decision, so topology changes before the braking count too);

so the episode's return is w_cap × (mean ΔF over the windows) + w_stab × (−ΔSD over the
measured span): issue 26's reward with the flow averaged over the rounds instead of taken in
the 10 s before the braking.  PS2's windows come from a run of the same draw under PS2.

``WindowMeter`` is the run loop's recorder (``sumo.runner.simulate`` calls ``sample`` at the
sample interval with the road-ordered state), so it sees what a run's recorder sees.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from platoonctl.core.analytic_metrics import RewardConfig

#: PS2's integrated SD below this [m] is treated as "no speed variation to compare"
SD_FLOOR = 1e-6


@dataclass(frozen=True)
class Window:
    """One round's measurement: flow [veh/h], integrated speed SD [m], samples."""

    flow: float
    sd_int: float
    samples: int

    def to_list(self) -> list[float]:
        return [self.flow, self.sd_int, float(self.samples)]

    @classmethod
    def of(cls, v: list[float]) -> Window:
        return cls(float(v[0]), float(v[1]), int(v[2]))


class WindowMeter:
    """Streaming flow and speed-SD sums of the current window; ``close`` ends it."""

    def __init__(self, exclude_k: int = 3, sd_from_s: float = 0.0) -> None:
        self.first = exclude_k + 1
        self.sd_from_s = sd_from_s  # the SD integral counts samples from here on [s]
        self._reset()
        self._last: tuple[float, float] | None = None  # (t, sd) of the previous sample
        self.v_recovery: float | None = None

    def _reset(self) -> None:
        self._v_sum = self._sp_sum = self._sd_int = 0.0
        self._v_n = self._sp_n = self._n = 0

    # -- the run loop's recorder interface (sumo.runner.simulate / Disturber); one lane: a
    #    multi-lane road's samples are measured as one road order (no per-lane flow yet)
    def sample(self, t: float, ids: list[str], pos: NDArray[np.float64],
               speed: NDArray[np.float64], accel: NDArray[np.float64], topology: object,
               lane: NDArray | None = None) -> None:
        n = len(ids)
        if n >= 3:  # as dist_metrics.settled_flow_of: followers' speeds, every spacing
            self._v_sum += float(speed[1:].sum())
            self._v_n += n - 1
            self._sp_sum += float(pos[0] - pos[-1])  # sum of the front-to-front spacings
            self._sp_n += n - 1
        first = min(self.first, max(n - 1, 0))
        sd = float(speed[first:].std()) if n - first > 0 else 0.0
        if self._last is not None and self._last[0] >= self.sd_from_s:
            t0, sd0 = self._last
            self._sd_int += 0.5 * (sd + sd0) * (t - t0)
        self._last = (t, sd)
        self._n += 1

    def set_v_recovery(self, v: float) -> None:
        self.v_recovery = v

    def close(self) -> Window:
        """The window that ends now (its last sample starts the next one's integral)."""
        flow = (3600.0 * (self._v_sum / self._v_n) / (self._sp_sum / self._sp_n)
                if self._v_n and self._sp_sum > 0 else math.nan)
        w = Window(flow, self._sd_int, self._n)
        self._reset()
        return w


def pct(a: float, b: float) -> float:
    """100 (a - b) / b; 0 when either is not finite or b is 0 (no comparison possible)."""
    if not (math.isfinite(a) and math.isfinite(b)) or b == 0.0:
        return 0.0
    return 100.0 * (a - b) / b


def round_reward(w: Window, base: Window, base_sd_total: float, rounds: int,
                 rcfg: RewardConfig) -> dict[str, float]:
    """The reward of one round (module docstring) and its parts."""
    d_flow = pct(w.flow, base.flow)
    d_sd = (100.0 * (w.sd_int - base.sd_int) / base_sd_total
            if base_sd_total > SD_FLOOR else 0.0)
    r_cap = rcfg.w_capacity * d_flow / rounds
    r_stab = rcfg.w_stability * (-d_sd)
    return {"reward": r_cap + r_stab, "r_capacity": r_cap, "r_stability": r_stab,
            "d_flow_pct": d_flow, "d_sd_pct": d_sd, "flow": w.flow, "flow_base": base.flow,
            "sd_int": w.sd_int, "sd_int_base": base.sd_int}
