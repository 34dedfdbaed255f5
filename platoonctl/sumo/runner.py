"""``platoonctl run``: one co-simulation, from a scenario to a run directory.

Phases of ``run`` (each one function): ``plan_run`` reads and checks everything (scenario,
types, policy, disturbance, times; nothing written) -> ``make_run_dir`` chooses/creates the run
directory -> ``write_inputs`` writes the derived pattern vTypes and config.json and lets SUMO
check the scenario with them -> ``simulate`` (the loop) -> ``record_error`` / ``finish``
(summary.json).

Run directory: config.json (resolved RunConfig + scenario facts), summary.json, timeseries
.parquet/.csv, speeds.parquet, positions.parquet, platoonctl.vtypes.add.xml (the derived
pattern vTypes), fcd.xml (SUMO's FCD with vehicle params platoonctl.type/pattern/platoon/z),
collisions.xml, sumo.log (SUMO's messages, warnings included), sumo.stderr; startup.json (the
start-up wall time, only when PLATOONCTL_T0 is set: tools/bench_run.py).

summary.json is a pure function of the inputs (no wall-clock, no absolute paths), so the same
seed gives an identical file.
"""

from __future__ import annotations

import os
import signal
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, fields
from pathlib import Path
from types import FrameType
from typing import TYPE_CHECKING, Any

import numpy as np

from platoonctl import atomic
from platoonctl.core.models import ModelParams
from platoonctl.core.speeds import V_RECOVERY_NO_DISTURBANCE_MS
from platoonctl.core.types import VehicleType
from platoonctl.errors import Interrupted, PlatoonctlError, PolicyError, ScenarioError
from platoonctl.policy.base import (
    Policy,
    as_policy,
    dynamics_warning,
    is_oracle,
    oracle_warning,
    policy_stem,
    resolve_policy,
)
from platoonctl.sumo.controller import (
    FCD_PARAMS,
    ControllerConfig,
    Dynamics,
    Fleet,
    LeaderProfile,
    PlatoonController,
    check_policy,
)
from platoonctl.sumo.events import EventPlayer, parse_events
from platoonctl.sumo.inputs import Scenario, read_scenario, vehicle_ids_known
from platoonctl.sumo.plugin import VTYPES_FILE
from platoonctl.sumo.recorder import Recorder, write_vehicles
from platoonctl.sumo.run_types import (
    DisturbanceRun,
    DisturbanceSpec,
    LoopResult,
    Plan,
    RunConfig,
)
from platoonctl.sumo.summary import (  # noqa: F401  (re-exported)
    SUMMARY_VERSION,
    build_summary,
    parse_collisions,
    parse_emergency_brakings,
    recovery_time,
)
from platoonctl.sumo.vtypes import (
    Catalog,
    TypeMap,
    derived_vtypes_xml,
    resolve_types,
)

if TYPE_CHECKING:
    from platoonctl.sumo.adapter import VehicleState
    from platoonctl.sumo.check import PendingCheck

#: SUMO's default --seed (used when neither the option nor the cfg sets one)
SUMO_DEFAULT_SEED = 23423
#: run-directory files a failed disturbance leaves out (the run's bulk; the summary, config
#: and SUMO's log stay)
BULK_OUTPUTS = ("fcd.xml", "speeds.parquet", "positions.parquet", "roles.parquet",
                "vehicles.parquet", "timeseries.parquet", "timeseries.csv")


class DisturbanceError(ScenarioError):
    """The disturbance vehicle is not on the road when the disturbance starts (bad input
    found while running: the run's bulky outputs are removed)."""
#: the paper's models, which the analytic capacity and G_h assume, per type
PAPER_MODEL = {VehicleType.HV: "IDM", VehicleType.CHV: "IDM", VehicleType.AV: "ACC",
               VehicleType.CAV: "ACC"}


#: between full state reads the run loop derives positions from speeds (Euler); resync period.
#: The derivation is bit-exact (tests/sumo/test_scenarios.py), so this is only a safety net; at
#: 1 s it cost 10 % of a 1000-vehicle run at a 0.1 s step (a position getter every 10th step)
RESYNC_MS = 10_000


def _ms(name: str, value: float, step_ms: int) -> int:
    ms = value * 1000.0
    if abs(ms - round(ms)) > 1e-6 or round(ms) % step_ms:
        raise ValueError(
            f"{name}: {value:g} s is not a whole multiple of the step length {step_ms / 1000:g} s")
    return round(ms)


# ------------------------------------------------------------------------------ phase 1: plan


def _disturbance_spec(cfg: RunConfig, sc: Scenario) -> DisturbanceSpec | None:
    vid, source = cfg.disturbance_vehicle, "option"
    if vid is None:
        vid, source = sc.meta.get("disturbance_vehicle"), "scenario.json"
        if vid is None and "disturbance_start_s" in sc.meta:
            vid = "first"  # shipped scenarios written before the field existed
    if vid is None or vid == "none":
        return None
    if vid != "first" and not vehicle_ids_known(sc, vid):
        raise ScenarioError(f"disturbance: vehicle {vid!r} never departs (no <vehicle>/<trip> "
                            "of that id and no <flow> that makes it)")
    start = cfg.disturbance_start_s
    if start is None:
        start = float(sc.meta.get("disturbance_start_s", 600.0))
    depart = next((d.depart for d in sc.demand if d.kind != "flow" and d.id == vid), None)
    try:
        depart_s = float(depart) if depart is not None else None
    except ValueError:  # "triggered", "containerTriggered", "begin", ...
        depart_s = None
    if depart_s is not None and depart_s > start:
        raise ScenarioError(f"disturbance: vehicle {vid!r} departs at {depart_s:g} s, after the "
                            f"disturbance start ({start:g} s): it is not yet inserted then")
    # validates decel/duration against --v-ref now; the run uses the measured speed at start
    LeaderProfile(cfg.v_recovery or 1e9, start, cfg.disturbance_decel, cfg.disturbance_duration_s)
    return DisturbanceSpec(vid, start, source)


