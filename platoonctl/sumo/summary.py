"""summary.json of a run: SUMO's own outputs parsed (emergency brakings, collisions) and the
metrics aggregated over the time series (see docs/sumo.md, "Definitions" and "Metrics with a
time-varying vehicle set").  A pure function of the run's outputs and its config."""

from __future__ import annotations

import re
from dataclasses import asdict
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from platoonctl.metrics import run_flags
from platoonctl.metrics.run_flags import FlagThresholds
from platoonctl.policy.base import given_name, is_oracle, policy_used
from platoonctl.sumo.recorder import LIGHT_DUTY, Recorder, column

if TYPE_CHECKING:
    from platoonctl.sumo.controller import PlatoonController
    from platoonctl.sumo.run_types import (
        DisturbanceRun,
        LoopResult,
        Plan,
        RecoveryRule,
        RunConfig,
    )

SUMMARY_VERSION = 1

# ------------------------------------------------------------------------------ SUMO outputs


_NUM = r"(-?\d+(?:\.\d+)?)"
_EB_RE = re.compile(r"Vehicle '([^']+)' performs emergency braking .*?decel=" + _NUM
                    + r".*?time=" + _NUM)
_COLL_RE = re.compile(r'<collision [^>]*time="' + _NUM + r'"[^>]*collider="([^"]+)"[^>]*'
                      r'victim="([^"]+)"')


def parse_emergency_brakings(log: Path) -> list[tuple[str, float, float]]:
    """(vehicle, decel, time) of every 'performs emergency braking' warning in SUMO's log."""
    if not log.is_file():
        return []
    out = []
    for m in _EB_RE.finditer(log.read_text(errors="replace")):
        out.append((m.group(1), float(m.group(2)), float(m.group(3))))
    return out


def parse_collisions(path: Path) -> list[tuple[float, str, str]]:
    """(time, collider, victim) from --collision-output (regex: survives a cut-off file)."""
    if not path.is_file():
        return []
    return [(float(m.group(1)), m.group(2), m.group(3))
            for m in _COLL_RE.finditer(path.read_text(errors="replace"))]


# ------------------------------------------------------------------------------ summary


def recovery_time(t: np.ndarray, dev: np.ndarray, start: float, leader_back: float,
                  rule: RecoveryRule) -> float | None:
    """Seconds from the disturbance start until all vehicles are within rule.tol of v_recovery
    for rule.hold_s (searched from when the leader is back at its start speed); None if
    never."""
    if len(t) == 0 or t[-1] < leader_back:
        return None
    ok = dev < rule.tol_mps
    # time of the next not-ok sample at or after each index (inf if none)
    bad_t = np.where(ok, np.inf, t)
    next_bad = np.minimum.accumulate(bad_t[::-1])[::-1]
    cand = (t >= leader_back - 1e-9) & ok & (np.minimum(next_bad, t[-1] + 1e-9) - t >= rule.hold_s)
    idx = np.flatnonzero(cand)
    return float(round(t[idx[0]] - start, 6)) if idx.size else None


def _disturbance_part(cfg: RunConfig, dist: DisturbanceRun | None, ts: np.ndarray,
                      t: np.ndarray, v_recovery: float) -> dict:
    if dist is None or dist.profile is None:
        why = ("none configured" if dist is None else
               f"vehicle {dist.vehicle!r} did not drive it")
        return {"disturbance": {"ran": False, "note": why}, "recovery": None,
                "peaks_after_disturbance": None}
    profile = dist.profile
    pre = t < profile.start_s
    # measured relative to the disturbance only while its vehicle is on the road: after it
    # left, the vehicles behind it accelerate to their free speed (the road's end, not the dip)
    window = (t >= profile.start_s) & (t < (dist.left_s if dist.left_s is not None
                                            else np.inf))
    tw, dw = t[t < (dist.left_s or np.inf)], column(ts, "dev_max")[t < (dist.left_s or np.inf)]
    return {
        "disturbance": {"ran": True, "vehicle": dist.vehicle_id, "start_s": profile.start_s,
                        "speed_at_start_mps": profile.v_start, "decel_mps2": profile.decel,
                        "duration_s": profile.duration_s, "leader_back_s": profile.end_s,
                        "vehicle_left_s": dist.left_s,
                        **({"chosen": dist.note} if dist.note else {}),
                        "window": "from the start until the end of the run or until its "
                                  "vehicle left the road (vehicle_left_s)",
                        "source": dist.source},
        "recovery": {
            "definition": f"all vehicles within {cfg.recovery.tol_mps} m/s of v_recovery="
                          f"{round(v_recovery, 4)} m/s for {cfg.recovery.hold_s} s, measured from the "
                          "disturbance start",
            "v_ref_mps": v_recovery,  # the output's name since version 1 (users' scripts)
            "v_ref_from": ("--v-ref" if cfg.v_recovery is not None else
                           f"speed of {dist.vehicle_id} just before the dip"),
            "time_s": recovery_time(tw, dw, profile.start_s, profile.end_s, cfg.recovery),
            "dev_max_before_disturbance_mps": (float(column(ts, "dev_max")[pre][-1])
                                               if pre.any() else None),
        },
        "peaks_after_disturbance": _peaks(ts, window),
    }


