"""The paper's car-following laws as a vehicle drives them (Appendix B, SPEC §5), one step.

``paper_speeds`` gives the commanded next-step speeds of the vehicles a SUMO run drives under
the ``paper`` dynamics (``platoonctl.sumo.controller``): the Appendix B acceleration of each
vehicle's model (``core.models``: linear ACC, CACC in Taylor form), bounded by the vehicle's own
limits (free-road law, [-emergencyDecel, accel], maxSpeed and the Gipps/Krauss safe speed
behind the leader).  Pure numpy over arrays in lane order; the controller keeps the
per-vehicle limits (``PaperLimits``) while its lane orders hold.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np
from numpy.typing import NDArray

from platoonctl.core.models import ModelParams, acc_accel, cacc_accel, pattern_accel
from platoonctl.core.types import Model

__all__ = ["FREE_FLOW_GAIN", "LawConfig", "PaperLimits", "PaperRows", "PaperStep",
           "paper_speeds", "safe_speed"]


class LawConfig(Protocol):
    """What the laws read of a configuration (``sumo.controller.ControllerConfig`` is one):
    the model parameters and the SPEC's fixed clip used without per-vehicle limits."""

    @property
    def params(self) -> ModelParams: ...
    @property
    def accel_max(self) -> float: ...
    @property
    def decel_max(self) -> float: ...

#: free-road law of paper-driven vehicles: a = FREE_FLOW_GAIN * (v_des - v) [1/s] (SUMO's ACC
#: speed-control gain, 0.4)
FREE_FLOW_GAIN = 0.4


@dataclass(frozen=True)
class PaperLimits:
    """Per road position: each vehicle's own limits for the paper laws (its vType's, as SUMO
    holds them) and its free-road target speed."""

    accel: NDArray[np.float64]  # vType accel [m/s^2]
    emergency_decel: NDArray[np.float64]  # vType emergencyDecel [m/s^2]
    max_speed: NDArray[np.float64]  # vType maxSpeed [m/s]
    v_des: NDArray[np.float64]  # lane speed limit x speedFactor, capped at maxSpeed [m/s]

    def rows(self, idx: NDArray[np.intp], dt: float,
             first: NDArray[np.bool_] | None = None) -> PaperRows:
        """The limits of the rows ``idx`` (and of the vehicles ahead of them), precomputed
        for a step of ``dt`` (the controller keeps them while the lane order holds).
        ``first``: rows with no vehicle ahead in their lane (``core.lane_order``; None = only
        row 0, one lane)."""
        ahead = np.maximum(idx - 1, 0)
        b = self.emergency_decel[idx]
        has_lead = idx > 0 if first is None else (idx > 0) & ~first[idx]
        return PaperRows(self.accel[idx], -b, -b * dt, self.max_speed[idx], self.v_des[idx],
                         b, 2.0 / b, 0.5 / self.emergency_decel[ahead], bool(has_lead.all()),
                         dt, has_lead)


@dataclass
class PaperRows:
    """``PaperLimits`` of the rows a step computes (see ``PaperLimits.rows``)."""

    accel: NDArray[np.float64]
    lo: NDArray[np.float64]  # -emergencyDecel
    lo_dt: NDArray[np.float64]  # -emergencyDecel * dt
    max_speed: NDArray[np.float64]
    v_des: NDArray[np.float64]
    b: NDArray[np.float64]  # emergencyDecel
    two_over_b: NDArray[np.float64]  # 2 / emergencyDecel
    half_over_b_lead: NDArray[np.float64]  # 1 / (2 emergencyDecel of the vehicle ahead)
    all_lead: bool  # every row has a vehicle ahead
    dt: float
    has_lead: NDArray[np.bool_] | None = None  # rows with a vehicle ahead in their lane