def _model_notes(catalog: Catalog) -> list[str]:
    """Uncontrolled vehicles whose model is not the paper's (the analytics assume it)."""
    notes = []
    for vt, t in sorted(catalog.resolution.vtype_class.items()):
        model = catalog.vtypes[vt].cf_model if vt in catalog.vtypes else "?"
        if t in (VehicleType.AV, VehicleType.HV) and model != PAPER_MODEL[t]:
            notes.append(f"vType {vt!r} ({t.name}) drives {model}, not the paper's "
                         f"{PAPER_MODEL[t]}: analytic capacity / G_h assume {PAPER_MODEL[t]}")
    return notes


def _check_multi_lane(policy: Policy, cfg: RunConfig) -> None:
    """What a multi-lane corridor does not host (yet): one line before any work."""
    if is_oracle(policy):
        raise PolicyError("policy oracle: solves one lane sequence; this scenario has "
                          "multi-lane edges (run ps1, ps2, none or a trained policy)")
    if cfg.faults is not None and cfg.faults.enabled:
        raise ValueError("faults: V2V/sensing faults run on single-lane roads only; this "
                         "scenario has multi-lane edges")


def plan_run(cfg: RunConfig, policy: Policy | None = None) -> Plan:
    sc = read_scenario(cfg.scenario)
    policy = (as_policy(policy) if policy is not None
              else resolve_policy(cfg.policy, cfg.dynamics.value, cfg.model))
    tmap = TypeMap.parse(cfg.type_map)
    res = resolve_types(sc, tmap, cfg.unmapped)
    catalog = Catalog(res, sc.vtypes, tmap)
    step_ms = round(sc.step_length_s * 1000)
    if step_ms < 1:
        raise ScenarioError(f"{sc.cfg}: step-length must be >= 0.001 s")
    end_s = cfg.end_s or sc.end_s
    if end_s is None:
        raise ValueError("end: the scenario has no <end>; give --end")
    ctrl_ms = _ms("control_interval", cfg.control_interval_s, step_ms)
    sample_ms = _ms("sample_interval", cfg.sample_interval_s or step_ms / 1000, step_ms)
    if cfg.fcd_period_s:
        _ms("fcd_period", cfg.fcd_period_s, step_ms)
    if cfg.disturbance_start_s is not None and cfg.disturbance_start_s >= end_s:
        raise ValueError(f"disturbance_start: {cfg.disturbance_start_s:g} s is not before the "
                         f"run's end {end_s:g} s")
    dist = _disturbance_spec(cfg, sc)
    params = ModelParams()
    ccfg = ControllerConfig(dynamics=cfg.dynamics, control_interval_s=cfg.control_interval_s,
                            l_max=cfg.l_max, comm_range_m=cfg.comm_range_m,
                            bridging=cfg.bridging, headway_ramp_s_per_s=cfg.headway_ramp_s_per_s,
                            params=params, faults=cfg.faults, lane_change=cfg.lane_change)
    check_policy(policy, ccfg)  # before anything is written (the controller checks it too)
    if sc.road.multi_lane:
        _check_multi_lane(policy, cfg)
    parse_events(sc.meta, str(sc.cfg.parent / "scenario.json"))  # bad entries: before any work
    seed = cfg.seed if cfg.seed is not None else (sc.seed if sc.seed is not None
                                                  else SUMO_DEFAULT_SEED)
    return Plan(sc, policy, catalog, tmap, dist, params, ccfg, step_ms, ctrl_ms, sample_ms,
                float(end_s), round(end_s * 1000) // step_ms, int(seed),
                (*sc.warnings, *res.warnings, *_model_notes(catalog),
                 *filter(None, [dynamics_warning(policy.trained_on, cfg.dynamics.value,
                                                    policy.label),
                                oracle_warning(policy, cfg.dynamics.value)])))


# ------------------------------------------------------------------------------ phase 2: dir


def make_run_dir(cfg: RunConfig, plan: Plan, out_dir: Path | None = None) -> Path:
    """Choose and create the run directory (probed for writing; stale results removed).

    ``out_dir`` (the CLI's ``DIR.partial``) wins over ``cfg.out``; the default is a new,
    never reused name (platoonctl.outdir)."""
    from platoonctl.outdir import unique_name

    out = out_dir or cfg.out or Path("runs") / unique_name(
        f"{plan.scenario.cfg.parent.name}_{policy_stem(cfg.policy)}_{cfg.dynamics.value}")
    try:
        out.mkdir(parents=True, exist_ok=True)
        (out / ".write_test").write_text("")
        (out / ".write_test").unlink()
    except OSError as exc:
        raise PlatoonctlError(f"out: cannot write to {out} ({exc.strerror})") from None
    for stale in ("timeseries.csv", "summary.json"):
        (out / stale).unlink(missing_ok=True)
    return out


# ------------------------------------------------------------------------------ phase 3: inputs


