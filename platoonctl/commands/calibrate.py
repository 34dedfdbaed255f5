"""``platoonctl calibrate``: a model profile from the scenario's own vTypes (SUMO's laws)."""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from platoonctl import tables
from platoonctl.atomic import write_json
from platoonctl.core.profile import describe


def parse_speeds(text: str) -> tuple[float, ...]:
    """``20`` | ``18,20,22`` | ``LO:HI:STEP`` (inclusive) -> speeds [m/s]."""
    try:
        if ":" in text:
            lo, hi, step = (float(x) for x in text.split(":"))
            if not (step > 0 and hi >= lo):
                raise ValueError
            n = int(np.floor((hi - lo) / step + 1e-9)) + 1
            return tuple(float(round(lo + i * step, 6)) for i in range(n))
        return tuple(float(x) for x in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"{text!r}: expected a speed, a comma list or LO:HI:STEP in m/s") from None


#: calibrate's table (one row per pattern at --at)
CALIBRATE_HEADER = ["pattern", "model", "lambda", "max|H|", "w_peak [rad/s]", "spacing [m]",
                    "regimes", "lambda, max|H| taken in"]
CALIBRATE_LEGEND = ("regimes: branches of the vTypes' car-following law at v_e; lambda, max|H| "
                    "taken in: the branch the linearisation holds in (a pattern of several vTypes: "
                    "their mean)")


def register(sub: argparse._SubParsersAction) -> None:
    from platoonctl.sumo.run_types import DEFAULT_SCENARIO
    from platoonctl.sumo.vtypes import UNMAPPED_CHOICES

    p = sub.add_parser(
        "calibrate",
        help="derive a model profile from the scenario's vTypes (SUMO's own laws)",
        description="Linearise the car-following law of every vType that drives a headway "
        "pattern in SCENARIO (the derived CAV/CHV pattern vTypes, the AV/HV vTypes as written) "
        "through libsumo's getFollowSpeed, without simulating the demand: equilibrium gap by "
        "bisection, finite-difference coefficients on either side of the equilibrium, the "
        "regimes of piecewise laws, lambda, |H(iw)| and the equilibrium spacing per v_e. The "
        "profile is used with --model FILE by analyze, train, evaluate and experiment "
        "(docs/model.md).",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    p.add_argument("scenario", nargs="?", default=str(DEFAULT_SCENARIO),
                   help="the .sumocfg (or its folder) whose vTypes are calibrated, or the name "
                   "of a bundled scenario (platoonctl scenarios)")
    p.add_argument("--out", required=True, help="profile JSON to write")
    p.add_argument("--overwrite", action="store_true", help="replace an existing --out file")
    p.add_argument("--type-map", default=None,
                   help="VTYPE=TYPE entries or @file, as for run (docs/sumo.md)")
    p.add_argument("--unmapped", choices=UNMAPPED_CHOICES, default="error",
                   help="type of vTypes without a platoonctl type")
    p.add_argument("--v-e", type=parse_speeds, default=None, metavar="SPEEDS",
                   help="equilibrium speeds of the grid [m/s]: V, V1,V2,... or LO:HI:STEP "
                   "(default: from the scenario: up to the highest speed every probed vType "
                   "keeps on the probe lane (its limit x speedFactor, maxSpeed), down to half "
                   "of it, every 0.25 m/s)")
    p.add_argument("--step-length", type=float, default=None,
                   help="simulation step the law is linearised at [s] (default: the scenario's)")
    p.add_argument("--exclude", default=None,
                   help="comma-separated vTypes not to probe (default: the disturbance "
                   "leader's vType of platoonctl's generated scenarios)")
    p.add_argument("--name", default=None, help="profile name (default: the --out file's stem)")
    p.add_argument("--at", type=float, default=20.0, help="v_e of the printed table [m/s]")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from platoonctl.sumo.calibrate import CalibrateConfig, calibrate

    out = Path(args.out)
    if out.is_dir():
        raise ValueError(f"--out {args.out}: is a directory; give a file name")
    if not out.parent.is_dir():
        raise ValueError(f"--out {args.out}: folder {out.parent} does not exist")
    if out.exists() and not args.overwrite:
        raise ValueError(f"--out {args.out} exists (give --overwrite or another --out)")
    exclude = None if args.exclude is None else tuple(
        x.strip() for x in args.exclude.split(",") if x.strip())
    from platoonctl.resources import scenario_arg

    cfg = CalibrateConfig(scenario_arg(args.scenario), args.type_map, args.unmapped, args.v_e,
                          args.step_length, args.name or out.stem, exclude)
    cal = calibrate(cfg)
    prof = cal.profile
    write_json(out, prof.to_json())
    at = min(prof.v_e, key=lambda v: abs(v - args.at))
    print(f"profile {prof.name!r} ({prof.hash[:12]}): {len(cal.members)} vTypes, "
          f"{len(prof.v_e)} speeds {prof.v_e[0]:g}-{prof.v_e[-1]:g} m/s, step "
          f"{prof.step_length_s:g} s, {cal.seconds:.2f} s")
    print(f"at v_e = {at:g} m/s:")
    rows = [[r["pattern"], r["model"], f"{r['lambda']:.3f}", f"{r['max_gain']:.4f}",
             f"{r['omega_peak']:.3f}", f"{r['spacing_m']:.2f}", str(r["regimes"]),
             str(r["gh_regime"])] for r in describe(prof, at)]
    print("\n".join(tables.table(CALIBRATE_HEADER, rows)))
    print(CALIBRATE_LEGEND)
    for n in prof.source.get("notes", []):
        print(f"note: {n}")
    print(f"wrote {args.out}")
    return 0
