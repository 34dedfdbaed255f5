"""``platoonctl run``: one co-simulation, from a scenario to a run directory.

Run directory: config.json (resolved RunConfig + scenario facts), summary.json, timeseries
.parquet/.csv, speeds.parquet, positions.parquet, fcd.xml (SUMO's FCD with vehicle params
platoonctl.type/pattern/platoon/z), collisions.xml, sumo.log (SUMO's messages, warnings
included), sumo.stderr.

summary.json is a pure function of the inputs (no wall-clock, no absolute paths), so the same
seed gives an identical file.
"""

from __future__ import annotations

import json
import os
import re
import signal
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field, fields, replace
from pathlib import Path

import numpy as np

from platoonctl.core.faults import FaultConfig
from platoonctl.core.models import ModelParams
from platoonctl.core.topology import Bridging
from platoonctl.errors import Interrupted, PlatoonctlError, ScenarioError
from platoonctl.policy.base import Policy, resolve_policy
from platoonctl.sumo.controller import (
    FCD_PARAMS,
    ControllerConfig,
    Dynamics,
    LeaderProfile,
    PlatoonController,
)
from platoonctl.sumo.recorder import Recorder, column
from platoonctl.sumo.scenario import REQUIRED_VTYPES


def _default_scenario() -> Path:
    """sumo_scenarios/default of the working directory, else of the source checkout."""
    local = Path("sumo_scenarios") / "default"
    return local if local.is_dir() else (
        Path(__file__).resolve().parents[2] / "sumo_scenarios" / "default")


DEFAULT_SCENARIO = _default_scenario()
SUMMARY_VERSION = 1
#: between full state reads the run loop derives positions from speeds (Euler); resync period.
#: The derivation is bit-exact (tests/sumo/test_scenarios.py), so this is only a safety net; at
#: 1 s it cost 10 % of a 1000-vehicle run at a 0.1 s step (a position getter every 10th step)
RESYNC_MS = 10_000


@dataclass(frozen=True)
class RecoveryRule:
    """Recovered when every vehicle is within tol_mps of v_ref and stays so for hold_s."""

    tol_mps: float = 0.1
    hold_s: float = 10.0


@dataclass(frozen=True)
class RunConfig:
    scenario: Path = DEFAULT_SCENARIO
    policy: str = "ps2"
    dynamics: Dynamics = Dynamics.SUMO
    control_interval_s: float = 0.1
    sample_interval_s: float | None = None  # None = every step
    seed: int | None = None  # SUMO --seed; None = the scenario's
    out: Path | None = None
    end_s: float | None = None  # None = the scenario's end
    fcd_period_s: float = 0.1  # 0 = no FCD
    disturbance_start_s: float | None = None  # None = scenario.json suggestion or 600
    disturbance_decel: float = 1.0
    disturbance_duration_s: float = 3.0
    v_ref: float = 20.0
    l_max: int | None = None
    comm_range_m: float = 300.0
    bridging: Bridging = Bridging.TABLE2
    headway_ramp_s_per_s: float = 0.05
    recovery: RecoveryRule = field(default_factory=RecoveryRule)
    chunk_samples: int = 2000
    write_wide: bool = True
    # V2V/sensing faults; default none (FaultConfig()); None = no fault machinery at all
    faults: FaultConfig | None = field(default_factory=FaultConfig)

    def __post_init__(self) -> None:
        object.__setattr__(self, "scenario", Path(self.scenario))
        if self.out is not None:
            object.__setattr__(self, "out", Path(self.out))
        object.__setattr__(self, "dynamics", Dynamics(self.dynamics))
        object.__setattr__(self, "bridging", Bridging(self.bridging))

        def pos(name: str, v: float | None, allow_none: bool = False, zero: bool = False):
            if v is None and allow_none:
                return
            ok = v is not None and np.isfinite(v) and (v >= 0 if zero else v > 0)
            if not ok:
                raise ValueError(f"{name}: must be {'>= 0' if zero else '> 0'}, got {v!r}")

        pos("control_interval", self.control_interval_s)
        pos("sample_interval", self.sample_interval_s, allow_none=True)
        pos("end", self.end_s, allow_none=True)
        pos("fcd_period", self.fcd_period_s, zero=True)
        pos("disturbance_start", self.disturbance_start_s, allow_none=True, zero=True)
        pos("disturbance_decel", self.disturbance_decel, zero=True)
        pos("disturbance_duration", self.disturbance_duration_s, zero=True)
        pos("v_ref", self.v_ref)
        pos("range", self.comm_range_m, zero=True)
        pos("headway_ramp", self.headway_ramp_s_per_s, zero=True)
        if self.seed is not None and (int(self.seed) != self.seed or self.seed < 0):
            raise ValueError(f"seed: must be an integer >= 0, got {self.seed!r}")
        if self.l_max is not None and self.l_max < 2:
            raise ValueError(f"l_max: must be >= 2, got {self.l_max!r}")
        if self.chunk_samples < 1:
            raise ValueError(f"chunk_samples: must be >= 1, got {self.chunk_samples!r}")

    def to_json(self) -> dict:
        d = asdict(self)
        for k, v in d.items():
            if isinstance(v, Path):
                d[k] = str(v)
            elif hasattr(v, "value"):
                d[k] = v.value
        return d