def sumo_args(cfg: RunConfig, plan: Plan, out: Path) -> list[str]:
    sc = plan.scenario
    adds = [str(p.resolve()) for p in sc.additional] + [str((out / VTYPES_FILE).resolve())]
    args = ["-c", str(sc.cfg), "--end", f"{plan.end_s:g}", "--additional-files", ",".join(adds),
            "--log", str(out / "sumo.log"), "--collision-output", str(out / "collisions.xml"),
            "--collision.action", "warn", "--collision.mingap-factor", "0",
            "--collision.check-junctions", "true",
            "--time-to-teleport", "-1", "--no-step-log", "true"]
    if cfg.seed is not None:
        args += ["--seed", str(cfg.seed)]
    if cfg.fcd_period_s:
        args += ["--fcd-output", str(out / "fcd.xml"), "--device.fcd.period",
                 f"{cfg.fcd_period_s:g}", "--fcd-output.params", ",".join(FCD_PARAMS)]
    return args


def write_inputs(cfg: RunConfig, plan: Plan, out: Path, args: list[str]) -> PendingCheck:
    """Derived pattern vTypes and config.json into the run directory; SUMO's check of them
    started (``sumo -X always`` as a subprocess: libsumo's own start does not validate
    schemas): ``wait()`` for it before libsumo starts (``run`` imports libsumo meanwhile)."""
    from platoonctl.sumo.check import start_check

    f = out / VTYPES_FILE
    atomic.write_text(f, derived_vtypes_xml(plan.scenario, plan.catalog.resolution, plan.params))
    ccfg = plan.ccfg
    scheme = plan.policy.scheme
    final = Path(cfg.out) if cfg.out is not None else out  # where the run ends up
    atomic.write_json(out / "config.json", {
        "run": cfg.to_json(), "resolved": {
            "paths": "as given, or relative to the run directory (sumo_args: `cd RUN && sumo "
                     "ARGS` repeats SUMO's side without the controller)",
            "scenario_cfg": _rel(plan.scenario.cfg, final),
            "step_length_s": plan.step_ms / 1000,
            "end_s": plan.end_s, "sample_interval_s": plan.sample_ms / 1000,
            "sumo_seed": plan.sumo_seed,
            "disturbance": asdict(plan.disturbance) if plan.disturbance else None,
            "disturbance_start_s": plan.disturbance.start_s if plan.disturbance else None,
            "types": plan.catalog.summary(), "type_map": [
                [p, t.name] for p, t in plan.type_map.entries],
            "derived_vtypes": {b: [f"{b}.{n}" for n in _pattern_names(pats)]
                               for b, pats in plan.catalog.resolution.bases},
            "road": {"edges": list(plan.scenario.road.edges),
                     "length_m": plan.scenario.road.length_m},
            "warnings": list(plan.warnings),
            "policy_scheme": scheme.value,
            "sumo_args": recorded_args(args, out, final), "model_params": asdict(plan.params),
            "controller": {f.name: (getattr(ccfg, f.name).value
                                    if hasattr(getattr(ccfg, f.name), "value")
                                    else getattr(ccfg, f.name))
                           for f in fields(ccfg) if f.name not in ("params", "faults")},
        }, "scenario_meta": plan.scenario.meta})
    sc = plan.scenario
    return start_check(sc.cfg, ["--additional-files", args[args.index("--additional-files") + 1]],
                       files=[sc.cfg, sc.net, *sc.routes, *sc.additional, f])


def _rel(path: Path | str, run_dir: Path) -> str:
    """``path`` relative to the run directory ``run_dir`` (true after the .partial rename)."""
    return os.path.relpath(Path(path).resolve(), Path(run_dir).resolve())


#: the options of ``sumo_args`` whose value is a file (or a comma-separated list of files)
PATH_OPTIONS = frozenset({"-c", "--additional-files", "--log", "--collision-output",
                          "--fcd-output"})


def recorded_args(args: list[str], work: Path, final: Path) -> list[str]:
    """SUMO's arguments as config.json records them: files of the run directory by their
    name, every other file relative to the final run directory."""
    work_abs = work.resolve()
    out = list(args)
    for k in range(1, len(args)):
        if args[k - 1] in PATH_OPTIONS:
            files = [Path(x).resolve() for x in args[k].split(",")]
            out[k] = ",".join(f.name if f.parent == work_abs else _rel(f, final) for f in files)
    return out


def _pattern_names(pats: tuple[int, ...]) -> list[str]:
    from platoonctl.core.types import PATTERN_NAMES

    return [PATTERN_NAMES[p] for p in pats]


# ------------------------------------------------------------------------------ phase 4: loop


def _start_profile(cfg: RunConfig, dist: DisturbanceRun, v0: float) -> LeaderProfile:
    try:
        return LeaderProfile(v0, dist.start_s, cfg.disturbance_decel, cfg.disturbance_duration_s)
    except ValueError:
        raise ScenarioError(
            f"disturbance: vehicle {dist.vehicle_id!r} drives {v0:.3g} m/s at the start; "
            "decel * duration must stay below that (no stop)") from None


#: ``--disturbance first`` picks a vehicle that stays on the road this long after the dip [s]
FIRST_RECOVERY_S = 120.0


def _stays(seen: list[tuple[str, float]]) -> str:
    txt = ", ".join(f"{v} ({t:.0f} s)" for v, t in seen[:5])
    return txt + (" ..." if len(seen) > 5 else "")