def _nan_stat(fn, col: np.ndarray) -> float | None:
    col = col[~np.isnan(col)]
    return float(fn(col)) if col.size else None


def _peaks(ts: np.ndarray, mask: np.ndarray) -> dict[str, float | None]:
    keys = ("ttci_mean", "ttci_max", "speed_sd", "fuel_mL_s_mean", "co2_mg_s_mean",
            "nox_mg_s_mean", "dev_max")
    mask = mask & (column(ts, "n_veh") > 0)
    return {k: _nan_stat(np.max, column(ts, k)[mask]) for k in keys}


def _emissions(rec: Recorder, ts: np.ndarray, dt: float) -> tuple[dict, list[str]]:
    """VT-Micro per vClass: light-duty vClasses counted, the others (trucks, buses, ...) left
    out of every fuel/CO2/NOx figure, with a warning (VT-Micro is a light-duty model; SUMO's
    own HBEFA/PHEMlight output would be a different model, so it is not mixed in)."""
    n_by: dict[str, int] = {}
    for vid in rec.vehicle_ids:
        vc = rec.vclass.get(vid, "passenger")
        n_by[vc] = n_by.get(vc, 0) + 1
    by: dict[str, dict] = {}
    light = [vc for vc in n_by if vc in LIGHT_DUTY]
    for vc in sorted(n_by):
        if vc not in LIGHT_DUTY:
            by[vc] = {"vehicles": n_by[vc], "model": "excluded (not light-duty)"}
            continue
        if len(light) == 1:  # the whole time series
            sums = [float(np.nansum(column(ts, k + "_total"))) for k in
                    ("fuel_mL_s", "co2_mg_s", "nox_mg_s")]
        else:
            sums = [float(x) for x in rec.vclass_rate_sums.get(vc, np.zeros(3))]
        by[vc] = {"vehicles": n_by[vc], "model": "VT-Micro", "fuel_total_mL": sums[0] * dt,
                  "co2_total_g": sums[1] * dt / 1000, "nox_total_g": sums[2] * dt / 1000}
    out = {"model": "VT-Micro for light-duty vClasses; other vClasses excluded",
           "light_duty_vclasses": sorted(LIGHT_DUTY), "by_vclass": by}
    left = {vc: n for vc, n in n_by.items() if vc not in LIGHT_DUTY}
    warn = []
    if left:
        what = ", ".join(f"{n} of vClass {vc}" for vc, n in sorted(left.items()))
        warn.append(f"VT-Micro is a light-duty model: {what} left out of every fuel/CO2/NOx "
                    "figure (means per vehicle and per vehicle-km cover the light-duty ones)")
    return out, warn


def safety_part(ts: np.ndarray, dt: float, ctrl: PlatoonController | None,
                th: FlagThresholds | None = None) -> tuple[dict, list[str]]:
    """summary.json ``safety`` (``platoonctl.metrics.run_flags``) and one warning per flag."""
    th = th or FlagThresholds()
    t = column(ts, "t")
    gaps = ctrl.min_gaps() if ctrl else []
    smallest = min(gaps) if gaps else None
    close = run_flags.close_gap(t, column(ts, "gap_min"), th.close_gap_m(smallest), dt)
    close["smallest_vtype_min_gap_m"] = smallest
    still = run_flags.standstill(t, column(ts, "speed_min"), column(ts, "leader_speed"), dt, th)
    law = (run_flags.law_override(ctrl.n_law_steps, ctrl.n_brake_clipped,
                                  ctrl.n_safety_capped, ctrl.n_clipped, th) if ctrl else None)
    parts = {"close_gap": close, "standstill": still, "law_override": law}
    flags = run_flags.flag_names(parts)
    warn = []
    if close["flagged"]:
        warn.append(f"safety: a bumper gap of {close['min_gap_m']:.3g} m, below the close-gap "
                    f"threshold {close['threshold_m']:g} m, in {close['samples']} samples "
                    f"(first at t={close['first_s']:g} s)")
    if still["flagged"]:
        warn.append(f"safety: a vehicle halted (<= {th.standstill_speed_mps:g} m/s) while "
                    f"the front vehicle drove >= {th.moving_front_mps:g} m/s, "
                    f"{still['episodes']} times for {still['seconds']:.1f} s in all (first at "
                    f"t={still['first_s']:g} s, longest {still['longest_s']:.1f} s)")
    if law is not None and law["flagged"]:
        warn.append(f"safety: the paper law asked for braking beyond emergencyDecel or a speed "
                    f"above the safe speed in {law['override_share']:.2%} of its vehicle-steps "
                    f"(threshold {th.override_share:.2%}); the motion is the bounds', not the law's")
    if warn:
        warn[-1] += " (summary.json safety; docs/metrics.md, Safety flags)"
    return {"flagged": bool(flags), "flags": flags, "thresholds": asdict(th), **parts}, warn


