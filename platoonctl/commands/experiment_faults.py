"""``platoonctl experiment faults``: platoon integrity under V2V loss (registered by
``platoonctl.commands.experiment``; the work is in ``platoonctl.experiments.faults``)."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable

from platoonctl.options.speed import add_v_e


def register_faults(es: argparse._SubParsersAction, fmt: type,
                    exec_options: Callable[[argparse.ArgumentParser], None],
                    policy_option: Callable[[argparse.ArgumentParser], None]) -> None:
    f = es.add_parser(
        "faults", formatter_class=fmt,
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
    policy_option(f)
    exec_options(f)
    f.set_defaults(func=cmd_faults)


def cmd_faults(args: argparse.Namespace) -> int:
    from platoonctl.experiments import faults as F
    from platoonctl.experiments import seams
    from platoonctl.experiments.common import find_policy, parse_floats, parse_list
    from platoonctl.experiments.executor import ExecOptions

    notes: list[str] = []
    pols = parse_list(args.policies, F.STRATEGIES, "policies")
    pfile = None
    if "drl" in pols:
        ok, why = seams.available("drl")
        pfile = find_policy(args.policy) if ok else None
        if not ok or pfile is None:
            pols.remove("drl")
            notes.append(f"skipped drl: {why or 'no policy file (give --policy FILE)'}")
    if not pols:
        raise ValueError("policies: none of the requested strategies is available")
    sumo = not args.no_sumo
    if sumo:
        ok, why = seams.available("sumo")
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
    for m in notes:
        print(f"note: {m}", file=sys.stderr)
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