class Disturber:
    """Drives the disturbance vehicle: found when it departs, the dip from its speed at the
    start (``act`` runs only from ``lo`` on: the loop compares one float per step)."""

    def __init__(self, cfg: RunConfig, spec: DisturbanceSpec, adapter, ctrl: PlatoonController,
                 dt: float, road=None, end_s: float = float("inf")) -> None:
        self.cfg, self.adapter, self.ctrl, self.dt = cfg, adapter, ctrl, dt
        self.road, self.end_s = road, end_s
        self.run = DisturbanceRun(spec.vehicle, spec.start_s, spec.source)
        self.lo = spec.start_s - 2 * dt  # first step that commands
        self.hi = float("inf")
        self.last_cmd: float | None = None
        #: called with the vehicle's measured speed when the dip starts
        self.on_start: Callable[[float], None] | None = None

    def fleet(self, new: tuple[str, ...], gone: tuple[str, ...], fleet: Fleet,
              t_now: float) -> None:
        d = self.run
        if gone and d.vehicle_id in gone:
            d.left_s = t_now
        if d.vehicle_id is None and new and d.vehicle != "first" and d.vehicle in new:
            d.vehicle_id = d.vehicle
            self.ctrl.set_leader(d.vehicle)

    def _choose(self, ids: list[str]) -> str:
        """The disturbance vehicle at the start: ``first`` = the front vehicle on the road
        now; an id must be on the road (else one line: not yet inserted / already left)."""
        d = self.run
        if d.vehicle == "first":
            if not ids:
                raise DisturbanceError(f"disturbance: no vehicle is on the road at the "
                                       f"disturbance start ({d.start_s:g} s) (first = the front "
                                       "vehicle then)")
            vid = self._first_that_stays(ids)
            d.vehicle_id = vid
            self.ctrl.set_leader(vid)
            return vid
        vid = d.vehicle_id
        if vid is None:
            why = "not yet inserted"
        elif vid not in ids:
            why = (f"it left the road at {d.left_s:g} s" if d.left_s is not None
                   else "it is not on the road (teleporting)")
        else:
            return vid
        raise DisturbanceError(f"disturbance: vehicle {d.vehicle!r} is not on the road at the "
                               f"disturbance start ({d.start_s:g} s): {why}")

    def window_s(self) -> float:
        """How long ``first``'s vehicle must stay: the dip (down and back up) and
        ``FIRST_RECOVERY_S`` of recovery after it, or to the run's end if that comes first."""
        d = self.run
        return min(2.0 * self.cfg.disturbance_duration_s + FIRST_RECOVERY_S,
                   self.end_s - d.start_s)

    def _first_that_stays(self, ids: list[str]) -> str:
        """The front-most vehicle on the road whose route keeps it on the road for the
        disturbance and its recovery window (time to its route's end at the fastest it can
        drive there: its maxSpeed or the road's highest limit x its speed factor, a lower
        bound); one line naming the front ones when none does."""
        st = self.adapter.read_state(ids, with_accel=False)
        if self.road is None:
            return st.ids[0]
        need = self.window_s()
        # the shortest stay in which a recovery can be measured: the dip and the rule's hold
        least = 2.0 * self.cfg.disturbance_duration_s + self.cfg.recovery.hold_s
        limit = max(self.road.speeds.values(), default=float("inf"))
        seen: list[tuple[str, float]] = []
        for vid, x, v in zip(st.ids, st.pos, st.speed, strict=True):
            end = self.adapter.route_end(vid, self.road.offsets)
            fast = max(v, self.adapter.top_speed(vid, limit))
            stay = (end - x) / fast if fast > 0.1 else float("inf")
            if stay >= need:
                self.run.note = (
                    f"first: {vid}, the front-most vehicle on the road that stays {need:g} s "
                    f"(the dip and {FIRST_RECOVERY_S:g} s of recovery; {stay:.0f} s to its "
                    "route's end)" + (f"; passed over {_stays(seen)}" if seen else ""))
                return vid
            seen.append((vid, stay))
        # none stays the whole window: the front-most that stays the dip and the hold (the
        # vehicles behind it see the disturbance), its recovery window cut to its stay
        k = next((k for k, (_v, t) in enumerate(seen) if t >= least), None)
        if k is not None:
            vid, stay = seen[k]
            self.run.note = (
                f"first: {vid}, the front-most vehicle on the road that stays the dip and the "
                f"recovery hold ({least:g} s; {stay:.0f} s to its route's end); none stays the "
                f"dip and {FIRST_RECOVERY_S:g} s of recovery ({need:g} s): its recovery window "
                "is cut to its stay" + (f"; passed over {_stays(seen[:k])}" if k else ""))
            return vid
        raise DisturbanceError(
            f"disturbance: no vehicle on the road at the disturbance start ({self.run.start_s:g}"
            f" s) stays for the dip and the recovery hold ({least:g} s; time to each one's "
            f"route end: {_stays(seen)}): give --disturbance VEHICLE or an earlier "
            "--disturbance-start")

    def act(self, t_now: float, ids: list[str]) -> None:
        d, a = self.run, self.adapter
        vid = d.vehicle_id
        if d.profile is None:  # the disturbance starts: from the vehicle's speed now
            vid = self._choose(ids)
            d.profile = _start_profile(self.cfg, d, float(a.hot_path()[3](vid)))
            self.hi = d.profile.end_s + 2 * self.dt
            if self.on_start is not None:
                self.on_start(d.profile.v_start)
        if t_now > self.hi or vid not in ids:
            self.lo = float("inf")  # done
            if vid in ids:
                a.set_speed(vid, -1.0)  # back to its own model
            return
        v_cmd = d.profile.speed_at(t_now + self.dt)
        if v_cmd != self.last_cmd:
            a.set_speed(vid, v_cmd)
            self.last_cmd = v_cmd