def vehicle_counts(vehicles: dict[str, tuple[str, str]]) -> dict:
    """Vehicles seen per platoonctl type and per (own vType, type): vehicle-level
    platoonctl.type params show as a second type under their vType."""
    by_type: dict[str, int] = {}
    by_vtype: dict[str, dict[str, int]] = {}
    for t, vt in vehicles.values():
        by_type[t] = by_type.get(t, 0) + 1
        d = by_vtype.setdefault(vt, {})
        d[t] = d.get(t, 0) + 1
    order = ("CAV", "CHV", "AV", "HV")
    return {"by_type": {t: by_type[t] for t in order if t in by_type},
            "by_vtype": {vt: {t: d[t] for t in order if t in d}
                         for vt, d in sorted(by_vtype.items())}}


def build_summary(cfg: RunConfig, plan: Plan, rec: Recorder, res: LoopResult, out: Path,
                  ctrl: PlatoonController | None) -> dict:
    ts = rec.timeseries()
    t = column(ts, "t")
    dt_sample = plan.sample_ms / 1000
    ebs = parse_emergency_brakings(out / "sumo.log")
    colls = parse_collisions(out / "collisions.xml")
    fuel_mL = float(np.nansum(column(ts, "fuel_mL_s_total")) * dt_sample)
    vkm = rec.vehicle_km(light_duty_only=True)
    emissions, emission_warning = _emissions(rec, ts, dt_sample)
    safety, safety_warning = safety_part(ts, dt_sample, ctrl)
    present = column(ts, "n_veh") > 0
    means = {k: _nan_stat(np.mean, column(ts, k)[present])
             for k in ("ttci_mean", "speed_sd", "fuel_mL_s_mean", "co2_mg_s_mean",
                       "nox_mg_s_mean", "n_platoons", "platoon_mean_size")}
    eb_veh: dict[str, int] = {}
    for vid, _d, _t in ebs:
        eb_veh[vid] = eb_veh.get(vid, 0) + 1
    last = np.flatnonzero(present)
    n_veh = column(ts, "n_veh")
    return {
        "summary_version": SUMMARY_VERSION,
        "complete": res.complete,
        "error": res.error,
        "end_reason": res.end_reason,
        "scenario": f"{plan.scenario.cfg.parent.name}/{plan.scenario.cfg.name}",
        "policy": given_name(cfg.policy),
        "policy_used": policy_used(plan.policy, cfg.policy, cfg.dynamics.value),
        # the oracle's objective, profile and v_e rule, and its round counters (only in an
        # oracle run's summary: the other runs' summaries stay as they were)
        **({"oracle": {**plan.policy.record(), **(ctrl.oracle_counters() if ctrl else {})}}
           if is_oracle(plan.policy) else {}),
        "dynamics": cfg.dynamics.value,
        "sumo_seed": plan.sumo_seed,
        "simulated_until_s": round(res.t_end, 6),
        "n_samples": len(ts),
        "sample_interval_s": dt_sample,
        "n_vehicles": len(rec.vehicle_ids),
        "vehicles": {
            "definition": "every aggregate is over the vehicles present in the sample; samples "
                          "without vehicles have no aggregates and count in no peak or mean",
            "seen": len(rec.vehicle_ids),
            "max_present": int(np.nanmax(n_veh)) if len(ts) else 0,
            "samples_without_vehicles": int(np.count_nonzero(~present)),
            "last_sample_with_vehicles_s": float(t[last[-1]]) if last.size else None,
            "first_arrival_s": res.first_arrival_s,
            "network_emptied_s": res.emptied_s,
        },
        "types": plan.catalog.summary(),
        "vehicle_counts": vehicle_counts(ctrl.vehicle_types() if ctrl else {}),
        "type_map": plan.type_map.source or None,
        "unmapped": cfg.unmapped,
        "warnings": list(plan.warnings) + emission_warning + safety_warning,
        **_disturbance_part(cfg, res.disturbance, ts, t, rec.v_recovery),
        "peaks_whole_run": _peaks(ts, np.ones(len(ts), dtype=bool)),
        "means_whole_run": means,
        "min_gap_m": _nan_stat(np.min, column(ts, "gap_min")),
        "min_speed_mps": _nan_stat(np.min, column(ts, "speed_min")),
        "safety": safety,
        "platoons": {
            "max_size": int(np.nanmax(column(ts, "platoon_max_size"))) if len(ts) else 0,
            "final_count": int(column(ts, "n_platoons")[-1]) if len(ts) else 0,
            "final_mean_size": float(column(ts, "platoon_mean_size")[-1]) if len(ts) else 0.0,
        },
        "energy": {
            "fuel_total_mL": fuel_mL,
            "co2_total_g": float(np.nansum(column(ts, "co2_mg_s_total")) * dt_sample / 1000),
            "nox_total_g": float(np.nansum(column(ts, "nox_mg_s_total")) * dt_sample / 1000),
            "vehicle_km": vkm,
            "fuel_mL_per_vehicle_km": fuel_mL / vkm if vkm > 0 else None,
            "fuel_L_per_100km": fuel_mL / vkm / 10.0 if vkm > 0 else None,
        },
        "emissions": emissions,
        "collisions": {
            "count": len(colls),
            "vehicles": sorted({v for _t, a, b in colls for v in (a, b)}),
            "first": [{"time": a, "collider": b, "victim": c} for a, b, c in colls[:10]],
        },
        "emergency_brakings": {
            "count": len(ebs),
            "vehicles": len(eb_veh),
            "max_decel_mps2": max((d for _v, d, _t in ebs), default=None),
            "first": [{"vehicle": v, "decel": d, "time": tt} for v, d, tt in ebs[:10]],
        },
        "faults": ctrl.faults.summary() if ctrl and ctrl.faults else None,
        # multi-lane roads only (sumo.lanes): lane changes, cut-ins, splits, per-lane platoons
        **({"lanes": lane_summary(ctrl, rec, res)}
           if ctrl and ctrl.lanes is not None else {}),
        "control": {
            "rounds": ctrl.n_rounds if ctrl else 0,
            "policy_calls": ctrl.n_policy_calls if ctrl else 0,
            "policy_calls_reused": ctrl.n_policy_reused if ctrl else 0,
            "policy_calls_same_decisions": ctrl.n_same_decisions if ctrl else 0,
            "pattern_commands": ctrl.n_commands if ctrl else 0,
            "paper_accel_clipped": ctrl.n_clipped if ctrl else 0,
            "paper_speed_capped": ctrl.n_speed_capped if ctrl else 0,
            "paper_safety_capped": ctrl.n_safety_capped if ctrl else 0,
            "paper_brake_clipped": ctrl.n_brake_clipped if ctrl else 0,
            "paper_law_steps": ctrl.n_law_steps if ctrl else 0,
        },
    }




