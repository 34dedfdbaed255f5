"""``platoonctl replay RUN_DIR``: replay a run's FCD in sumo-gui, coloured by type and platoon role."""

from __future__ import annotations

import argparse
import math
import os
import shutil
import sys
from pathlib import Path

from platoonctl.errors import PlatoonctlError
from platoonctl.replay.layout import SCREENSHOT_SIZE

LEGEND = (
    "colours: hue = vehicle type (CAV blue, CHV green, AV orange, HV grey, scenario leader red); "
    "shade = platoon role (darkest = platoon leader, full = member, light = no platoon)"
)


def _size(text: str) -> tuple[int, int]:
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected WIDTHxHEIGHT in pixels, got {text!r}") from None
    if not (64 <= w <= 8192 and 64 <= h <= 8192):
        raise argparse.ArgumentTypeError(f"size must be 64..8192 px per side, got {text!r}")
    return w, h


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "replay",
        help="replay a run in sumo-gui, vehicles coloured by type and platoon role",
        description="Open sumo-gui on the run's FCD (RUN_DIR/fcd.xml) and the scenario's net "
        "(from RUN_DIR/config.json).  Every vehicle follows its recorded trajectory (SUMO's "
        "fcd-replay device); its colour shows its type and platoon role over time.  "
        + LEGEND
        + ".  With --screenshot the replay runs headless (Xvfb when DISPLAY is unset), writes "
        "one PNG and quits.  Generated files go to RUN_DIR/replay/ (sumo-gui -c "
        "RUN_DIR/replay/replay.sumocfg replays it by hand).",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    p.add_argument(
        "run_dir", type=Path, metavar="RUN_DIR", help="a run directory of platoonctl run"
    )
    p.add_argument(
        "--screenshot",
        type=Path,
        metavar="FILE",
        default=None,
        help="write a PNG of the view at --screenshot-time and quit (headless)",
    )
    p.add_argument(
        "--screenshot-time",
        type=float,
        metavar="S",
        default=None,
        help="simulation time of the screenshot [s]; default: the last FCD time in the window",
    )
    p.add_argument(
        "--begin", type=float, metavar="S", default=None, help="replay from this time [s]"
    )
    p.add_argument(
        "--end", type=float, metavar="S", default=None, help="replay up to this time [s]"
    )
    p.add_argument(
        "--delay",
        type=float,
        metavar="MS",
        default=20.0,
        help="wall time per simulation step of the interactive replay [ms] (0 = as fast as "
        "possible)",
    )
    p.add_argument(
        "--gui-binary",
        type=Path,
        metavar="PATH",
        default=None,
        help="sumo-gui executable; default: sumo-gui from PATH or next to this Python",
    )
    p.add_argument(
        "--net",
        type=Path,
        metavar="FILE",
        default=None,
        help="net file; default: the one named in RUN_DIR/config.json",
    )
    p.add_argument(
        "--size",
        type=_size,
        metavar="WxH",
        default="x".join(map(str, SCREENSHOT_SIZE)),
        help="screenshot size [px]",
    )
    p.add_argument(
        "--view-width",
        type=float,
        metavar="M",
        default=None,
        help="length of road shown [m], from the front vehicle backwards; default: all "
        "vehicles in the screenshot, 0.6 m per pixel of --size width in the interactive replay",
    )
    p.add_argument(
        "--rows",
        type=int,
        metavar="N",
        default=None,
        help="fold the road into N rows in the screenshot, front of the traffic first; "
        "default: as few rows as keep <= 0.6 m per pixel",
    )
    p.add_argument(
        "--out-dir",
        type=Path,
        metavar="DIR",
        default=None,
        help="where to write the replay files; default: RUN_DIR/replay",
    )
    p.set_defaults(func=run)


def find_gui_binary(explicit: Path | None) -> Path:
    if explicit is not None:
        if not (explicit.is_file() and os.access(explicit, os.X_OK)):
            raise PlatoonctlError(f"--gui-binary: {explicit} is not an executable file")
        return explicit
    found = shutil.which("sumo-gui")
    if found:
        return Path(found)
    sibling = Path(sys.executable).parent / "sumo-gui"
    if sibling.is_file() and os.access(sibling, os.X_OK):
        return sibling
    raise PlatoonctlError("sumo-gui not found (install eclipse-sumo, or pass --gui-binary PATH)")


def _check_args(args: argparse.Namespace) -> None:
    for name in ("begin", "end", "screenshot_time", "delay", "view_width"):
        v = getattr(args, name)
        if v is not None and not math.isfinite(v):
            raise PlatoonctlError(f"--{name.replace('_', '-')}: must be finite, got {v}")
    if args.delay < 0:
        raise PlatoonctlError(f"--delay: must be >= 0 ms, got {args.delay}")
    if args.begin is not None and args.end is not None and args.end < args.begin:
        raise PlatoonctlError(f"--end ({args.end}) is before --begin ({args.begin})")
    if args.view_width is not None and args.view_width <= 0:
        raise PlatoonctlError(f"--view-width: must be > 0 m, got {args.view_width}")
    if args.screenshot is not None:
        if args.screenshot.suffix.lower() != ".png":
            raise PlatoonctlError(f"--screenshot: {args.screenshot} must end in .png")
        parent = args.screenshot.resolve().parent
        if not parent.is_dir():
            raise PlatoonctlError(f"--screenshot: directory {parent} does not exist")


def run(args: argparse.Namespace) -> int:
    from platoonctl.replay.session import ReplayOptions, replay

    _check_args(args)
    opts = ReplayOptions(
        run_dir=args.run_dir,
        net=args.net,
        gui_binary=find_gui_binary(args.gui_binary),
        begin=args.begin,
        end=args.end,
        delay_ms=args.delay,
        screenshot=args.screenshot,
        screenshot_time=args.screenshot_time,
        size=args.size,
        view_width_m=args.view_width,
        rows=args.rows,
        out_dir=args.out_dir,
    )
    result = replay(opts, log=lambda msg: print(msg, file=sys.stderr))
    if result.screenshot is not None:
        print(f"screenshot: {result.screenshot} (t = {result.screenshot_time:g} s)")
    print(f"replay files: {result.files.sumocfg} (sumo-gui -c {result.files.sumocfg})")
    return 0
