"""Find what a replay needs in a run directory: the FCD and the scenario's net file."""

from __future__ import annotations

import json
import xml.etree.ElementTree as ET
from collections.abc import Iterator
from pathlib import Path

from platoonctl.errors import PlatoonctlError

NET_SUFFIXES = (".net.xml", ".net.xml.gz")


def find_fcd(run_dir: Path) -> Path:
    if not run_dir.exists():
        raise PlatoonctlError(f"{run_dir}: run directory not found")
    if not run_dir.is_dir():
        raise PlatoonctlError(f"{run_dir}: not a directory (expected a run directory)")
    for name in ("fcd.xml", "fcd.xml.gz"):
        if (run_dir / name).is_file():
            return run_dir / name
    raise PlatoonctlError(f"{run_dir}: no fcd.xml (was the run written with FCD output?)")


def _strings(node: object, key: str = "") -> Iterator[tuple[str, str]]:
    if isinstance(node, dict):
        for k, v in node.items():
            yield from _strings(v, str(k))
    elif isinstance(node, list):
        for v in node:
            yield from _strings(v, key)
    elif isinstance(node, str):
        yield key, node


def _resolve(text: str, bases: list[Path]) -> Path | None:
    p = Path(text).expanduser()
    if p.is_absolute():
        return p if p.is_file() else None
    for base in bases:
        if (base / p).is_file():
            return base / p
    return None


def net_from_sumocfg(sumocfg: Path) -> Path:
    try:
        root = ET.parse(sumocfg).getroot()
    except (ET.ParseError, OSError) as exc:
        raise PlatoonctlError(f"{sumocfg}: cannot read the sumocfg: {exc}") from None
    node = root.find("./input/net-file")
    if node is None:
        node = root.find(".//net-file")
    if node is None or not node.get("value"):
        raise PlatoonctlError(f"{sumocfg}: no <net-file> in the sumocfg")
    value = node.get("value", "").split(",")[0].strip()
    net = _resolve(value, [sumocfg.parent])
    if net is None:
        raise PlatoonctlError(f"{sumocfg}: net file {value!r} not found")
    return net


def find_net(run_dir: Path) -> Path:
    """The net file named in RUN_DIR/config.json (any string value ending in .net.xml[.gz], or
    the net-file of a .sumocfg it names); relative paths are tried against the run directory,
    the current directory and the sumocfg's directory."""
    cfg_path = run_dir / "config.json"
    if not cfg_path.is_file():
        raise PlatoonctlError(f"{run_dir}: no config.json to find the net in (pass --net FILE)")
    try:
        cfg = json.loads(cfg_path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise PlatoonctlError(f"{cfg_path}: malformed JSON: {exc}") from None
    bases = [run_dir, Path.cwd()]
    strings = list(_strings(cfg))
    for _key, value in strings:
        if value.endswith(NET_SUFFIXES):
            net = _resolve(value, bases)
            if net is not None:
                return net
    for _key, value in strings:
        if value.endswith(".sumocfg"):
            sumocfg = _resolve(value, bases)
            if sumocfg is not None:
                return net_from_sumocfg(sumocfg)
    raise PlatoonctlError(f"{cfg_path}: names no existing net or sumocfg file (pass --net FILE)")


def find_sumocfg(run_dir: Path) -> Path | None:
    """The scenario .sumocfg named in RUN_DIR/config.json (None if none is found)."""
    try:
        cfg = json.loads((run_dir / "config.json").read_text())
    except (OSError, json.JSONDecodeError, UnicodeDecodeError):
        return None
    for _key, value in _strings(cfg):
        if value.endswith(".sumocfg"):
            found = _resolve(value, [run_dir, Path.cwd()])
            if found is not None:
                return found
    return None