def _disturber(cfg: RunConfig, plan: Plan, adapter, ctrl: PlatoonController, rec: Recorder,
               dt: float) -> Disturber | None:
    """The run's Disturber (None without a disturbance), wired to the recorder when the
    recovery reference is the measured speed before the dip."""
    dist = None if plan.disturbance is None else Disturber(
        cfg, plan.disturbance, adapter, ctrl, dt, plan.scenario.road, plan.end_s)
    if dist is not None and cfg.v_recovery is None:
        dist.on_start = rec.set_v_recovery  # recovery reference: the measured speed before the dip
    return dist


class StateReader:
    """The loop's state reads: between full reads (every RESYNC_MS, or when the fleet or the
    step chain changed) positions and accelerations are derived from one speed getter per
    vehicle, as SUMO's Euler update does (x += v dt, a = dv/dt; bit for bit, tested)."""

    def __init__(self, adapter, get_speed: Callable[[str], float], step_ms: int,
                 euler: bool) -> None:
        from platoonctl.sumo.adapter import VehicleState

        self.adapter, self.get_speed, self.step_ms, self.euler = adapter, get_speed, step_ms, euler
        self.state_cls = VehicleState  # bound once: an import statement per read costs ~1.5 us
        self.dt = step_ms / 1000
        self.prev_ms, self.prev_ids = -1, None
        self.prev_speed: np.ndarray | None = None
        self.prev_pos: np.ndarray | None = None
        self.full_ms = -RESYNC_MS

    def read(self, t_ms: int, ids: list[str], sample: bool) -> VehicleState:
        """The state of ``ids`` at ``t_ms`` (accelerations when ``sample``; zeros else: only
        the recorder reads them)."""
        dt, prev_speed = self.dt, self.prev_speed
        follows = self.prev_ms == t_ms - self.step_ms and self.prev_ids is ids
        if follows and self.euler and t_ms - self.full_ms < RESYNC_MS:
            # one getter per vehicle: SUMO's Euler update is x += v dt and a = dv/dt,
            # reproduced bit for bit (tested); positions are re-read every RESYNC_MS.
            # Per-vehicle getters stay the cheapest read (tools/bench_reads.py)
            spd = np.fromiter(map(self.get_speed, ids), np.float64, len(ids))  # read_speeds
            state = self.state_cls(ids, self.prev_pos + spd * dt, spd,
                                   (spd - prev_speed) / dt if sample else np.zeros(len(ids)))
        else:
            self.full_ms = t_ms
            state = self.adapter.read_state(ids, with_accel=sample and not follows)
            if sample and follows and state.ids is ids:
                state.accel = (state.speed - prev_speed) / dt
            elif sample and follows:
                state = self.adapter.read_state(ids, with_accel=True)
        self.prev_ms, self.prev_ids = t_ms, state.ids
        self.prev_speed, self.prev_pos = state.speed, state.pos
        return state


def simulate(cfg: RunConfig, plan: Plan, adapter, ctrl: PlatoonController, rec: Recorder,
             res: LoopResult, listeners: Sequence[Callable[[float], None]], bar) -> None:
    """The hot loop: locals only, one SUMO step, and state reads (StateReader) only when
    needed."""
    step_ms, sample_ms, ctrl_ms = plan.step_ms, plan.sample_ms, plan.ctrl_ms
    dt = step_ms / 1000
    dist = _disturber(cfg, plan, adapter, ctrl, rec, dt)
    res.disturbance = dist.run if dist else None
    bar_next = 1000
    ids: list[str] = []
    fleet = Fleet()
    step = adapter.raw_step
    departed, arrived, teleported, get_speed = adapter.hot_path()
    # multi-lane: every read is a full one (lanes change; the Euler shortcut knows no lanes)
    reads = StateReader(adapter, get_speed, step_ms,
                        euler=not plan.scenario.ballistic and not plan.scenario.road.multi_lane)
    every_step = cfg.dynamics == Dynamics.PAPER
    cbs = tuple(listeners)
    t_now = 0.0
    try:
        for k in range(1, plan.n_steps + 1):
            step()
            t_ms = k * step_ms
            t_now = t_ms / 1000
            if departed() or arrived() or teleported():  # the fleet changed
                fleet = _fleet_changed(adapter, fleet, dist, res, t_now)
                ids = fleet.ids
                if not ids and adapter.pending() == 0:
                    _road_emptied(rec, res, t_now, ids)
                    break
            sample = t_ms % sample_ms == 0
            if sample or every_step or t_ms % ctrl_ms == 0 or ctrl.topology is None:
                state = reads.read(t_ms, ids, sample)
                fleet.ids = ids = state.ids
                ctrl.update(t_now, state, dt)
                if sample:
                    rec.sample(t_now, state.ids, state.pos, state.speed, state.accel,
                               ctrl.topology, state.lane)
            if dist is not None and t_now >= dist.lo:
                dist.act(t_now, ids)
            if cbs:
                for cb in cbs:
                    cb(t_now)
            if bar is not None and t_ms >= bar_next:
                bar.update(round(t_ms / 1000) - bar.n)
                bar_next = t_ms + 1000
        else:
            res.end_reason = "end"
    finally:
        res.t_end = t_now
    _check_disturbance_ran(dist, res)
    res.complete = True


def _road_emptied(rec: Recorder, res: LoopResult, t_now: float, ids: list[str]) -> None:
    """Every vehicle left and none is waiting: a last (empty) sample, and the run ends."""
    res.emptied_s = t_now
    rec.sample(t_now, ids, np.zeros(0), np.zeros(0), np.zeros(0), None)
    res.end_reason = "network_empty"


