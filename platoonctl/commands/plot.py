"""``platoonctl plot RUN_DIR``: the pictures of a run (time-space diagram, speeds), again."""

from __future__ import annotations

import argparse
import time
from pathlib import Path


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "plot",
        help="draw a run's pictures: time-space diagram by type and platoon role, speeds",
        description="Draw the pictures `platoonctl run` writes (unless --no-plots) from the "
        "run directory's own tables (positions/speeds/roles/vehicles.parquet, summary.json): "
        "time_space.png (1600x900 px: every vehicle's position over time, hue = type CAV "
        "blue, CHV green, AV orange, HV grey, the disturbance vehicle red; shade = platoon "
        "role: darkest = platoon leader, full = member, light = no platoon) and speeds.png "
        "(1600x600 px: every vehicle's speed [m/s] over time in its type's colour, the mean "
        "over the road black).  Samples are thinned to about one per pixel of the time axis.",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    p.add_argument("run_dir", type=Path, metavar="RUN_DIR", help="a run directory of platoonctl run")
    p.add_argument("--out", type=Path, default=None, metavar="DIR",
                   help="folder of the PNGs (default: RUN_DIR)")
    p.set_defaults(func=plot_command)


def plot_command(args: argparse.Namespace) -> int:
    from platoonctl.outdir import check_writable_dir
    from platoonctl.run_plots import check_run_dir, write_pictures

    check_run_dir(args.run_dir)
    check_writable_dir(args.out if args.out is not None else args.run_dir)
    t0 = time.perf_counter()
    files = write_pictures(args.run_dir, args.out)
    print(f"pictures: {', '.join(str(f) for f in files)} ({time.perf_counter() - t0:.1f} s)")
    return 0
