"""Read SUMO's standard ``--fcd-output`` into struct-of-arrays (pure: no SUMO needed).

One record per (timestep, vehicle) line.  Required attributes: ``id``, ``x``, ``y``, ``type``;
``angle``, ``speed``, ``pos``, ``lane`` are used when present.  The vehicle params written by
``--fcd-output.params`` are optional and may be missing on some records: ``z`` (position in the
platoon, 0 = none, 1 = leader), ``platoon`` (platoon id: any text, e.g. the leader's id or an
index; "-1" / "" / "none" = none), ``pattern`` and ``platoonctl.type``.
Malformed XML or a file without vehicles raises :class:`FcdError` (one line, CLI exit 2).
"""

from __future__ import annotations

import gzip
import math
import xml.etree.ElementTree as ET
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from platoonctl.errors import PlatoonctlError


class FcdError(PlatoonctlError):
    """The FCD file is missing, malformed or holds no usable vehicle records."""


@dataclass(frozen=True)
class Fcd:
    """Records in file order (grouped by timestep).  Indices point into the name tables."""

    times: NDArray[np.float64]  # (T,) timestep times [s], increasing
    t_idx: NDArray[np.int32]  # (R,) index into times
    veh: NDArray[np.int32]  # (R,) index into veh_ids
    x: NDArray[np.float64]  # (R,) [m]
    y: NDArray[np.float64]
    angle: NDArray[np.float64]  # (R,) [deg], NaN if absent
    speed: NDArray[np.float64]  # (R,) [m/s], NaN if absent
    pos: NDArray[np.float64]  # (R,) position on the lane [m], NaN if absent
    lane: NDArray[np.int32]  # (R,) index into lanes, -1 if absent
    vtype: NDArray[np.int32]  # (R,) index into vtypes
    platoon: NDArray[np.int32]  # (R,) index into platoons; -1 = absent or "no platoon"
    z: NDArray[np.int32]  # (R,) position-in-platoon param, -1 if absent
    pattern: NDArray[np.int32]  # (R,) index into patterns (``pattern`` param), -1 if absent
    ptype: NDArray[np.int32]  # (R,) index into ptypes (``platoonctl.type`` param), -1 if absent
    veh_ids: tuple[str, ...]
    lanes: tuple[str, ...]
    vtypes: tuple[str, ...]
    platoons: tuple[str, ...] = ()
    patterns: tuple[str, ...] = ()
    ptypes: tuple[str, ...] = ()

    @property
    def n_records(self) -> int:
        return int(self.t_idx.shape[0])

    def period(self) -> float:
        """The sampling period [s]: median spacing of the timesteps (1.0 with one timestep)."""
        if self.times.shape[0] < 2:
            return 1.0
        return float(np.median(np.diff(self.times)))

    def has_params(self) -> NDArray[np.bool_]:
        """(R,) the record carries the ``z`` param (its platoon role)."""
        return self.z != ABSENT_Z


ABSENT_Z = -1
NO_PLATOON = frozenset({"", "-1", "none", "None"})


def _open(path: Path):
    with open(path, "rb") as fh:
        magic = fh.read(2)
    return gzip.open(path, "rb") if magic == b"\x1f\x8b" else open(path, "rb")


def _float(attrs: dict, key: str, rid: str, where: str) -> float:
    text = attrs.get(key)
    if text is None:
        return math.nan
    try:
        return float(text)
    except ValueError:
        raise FcdError(f"{where}: vehicle {rid!r}: {key}={text!r} is not a number") from None


def _int(attrs: dict, key: str, absent: int, rid: str, where: str) -> int:
    text = attrs.get(key)
    if text is None or text == "":
        return absent
    try:
        return int(float(text))
    except ValueError:
        raise FcdError(f"{where}: vehicle {rid!r}: {key}={text!r} is not a number") from None