def _ms(name: str, value: float, step_ms: int) -> int:
    ms = value * 1000.0
    if abs(ms - round(ms)) > 1e-6 or round(ms) % step_ms:
        raise ValueError(
            f"{name}: {value:g} s is not a whole multiple of the step length {step_ms / 1000:g} s")
    return round(ms)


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
    """Seconds from the disturbance start until all vehicles are within rule.tol of v_ref
    for rule.hold_s (searched from when the leader is back at v_ref); None if never."""
    if len(t) == 0 or t[-1] < leader_back:
        return None
    ok = dev < rule.tol_mps
    # time of the next not-ok sample at or after each index (inf if none)
    bad_t = np.where(ok, np.inf, t)
    next_bad = np.minimum.accumulate(bad_t[::-1])[::-1]
    cand = (t >= leader_back - 1e-9) & ok & (np.minimum(next_bad, t[-1] + 1e-9) - t >= rule.hold_s)
    idx = np.flatnonzero(cand)
    return float(round(t[idx[0]] - start, 6)) if idx.size else None


def _peaks(ts: np.ndarray, mask: np.ndarray) -> dict[str, float | None]:
    keys = ("ttci_mean", "ttci_max", "speed_sd", "fuel_mL_s_mean", "co2_mg_s_mean",
            "nox_mg_s_mean", "dev_max")
    out: dict[str, float | None] = {}
    for k in keys:
        col = column(ts, k)[mask]
        out[k] = float(np.nanmax(col)) if col.size else None
    return out