def _check_disturbance_ran(dist: Disturber | None, res: LoopResult) -> None:
    """A disturbance that never started is bad input found while running (DisturbanceError)."""
    if dist is not None and dist.run.profile is None:
        d = dist.run
        if d.vehicle != "first" and d.vehicle_id is None:
            raise DisturbanceError(f"disturbance: vehicle {d.vehicle!r} never departed before "
                                   f"the run's end ({res.t_end:g} s)")
        if res.end_reason == "network_empty":
            raise DisturbanceError(f"disturbance: every vehicle had left the road at "
                                   f"{res.t_end:g} s, before the disturbance start "
                                   f"({d.start_s:g} s)")


def _fleet_changed(adapter, fleet: Fleet, dist: Disturber | None, res: LoopResult,
                   t_now: float) -> Fleet:
    """Vehicles departed, arrived or started teleporting in the last step (bulk id lists)."""
    if adapter.teleporting_ids():
        return Fleet(list(adapter.vehicle_ids()))
    new, gone = adapter.departed_ids(), adapter.arrived_ids()
    fleet.update(new, gone)
    if gone and res.first_arrival_s is None:
        res.first_arrival_s = t_now
    if dist is not None:
        dist.fleet(new, gone, fleet, t_now)
    return fleet


# ------------------------------------------------------------------------------ the run


@dataclass
class RunResult:
    out: Path
    summary: dict
    wall_s: float


def detector_position(road) -> float:
    """Where a multi-lane run counts the flow per lane: the middle of the main line's last
    edge [m along the road]."""
    last = road.offsets.get(road.edges[-1], 0.0)
    return last + 0.5 * (road.length_m - last)


def write_lane_table(path: Path, rec: Recorder) -> None:
    """``lanes.csv``: one row per sample and lane (``recorder.LANE_COLUMNS``)."""
    from platoonctl.sumo.recorder import LANE_COLUMNS

    rows = np.concatenate(rec.lane_chunks)
    # one %-template per row over Python floats (tolist): the same text as formatting each
    # value with f"{x:.6g}" / int(x), several times faster
    row = "%.6g,%d,%d" + ",%.6g" * (rows.shape[1] - 3) if rows.ndim == 2 else ""
    lines = [",".join(LANE_COLUMNS)]
    lines += [row % tuple(r) for r in rows.tolist()]
    atomic.write_text(path, "\n".join(lines) + "\n")


def record_error(res: LoopResult, reason: str, message: str) -> str:
    """Note why the run stopped (summary.json "error" / "end_reason"); returns the message."""
    res.error = message
    res.end_reason = reason
    return message


def finish(cfg: RunConfig, plan: Plan, rec: Recorder, res: LoopResult, out: Path,
           ctrl: PlatoonController | None) -> dict:
    summary = build_summary(cfg, plan, rec, res, out, ctrl)
    if rec.lane_chunks:
        write_lane_table(out / "lanes.csv", rec)
    if cfg.write_wide and rec.vehicle_ids:  # the wide tables' vehicles, for the pictures
        write_vehicles(out, rec, ctrl.vehicle_types() if ctrl is not None else {})
    atomic.write_json(out / "summary.json", summary)
    return summary


def _gui_args(out: Path, screenshot: bool) -> tuple[str, ...]:
    """sumo-gui options of ``run --gui``: the replay's view scheme (white background, vehicles
    LIVE_EXAGGERATION times their size) and, for a screenshot, a window whose canvas holds the
    screenshot's widest strip at 1:1 (platoonctl/replay/layout.py; it costs ~15 % more wall
    time on tiny under Xvfb, so only then)."""
    from platoonctl.replay.files import View, view_settings
    from platoonctl.replay.layout import LIVE_EXAGGERATION, live_window

    settings = out / GUI_VIEW_FILE
    atomic.write_text(settings, view_settings(View(0, 0, 0, 0, LIVE_EXAGGERATION), 0.0))
    if not screenshot:
        return ("--gui-settings-file", str(settings))
    w, h = live_window()
    return ("--gui-settings-file", str(settings), "--window-size", f"{w},{h}")


#: the view settings ``run --gui`` writes into the run directory
GUI_VIEW_FILE = "gui-view.xml"


def _adapter(cfg: RunConfig, plan: Plan, gui_env: dict[str, str] | None, out: Path):
    """The SUMO adapter of the run (sumo-gui with ``cfg.gui``), told the road's offsets."""
    from platoonctl.sumo.adapter import GuiOptions, SumoAdapter

    adapter = SumoAdapter(GuiOptions(cfg.gui_binary, cfg.gui_delay_s, env=gui_env,
                                     extra_args=_gui_args(out, cfg.gui_screenshot is not None))
                          if cfg.gui else None)
    adapter.use_road(plan.scenario.road.offsets)
    adapter.use_lanes(plan.scenario.road.lane_keys)
    return adapter


def _v_recovery(cfg: RunConfig, plan: Plan) -> float | None:
    """The recovery reference speed: the option's, a fixed one without a disturbance, else
    None (the time series wait in memory for the measured speed at the dip's start)."""
    v_recovery = cfg.v_recovery
    if v_recovery is None and plan.disturbance is None:
        v_recovery = V_RECOVERY_NO_DISTURBANCE_MS
    return v_recovery


def _raise_interrupted(_sig: int, _frm: FrameType | None) -> None:
    raise Interrupted(signal.SIGTERM)