@dataclass(frozen=True)
class PaperStep:
    v_next: NDArray[np.float64]
    accel: NDArray[np.float64]
    n_clipped: int  # law outside [-emergencyDecel, accel]
    n_speed_capped: int  # v + a dt above maxSpeed
    n_safety_capped: int  # v + a dt above the safe speed behind the leader
    n_brake_clipped: int = 0  # law below -emergencyDecel: braking the vehicle cannot do


def safe_speed(gap: NDArray[np.float64], v_lead: NDArray[np.float64],
               b_follow: NDArray[np.float64], b_lead: NDArray[np.float64],
               dt: float) -> NDArray[np.float64]:
    """Largest next-step speed v+ from which the follower, braking at b_follow after this
    step, stops behind a leader that brakes at b_lead from v_lead now (semi-implicit Euler:
    v+ dt + v+^2 / (2 b_follow) <= gap + v_lead^2 / (2 b_lead) - v_lead dt / 2; gap
    bumper-to-bumper [m]).  The Gipps/Krauss safe speed, with both vehicles' emergencyDecel."""
    return _safe(gap, v_lead, b_follow, 2.0 / b_follow, 0.5 / b_lead, dt)


def _safe(gap: NDArray[np.float64], v_lead: NDArray[np.float64], b: NDArray[np.float64],
          two_over_b: NDArray[np.float64], half_over_b_lead: NDArray[np.float64],
          dt: float) -> NDArray[np.float64]:
    room = np.maximum(gap + v_lead * (v_lead * half_over_b_lead - 0.5 * dt), 0.0)
    return b * (np.sqrt(dt * dt + two_over_b * room) - dt)


def paper_speeds(
    model: NDArray[np.int8],
    pos: NDArray[np.float64],
    speed: NDArray[np.float64],
    tau: NDArray[np.float64],
    dt: float,
    cfg: LawConfig,
    idx: NDArray[np.intp] | None = None,
    gap_err: NDArray[np.float64] | None = None,
    lead_speed: NDArray[np.float64] | None = None,
    length: NDArray[np.float64] | None = None,
    min_gap: NDArray[np.float64] | None = None,
    limits: PaperLimits | PaperRows | None = None,
) -> PaperStep:
    """Commanded next-step speeds of the vehicles ``idx`` (road positions; default all but
    the first) under the Appendix B laws of their ``model``.

    Returns a PaperStep for ``idx``; semi-implicit Euler as SUMO integrates:
    v_{k+1} = v_k + a_k dt, x_{k+1} = x_k + v_{k+1} dt.

    With ``limits`` (the controller always gives them), per vehicle (docs/sumo.md):
    a = clip(min(a_law, FREE_FLOW_GAIN (v_des - v)), -emergencyDecel, accel),
    v+ = max(min(v + a dt, maxSpeed, v_safe), v - emergencyDecel dt, 0), v_safe =
    ``safe_speed`` behind the vehicle ahead (true gap minus the follower's minGap, the
    leader's emergencyDecel).  A
    vehicle at road position 0 (no leader) drives the free-road law only.  Without
    ``limits``: the SPEC's fixed clip [-cfg.decel_max, cfg.accel_max], no free-road law, no
    speed caps.
    Fault hooks (``platoonctl.sumo.faults``; None = exact), arrays over all road positions:
    gap_err [m] added to each measured gap, lead_speed[k] = the leader speed row k's law sees
    (noisy / delayed) [m/s]; length / min_gap: per-vehicle length and standstill gap s0 [m]
    (None = the ModelParams values)."""
    if idx is None:
        idx = np.arange(1, len(pos))
    if idx.size == 0:
        z = np.zeros(0)
        return PaperStep(z, z, 0, 0, 0)
    ahead = np.maximum(idx - 1, 0)
    lead_len = cfg.params.length_m if length is None else length[ahead]
    true_gap = pos[ahead] - pos[idx] - lead_len  # bumper-to-bumper [m]
    gap = true_gap if gap_err is None else true_gap + gap_err[idx]
    v = speed[idx]
    v_ahead = speed[ahead]
    dv = (v_ahead if lead_speed is None else lead_speed[idx]) - v
    acc = _law_accel(model[idx], gap, v, dv, tau[idx], cfg,
                     None if min_gap is None else min_gap[idx])
    if limits is None:
        clipped = np.clip(acc, -cfg.decel_max, cfg.accel_max)
        n_clip = int(np.count_nonzero(clipped != acc))
        return PaperStep(np.maximum(v + clipped * dt, 0.0), clipped, n_clip, 0, 0,
                         int(np.count_nonzero(acc < -cfg.decel_max)))
    r = limits if isinstance(limits, PaperRows) else limits.rows(idx, dt)
    # the safe speed keeps the follower's minGap, as SUMO's own models do (they stop at
    # minGap behind a stopped leader; with the bare gap a law that overshoots, e.g. the linear
    # ACC into a standing queue, is stopped at bumper contact: docs/sumo.md)
    safe_gap = true_gap - (cfg.params.s0 if min_gap is None else min_gap[idx])
    return _limited_step(acc, v, v_ahead, safe_gap, idx, r, dt)