def build_summary(cfg: RunConfig, rec: Recorder, profile: LeaderProfile, dt_sample: float,
                  complete: bool, t_end: float, out: Path, ctrl: PlatoonController | None,
                  error: str | None, scenario_label: str) -> dict:
    ts = rec.timeseries()
    t = column(ts, "t")
    after = t >= profile.start_s
    ebs = parse_emergency_brakings(out / "sumo.log")
    colls = parse_collisions(out / "collisions.xml")
    fuel_mL = float(np.nansum(column(ts, "fuel_mL_s_total")) * dt_sample)
    vkm = rec.vehicle_km()
    means = {k: (float(np.nanmean(column(ts, k))) if len(ts) else None)
             for k in ("ttci_mean", "speed_sd", "fuel_mL_s_mean", "co2_mg_s_mean",
                       "nox_mg_s_mean", "n_platoons", "platoon_mean_size")}
    pre = t < profile.start_s
    eb_veh: dict[str, int] = {}
    for vid, _d, _t in ebs:
        eb_veh[vid] = eb_veh.get(vid, 0) + 1
    return {
        "summary_version": SUMMARY_VERSION,
        "complete": complete,
        "error": error,
        "scenario": scenario_label,
        "policy": cfg.policy if "/" not in cfg.policy else Path(cfg.policy).name,
        "dynamics": cfg.dynamics.value,
        "simulated_until_s": round(t_end, 6),
        "n_samples": len(ts),
        "sample_interval_s": dt_sample,
        "n_vehicles": len(rec.vehicle_ids),
        "disturbance": {"start_s": profile.start_s, "decel_mps2": profile.decel,
                        "duration_s": profile.duration_s, "leader_back_s": profile.end_s},
        "recovery": {
            "definition": f"all vehicles within {cfg.recovery.tol_mps} m/s of v_ref="
                          f"{cfg.v_ref} m/s for {cfg.recovery.hold_s} s, measured from the "
                          "disturbance start",
            "time_s": recovery_time(t, column(ts, "dev_max"), profile.start_s, profile.end_s,
                                    cfg.recovery),
            "dev_max_before_disturbance_mps": (float(column(ts, "dev_max")[pre][-1])
                                               if pre.any() else None),
        },
        "peaks_after_disturbance": _peaks(ts, after),
        "peaks_whole_run": _peaks(ts, np.ones(len(ts), dtype=bool)),
        "means_whole_run": means,
        "min_gap_m": float(np.nanmin(column(ts, "gap_min"))) if len(ts) else None,
        "min_speed_mps": float(np.nanmin(column(ts, "speed_min"))) if len(ts) else None,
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
        "control": {
            "rounds": ctrl.n_rounds if ctrl else 0,
            "pattern_commands": ctrl.n_commands if ctrl else 0,
            "paper_accel_clipped": ctrl.n_clipped if ctrl else 0,
        },
    }


def _atomic_json(path: Path, data: dict) -> None:
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_text(json.dumps(data, indent=2, sort_keys=False) + "\n")
    os.replace(tmp, path)


# ------------------------------------------------------------------------------ the run


@dataclass
class RunResult:
    out: Path
    summary: dict
    wall_s: float


