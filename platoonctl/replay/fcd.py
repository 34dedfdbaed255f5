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
    # one raw tuple per record, converted column-wise at the end (C speed): the per-record
    # Python work is what limits reading a 900 s, 100-vehicle FCD
    recs: list[tuple] = []
    append = recs.append
    root_seen = False
    keep = False
    t = t_last = -math.inf
    n_t = -1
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
                            n_t += 1
                    continue
                if tag == "timestep":
                    elem.clear()
                    if progress is not None:
                        progress(fh.tell())
                    continue
                if tag != "vehicle" or not keep:
                    continue  # persons, containers: cleared with their timestep
                a = elem.attrib
                g = a.get
                try:
                    append(
                        (n_t, a["id"], a["x"], a["y"], g("angle", "nan"), g("speed", "nan"),
                         g("pos", "nan"), g("lane"), a["type"], g("platoon"), g("z", "-1"),
                         g("pattern"), g("platoonctl.type"))
                    )  # fmt: skip
                except KeyError as exc:
                    raise FcdError(
                        f"{where}: vehicle {g('id')!r} at time {t}: attribute {exc} missing"
                    ) from None
    except ET.ParseError as exc:
        raise FcdError(f"{where}: malformed XML: {exc}") from None
    except (OSError, EOFError) as exc:
        raise FcdError(f"{where}: cannot read: {exc}") from None
    if not root_seen:
        raise FcdError(f"{where}: empty file")
    if not recs:
        span = "" if begin is None and end is None else f" between {begin} and {end} s"
        raise FcdError(f"{where}: no vehicle records{span}")
    return _columns(times, recs, where)


def _numbers(col: tuple, ids: tuple, times: list[float], t_idx: tuple, key: str, where: str):
    try:
        return np.fromiter(map(float, col), dtype=np.float64, count=len(col))
    except ValueError:
        for i, text in enumerate(col):
            try:
                float(text)
            except ValueError:
                raise FcdError(
                    f"{where}: vehicle {ids[i]!r} at time {times[t_idx[i]]}: "
                    f"{key}={text!r} is not a number"
                ) from None
        raise


def _factorize(col: tuple, none: frozenset[str] = frozenset()) -> tuple[NDArray, tuple[str, ...]]:
    """Codes in order of first appearance; None (absent) and ``none`` values -> -1."""
    table: dict[str, int] = {}
    codes = np.fromiter(
        (-1 if v is None or v in none else table.setdefault(v, len(table)) for v in col),
        dtype=np.int32,
        count=len(col),
    )
    return codes, tuple(table)


def _columns(times: list[float], recs: list[tuple], where: str) -> Fcd:
    (t_idx, ids, xs, ys, angle, speed, pos, lane, vtype, platoon, z, pattern, ptype) = zip(
        *recs, strict=True
    )

    def num(col: tuple, key: str) -> NDArray[np.float64]:
        return _numbers(col, ids, times, t_idx, key, where)

    x, y = num(xs, "x"), num(ys, "y")
    bad = ~(np.isfinite(x) & np.isfinite(y))
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise FcdError(f"{where}: vehicle {ids[i]!r} at time {times[t_idx[i]]}: x/y not finite")
    veh, veh_ids = _factorize(ids)
    lane_c, lanes = _factorize(lane)
    vt_c, vtypes = _factorize(vtype)
    pl_c, platoons = _factorize(
        tuple(None if v is None else v.strip() for v in platoon), NO_PLATOON
    )
    pat_c, patterns = _factorize(pattern)
    pt_c, ptypes = _factorize(ptype)
    zf = num(z, "z")
    return Fcd(
        times=np.asarray(times, dtype=np.float64),
        t_idx=np.asarray(t_idx, dtype=np.int32),
        veh=veh,
        x=x,
        y=y,
        angle=num(angle, "angle"),
        speed=num(speed, "speed"),
        pos=num(pos, "pos"),
        lane=lane_c,
        vtype=vt_c,
        platoon=pl_c,
        z=np.where(np.isfinite(zf), zf, ABSENT_Z).astype(np.int32),
        pattern=pat_c,
        ptype=pt_c,
        veh_ids=veh_ids,
        lanes=lanes,
        vtypes=vtypes,
        platoons=platoons,
        patterns=patterns,
        ptypes=ptypes,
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


def last_time(path: str | Path, tail_bytes: int = 1 << 20,
              with_vehicles: bool = False) -> float | None:
    """Time of the last ``<timestep>`` in the file (``with_vehicles``: the last one holding a
    vehicle record, i.e. the last time with vehicles on the road), read from its tail (plain
    XML only; None if not found there, e.g. gzip)."""
    import re

    p = Path(path)
    with open(p, "rb") as fh:
        if fh.read(2) == b"\x1f\x8b":
            return None
        size = p.stat().st_size
        fh.seek(max(0, size - tail_bytes))
        tail = fh.read()
    if with_vehicles:  # an empty timestep is written as <timestep time="..."/>
        found = re.findall(rb'<timestep time="([^"]+)"\s*>\s*<vehicle\b', tail)
    else:
        found = re.findall(rb'<timestep time="([^"]+)"', tail)
    try:
        return float(found[-1]) if found else None
    except ValueError:
        return None