def _law_accel(m: NDArray[np.int8], gap: NDArray[np.float64], v: NDArray[np.float64],
               dv: NDArray[np.float64], T: NDArray[np.float64], cfg: LawConfig,
               min_gap: NDArray[np.float64] | None) -> NDArray[np.float64]:
    """The Appendix B acceleration of each row under its model ``m`` (min_gap: the rows'
    standstill gaps s0, None = the ModelParams value)."""
    if (m == Model.IDM).any():  # general path (the controller never sends IDM vehicles here)
        return pattern_accel(m, gap, v, dv, T, cfg.params)
    # the same core laws without pattern_accel's masking: this runs every step
    net = gap - (cfg.params.s0 if min_gap is None else min_gap)
    return np.where(m == Model.ACC, acc_accel(net, v, dv, T, cfg.params.acc),
                    cacc_accel(net, v, dv, T, cfg.params.cacc))


def _limited_step(acc: NDArray[np.float64], v: NDArray[np.float64],
                  v_ahead: NDArray[np.float64], safe_gap: NDArray[np.float64],
                  idx: NDArray[np.intp], r: PaperRows, dt: float) -> PaperStep:
    """``paper_speeds`` with each vehicle's own limits: the free-road law, the clip to
    [-emergencyDecel, accel], then the caps maxSpeed and the safe speed behind the leader."""
    lead = (idx > 0) if r.has_lead is None else r.has_lead
    if not r.all_lead:
        acc = np.where(lead, acc, np.inf)  # no vehicle ahead: the free-road law only
    acc = np.minimum(acc, FREE_FLOW_GAIN * (r.v_des - v))
    clipped = np.minimum(np.maximum(acc, r.lo), r.accel)  # np.clip, cheaper
    n_clip = int(np.count_nonzero(clipped != acc))
    n_brake = int(np.count_nonzero(acc < r.lo))
    v_law = v + clipped * dt
    v_safe = _safe(safe_gap, v_ahead, r.b, r.two_over_b, r.half_over_b_lead, dt)
    if not r.all_lead:
        v_safe = np.where(lead, v_safe, np.inf)
    cap = np.minimum(r.max_speed, v_safe)
    over = v_law > cap
    if not np.count_nonzero(over):  # the usual case: no bound binds, the law as it is
        v_next = np.maximum(v_law, 0.0)
        return PaperStep(v_next, clipped, n_clip, 0, 0, n_brake)
    n_speed = int(np.count_nonzero(v_law > r.max_speed))
    n_safe = int(np.count_nonzero(np.minimum(v_law, r.max_speed) > v_safe))
    # never brake harder than emergencyDecel (v_law >= v - emergencyDecel dt already)
    v_next = np.maximum(np.where(over, np.maximum(cap, v + r.lo_dt), v_law), 0.0)
    return PaperStep(v_next, (v_next - v) / dt, n_clip, n_speed, n_safe, n_brake)
