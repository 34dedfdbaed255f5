"""``platoonctl run``: co-simulate a scenario in SUMO with a platooning policy."""

from __future__ import annotations

import argparse
import contextlib
from pathlib import Path

from platoonctl import tables
from platoonctl.errors import PlatoonctlError
from platoonctl.options.faults import add_fault_options, faults_from
from platoonctl.options.model import model_name
from platoonctl.options.number import number
from platoonctl.options.speed import add_v_recovery
from platoonctl.options.topology import add_topology
from platoonctl.resources import scenario_arg


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "run",
        help="co-simulate a SUMO scenario with PS1/PS2/none or a trained policy",
        description="Run a SUMO scenario (libsumo, in-process) with the platoon controller: "
        "every control interval the topology is rebuilt from measured distances, the policy "
        "decides joins, and CAV/CHV vehicles are switched to their pattern's headway/model "
        "(vTypes derived from the scenario's own). Any single-lane road or multi-lane corridor (on-/off-ramps) runs: vehicle "
        "types come from platoonctl.type params or --type-map. Writes time series (TTCI, speed SD, VT-Micro fuel/"
        "CO2/NOx, platoons), per-vehicle speeds, summary.json, config.json, SUMO's log and FCD.",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    p.add_argument("scenario", nargs="?", type=scenario_arg, default=None,
                   help="scenario .sumocfg (or its folder), or the name of a bundled scenario "
                   "(platoonctl scenarios); default the bundled default")
    p.add_argument("--policy", default="ps2",
                   help="ps1 (connected platooning), ps2 (hybrid), none (no platoons), "
                   "drl (the shipped generalist of --dynamics: drl-sumo, trained on SUMO's calibrated laws, "
                   "its thresholds chosen in SUMO, or drl-paper, on the paper's model), drl-sumo-analytic "
                   "(drl-sumo's weights at their analytic thresholds), drl-general, drl-v1, drl-ve20.87 (trained at "
                   "v_e = 20.87 m/s), drl-v2-ve20.87 (its oracle-initialised successor), a trained "
                   "policy file (.safetensors + .json), or oracle: a centralised upper reference, "
                   "not deployable: every control round the exact optimum of the training "
                   "objective (capacity + G_h vs PS2, 5 %% capacity-loss penalty) over all join "
                   "decisions of the whole measured lane sequence, under the model profile of "
                   "--dynamics (or --model) at v_e = the front vehicle's speed on the profile's "
                   "grid (a new value once held for 30 s, as a DRL policy is told); re-solved (a few ms) "
                   "only when the sequence, a range check or v_e changes (docs/sumo.md)")
    p.add_argument("--model", default=None, metavar="paper|sumo|FILE", type=model_name,
                   help="model profile of --policy oracle's objective (capacity and G_h): "
                   "paper, sumo (SUMO's laws, calibrated) or a profile JSON of platoonctl "
                   "calibrate; default the profile of --dynamics (sumo -> sumo, paper -> "
                   "paper). Only the oracle reads it")
    p.add_argument("--dynamics", choices=["sumo", "paper"], default="sumo",
                   help="sumo: SUMO's IDM/ACC/CACC per pattern vType; paper: the Appendix B "
                   "ACC/CACC laws computed in Python each step (IDM native), within each "
                   "vehicle's vType accel/emergencyDecel/maxSpeed, with a free-road law toward "
                   "lane limit x speedFactor and a safe-speed cap (docs/sumo.md)")
    p.add_argument("--platoon-lane-change", choices=["free", "hold", "leave-first"],
                   default="free",
                   help="multi-lane roads: what platoon members may do. free: SUMO's lane-"
                   "change model decides; hold: followers keep their lane while in a platoon "
                   "(lane-change mode 514, strategic changes only, as simpla); leave-first: as "
                   "hold, and a follower that wants to change lane leaves its platoon first. "
                   "A leader's lane change splits its platoon (docs/sumo.md, Multi-lane roads)")
    p.add_argument("--control-interval", type=number, default=0.1, metavar="S",
                   help="topology/policy period [s], a multiple of the step length")
    p.add_argument("--sample-interval", type=number, default=None, metavar="S",
                   help="metrics sampling period [s]; default every simulation step")
    p.add_argument("--seed", type=int, default=None, help="SUMO --seed (default: the scenario's)")
    p.add_argument("--out", type=Path, default=None,
                   help="run directory; default a new runs/<scenario>_<policy>_<dynamics>_"
                   "<YYYYmmdd-HHMMSS-ms>_<random>. Written as DIR.partial/ and renamed to DIR "
                   "when the run is complete; an existing DIR is refused (see --overwrite)")
    p.add_argument("--overwrite", action="store_true",
                   help="replace an existing --out, but only once the new run has succeeded "
                   "(until then the old result stays untouched)")
    p.add_argument("--end", type=number, default=None, metavar="S",
                   help="simulated end time [s] (default: the scenario's)")
    p.add_argument("--fcd-period", type=number, default=0.1, metavar="S",
                   help="FCD output period [s]; 0 = no FCD")
    g = p.add_argument_group("vehicle types (CAV, CHV, AV, HV)")
    g.add_argument("--type-map", default="", metavar="MAP",
                   help="vType -> type, after the platoonctl.type params of vehicles and vTypes: "
                   "'car*=HV,cav=CAV,acc=AV,conn=CHV' (vType ids may be shell globs, first "
                   "match wins) or @FILE (TOML/JSON table of the same entries)")
    g.add_argument("--unmapped", choices=["error", "HV", "AV"], default="error",
                   help="type of vehicles nothing maps (error: refuse to run, naming the vTypes)")
    g = p.add_argument_group("disturbance (speed dip of one vehicle)")
    g.add_argument("--disturbance", dest="disturbance_vehicle", default=None,
                   metavar="VEHICLE_ID|first|none",
                   help="vehicle that drives the dip (first = the front-most vehicle on the "
                   "road at the disturbance start that stays for the dip and 120 s of "
                   "recovery; an id must be on the road then); "
                   "default: the scenario.json suggestion (shipped scenarios: their leader), "
                   "else none")
    g.add_argument("--disturbance-start", type=number, default=None, metavar="S",
                   help="start of the deceleration [s] (default: the scenario's "
                   "suggestion in scenario.json, else 600)")
    g.add_argument("--disturbance-decel", type=number, default=1.0, metavar="M/S2",
                   help="deceleration and re-acceleration [m/s^2]; the dip starts from the "
                   "vehicle's speed at the start and returns to it")
    g.add_argument("--disturbance-duration", type=number, default=3.0, metavar="S",
                   help="how long the vehicle decelerates [s]")
    add_v_recovery(g, number)
    g = p.add_argument_group("topology")
    add_topology(g, number=number, range_note=" on the measured distance")
    g.add_argument("--headway-ramp", type=number, default=0.05, metavar="S/S",
                   help="maximum rate of a headway increase [s of headway per s]; 0 = jump")
    add_fault_options(p)
    g = p.add_argument_group("live view (sumo-gui)")
    g.add_argument("--gui", action="store_true",
                   help="run the same co-simulation in sumo-gui over TraCI (instead of libsumo "
                   "in-process), vehicles coloured as in the replay; needs a DISPLAY")
    g.add_argument("--gui-delay", type=number, default=0.0, metavar="MS",
                   help="minimum wall time per simulation step [ms] (--gui)")
    g.add_argument("--gui-screenshot", type=Path, default=None, metavar="PNG",
                   help="save the view at the run's last step (--gui); without a DISPLAY a "
                   "private Xvfb is used")
    g.add_argument("--gui-binary", type=Path, default=None, metavar="PATH",
                   help="sumo-gui executable (default: the installed eclipse-sumo's)")
    p.add_argument("--no-plots", action="store_true",
                   help="do not draw the run's pictures (time_space.png, speeds.png; "
                   "platoonctl plot RUN_DIR draws them later)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=run_command)


def config_from(args: argparse.Namespace):
    from platoonctl.sumo.run_types import DEFAULT_SCENARIO, RunConfig

    return RunConfig(
        scenario=args.scenario or DEFAULT_SCENARIO, policy=args.policy, dynamics=args.dynamics,
        model=args.model,
        control_interval_s=args.control_interval, sample_interval_s=args.sample_interval,
        seed=args.seed, out=args.out, end_s=args.end, fcd_period_s=args.fcd_period,
        disturbance_start_s=args.disturbance_start, disturbance_decel=args.disturbance_decel,
        disturbance_duration_s=args.disturbance_duration, v_recovery=args.v_recovery, l_max=args.l_max,
        lane_change=args.platoon_lane_change,
        comm_range_m=args.comm_range, bridging=args.bridging,
        headway_ramp_s_per_s=args.headway_ramp, faults=faults_from(args),
        type_map=args.type_map, unmapped=args.unmapped,
        disturbance_vehicle=args.disturbance_vehicle,
        gui=args.gui, gui_delay_s=args.gui_delay / 1000.0, gui_screenshot=args.gui_screenshot,
    )


def _fmt(v: object) -> str:
    if v is None:
        return "-"
    if isinstance(v, float):
        return f"{v:.4g}"
    return str(v)


def print_summary(res, pictures_s: float | None = None) -> None:
    """The run's summary; ``pictures_s``: the pictures' wall time [s] (None: not drawn)."""
    s = res.summary
    ran = s["disturbance"]["ran"]
    pk = s["peaks_after_disturbance"] if ran else s["peaks_whole_run"]
    rows = [
        ("complete", s["complete"]),
        ("simulated [s]", s["simulated_until_s"]),
        ("SUMO seed", s["sumo_seed"]),
        ("vehicles", s["n_vehicles"]),
    ]
    if s["vehicles"]["network_emptied_s"] is not None:
        rows.append(("network emptied [s]", s["vehicles"]["network_emptied_s"]))
    if ran:
        rows.append(("recovery time [s]", s["recovery"]["time_s"]))
        rows.append(("recovery reference v_recovery [m/s]", s["recovery"].get("v_ref_mps")))
    rows += [
        ("peak mean TTCI [1/s]", pk["ttci_mean"]),
        ("peak max TTCI [1/s]", pk["ttci_max"]),
        ("peak speed SD [m/s]", pk["speed_sd"]),
        ("peak mean fuel [mL/s]", pk["fuel_mL_s_mean"]),
        ("peak mean CO2 [mg/s]", pk["co2_mg_s_mean"]),
        ("peak mean NOx [mg/s]", pk["nox_mg_s_mean"]),
        ("fuel [L/100km]", s["energy"]["fuel_L_per_100km"]),
        ("max platoon size", s["platoons"]["max_size"]),
        ("platoons at end", s["platoons"]["final_count"]),
        ("min gap [m]", s["min_gap_m"]),
        ("collisions", s["collisions"]["count"]),
        ("emergency brakings", s["emergency_brakings"]["count"]),
        # the flags (close gap, standstill, law override) of platoonctl.metrics.run_flags;
        # each one also has its warning below
        ("safety flags", ", ".join(s["safety"]["flags"]) or "none"),
    ]
    f = s.get("faults")
    if f:
        # C vehicles in their stand-alone pattern (CAV in A, CHV in H): by choice or by faults
        rows.append(("C alone (A/H) [veh-s]", f["demoted_vehicle_s"]))
    if f and f["enabled"]:
        rows += [("fault dissolutions", f["dissolutions"]),
                 ("fault-blocked joins", f["blocked_joins"]),
                 ("fault fallback [veh-s]", f["fault_fallback_vehicle_s"])]
    ln = s.get("lanes")
    if ln:
        rows += [("lane changes", ln["lane_changes"]), ("ramp merges", ln["ramp_merges"]),
                 ("cut-ins into platoons", ln["cut_ins"]),
                 ("platoon splits", ln["platoon_splits"]),
                 ("left before lane change", ln["left_before_lane_change"]),
                 ("flow total [veh/h]", ln["flow_veh_h_total"])]
        for key, d in ln["per_lane"].items():
            rows.append((f"lane {key} platooned", f"{d['platooned_share']:.0%} of "
                         f"{d['vehicle_s']:.0f} veh-s, mean {d['mean_platoons']:.2g} "
                         f"platoons, max {d['max_platoon_size']}, flow "
                         f"{ln['flow_veh_h'].get(key, 0):g} veh/h, mean TTCI "
                         f"{d.get('ttci_mean', float('nan')):.3g} 1/s"))
    where = (f"peaks after the disturbance of {s['disturbance']['vehicle']} at "
             f"{s['disturbance']['start_s']:g} s" if ran else "no disturbance: whole-run peaks")
    used = s.get("policy_used")
    pol = s["policy"] if not used or used["name"] == s["policy"] else f"{s['policy']} -> {used['name']}"
    print(f"\n{s['scenario']}  policy={pol}  dynamics={s['dynamics']}  ({where})")
    types = ", ".join(f"{vt}={d['type']}" for vt, d in s["types"].items())
    print(f"  types: {types}")
    vc = s.get("vehicle_counts") or {}
    if vc.get("by_type"):
        per = ", ".join(f"{t} {n}" for t, n in vc["by_type"].items())
        mixed = [f"{vt}: " + "/".join(f"{t} {n}" for t, n in d.items())
                 for vt, d in vc["by_vtype"].items() if len(d) > 1]
        print(f"  vehicles per type: {per}" + (f" (vehicle params: {'; '.join(mixed)})"
                                                if mixed else ""))
    print("\n".join(tables.pairs([(k, _fmt(v)) for k, v in rows])))
    if s["vehicles"]["network_emptied_s"] is not None:
        print(f"  note: every vehicle had left the road at {s['vehicles']['network_emptied_s']:g} s"
              f" (before --end): metrics cover the vehicles present until then")
    if ran and s["disturbance"].get("chosen"):
        print(f"  note: --disturbance {s['disturbance']['chosen']}")
    if ran and s["disturbance"].get("vehicle_left_s") is not None:
        print(f"  note: the disturbance vehicle left the road at "
              f"{s['disturbance']['vehicle_left_s']:g} s: disturbance peaks and recovery use "
              "the samples before that")
    for w in s["warnings"]:
        print(f"  note: {w}")
    print(f"\noutputs: {res.out}/ (summary.json, timeseries.parquet/.csv, speeds.parquet, "
          "positions.parquet, roles.parquet, fcd.xml, sumo.log)")
    if pictures_s is not None:
        from platoonctl.run_plots import PICTURES  # drawn: imported already (not with --no-plots)

        print(f"pictures: {', '.join(PICTURES)} ({pictures_s:.1f} s; platoonctl plot "
              f"{res.out} redraws them)")
    print(f"replay:  platoonctl replay {res.out}")
    print(f"wall time {res.wall_s:.1f} s" + (f" + pictures {pictures_s:.1f} s"
                                            if pictures_s is not None else ""))


def default_stem(cfg) -> str:
    """<scenario>_<policy>_<dynamics> of the default run directory name."""
    scen = Path(cfg.scenario)
    scen_name = scen.name if scen.suffix != ".sumocfg" else scen.resolve().parent.name
    from platoonctl.policy.base import policy_stem

    return f"{scen_name}_{policy_stem(cfg.policy)}_{cfg.dynamics.value}"


def run_command(args: argparse.Namespace) -> int:
    from dataclasses import replace

    from platoonctl import outdir
    from platoonctl.sumo.runner import run

    cfg = config_from(args)  # validates every option value (no directory created yet)
    if not cfg.gui and (args.gui_screenshot or args.gui_delay or args.gui_binary):
        raise PlatoonctlError("--gui-delay, --gui-screenshot and --gui-binary need --gui")
    if cfg.gui_screenshot is not None:  # before SUMO starts, not silently after the run
        outdir.check_file_target(cfg.gui_screenshot, "gui-screenshot")
    with contextlib.ExitStack() as stack:
        env = None
        if cfg.gui:
            import os

            from platoonctl.commands.replay import find_gui_binary
            from platoonctl.replay.display import display_for

            cfg = replace(cfg, gui_binary=str(find_gui_binary(args.gui_binary)))
            from platoonctl.replay.layout import live_window

            w, h = live_window()  # a private Xvfb: the screen holds sumo-gui's window
            disp = stack.enter_context(display_for(cfg.gui_screenshot is not None, w + 300,
                                                   h + 600))
            env = {**os.environ, "DISPLAY": disp}
        od = outdir.prepare(cfg.out, default_stem=default_stem(cfg), overwrite=args.overwrite)
        with outdir.session(od):
            res = run(replace(cfg, out=od.final), progress=not args.no_progress,
                      out_dir=od.work, gui_env=env)
            if not res.summary.get("complete"):
                raise PlatoonctlError(f"run incomplete: {res.summary.get('error')}")
            pictures_s = None if args.no_plots else _pictures(od.work)
    res.out = od.final
    print_summary(res, pictures_s)
    if cfg.gui_screenshot is not None:
        shot = Path(cfg.gui_screenshot)
        print(f"screenshot: {shot}" if shot.is_file() else
              f"warning: sumo-gui wrote no screenshot to {shot}")
    return 0


def _pictures(run_dir: Path) -> float | None:
    """Draw the run's pictures into its (still partial) directory; their wall time [s], or
    None when the run wrote no wide tables to draw from."""
    import time

    from platoonctl.run_plots import write_pictures

    if not (run_dir / "positions.parquet").is_file():
        return None
    t0 = time.perf_counter()
    write_pictures(run_dir)
    return time.perf_counter() - t0
