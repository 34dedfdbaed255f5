"""``platoonctl analyze``: analytic capacity, G_h and platoon statistics of PS1 and PS2."""

from __future__ import annotations

import argparse
import json

import numpy as np

from platoonctl import tables
from platoonctl.core import (
    MetricConfig,
    Penetration,
    TopologyConfig,
    build_topology,
    sample_types,
    sequence_metrics,
)
from platoonctl.core.analytic_metrics import road_metrics
from platoonctl.core.topology import Bridging, Scheme
from platoonctl.options.model import add_model_option, metric_profile, profile_from
from platoonctl.options.speed import add_v_e
from platoonctl.options.topology import add_topology

METRIC_LABELS = {
    "capacity": "capacity [veh/h]",
    "gh": "G_h [-]",
    "n_platoons": "platoons (size>=2)",
    "mean_size": "mean platoon size",
    "max_size": "max platoon size",
}


def add_scenario_options(p: argparse.ArgumentParser) -> None:
    """Penetration and topology options shared by the analytic commands."""
    g = p.add_argument_group("traffic")
    g.add_argument("--p-cav", type=float, default=0.25, help="share of CAVs [0-1]")
    g.add_argument("--p-chv", type=float, default=0.25, help="share of CHVs [0-1]")
    g.add_argument("--p-av", type=float, default=0.25, help="share of AVs [0-1]")
    g.add_argument("--p-hv", type=float, default=0.25, help="share of HVs [0-1]")
    g.add_argument("--n", type=int, default=1000, help="vehicles per sequence")
    g.add_argument("--lanes", type=int, default=1, metavar="N",
                   help="lanes of the road: N independent sequences of --n vehicles each, "
                   "capacity and G_h summed over the lanes (an approximation: no lane "
                   "changes, lanes independent; docs/core.md)")
    g = p.add_argument_group("topology")
    add_topology(g)
    add_v_e(g, "of capacity, G_h and the range check")


def penetration_from(args: argparse.Namespace) -> Penetration:
    return Penetration(args.p_cav, args.p_chv, args.p_av, args.p_hv)


def topology_config_from(args: argparse.Namespace, scheme: Scheme | str) -> TopologyConfig:
    return TopologyConfig(
        scheme=Scheme(scheme), l_max=args.l_max, comm_range_m=args.comm_range,
        bridging=Bridging(args.bridging),
    )


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "analyze",
        help="analytic capacity, G_h and platoon statistics of PS1 and PS2",
        description="Draw random sequences and print lane capacity, the string-stability "
        "discriminant G_h and platoon statistics under PS1 (connected) and PS2 (hybrid) "
        "platooning, as mean and standard deviation over the seeds.",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    add_scenario_options(p)
    p.add_argument("--seeds", type=int, default=20, help="number of random sequences")
    p.add_argument("--seed", type=int, default=0, help="first random seed")
    p.add_argument(
        "--scheme", choices=["ps1", "ps2", "both"], default="both", help="schemes to analyse"
    )
    p.add_argument("--json", action="store_true", help="print JSON instead of a table")
    add_model_option(p)
    p.set_defaults(func=run)


def analyze(args: argparse.Namespace) -> dict[str, dict[str, dict[str, float]]]:
    if args.n < 2:
        raise ValueError(f"n: need at least 2 vehicles, got {args.n}")
    if args.seeds < 1:
        raise ValueError(f"seeds: need at least 1, got {args.seeds}")
    lanes = int(getattr(args, "lanes", 1))
    if lanes < 1:
        raise ValueError(f"lanes: need at least 1, got {lanes}")
    pen = penetration_from(args)
    mcfg = MetricConfig(v_e=args.v_e, profile=metric_profile(args))
    rng = np.random.default_rng(args.seed)
    types = sample_types(rng, args.seeds * lanes, args.n, pen)  # road e: rows e*lanes..
    schemes = ["ps1", "ps2"] if args.scheme == "both" else [args.scheme]
    out: dict[str, dict[str, dict[str, float]]] = {}
    for s in schemes:
        topo = build_topology(types, config=topology_config_from(args, s), v_e=args.v_e,
                              spacing_m=mcfg.loose_spacing(types))
        m = road_metrics(sequence_metrics(topo, mcfg), lanes)
        out[s] = {
            k: {"mean": float(np.mean(getattr(m, k))), "sd": float(np.std(getattr(m, k)))}
            for k in METRIC_LABELS
        }
    return out


def run(args: argparse.Namespace) -> int:
    res = analyze(args)
    if args.json:
        print(json.dumps({"config": vars_json(args),
                          "model_profile": profile_from(args).record(args.model),
                          "results": res}, indent=2))
        return 0
    schemes = list(res)
    print(
        f"N = {args.n}" + (f" per lane x {args.lanes} lanes (capacity and G_h: sums "
                           "over the lanes)" if getattr(args, "lanes", 1) > 1 else "")
        + f", {args.seeds} seeds, P = (CAV {args.p_cav}, CHV {args.p_chv}, "
        f"AV {args.p_av}, HV {args.p_hv}), v_e = {args.v_e} m/s, "
        f"l_max = {args.l_max or 'unbounded'}, range = {args.comm_range} m, "
        f"model {args.model}"
    )
    rows = [[label, *(f"{res[s][k]['mean']:.3f} ± {res[s][k]['sd']:.3f}" for s in schemes)]
            for k, label in METRIC_LABELS.items()]
    print("\n".join(tables.table(["metric", *(s.upper() for s in schemes)], rows)))
    return 0


def vars_json(args: argparse.Namespace) -> dict[str, object]:
    return {k: v for k, v in vars(args).items() if k not in ("func",)}