def run(cfg: RunConfig, listeners: Sequence[Callable[[float], None]] = (),
        progress: bool = True, policy: Policy | None = None,
        out_dir: Path | None = None) -> RunResult:
    """Run one co-simulation; KeyboardInterrupt (Ctrl-C, SIGTERM) flushes and re-raises.

    ``listeners`` are called with the simulated time after every step; ``policy`` overrides
    ``cfg.policy`` with a Policy object (library use; cfg.policy is then only a label);
    ``out_dir`` is where to write (the CLI's ``DIR.partial``; default cfg.out)."""
    from platoonctl.sumo.adapter import SumoAdapter, TraCIException, VehicleState, preflight

    files = preflight(cfg.scenario, REQUIRED_VTYPES)
    policy = policy if policy is not None else resolve_policy(cfg.policy)
    meta_path = files.cfg.parent / "scenario.json"
    meta = json.loads(meta_path.read_text()) if meta_path.is_file() else {}
    start = cfg.disturbance_start_s
    if start is None:
        start = float(meta.get("disturbance_start_s", 600.0))
    profile = LeaderProfile(cfg.v_ref, start, cfg.disturbance_decel, cfg.disturbance_duration_s)
    step_ms = round(files.step_length_s * 1000)
    if step_ms < 1:
        raise ScenarioError(f"{files.cfg}: step-length must be >= 0.001 s")
    end_s = cfg.end_s or files.end_s
    if end_s is None:
        raise ValueError("end: the scenario has no <end>; give --end")
    if cfg.disturbance_start_s is not None and cfg.disturbance_start_s >= end_s:
        raise ValueError(f"disturbance_start: {cfg.disturbance_start_s:g} s is not before the "
                         f"run's end {end_s:g} s")
    ctrl_ms = _ms("control_interval", cfg.control_interval_s, step_ms)
    sample_ms = _ms("sample_interval", cfg.sample_interval_s or step_ms / 1000, step_ms)
    if cfg.fcd_period_s:
        _ms("fcd_period", cfg.fcd_period_s, step_ms)
    n_steps = round(end_s * 1000) // step_ms

    from platoonctl.outdir import unique_name

    out = out_dir or cfg.out or Path("runs") / unique_name(
        f"{files.cfg.parent.name}_{policy.name if hasattr(policy, 'name') else 'policy'}_"
        f"{cfg.dynamics.value}")
    try:
        out.mkdir(parents=True, exist_ok=True)
        (out / ".write_test").write_text("")
        (out / ".write_test").unlink()
    except OSError as exc:
        raise PlatoonctlError(f"out: cannot write to {out} ({exc.strerror})") from None
    for stale in ("timeseries.csv", "summary.json"):
        (out / stale).unlink(missing_ok=True)

    args = ["-c", str(files.cfg), "--end", f"{end_s:g}",
            "--log", str(out / "sumo.log"), "--collision-output", str(out / "collisions.xml"),
            "--collision.action", "warn", "--collision.mingap-factor", "0",
            "--time-to-teleport", "-1", "--no-step-log", "true"]
    if cfg.seed is not None:
        args += ["--seed", str(cfg.seed)]
    if cfg.fcd_period_s:
        args += ["--fcd-output", str(out / "fcd.xml"), "--device.fcd.period",
                 f"{cfg.fcd_period_s:g}", "--fcd-output.params", ",".join(FCD_PARAMS)]
    params = ModelParams()
    ccfg = ControllerConfig(dynamics=cfg.dynamics, control_interval_s=cfg.control_interval_s,
                            l_max=cfg.l_max, comm_range_m=cfg.comm_range_m,
                            bridging=cfg.bridging, headway_ramp_s_per_s=cfg.headway_ramp_s_per_s,
                            params=params, faults=cfg.faults)
    _atomic_json(out / "config.json", {
        "run": cfg.to_json(), "resolved": {
            "scenario_cfg": str(files.cfg), "step_length_s": step_ms / 1000, "end_s": end_s,
            "sample_interval_s": sample_ms / 1000, "disturbance_start_s": start,
            "policy_scheme": getattr(policy, "scheme", "ps2").value
            if hasattr(getattr(policy, "scheme", None), "value") else "ps2",
            "sumo_args": args, "model_params": asdict(params),
            "controller": {f.name: (getattr(ccfg, f.name).value
                                    if hasattr(getattr(ccfg, f.name), "value")
                                    else getattr(ccfg, f.name))
                           for f in fields(ccfg) if f.name not in ("params", "faults")},
        }, "scenario_meta": meta})

    adapter = SumoAdapter()
    rec = Recorder(out, cfg.v_ref, params.length_m, cfg.chunk_samples, cfg.write_wide)
    ctrl: PlatoonController | None = None
    complete = False
    error: str | None = None
    t_now = 0.0
    wall0 = time.perf_counter()
    old_term = signal.getsignal(signal.SIGTERM)

    def _term(_sig, _frm):
        raise Interrupted(signal.SIGTERM)

    in_main = _is_main_thread()
    if in_main:
        signal.signal(signal.SIGTERM, _term)
    bar = None
    try:
        adapter.start(args, stderr_path=out / "sumo.stderr")
        ctrl = PlatoonController(adapter, policy, ccfg, profile)
        if progress:
            from tqdm import tqdm

            bar = tqdm(total=round(end_s), unit="sim-s", file=adapter.console(),
                       desc=f"{policy.name if hasattr(policy, 'name') else 'policy'}/"
                            f"{cfg.dynamics.value}", dynamic_ncols=True, leave=True)
        dt = step_ms / 1000
        last_leader_cmd = None
        lead_lo, lead_hi = profile.start_s - 2 * dt, profile.end_s + 2 * dt
        bar_next = 1000
        ids: list[str] = []
        prev_ms, prev_ids, prev_speed, prev_pos = -1, None, None, None
        euler = not files.ballistic
        full_ms = -RESYNC_MS
        # the hot loop: locals only, one SUMO step, and state reads only when needed
        step = adapter.raw_step
        departed, arrived, teleported, get_speed = adapter.hot_path()
        fromiter, f64 = np.fromiter, np.float64
        stale = True  # the id list must be (re)read
        every_step = cfg.dynamics == Dynamics.PAPER
        cbs = tuple(listeners)
        for k in range(1, n_steps + 1):
            step()
            t_ms = k * step_ms
            t_now = t_ms / 1000
            if departed() or arrived() or teleported():  # adapter.fleet_changed, inlined
                stale = True
            sample = t_ms % sample_ms == 0
            if sample or every_step or t_ms % ctrl_ms == 0 or ctrl.topology is None:
                if stale:
                    ids = list(adapter.vehicle_ids())
                    stale = False
                follows = prev_ms == t_ms - step_ms and prev_ids is ids
                if follows and euler and t_ms - full_ms < RESYNC_MS:
                    # one getter per vehicle: SUMO's Euler update is x += v dt and a = dv/dt,
                    # reproduced bit for bit (tested); positions are re-read every RESYNC_MS
                    spd = fromiter(map(get_speed, ids), f64, len(ids))  # read_speeds
                    state = VehicleState(ids, prev_pos + spd * dt, spd, (spd - prev_speed) / dt)
                else:
                    full_ms = t_ms
                    state = adapter.read_state(ids, with_accel=sample and not follows)
                    if follows and state.ids is ids:
                        state.accel = (state.speed - prev_speed) / dt
                    elif sample and follows:
                        state = adapter.read_state(ids, with_accel=True)
                ids = state.ids
                prev_ms, prev_ids, prev_speed, prev_pos = t_ms, ids, state.speed, state.pos
                ctrl.update(t_now, state, dt)
                if sample:
                    rec.sample(t_now, state.ids, state.pos, state.speed, state.accel,
                               ctrl.topology)
            if (lead_lo <= t_now <= lead_hi or last_leader_cmd is None) and ctrl.leader_id:
                v_cmd = profile.speed_at(t_now + dt)
                if v_cmd != last_leader_cmd:
                    adapter.set_speed(ctrl.leader_id, v_cmd)
                    last_leader_cmd = v_cmd
            if cbs:
                for cb in cbs:
                    cb(t_now)
            if bar is not None and t_ms >= bar_next:
                bar.update(round(t_ms / 1000) - bar.n)
                bar_next = t_ms + 1000
        complete = True
    except KeyboardInterrupt as exc:
        how = f" by {exc.signame}" if isinstance(exc, Interrupted) else ""
        error = f"interrupted{how} at t={t_now:g} s"
        if isinstance(exc, Interrupted):  # the CLI prints it, in its one line
            exc.detail = f" at t={t_now:g} s"  # type: ignore[attr-defined]
        else:
            print(f"{error}: partial outputs in {out}/ (summary.json complete=false)",
                  file=adapter.console() if adapter.running else sys.stderr)
        raise
    except TraCIException as exc:
        error = f"SUMO error at t={t_now:g} s: {' '.join(str(exc).split())}"
        raise PlatoonctlError(error) from None
    except PlatoonctlError as exc:  # SUMO refused to start (all its error lines)
        error = str(exc)
        raise
    finally:
        if bar is not None:
            bar.close()
        try:
            rec.close()
        finally:
            adapter.close()
            if in_main:
                signal.signal(signal.SIGTERM, old_term)
        summary = build_summary(cfg, rec, profile, sample_ms / 1000, complete, t_now, out, ctrl,
                                error, f"{files.cfg.parent.name}/{files.cfg.name}")
        _atomic_json(out / "summary.json", summary)
    return RunResult(out, summary, time.perf_counter() - wall0)


def _is_main_thread() -> bool:
    import threading

    return threading.current_thread() is threading.main_thread()


def with_overrides(cfg: RunConfig, **kw) -> RunConfig:
    return replace(cfg, **kw)

