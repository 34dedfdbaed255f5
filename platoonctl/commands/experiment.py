"""``platoonctl experiment``: the paper's evaluation (Section 5) as commands.

Sub-commands: generalization, disturbance, validate, sensitivity, report, all, faults.  Every sub-command runs
its tasks through platoonctl.experiments.executor (local process pool, or Ray with --ray),
caches each finished task under OUT/cache/ and resumes from there.
"""

from __future__ import annotations

import argparse
import math
from typing import Any

from platoonctl.errors import PlatoonctlError
from platoonctl.options.model import model_name
from platoonctl.options.speed import add_v_e
from platoonctl.options.topology import add_topology

HELP_FMT = argparse.ArgumentDefaultsHelpFormatter


def _exec_options(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("execution")
    g.add_argument("--out", default="experiments", help="output directory (cache in OUT/cache/)")
    g.add_argument(
        "--workers", type=int, default=None,
        help="local worker processes; default = all cores; 1 = serial in this process",
    )
    g.add_argument(
        "--ray", dest="ray", default=None, metavar="ADDRESS",
        help="run the tasks on a Ray cluster at ADDRESS (e.g. ray://head:10001 or auto); "
        "'local' starts a local Ray instance with --workers CPUs",
    )
    g.add_argument("--no-progress", action="store_true", help="hide the progress bars")


def _topology_options(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("topology and reward")
    add_topology(g)


def _policy_option(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--policy", default=None, metavar="FILE",
        help="DRL policy: a shipped name (drl = the generalist of the dynamics / --model: "
        "drl-sumo under sumo, drl-paper under paper; drl-general, drl-v1, drl-ve20.87, "
        "drl-v2-ve20.87) or a file (.safetensors), used under every dynamics; default drl",
    )


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "experiment",
        help="the paper's evaluation: generalization, disturbance, sensitivity, report",
        description="Reproduce Section 5 of the paper. Tasks run on a local process pool "
        "(or Ray with --ray), are cached under OUT/cache/ by their config, and a rerun "
        "resumes: finished tasks are loaded, not recomputed.",
        formatter_class=HELP_FMT,
    )
    es = p.add_subparsers(dest="experiment", metavar="EXPERIMENT", parser_class=type(p))

    g = es.add_parser(
        "generalization", formatter_class=HELP_FMT,
        help="Fig. 6: random trials with P_CAV = P_CHV ~ U[0, 0.5] (analytic metrics)",
        description="Random trials, each a sequence of N vehicles with P_CAV = P_CHV ~ "
        "U[0, p_max] and P_AV = P_HV = 0.5 - P_CAV; reward, capacity, G_h and platoon "
        "statistics of DRL, PS2, PS1 and the oracle. Writes OUT/generalization/trials.csv, "
        "binned.csv, fig6_generalization.png and summary.json.",
    )
    g.add_argument("--trials", type=int, default=10_000, help="number of random trials")
    g.add_argument("--n", dest="n_veh", type=int, default=1000, help="vehicles per trial")
    g.add_argument("--seed", type=int, default=0, help="master seed (trial t uses [seed, t])")
    g.add_argument("--p-max", type=float, default=0.5, help="P_CAV = P_CHV ~ U[0, p_max] [-]")
    add_v_e(g, "of capacity and G_h")
    g.add_argument(
        "--policies", default="drl,ps2,ps1,oracle",
        help="comma-separated strategies from drl, ps2, ps1, oracle",
    )
    from platoonctl.commands.evaluate import add_mix_from

    add_mix_from(g)
    g.add_argument("--chunk", type=int, default=250, help="trials per task (vectorised batch)")
    g.add_argument("--bins", type=int, default=20, help="P_CAV bins of the figure")
    _policy_option(g)
    _topology_options(g)
    _exec_options(g)
    from platoonctl.options.model import add_model_option

    add_model_option(g)
    g.set_defaults(func=cmd_generalization)

    d = es.add_parser(
        "disturbance", formatter_class=HELP_FMT,
        help="Fig. 7 and Section 5.3-5.4: leader braking in SUMO, safety and emissions",
        description="Runs the SUMO disturbance scenarios (R replications per penetration, "
        "strategy and dynamics, paired across strategies), then plots vehicle-time speed "
        "heatmaps, average and maximum TTCI, speed SD, fuel, CO2 and NOx against time (mean "
        "and 95% CI), recovery, collisions, emergency brakings and string amplification, "
        "and tables of peak and integrated values (all vehicles and leader-excluded) with "
        "paired % changes, CIs and p-values. Run directories are named by the hash of "
        "their full inputs, so a changed input never reuses an old run.",
    )
    d.add_argument(
        "--dynamics", default="sumo", help="car-following dynamics: sumo, paper, or both (comma)"
    )
    d.add_argument(
        "--penetrations", default=argparse.SUPPRESS,
        help="P_CAV values (P_CHV = P_CAV) [-] (default: 0.1,0.2,0.3,0.4)",
    )
    d.add_argument("--policies", default="drl,ps2,ps1",
                   help="strategies from drl, ps2, ps1, none, oracle (the centralised upper "
                   "reference: each control round the exact optimum of the objective on the "
                   "measured lane sequence, under the dynamics' model profile)")
    d.add_argument("--model", default=None, metavar="sumo|FILE", type=model_name,
                   help="model profile of the oracle strategy's objective under the sumo "
                   "dynamics (default sumo; the paper dynamics: always the paper's model); "
                   "needs oracle in --policies")
    d.add_argument(
        "--end", type=float, default=None,
        help="simulation end time [s]; default: the scenario's own end",
    )
    d.add_argument("--seed", type=int, default=0,
                   help="master seed: replication r uses type-order seed 1 + r + 1000 seed and "
                   "SUMO seed 42 + r + 1000 seed (seed 0, r 0 = the shipped scenario)")
    d.add_argument(
        "--scenarios", default=None, metavar="DIR",
        help="directory of the disturbance scenarios paper_pXX/ whose scenario.json spec each "
        "replication regenerates; default the bundled scenarios (platoonctl scenarios)",
    )
    d.add_argument("--replications", "-R", type=int, default=argparse.SUPPRESS,
                   help="replications per (penetration, strategy), each with its own type "
                   "order and SUMO seed, shared by the strategies (paired) (default: 10)")
    d.add_argument("--drivers", choices=["human", "paper"], default="human",
                   help="human: imperfect human drivers on the IDM vTypes (the three options "
                   "below); paper: the paper's deterministic drivers")
    d.add_argument("--human-speed-dev", type=float, default=0.1,
                   help="SUMO speedDev of human drivers: spread of the desired speed [-]")
    d.add_argument("--human-awareness", type=float, default=0.9,
                   help="SUMO driver-state device awareness of human drivers, in (0, 1]; "
                   "perception errors of gap and speed difference scale with 1 - awareness "
                   "(1 = no device)")
    d.add_argument("--human-sigma", type=float, default=0.5,
                   help="SUMO sigma of human drivers [-] (written to the vTypes; SUMO 1.28's "
                   "IDM ignores it)")
    d.add_argument("--exclude-k", type=int, default=3,
                   help="the leader-excluded metrics drop the leader and its first K followers")
    d.add_argument("--warmup", type=float, default=None, metavar="S",
                   help="disturbance start [s]; default the scenario's (600 s)")
    d.add_argument("--no-plots", action="store_true",
                   help="write the tables and summary only (no figures)")
    d.add_argument("--quick", action="store_true",
                   help="small grid: P_CAV 0.1,0.4, 3 replications, 240 s warm-up, end 90 s "
                   "after the braking (explicit --penetrations/--replications/--warmup/--end "
                   "win)")
    _policy_option(d)
    _exec_options(d)
    d.set_defaults(func=cmd_disturbance)

    s = es.add_parser(
        "sensitivity", formatter_class=HELP_FMT,
        help="G_h, capacity and reward against v_e and l_max at 25%% of each type",
        description="Sensitivity study of SPEC §6: mean G_h, capacity and reward of PS1, PS2, "
        "DRL and the oracle over random sequences with 25%% of each type, against the "
        "reference speed v_e and against the maximum platoon size l_max.",
    )
    s.add_argument("--v-values", default="15,16,17,18,19,19.5,20,20.5,21,21.5,22,23,24,25",
                   help="reference speeds v_e [m/s]")
    s.add_argument("--l-values", default="2,3,4,5,6,8,10,15,20,30,40,none",
                   help="maximum platoon sizes [vehicles]; 'none' = unbounded")
    s.add_argument("--sequences", type=int, default=50, help="random sequences per point")
    s.add_argument("--n", dest="n_veh", type=int, default=1000, help="vehicles per sequence")
    s.add_argument("--seed", type=int, default=0, help="seed of the sequences (same at every point)")
    add_v_e(s, "of the l_max sweep")
    s.add_argument("--policies", default="drl,ps2,ps1,oracle", help="strategies")
    _policy_option(s)
    _exec_options(s)
    add_model_option(s)
    s.set_defaults(func=cmd_sensitivity)

    r = es.add_parser(
        "report", formatter_class=HELP_FMT,
        help="write OUT/report.md from the experiments already in OUT",
        description="Markdown report with the figures embedded and each headline number of "
        "the paper beside ours, from whatever experiments OUT holds.",
    )
    r.add_argument("--out", default="experiments", help="experiment output directory")
    add_v_e(r, "of the training-result table", default=None,
            default_text="default the policy's own: its one training speed or the low end of "
            "its training range, else 20")
    _policy_option(r)
    r.set_defaults(func=cmd_report)

    a = es.add_parser(
        "all", formatter_class=HELP_FMT,
        help="generalization, sensitivity, disturbance and the report",
        description="Runs every experiment with its defaults (or small sizes with --quick) "
        "and writes OUT/report.md.",
    )
    a.add_argument("--quick", action="store_true", help="small sizes: a smoke test in seconds")
    a.add_argument("--seed", type=int, default=0, help="master seed")
    a.add_argument("--dynamics", default="sumo", help="disturbance dynamics: sumo, paper or both")
    a.add_argument("--skip", default="", help="comma-separated experiments to skip "
                   "(generalization, sensitivity, disturbance)")
    _policy_option(a)
    _exec_options(a)
    a.set_defaults(func=cmd_all)

    v = es.add_parser(
        "validate", formatter_class=HELP_FMT,
        help="where the analytic model (a profile) predicts SUMO: string gains, spacing",
        description="Per pattern, a homogeneous string behind a front vehicle driven by a "
        "multisine (0.025-0.8 rad/s) and a dip: measured per-vehicle gain per frequency beside "
        "the profile's |H(iw)|, the stability verdict beside the sign of lambda, and the "
        "equilibrium spacing beside the profile's; paper dynamics against the paper profile, "
        "sumo dynamics against --model. Writes gains.csv, spacing.csv, summary.csv, "
        "gains_<dynamics>.png, validate.md and config.json to --out (docs/model.md).",
    )
    v.add_argument("--dynamics", choices=["paper", "sumo", "both"], default="both",
                   help="dynamics to validate")
    v.add_argument("--model", default="sumo", metavar="sumo|FILE", type=model_name,
                   help="the profile the sumo dynamics is checked against (paper dynamics: "
                   "always the paper profile)")
    v.add_argument("--scenario", default=None,
                   help="scenario whose vTypes drive the patterns (default: the bundled default)")
    v.add_argument("--type-map", default=None, help="VTYPE=TYPE entries or @file, as for run")
    v.add_argument("--unmapped", choices=["error", "HV", "AV"], default="error",
                   help="type of vTypes without a platoonctl type")
    v.add_argument("--patterns", default="PA,PH,CA,CH,A,H",
                   help="comma-separated patterns to validate")
    v.add_argument("--followers", type=int, default=30, help="followers per string")
    add_v_e(v, "of the strings and the grid")
    v.add_argument("--step-length", type=float, default=None,
                   help="simulation step of the strings [s] (default: the step --model was "
                   "calibrated at, 0.1 s for a continuous profile; max|H| depends on it)")
    v.add_argument("--amplitude", type=float, default=0.02,
                   help="multisine amplitude per tone [m/s]")
    v.add_argument("--quick", action="store_true",
                   help="10 followers; strategy grid P_CAV 0.4, 2 replications, deterministic "
                   "drivers, 240 s warm-up + 90 s: a smoke test in minutes")
    g = v.add_argument_group("(c) throughput and (d) strategy order: the replicated grid")
    g.add_argument("--no-orders", action="store_true", help="skip (c) and (d)")
    g.add_argument("--strategies", default="drl,ps2,ps1,none",
                   help="strategies compared, from drl, ps2, ps1, none, oracle (the "
                   "centralised upper reference; its runs optimise --model's objective under "
                   "the sumo dynamics, the paper's under the paper dynamics)")
    # SUPPRESS: an option not given is absent, and VALIDATE_GRID (full or --quick) fills it
    d = {k: f"default {full}, --quick {quick}" for k, (full, quick) in VALIDATE_GRID.items()}
    g.add_argument("--penetrations", default=argparse.SUPPRESS,
                   help=f"P_CAV values ({d['penetrations']})")
    g.add_argument("--replications", type=int, default=argparse.SUPPRESS,
                   help=f"replications R per cell ({d['replications']})")
    g.add_argument("--drivers", default=argparse.SUPPRESS,
                   help="paper = deterministic drivers, human = imperfect (comma list; "
                   f"{d['drivers']})")
    g.add_argument("--warmup", type=float, default=argparse.SUPPRESS,
                   help="disturbance start of the grid's runs [s] (platoons form and settle; "
                   f"{d['warmup']})")
    g.add_argument("--end", type=float, default=argparse.SUPPRESS,
                   help="end of the grid's runs [s] (speed SD integrated from the disturbance; "
                   f"{d['end']})")
    g.add_argument("--policy", default=None,
                   help="DRL policy (shipped name or file; default: the shipped drl)")
    g.add_argument("--keep-runs", action="store_true",
                   help="keep the grid's SUMO run directories (large; default: tables only)")
    g.add_argument("--workers", type=int, default=None,
                   help="worker processes of the grid; default = all cores")
    v.add_argument("--out", default="validate", help="output directory")
    v.add_argument("--overwrite", action="store_true", help="replace an existing --out")
    v.add_argument("--no-progress", action="store_true", help="hide the progress bars")
    v.set_defaults(func=cmd_validate)

    register_faults(es)
    p.set_defaults(func=lambda args: (p.print_help(), 2)[1])


#: validate's strategy grid: option -> (default, --quick default); an option given wins
VALIDATE_GRID: dict[str, tuple[Any, Any]] = {
    "penetrations": ("0.3,0.4", "0.4"), "replications": (10, 2),
    "drivers": ("paper,human", "paper"), "warmup": (300.0, 240.0), "end": (500.0, 330.0),
}


def _opts(args: argparse.Namespace, desc: str) -> Any:
    from platoonctl.experiments.executor import ExecOptions
    from platoonctl.outdir import check_writable_dir, hold_folder_lock

    check_writable_dir(args.out)  # before any task runs (issue 13)
    hold_folder_lock(args.out)  # a second experiment into this --out is refused (issue 20)
    return ExecOptions(
        workers=args.workers, ray_address=args.ray, progress=not args.no_progress, desc=desc
    )


def _note(msgs: list[str]) -> None:
    """Notes and warnings go to stdout: stderr keeps the one error line (docs/errors.md)."""
    for m in msgs:
        print(f"note: {m}", flush=True)


def cmd_generalization(args: argparse.Namespace) -> int:
    from platoonctl.commands.evaluate import apply_mix_from
    from platoonctl.core import RewardConfig, TopologyConfig
    from platoonctl.experiments import generalization as G
    from platoonctl.experiments.common import drl_policy, model_dynamics, parse_list

    shares = apply_mix_from(args, many=False)
    pols = tuple(parse_list(args.policies, ("drl", "ps2", "ps1", "oracle"), "policies"))
    kept, notes, pfile = drl_policy(pols, args.policy, model_dynamics(args.model))
    _note(notes)
    if not kept:
        raise ValueError("policies: none of the requested strategies is available")
    cfg = G.GeneralizationConfig(
        trials=args.trials, n_veh=args.n_veh, seed=args.seed, p_max=args.p_max,
        v_e=args.v_e, policies=kept, policy_file=pfile,
        topology=TopologyConfig(l_max=args.l_max, comm_range_m=args.comm_range,
                                bridging=args.bridging),
        reward=RewardConfig(), chunk=args.chunk, bins=args.bins, model=args.model,
        mix=shares,
    )
    s = G.run(cfg, args.out, _opts(args, "generalization"), notes)
    _print_summary(s)
    return 0


def cmd_disturbance(args: argparse.Namespace) -> int:
    from platoonctl.experiments import disturbance as D

    cfg, notes = _disturbance_config(args)
    _note(notes)
    s = D.run(cfg, args.out, _opts(args, "disturbance"), notes, plots=not args.no_plots)
    _print_summary(s)
    for dyn, tab in (s.get("headline") or {}).items():
        _print_reward(tab.get("reward") or [], f"{dyn} ")
    for dyn, tab in (s.get("headline") or {}).items():
        _print_flagged(tab.get("events") or [], dyn)
    return 0


def _print_flagged(events: list[dict[str, Any]], dyn: str) -> None:
    """A warning (stdout, docs/errors.md) per grid cell with safety-flagged runs."""
    from platoonctl.experiments.dist_tables import LABEL, flag_cell

    for e in events:
        if e.get("flagged_runs"):
            print(f"  note: safety: {dyn} P_CAV {e['p_cav']:g} {LABEL[e['strategy']]}: "
                  f"{flag_cell(e)} of {e['replications']} runs flagged (events_{dyn}.csv; "
                  "docs/metrics.md, Safety flags)")


def _print_reward(rows: list[dict[str, Any]], prefix: str = "") -> None:
    """One line per strategy cell: the reward measured in SUMO beside the predicted one."""
    for r in rows:
        if r["strategy"] == "ps2":
            continue
        drv = f"{r['drivers']} drivers " if "drivers" in r else ""
        m, lo, hi = r["reward_measured.mean"], r["reward_measured.lo"], r["reward_measured.hi"]
        print(f"  reward {prefix}{drv}P_CAV {r['p_cav']:g} "
              f"{r['strategy']}: measured {m:+.2f} % [{lo:+.2f}, {hi:+.2f}] (R {r['replications']}),"
              f" predicted {r['reward_predicted']:+.2f} %: {r['verdict']}")


def _disturbance_config(args: argparse.Namespace) -> tuple[Any, list[str]]:
    """(DisturbanceConfig, notes) of ``experiment disturbance``'s options.

    ``--penetrations`` and ``--replications`` default to ``argparse.SUPPRESS``: an option the
    user gave is present in ``args``, so ``--quick`` shrinks only the ones not given (whatever
    their values) and an absent one takes the DisturbanceConfig default."""
    from platoonctl.experiments import bridge
    from platoonctl.experiments.common import parse_floats, parse_list
    from platoonctl.experiments.dist_design import (
        STRATEGIES,
        DisturbanceConfig,
        DriverConfig,
        base_spec,
        default_scenarios_dir,
    )
    from platoonctl.experiments.disturbance import drl_policies, quick

    given_pens, given_reps = hasattr(args, "penetrations"), hasattr(args, "replications")
    defaults = DisturbanceConfig.__dataclass_fields__
    notes: list[str] = []
    dyn = tuple(parse_list(args.dynamics.replace("both", "sumo,paper"), ("sumo", "paper"),
                           "dynamics"))
    pols = parse_list(args.policies, STRATEGIES, "policies")
    pens = (tuple(parse_floats(args.penetrations, "penetrations")) if given_pens
            else defaults["penetrations"].default)
    for p in pens:
        if not (0 <= p <= 0.5):
            raise ValueError(f"penetrations: P_CAV must be in [0, 0.5], got {p}")
    if args.end is not None and not args.end > 0:
        raise ValueError(f"end: must be > 0 s, got {args.end}")
    drivers = DriverConfig(args.drivers, args.human_sigma, args.human_speed_dev,
                           args.human_awareness)
    ok, why = bridge.available("sumo")
    if not ok:
        raise ValueError(f"disturbance: the SUMO co-simulation is not available: {why}")
    pfile, by_dyn = drl_policies(args.policy, dyn, notes) if "drl" in pols else (None, ())
    if "drl" in pols and pfile is None:
        pols.remove("drl")
        notes.append("skipped drl: no policy file (give --policy FILE)")
    if not pols:
        raise ValueError("policies: none of the requested strategies is available")
    if args.model is not None:
        if "oracle" not in pols:
            raise ValueError("--model: only the oracle strategy reads a model profile (add "
                             "oracle to --policies)")
        from platoonctl.core.profile import resolve_profile

        resolve_profile(args.model)  # a bad --model: one line before any work
    cfg = DisturbanceConfig(
        dynamics=dyn, penetrations=pens, policies=tuple(pols), model=args.model,
        policy_file=str(pfile) if "drl" in pols else None,
        policy_by_dynamics=by_dyn if "drl" in pols else (),
        scenarios_dir=str(args.scenarios or default_scenarios_dir()), end_s=args.end,
        seed=args.seed, drivers=drivers,
        replications=args.replications if given_reps else defaults["replications"].default,
        exclude_k=args.exclude_k, warmup_s=args.warmup,
    )
    if args.quick:
        cfg = quick(cfg, explicit_pens=given_pens, explicit_reps=given_reps)
    from platoonctl.experiments.dist_reward import no_baseline_note

    if (rnote := no_baseline_note(cfg.policies)) is not None:
        notes.append(rnote)
    for p in cfg.penetrations:  # fail now, not in a worker
        base_spec(cfg, p)
    return cfg, notes


def step_note(prof: Any, step: float, what: str) -> str:
    """The warning for a profile used at another step than it was calibrated at."""
    return (f"model profile {prof.name!r} was linearised at a {prof.step_length_s:g} s step, "
            f"{what} use {step:g} s: its max|H| is for {prof.step_length_s:g} s (lambda and "
            f"spacing do not depend on the step; SUMO's CACC amplifies more at a smaller one): "
            f"calibrate with --step-length {step:g} for these runs")


def _percent(fraction: float) -> str:
    """``+1.23 %`` for a finite fraction, ``-`` where nothing was measured."""
    from platoonctl.tables import num

    return num(100 * fraction, "+.2f") + " %" if math.isfinite(fraction) else "-"


def cmd_validate(args: argparse.Namespace) -> int:
    from pathlib import Path

    from platoonctl import atomic
    from platoonctl.core.profile import resolve_profile
    from platoonctl.core.types import PATTERN_NAMES
    from platoonctl.experiments.validate import GAIN_TOL, ValidateConfig, validate
    from platoonctl.tables import num, table

    pats = []
    for name in (x.strip().upper() for x in args.patterns.split(",") if x.strip()):
        if name not in PATTERN_NAMES:
            raise ValueError(f"patterns: unknown pattern {name!r} (one of "
                             f"{', '.join(PATTERN_NAMES)})")
        pats.append(PATTERN_NAMES.index(name))
    prof = resolve_profile(args.model)  # a bad --model: one line before any work
    step = args.step_length if args.step_length is not None else (prof.step_length_s or 0.1)
    if prof.step_length_s and abs(step - prof.step_length_s) > 1e-9 and "sumo" in (
            ("paper", "sumo") if args.dynamics == "both" else (args.dynamics,)):
        _note([step_note(prof, step, "the strings")])
    out = Path(args.out)
    if out.exists() and not args.overwrite:
        raise ValueError(f"--out {args.out} exists (give --overwrite or another --out)")
    # OUT.partial of an interrupted validate is resumed: its grid cache holds finished runs
    work = out.with_name(out.name + ".partial")
    cfg = ValidateConfig(work, ("paper", "sumo") if args.dynamics == "both"
                         else (args.dynamics,), args.model,
                         Path(args.scenario) if args.scenario else None, args.type_map,
                         args.unmapped, tuple(pats), 10 if args.quick else args.followers,
                         args.v_e, step, args.amplitude)
    opts = None
    if not args.no_orders:
        from dataclasses import replace as _replace

        from platoonctl.experiments.common import parse_floats, parse_list
        from platoonctl.experiments.disturbance import drl_policies
        from platoonctl.experiments.executor import ExecOptions
        from platoonctl.experiments.orders import STRATEGIES, OrdersConfig

        strat = tuple(parse_list(args.strategies, STRATEGIES, "strategies"))
        pnotes: list[str] = []
        pfile, by_dyn = (drl_policies(args.policy, cfg.dynamics, pnotes) if "drl" in strat
                         else (None, ()))
        _note(pnotes)
        if "drl" in strat and pfile is None:
            raise ValueError("policy: no DRL policy installed (give --policy FILE)")
        from platoonctl.experiments.dist_reward import no_baseline_note

        if (rnote := no_baseline_note(strat)) is not None:
            _note([rnote])
        grid = {k: getattr(args, k) if hasattr(args, k)
                else VALIDATE_GRID[k][1 if args.quick else 0] for k in VALIDATE_GRID}
        traffic = None
        if args.scenario:  # (c)-(e) on the user's traffic: its vTypes in their shares
            from platoonctl.sumo.traffic import traffic_of

            traffic = traffic_of(args.scenario, args.type_map, args.unmapped, prof, args.v_e)
            given = [k for k in ("penetrations", "drivers") if hasattr(args, k)]
            if given:
                raise ValueError(f"--{given[0]}: with --scenario the grid runs the scenario's "
                                 "own mix and drivers (its vTypes as written)")
            grid["penetrations"] = f"{round(traffic['shares'][0], 4):g}"
            grid["drivers"] = "own"
            _note([f"(c)-(e): strings of {args.scenario}'s vTypes in its demand shares ("
                   + ", ".join(f"{k} {x:.3f}" for k, x in zip(
                       ("CAV", "CHV", "AV", "HV"), traffic["shares"], strict=True))
                   + "), its own drivers, on a road at the profile's probe-lane limit "
                   f"{traffic['road_speed_mps']:g} m/s"])
        oc = OrdersConfig(dynamics=cfg.dynamics,
                          penetrations=tuple(parse_floats(grid["penetrations"], "penetrations")),
                          strategies=strat, policy_file=str(pfile) if pfile else None,
                          policy_by_dynamics=by_dyn, model=args.model,
                          replications=grid["replications"],
                          drivers=tuple(parse_list(grid["drivers"], ("paper", "human", "own"),
                                                   "drivers")),
                          v_e=args.v_e, warmup_s=grid["warmup"], end_s=grid["end"],
                          traffic=traffic)
        cfg = _replace(cfg, orders=oc, keep_runs=args.keep_runs)
        from platoonctl.experiments.dist_design import (
            DisturbanceConfig,
            base_spec,
            default_scenarios_dir,
        )

        if traffic is not None:
            grid_step = float(traffic["step_length_s"])
        else:
            spec, _ = base_spec(DisturbanceConfig(scenarios_dir=str(default_scenarios_dir()),
                                                  policies=("ps2",)), oc.penetrations[0])
            grid_step = float(spec.get("step_length_s", 0.01))
        if prof.step_length_s and abs(grid_step - prof.step_length_s) > 1e-9 and \
                "sumo" in cfg.dynamics:
            _note([step_note(prof, grid_step, "the (c)-(e) grid's runs")])
        opts = ExecOptions(workers=args.workers, progress=not args.no_progress,
                           desc="validate grid")
    res = _validate_in(work, lambda: validate(
        cfg, progress=lambda s: print(f"validate: {s}", flush=True), opts=opts))
    atomic.publish_dir(work, out, overwrite=True)  # --overwrite was checked before any work
    rows = [[r["dynamics"], r["pattern"], r["vtype"], num(r["lambda"], "+.3f"),
             num(r["max_gain_profile_tones"], ".4f"), num(r["max_gain_measured_tones"], ".4f"),
             "yes" if r["gain_within_tol"] else "NO !",
             f"{r['verdict_profile']}/{r['verdict_measured']}",
             _percent(r["spacing_rel_error"])] for r in res["summary"]]
    print("\n".join(table(["dynamics", "pattern", "vType", "lambda", "max|H| profile",
                           "measured", "within tol", "verdict profile/measured",
                           "spacing error"], rows, align="<<<>>>><>")))
    print(f"within tol: measured max|H| within ±{GAIN_TOL} of the profile's (NO !: outside "
          "it); verdict: string stability from the sign of lambda / from the measured gains; "
          "spacing error: measured equilibrium spacing vs the profile's (-: not measured)")
    n = len(res["summary"])
    pats = [r for r in res["summary"] if r.get("pattern_row", True)]
    from platoonctl.experiments.validate import SPACING_TOL

    print(f"patterns (a mix of several vTypes as the profile's mix): verdicts right "
          f"{sum(r['verdict_agrees'] for r in pats)}/{len(pats)}; spacing within "
          f"{100 * SPACING_TOL:g} % per vType: "
          f"{sum(abs(r['rel_error']) <= SPACING_TOL for r in res['spacing'])}/"
          f"{len(res['spacing'])}")
    if res["orders"]:
        from platoonctl.experiments.orders import CAPACITY_TOL, capacity_flags, tau_text

        assert cfg.orders is not None
        for f in capacity_flags(res["orders"], cfg.orders.strategies):
            print(f"FLAG {f['strategy']} {f['drivers']} {f['dynamics']} P_CAV {f['p_cav']:g}: "
                  f"settled flow {f['flow_measured']:.0f} veh/h is {100 * f['miss']:+.2f} % off "
                  f"the profile's capacity {f['capacity_profile']:.0f} of its topology "
                  f"(tolerance {100 * CAPACITY_TOL:g} %)")
        for o in res["orders"]:
            print(f"order {o['drivers']:<6} {o['dynamics']:<6} P_CAV {o['p_cav']:g}: "
                  f"tau(G_h, -speed SD) "
                  f"{tau_text(o['tau_gh_sd'], o.get('tau_gh_sd_undefined'))}, "
                  "tau(G_h, -amplification) "
                  f"{tau_text(o['tau_gh_amp'], o.get('tau_gh_amp_undefined'))}")
    for r in res.get("reward") or []:
        _print_reward([r], f"{r['dynamics']} ")
    print(f"gains within ±{GAIN_TOL}: {sum(r['gain_within_tol'] for r in res['summary'])}/{n}; "
          f"verdicts right: {sum(r['verdict_agrees'] for r in res['summary'])}/{n}; "
          f"wrote {args.out}/validate.md")
    return 0


def _validate_in(work: Any, body: Any) -> Any:
    """``body()`` writing into ``work`` (OUT.partial, a resumable cache): the folder is made
    and probed before any simulation (an unwritable or /proc --out is one line at once); on
    an error or a signal an empty one is removed, else it is kept with status.json and the
    CLI's line says so (docs/errors.md)."""
    from platoonctl.outdir import OWNER, OutputDir, claim

    od = OutputDir(work.with_name(work.name.removesuffix(".partial")), work)
    try:
        work.mkdir(parents=True, exist_ok=True)
        claim(work)  # the probe write; it also tells a later command who wrote the folder
    except OSError as exc:
        od.mark_incomplete(exc)  # removes what this made: it holds nothing
        raise PlatoonctlError(f"out: cannot write to {work} ({exc.strerror})") from None
    try:
        res = body()
    except BaseException as exc:
        od.mark_incomplete(exc)  # an empty folder removed; kept work named with its status
        raise
    (work / OWNER).unlink(missing_ok=True)
    (work / "status.json").unlink(missing_ok=True)  # a resumed validate has completed
    return res


def cmd_sensitivity(args: argparse.Namespace) -> int:
    from platoonctl.experiments import sensitivity as S

    cfg, notes = S.config_from_args(args)
    _note(notes)
    s = S.run(cfg, args.out, _opts(args, "sensitivity"), notes)
    _print_summary(s)
    return 0


def cmd_report(args: argparse.Namespace) -> int:
    from platoonctl.experiments import report as R

    path = R.write_report(args.out, policy=args.policy, v_e=args.v_e)
    print(f"report: {path}")
    return 0


def cmd_all(args: argparse.Namespace) -> int:
    from platoonctl.experiments import suite

    path = suite.run_all(args, _opts(args, "all"))
    print(f"report: {path}")
    return 0


def _print_summary(s: dict[str, Any]) -> None:
    from pathlib import Path

    ex = s.get("executor", {})
    wall = s.get("wall_s", {})
    print(
        f"{s['experiment']}: {ex.get('tasks')} tasks ({ex.get('cached')} cached, "
        f"{ex.get('computed')} computed) in {wall.get('total', float('nan')):.1f} s "
        f"on {ex.get('workers')} workers" + (f" via Ray {ex['ray']}" if ex.get("ray") else "")
    )
    for k, v in (s.get("headline") or {}).items():
        if isinstance(v, float):
            print(f"  {k}: {v:.4g}")
    if s.get("dir"):
        print(f"  outputs: {Path(s['dir'])}")


# --------------------------------------------------------------------------- experiment faults
# platoon integrity under V2V loss; the work is in platoonctl.experiments.faults


def register_faults(es: argparse._SubParsersAction) -> None:
    f = es.add_parser(
        "faults", formatter_class=HELP_FMT,
        help="V2V message loss 0-50%% x {DRL, PS2, PS1}: capacity, G_h (analytic), TTCI, "
        "collisions (SUMO)",
        description="Platoon integrity under communication faults (PS2's rule: a member "
        "that loses sight of a platoon mate's state splits the platoon there for that "
        "control interval). For each loss rate and strategy: the analytic model (capacity, "
        "G_h, platoon statistics over random sequences) and a SUMO run of the disturbance "
        "scenario (peak TTCI, speed SD, collisions, emergency brakings, fault counters). "
        "Writes OUT/faults/analytic.csv, sumo.csv, faults.png and summary.json.",
    )
    f.add_argument("--losses", default="0,0.1,0.2,0.3,0.4,0.5",
                   help="mean V2V message loss rates per link and interval [0-1)")
    f.add_argument("--policies", default="drl,ps2,ps1", help="strategies from drl, ps2, ps1")
    f.add_argument("--p-cav", type=float, default=0.3, help="P_CAV = P_CHV [-]")
    f.add_argument("--burst-length", type=float, default=0.0, metavar="INTERVALS",
                   help="mean loss burst length (Gilbert-Elliott, same mean loss) [control "
                   "intervals]; 0 = Bernoulli")
    f.add_argument("--sensor-dropout", type=float, default=0.0, metavar="P",
                   help="CAV sensor dropout applied at every point [0-1]")
    f.add_argument("--v2v-latency", type=int, default=0, metavar="K",
                   help="V2V latency applied at every point [control intervals]")
    f.add_argument("--fault-seed", type=int, default=0, help="seed of the fault draws")
    g = f.add_argument_group("analytic model")
    g.add_argument("--sequences", type=int, default=200, help="random sequences per point")
    g.add_argument("--n", dest="n_veh", type=int, default=1000, help="vehicles per sequence")
    g.add_argument("--rounds", type=int, default=None,
                   help="control intervals per sequence (default: the DRL policy's, else 4)")
    add_v_e(g, "of the analytic half")
    g.add_argument("--seed", type=int, default=0, help="seed of the sequences")
    g.add_argument("--no-analytic", action="store_true", help="skip the analytic half")
    s = f.add_argument_group("SUMO")
    s.add_argument("--scenario", default=None, metavar="SUMOCFG",
                   help="scenario; default the bundled paper_pXX for --p-cav")
    s.add_argument("--dynamics", choices=["sumo", "paper"], default="sumo",
                   help="car-following dynamics of the runs")
    s.add_argument("--end", type=float, default=None, metavar="S",
                   help="simulated end time [s]; default the scenario's")
    s.add_argument("--disturbance-start", type=float, default=None, metavar="S",
                   help="leader's disturbance start [s]; default the scenario's")
    s.add_argument("--sumo-seed", type=int, default=0, help="SUMO --seed")
    s.add_argument("--no-sumo", action="store_true", help="skip the SUMO half")
    _policy_option(f)
    _exec_options(f)
    f.set_defaults(func=cmd_faults)


def cmd_faults(args: argparse.Namespace) -> int:
    from platoonctl.experiments import bridge
    from platoonctl.experiments import faults as F
    from platoonctl.experiments.common import drl_policy, parse_floats, parse_list
    from platoonctl.experiments.executor import ExecOptions

    pols, notes, pfile = drl_policy(parse_list(args.policies, F.STRATEGIES, "policies"),
                                    args.policy)
    pols = list(pols)
    if not pols:
        raise ValueError("policies: none of the requested strategies is available")
    sumo = not args.no_sumo
    if sumo:
        ok, why = bridge.available("sumo")
        if not ok:
            sumo = False
            notes.append(f"skipped the SUMO half: {why}")
    cfg = F.FaultsExperimentConfig(
        losses=tuple(parse_floats(args.losses, "losses")), policies=tuple(pols),
        policy_file=str(pfile) if pfile else None, p_cav=args.p_cav,
        burst_length=args.burst_length, sensor_dropout=args.sensor_dropout,
        latency=args.v2v_latency, fault_seed=args.fault_seed, analytic=not args.no_analytic,
        sequences=args.sequences, n_veh=args.n_veh, rounds=args.rounds, v_e=args.v_e,
        seed=args.seed, sumo=sumo, scenario=args.scenario or "", dynamics=args.dynamics,
        end_s=args.end, disturbance_start_s=args.disturbance_start, sumo_seed=args.sumo_seed,
    )
    if not (cfg.analytic or cfg.sumo):
        raise ValueError("faults: nothing to do (both halves skipped)")
    _note(notes)
    from platoonctl.outdir import check_writable_dir, hold_folder_lock

    check_writable_dir(args.out)
    hold_folder_lock(args.out)  # a second experiment into this --out is refused (issue 20)
    opts = ExecOptions(workers=args.workers, ray_address=args.ray,
                       progress=not args.no_progress, desc="faults")
    s = F.run(cfg, args.out, opts, notes)
    ex = s["executor"]
    print(f"faults: {ex['tasks']} tasks ({ex['cached']} cached, {ex['computed']} computed) in "
          f"{s['wall_s']['total']:.1f} s on {ex['workers']} workers")
    for k, v in s["headline"].items():
        print(f"  {k}: {v:.4g}")
    print(f"  outputs: {s['files']['figure']} and CSVs beside it")
    return 0
