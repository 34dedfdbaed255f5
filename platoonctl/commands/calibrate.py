"""``platoonctl calibrate``: a model profile from the scenario's own vTypes (SUMO's laws)."""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from platoonctl import tables
from platoonctl.atomic import write_json
from platoonctl.core.profile import describe

#: most speeds one calibration probes (~35 ms each on the 2-core machine: ~35 s), checked
#: before a grid is built, so a tiny STEP is refused at once instead of after minutes
MAX_V_GRID = 1000
#: how close --at must be to a grid speed to name it [m/s] (the grid is rounded to 1e-6)
AT_TOL = 1e-6


def parse_speeds(text: str) -> tuple[float, ...]:
    """``20`` | ``18,20,22`` | ``LO:HI:STEP`` (inclusive) -> speeds [m/s] (finite, at most
    MAX_V_GRID of them)."""
    bad = argparse.ArgumentTypeError(
        f"{text!r}: expected a speed, a comma list or LO:HI:STEP in m/s")
    try:
        vals = [float(x) for x in text.split(":" if ":" in text else ",")]
    except ValueError:
        raise bad from None
    if not all(np.isfinite(vals)):
        raise argparse.ArgumentTypeError(f"{text!r}: speeds must be finite numbers [m/s]")
    if ":" in text:
        if len(vals) != 3 or not (vals[2] > 0 and vals[1] >= vals[0]):
            raise bad
        lo, hi, step = vals
        n = int(np.floor((hi - lo) / step + 1e-9)) + 1  # finite: hi, lo, step are
        vals = [float(round(lo + i * step, 6)) for i in range(min(n, MAX_V_GRID + 1))]
    else:
        n = len(vals)
    if n > MAX_V_GRID:
        raise argparse.ArgumentTypeError(
            f"{text!r}: {n} speeds; at most {MAX_V_GRID} per calibration (a larger STEP)")
    return tuple(vals)


def table_speed(at: float | None, grid: tuple[float, ...]) -> float:
    """The v_e of the printed table: ``--at`` when it is on the grid (else an error naming the
    grid), without ``--at`` the grid speed nearest 20 m/s."""
    if at is None:
        return min(grid, key=lambda v: abs(v - 20.0))
    if not np.isfinite(at):
        raise ValueError(f"at: {at!r} is not a speed [m/s]")
    near = min(grid, key=lambda v: abs(v - at))
    if abs(near - at) > AT_TOL:
        span = (f"{grid[0]:g} m/s" if len(grid) == 1
                else f"{len(grid)} speeds, {grid[0]:g}-{grid[-1]:g} m/s")
        raise ValueError(f"at: {at:g} m/s is not a speed of the --v-e grid ({span}); give one "
                         "of the grid's speeds")
    return near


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
                   f"of it, every 0.25 m/s; at most {MAX_V_GRID} speeds)")
    p.add_argument("--step-length", type=float, default=None,
                   help="simulation step the law is linearised at [s] (default: the scenario's)")
    p.add_argument("--exclude", default=None,
                   help="comma-separated vTypes not to probe (default: the disturbance "
                   "leader's vType of platoonctl's generated scenarios)")
    p.add_argument("--name", default=None, help="profile name (default: the --out file's stem)")
    p.add_argument("--at", type=float, default=None,
                   help="v_e of the printed table [m/s]; must be a speed of the --v-e grid "
                   "(default: the grid speed nearest 20)")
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
    # a wrong --at costs nothing: refused before calibrating when --v-e gives the grid, else
    # (the grid comes from the scenario) right after it, before anything is written
    at = None if args.v_e is None else table_speed(args.at, args.v_e)
    exclude = None if args.exclude is None else tuple(
        x.strip() for x in args.exclude.split(",") if x.strip())
    from platoonctl.resources import scenario_arg

    cfg = CalibrateConfig(scenario_arg(args.scenario), args.type_map, args.unmapped, args.v_e,
                          args.step_length, args.name or out.stem, exclude)
    cal = calibrate(cfg)
    prof = cal.profile
    if at is None:
        at = table_speed(args.at, prof.v_e)
    write_json(out, prof.to_json())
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