def read_fcd(
    path: str | Path,
    begin: float | None = None,
    end: float | None = None,
    progress: Callable[[int], None] | None = None,
) -> Fcd:
    """Parse ``path`` (plain or gzip XML), keeping timesteps with begin <= time <= end.

    ``progress`` is called with the number of bytes read so far (for a progress bar).
    """
    p = Path(path)
    if not p.is_file():
        raise FcdError(f"{p}: FCD file not found")
    where = str(p)
    times: list[float] = []
    keys = ("t", "veh", "x", "y", "angle", "speed", "pos", "lane", "vtype", "platoon", "z",
            "pattern", "ptype")  # fmt: skip
    cols: dict[str, list] = {k: [] for k in keys}
    names: dict[str, dict[str, int]] = {
        k: {} for k in ("veh", "lane", "vtype", "platoon", "pattern", "ptype")
    }

    def name_index(table: str, text: str | None) -> int:
        if text is None:
            return -1
        t = names[table]
        return t.setdefault(text, len(t))

    root_seen = False
    keep = False
    t = t_last = -math.inf
    try:
        with _open(p) as fh:
            for event, elem in ET.iterparse(fh, events=("start", "end")):
                tag = elem.tag
                if event == "start":
                    if not root_seen:
                        root_seen = True
                        if tag != "fcd-export":
                            raise FcdError(
                                f"{where}: root element is <{tag}>, expected <fcd-export>"
                            )
                    elif tag == "timestep":
                        t = _float(elem.attrib, "time", "timestep", where)
                        if not math.isfinite(t):
                            raise FcdError(f"{where}: <timestep> without a valid time")
                        if t < t_last:
                            raise FcdError(
                                f"{where}: timestep {t} after {t_last}: not in time order"
                            )
                        t_last = t
                        keep = (begin is None or t >= begin - 1e-9) and (
                            end is None or t <= end + 1e-9
                        )
                        if keep:
                            times.append(t)
                    continue
                if tag == "timestep":
                    elem.clear()
                    if progress is not None:
                        progress(fh.tell())
                    continue
                if tag != "vehicle" or not keep:
                    continue  # persons, containers: cleared with their timestep
                a = elem.attrib
                rid = a.get("id")
                if rid is None:
                    raise FcdError(f"{where}: <vehicle> without id at time {t}")
                for key in ("x", "y", "type"):
                    if key not in a:
                        raise FcdError(
                            f"{where}: vehicle {rid!r} at time {t}: attribute {key!r} missing"
                        )
                x = _float(a, "x", rid, where)
                y = _float(a, "y", rid, where)
                if not (math.isfinite(x) and math.isfinite(y)):
                    raise FcdError(f"{where}: vehicle {rid!r} at time {t}: x/y not finite")
                cols["t"].append(len(times) - 1)
                cols["veh"].append(names["veh"].setdefault(rid, len(names["veh"])))
                cols["x"].append(x)
                cols["y"].append(y)
                cols["angle"].append(_float(a, "angle", rid, where))
                cols["speed"].append(_float(a, "speed", rid, where))
                cols["pos"].append(_float(a, "pos", rid, where))
                cols["lane"].append(name_index("lane", a.get("lane")))
                cols["vtype"].append(name_index("vtype", a["type"]))
                platoon = a.get("platoon")
                cols["platoon"].append(
                    -1 if platoon is None or platoon.strip() in NO_PLATOON
                    else name_index("platoon", platoon)
                )  # fmt: skip
                cols["z"].append(_int(a, "z", ABSENT_Z, rid, where))
                cols["pattern"].append(name_index("pattern", a.get("pattern")))
                cols["ptype"].append(name_index("ptype", a.get("platoonctl.type")))
    except ET.ParseError as exc:
        raise FcdError(f"{where}: malformed XML: {exc}") from None
    except (OSError, EOFError) as exc:
        raise FcdError(f"{where}: cannot read: {exc}") from None
    if not root_seen:
        raise FcdError(f"{where}: empty file")
    if not cols["t"]:
        span = "" if begin is None and end is None else f" between {begin} and {end} s"
        raise FcdError(f"{where}: no vehicle records{span}")

    def arr(key: str, dtype) -> NDArray:
        return np.asarray(cols[key], dtype=dtype)

    return Fcd(
        times=np.asarray(times, dtype=np.float64),
        t_idx=arr("t", np.int32),
        veh=arr("veh", np.int32),
        x=arr("x", np.float64),
        y=arr("y", np.float64),
        angle=arr("angle", np.float64),
        speed=arr("speed", np.float64),
        pos=arr("pos", np.float64),
        lane=arr("lane", np.int32),
        vtype=arr("vtype", np.int32),
        platoon=arr("platoon", np.int32),
        z=arr("z", np.int32),
        pattern=arr("pattern", np.int32),
        ptype=arr("ptype", np.int32),
        veh_ids=tuple(names["veh"]),
        lanes=tuple(names["lane"]),
        vtypes=tuple(names["vtype"]),
        platoons=tuple(names["platoon"]),
        patterns=tuple(names["pattern"]),
        ptypes=tuple(names["ptype"]),
    )


def subset(fcd: Fcd, t0: float, t1: float) -> Fcd:
    """The records with t0 <= time <= t1 (name tables kept)."""
    keep_t = (fcd.times >= t0 - 1e-9) & (fcd.times <= t1 + 1e-9)
    if not keep_t.any():
        raise FcdError(f"no FCD timesteps between {t0} and {t1} s")
    new_index = np.cumsum(keep_t) - 1
    rows = keep_t[fcd.t_idx]
    return Fcd(
        times=fcd.times[keep_t],
        t_idx=new_index[fcd.t_idx[rows]].astype(np.int32),
        veh=fcd.veh[rows],
        x=fcd.x[rows],
        y=fcd.y[rows],
        angle=fcd.angle[rows],
        speed=fcd.speed[rows],
        pos=fcd.pos[rows],
        lane=fcd.lane[rows],
        vtype=fcd.vtype[rows],
        platoon=fcd.platoon[rows],
        z=fcd.z[rows],
        pattern=fcd.pattern[rows],
        ptype=fcd.ptype[rows],
        veh_ids=fcd.veh_ids,
        lanes=fcd.lanes,
        vtypes=fcd.vtypes,
        platoons=fcd.platoons,
        patterns=fcd.patterns,
        ptypes=fcd.ptypes,
    )