@dataclass(frozen=True)
class SigtermSwap:
    """SIGTERM raises Interrupted while the run runs (only the main thread may set a signal
    handler); ``restore`` puts the previous handler back."""

    in_main: bool
    previous: Callable[[int, FrameType | None], object] | int | None

    @classmethod
    def install(cls) -> SigtermSwap:
        previous = signal.getsignal(signal.SIGTERM)
        in_main = _is_main_thread()
        if in_main:
            signal.signal(signal.SIGTERM, _raise_interrupted)
        return cls(in_main, previous)

    def restore(self) -> None:
        if self.in_main:
            signal.signal(signal.SIGTERM, self.previous)


def _gui_view(cfg: RunConfig, plan: Plan, adapter, ctrl: PlatoonController) -> GuiView | None:
    """``--gui``: the listener that colours the vehicles and takes the screenshot."""
    if not cfg.gui:
        return None
    return GuiView(adapter, ctrl, cfg.gui_screenshot, plan.end_s - plan.step_ms / 1000)


def _progress_bar(cfg: RunConfig, plan: Plan, adapter):
    """tqdm over simulated seconds, on the adapter's console."""
    from tqdm import tqdm

    return tqdm(total=round(plan.end_s), unit="sim-s", file=adapter.console(),
                desc=f"{policy_stem(cfg.policy)}/{cfg.dynamics.value}", dynamic_ncols=True,
                leave=True)


def _note_interrupt(res: LoopResult, exc: KeyboardInterrupt, out: Path, adapter) -> None:
    """Record the interrupt; a signal's is printed by the CLI, a Ctrl-C's here."""
    how = f" by {exc.signame}" if isinstance(exc, Interrupted) else ""
    msg = record_error(res, "interrupted", f"interrupted{how} at t={res.t_end:g} s")
    if isinstance(exc, Interrupted):  # the CLI prints it, in its one line
        exc.detail = f" at t={res.t_end:g} s"  # type: ignore[attr-defined]
    else:
        print(f"{msg}: partial outputs in {out}/ (summary.json complete=false)",
              file=adapter.console() if adapter is not None and adapter.running
              else sys.stderr)


def _note_sumo_error(res: LoopResult, exc: Exception) -> str:
    """Record SUMO's error, all of its lines on one line; returns the message."""
    reason = " ".join(str(exc).split())  # all of SUMO's lines, on one line
    return record_error(res, "error", f"SUMO error at t={res.t_end:g} s: {reason}")


def _release(bar, rec: Recorder, adapter, sigterm: SigtermSwap) -> None:
    """Close the bar, flush the recorder, stop SUMO, give SIGTERM back (in that order)."""
    if bar is not None:
        bar.close()
    try:
        rec.close()
    finally:
        if adapter is not None:
            adapter.close()
        sigterm.restore()


def _note_startup(out: Path) -> None:
    """With ``PLATOONCTL_T0`` (a ``time.time()`` its parent took when it spawned this process,
    e.g. tools/bench_run.py) set: write startup.json, the wall time from then to the first
    simulation step [s].  Not part of summary.json, which stays a pure function of the inputs."""
    t0 = os.environ.get("PLATOONCTL_T0")
    if t0:
        now = time.time()
        try:
            atomic.write_json(out / "startup.json", {"startup_s": now - float(t0)})
        except ValueError:  # not a number: nothing to record
            pass


def _drop_bulk_outputs(out: Path) -> None:
    """Remove the run's bulky outputs (BULK_OUTPUTS); the summary, config and SUMO's log stay."""
    for name in BULK_OUTPUTS:
        (out / name).unlink(missing_ok=True)


def run(cfg: RunConfig, listeners: Sequence[Callable[[float], None]] = (),
        progress: bool = True, policy: Policy | None = None,
        out_dir: Path | None = None, gui_env: dict[str, str] | None = None) -> RunResult:
    """Run one co-simulation; KeyboardInterrupt (Ctrl-C, SIGTERM) flushes and re-raises.

    ``listeners`` are called with the simulated time after every step; ``policy`` overrides
    ``cfg.policy`` with a Policy object (library use; cfg.policy is then only a label);
    ``out_dir`` is where to write (the CLI's ``DIR.partial``; default cfg.out); ``gui_env``:
    the environment of sumo-gui (``cfg.gui``; None = this process's)."""
    plan = plan_run(cfg, policy)
    out = make_run_dir(cfg, plan, out_dir)
    args = sumo_args(cfg, plan, out)
    adapter = None  # after SUMO's check has started: libsumo's import overlaps it
    sumo_errors: tuple[type[Exception], ...] = ()  # SUMO_ERRORS, once libsumo is imported
    check: PendingCheck | None = None
    ctrl: PlatoonController | None = None
    rec = Recorder(out, _v_recovery(cfg, plan), plan.params.length_m, cfg.chunk_samples,
                   cfg.write_wide, length_of=lambda v: ctrl.length_of(v),
                   vclass_of=lambda v: ctrl.vclass_of(v))
    if plan.scenario.road.multi_lane:
        rec.detector_m = detector_position(plan.scenario.road)
    res = LoopResult()
    wall0 = time.perf_counter()
    sigterm = SigtermSwap.install()
    bar = None
    drop_bulk = False
    try:
        check = write_inputs(cfg, plan, out, args)  # SUMO's check of the scenario, started
        from platoonctl.sumo.adapter import SUMO_ERRORS

        sumo_errors = SUMO_ERRORS
        adapter = _adapter(cfg, plan, gui_env, out)
        check.wait()  # its errors are recorded
        adapter.start(args, stderr_path=out / "sumo.stderr")
        ctrl = PlatoonController(adapter, plan.policy, plan.ccfg, catalog=plan.catalog)
        shot = _gui_view(cfg, plan, adapter, ctrl)
        if shot is not None:
            listeners = (*listeners, shot)
        events = parse_events(plan.scenario.meta, "scenario.json")
        if events:
            res.events = EventPlayer(adapter, events)
            listeners = (*listeners, res.events)
        if progress:
            bar = _progress_bar(cfg, plan, adapter)
        _note_startup(out)
        simulate(cfg, plan, adapter, ctrl, rec, res, listeners, bar)
        if shot is not None:
            shot.finish()
    except KeyboardInterrupt as exc:
        _note_interrupt(res, exc, out, adapter)
        raise
    except sumo_errors as exc:
        raise PlatoonctlError(_note_sumo_error(res, exc)) from None
    except PlatoonctlError as exc:
        record_error(res, "error", str(exc))
        drop_bulk = isinstance(exc, DisturbanceError)
        raise
    finally:
        if check is not None:
            check.cancel()  # still running only when something failed before its wait
        _release(bar, rec, adapter, sigterm)
        summary = finish(cfg, plan, rec, res, out, ctrl)
        if drop_bulk:  # bad input found while running: no bulk left behind
            _drop_bulk_outputs(out)
    return RunResult(out, summary, time.perf_counter() - wall0)


