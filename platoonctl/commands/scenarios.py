"""``platoonctl scenarios``: list the bundled SUMO scenarios; ``scenarios copy NAME DIR`` writes
one out for a user to edit."""

from __future__ import annotations

import argparse
import json
import xml.etree.ElementTree as ET
from pathlib import Path

from platoonctl import resources, tables


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "scenarios",
        help="list the bundled SUMO scenarios, or copy one out to edit",
        description="The SUMO scenarios that ship inside the package (found from any working "
        "directory).  Every command takes their names where it takes a scenario "
        "(`platoonctl run paper_p20`).  `platoonctl scenarios copy NAME DIR` writes scenario "
        "NAME into the new folder DIR (`platoonctl run DIR` then runs the copy).",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    p.set_defaults(func=list_command)
    acts = p.add_subparsers(dest="action", metavar="ACTION", parser_class=type(p))
    ls = acts.add_parser("list", help="list the bundled scenarios (the default action)")
    ls.set_defaults(func=list_command)
    cp = acts.add_parser("copy", help="write a bundled scenario into a new folder",
                         description="Copy the files of bundled scenario NAME into DIR "
                         "(created; an existing non-empty DIR is refused unless --overwrite).")
    cp.add_argument("name", metavar="NAME", help="bundled scenario (platoonctl scenarios)")
    cp.add_argument("dest", metavar="DIR", type=Path, help="folder to write it into")
    cp.add_argument("--overwrite", action="store_true",
                    help="write into an existing non-empty DIR (files of the same name replaced)")
    cp.set_defaults(func=copy_command)


def describe(d: Path) -> str:
    """One line on a bundled scenario: vehicles and mix (its scenario.json), step and end."""
    parts: list[str] = []
    spec_file = d / "scenario.json"
    meta = json.loads(spec_file.read_text()) if spec_file.is_file() else {}
    if "spec" in meta:  # written by tools/make_scenario.py
        spec = meta["spec"]
        shares = "/".join(f"{100 * float(spec.get(k, 0)):.0f}"
                          for k in ("p_cav", "p_chv", "p_av", "p_hv"))
        parts.append(f"{spec.get('n_vehicles', '?')} vehicles, CAV/CHV/AV/HV {shares} %")
    else:
        parts.append("own vTypes and demand (flows/routes)")
        if meta.get("lane_changes"):
            parts.append("scripted lane changes (scenario.json)")
    if (d / "types.toml").is_file():
        parts.append(f"run with --type-map @{d.name}/types.toml")
    try:
        root = ET.parse(d / resources.SCENARIO_FILE).getroot()
        step = root.find("./time/step-length")
        end = root.find("./time/end")
        if step is not None:
            parts.append(f"step {step.get('value')} s")
        if end is not None:
            parts.append(f"end {end.get('value')} s")
    except ET.ParseError:
        parts.append("unreadable scenario.sumocfg")
    return ", ".join(parts)


def list_command(args: argparse.Namespace) -> int:
    names = resources.scenario_names()
    if not names:
        raise resources.ResourceError(
            f"scenarios: no bundled scenarios under {resources.scenarios_dir()} (broken install)")
    print("bundled scenarios (inside the installed package, "
          f"{resources.scenarios_dir()}: copy one out before editing it):")
    rows = [(n, describe(resources.scenario_dir(n))
             + ("  (default)" if n == resources.DEFAULT_SCENARIO_NAME else "")) for n in names]
    print("\n".join(tables.pairs(rows)))
    print("run one: platoonctl run NAME (its files by name too: --type-map @NAME/types.toml); "
          "edit one: platoonctl scenarios copy NAME DIR, then platoonctl run DIR")
    return 0


def copy_command(args: argparse.Namespace) -> int:
    cfg = resources.copy_scenario(args.name, args.dest, overwrite=args.overwrite)
    print(f"copied {args.name} to {cfg.parent}/ (run it: platoonctl run {cfg})")
    return 0