def lane_summary(ctrl, rec: Recorder, res: LoopResult) -> dict:
    """The ``lanes`` section of a multi-lane run: the controller's lane counters
    (``sumo.lanes``) and, per lane, the sampled metrics (same-lane TTCI, speed SD, smallest
    gap) and the flow at the detector (``runner.detector_position``)."""
    out = ctrl.lanes.summary(ctrl.cfg.control_interval_s)
    span = max(float(res.t_end), 1e-9)
    out["scripted_lane_changes"] = res.events.done if res.events is not None else []
    out["flow_detector_m"] = rec.detector_m
    out["flow_veh_h"] = {str(k): round(n * 3600.0 / span, 3)
                         for k, n in sorted(rec.crossings.items())}
    out["flow_veh_h_total"] = round(sum(rec.crossings.values()) * 3600.0 / span, 3)
    if rec.lane_chunks:
        rows = np.concatenate(rec.lane_chunks)
        for key, d in out["per_lane"].items():
            r = rows[rows[:, 1] == int(key)]
            if not len(r):
                continue
            d["ttci_mean"] = round(float(np.mean(r[:, 5])), 6)
            d["ttci_max"] = round(float(np.max(r[:, 6])), 6)
            d["speed_sd_mean"] = round(float(np.mean(r[:, 4])), 6)
            g = r[:, 7][np.isfinite(r[:, 7])]
            d["gap_min_m"] = round(float(g.min()), 3) if g.size else None
    return out