class GuiView:
    """``--gui``: colours the vehicles as the replay does (type hue x platoon role shade,
    the disturbance vehicle red), only when a vehicle's class changes; takes the screenshot
    one step before the end (sumo-gui writes it during the next step) and composes it as the
    replay does (platoonctl/replay/image.py: SCREENSHOT_SIZE, rows, legend band)."""

    def __init__(self, adapter, ctrl: PlatoonController, screenshot: Path | None,
                 shot_s: float) -> None:
        self.adapter, self.ctrl, self.screenshot, self.shot_s = adapter, ctrl, screenshot, shot_s
        self._topo: object = None
        self._cls: dict[str, int] = {}
        self._framed = False
        self.shot_taken = False
        #: (raw capture, boundary it shows, Layout, time) once taken
        self._shot: tuple[Path, tuple[float, float, float, float], Any, float] | None = None

    def __call__(self, t: float) -> None:
        from platoonctl.core.types import TYPE_NAMES
        from platoonctl.replay.colours import class_colour, class_index

        ctrl = self.ctrl
        topo = ctrl.topology
        if topo is not None and topo is not self._topo and len(topo.z) == len(ctrl.ids):
            self._topo = topo
            for k, vid in enumerate(ctrl.ids):
                fam = "leader" if vid == ctrl.leader_id else TYPE_NAMES[ctrl.types[k]].lower()
                z = int(topo.z[k])
                role = "member" if z >= 2 else "lead" if z == 1 and topo.size[k] >= 2 else "free"
                c = class_index(fam, role)
                if self._cls.get(vid) != c:
                    self._cls[vid] = c
                    self.adapter.set_color(vid, class_colour(c))
        if not self._framed and ctrl.ids:  # start with the vehicles in view
            self.adapter.gui_frame(ctrl.ids)
            self._framed = True
        if self.screenshot is not None and not self.shot_taken and t >= self.shot_s - 1e-9:
            self._take(t)

    def _take(self, t: float) -> None:
        """Frame the vehicles as the replay's layout does and capture the canvas (written
        by sumo-gui during the next step)."""
        from platoonctl.replay.layout import (
            GUI_CHROME_PX,
            SCREENSHOT_SIZE,
            live_window,
            points_layout,
        )

        assert self.screenshot is not None
        ids = self.ctrl.ids
        if ids:
            x, y = self.adapter.gui_positions(ids)
        else:  # the road emptied: the view as it is
            x0, y0, x1, y1 = self.adapter.gui_boundary()
            x, y = [x1, x0], [(y0 + y1) / 2] * 2
        canvas_w = live_window()[0] - GUI_CHROME_PX[0]
        layout = points_layout(x, y, SCREENSHOT_SIZE, max_rows_=canvas_w // SCREENSHOT_SIZE[0])
        s = layout.strip
        visible = self.adapter.gui_set_boundary((s.xmin, s.ymin, s.xmax, s.ymax))
        png = self.screenshot.resolve()
        raw = png.with_name(png.stem + ".partial.png")
        raw.unlink(missing_ok=True)
        self.adapter.gui_screenshot(raw)
        self._shot = (raw, visible, layout, t)
        self.shot_taken = True

    def finish(self) -> None:
        """After the last step: take the screenshot now if the run stopped early (the road
        emptied), then compose it (the replay's rows and legend band)."""
        from platoonctl.replay.image import finish_screenshot, screenshot_title
        from platoonctl.replay.layout import LIVE_EXAGGERATION

        if self.screenshot is None:
            return
        if not self.shot_taken and self.adapter.running:
            self._take(self.shot_s)
            self.adapter.step()
        if self._shot is None:
            return
        raw, visible, layout, t = self._shot
        if not raw.is_file() or raw.stat().st_size == 0:
            raise PlatoonctlError(f"sumo-gui wrote no screenshot to {raw}")
        title = screenshot_title("platoonctl run --gui", t, layout, LIVE_EXAGGERATION)
        finish_screenshot(raw, self.screenshot, visible, layout, title)
        raw.unlink(missing_ok=True)


def _is_main_thread() -> bool:
    import threading

    return threading.current_thread() is threading.main_thread()
