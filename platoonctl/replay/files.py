"""Write the replay inputs for sumo-gui (pure: plain files, no SUMO needed).

SUMO's fcd-replay device (``--device.fcd-replay.files``) drives every vehicle along its
recorded trajectory (exact positions, speeds and angles).  It needs a vType for each ``type``
in the FCD and rejects unknown attributes (the ``platoon`` / ``z`` params), so the run's FCD is
rewritten with one replay vType per colour class (``pc_<family>_<role>``, see colours.py).
The device reads a vehicle's type only when it first appears; later class changes are applied
during the replay by :mod:`platoonctl.sumo.adapter` (``vehicle.setType``).

Files written into the replay directory: ``fcd_replay.xml``, ``types.add.xml``, ``view.xml``
(GUI settings) and ``replay.sumocfg`` (``sumo-gui -c replay.sumocfg`` replays it by hand, with
the colours of each vehicle's first appearance).
"""

from __future__ import annotations

import gzip
import math
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from platoonctl import atomic
from platoonctl.errors import PlatoonctlError
from platoonctl.replay.colours import CLASSES, class_colour
from platoonctl.replay.fcd import Fcd
from platoonctl.xml_text import quoteattr

REPLAY_TYPE_PREFIX = "pc_"
VEHICLE_LENGTH_M = 5.0  # SPEC: L = 5 m; the FCD does not record lengths
#: SUMO's default length per vClass [m] (a vType without ``length``)
VCLASS_LENGTH_M = {"passenger": 5.0, "private": 5.0, "taxi": 5.0, "evehicle": 5.0,
                   "delivery": 6.5, "truck": 7.1, "trailer": 16.5, "bus": 12.0, "coach": 14.0,
                   "tram": 22.0, "motorcycle": 2.2, "moped": 2.1, "bicycle": 1.6,
                   "emergency": 6.5}


@dataclass(frozen=True)
class Geometry:
    """How a vehicle is drawn: its vType's length [m], width [m] (None = SUMO's default),
    vClass (SUMO's default shape for it) and guiShape (None = the vClass's)."""

    length: float = VEHICLE_LENGTH_M
    width: float | None = None
    vclass: str = "passenger"
    shape: str | None = None


DEFAULT_GEOMETRY = Geometry()


def replay_type_id(cls: int, group: int = 0) -> str:
    """Replay vType of a colour class; ``group`` > 0: of the run's geometry group."""
    return REPLAY_TYPE_PREFIX + CLASSES[cls] + (f"~g{group}" if group else "")


@dataclass(frozen=True)
class TypeChange:
    """At timestep ``time`` vehicle ``veh_id`` switches to replay vType ``type_id``."""

    time: float
    veh_id: str
    type_id: str


def type_changes(fcd: Fcd, cls: NDArray[np.int16],
                 veh_group: NDArray[np.int32] | None = None) -> list[TypeChange]:
    """Records whose class differs from the same vehicle's previous record, in time order
    (``veh_group``: each vehicle's geometry group, see ``vehicle_geometry``)."""
    grp = np.zeros(len(fcd.veh_ids), dtype=np.int32) if veh_group is None else veh_group
    order = np.lexsort((fcd.t_idx, fcd.veh))  # by vehicle, then time
    v, c = fcd.veh[order], cls[order]
    changed = np.zeros(order.shape[0], dtype=bool)
    changed[1:] = (v[1:] == v[:-1]) & (c[1:] != c[:-1])
    rows = np.sort(order[changed])
    return [
        TypeChange(
            float(fcd.times[fcd.t_idx[r]]), fcd.veh_ids[fcd.veh[r]],
            replay_type_id(int(cls[r]), int(grp[fcd.veh[r]]))
        )
        for r in rows.tolist()
    ]


def vehicle_geometry(fcd: Fcd, vtypes: dict[str, dict[str, str]]
                     ) -> tuple[NDArray[np.int32], tuple[Geometry, ...]]:
    """Each vehicle's geometry group (from the vType of its first record; a derived pattern
    vType ``<vType>.<PATTERN>[@veh]`` is drawn as its ``<vType>``) and the groups, group 0 =
    the default 5 m car.  ``vtypes``: vType id -> its attributes (the run's scenario)."""
    groups: list[Geometry] = [DEFAULT_GEOMETRY]
    index = {DEFAULT_GEOMETRY: 0}
    out = np.zeros(len(fcd.veh_ids), dtype=np.int32)
    first = np.full(len(fcd.veh_ids), -1, dtype=np.int64)
    seen = np.zeros(len(fcd.veh_ids), dtype=bool)
    for r, v in enumerate(fcd.veh.tolist()):
        if not seen[v]:
            seen[v], first[v] = True, r
    for v in range(len(fcd.veh_ids)):
        if first[v] < 0:
            continue
        tid = fcd.vtypes[fcd.vtype[first[v]]].split("@", 1)[0]
        attrs = vtypes.get(tid)
        if attrs is None and "." in tid:
            attrs = vtypes.get(tid.rsplit(".", 1)[0])
        if attrs is None:
            continue
        vc = attrs.get("vClass", "passenger")
        try:
            length = float(attrs.get("length", VCLASS_LENGTH_M.get(vc, VEHICLE_LENGTH_M)))
            width = float(attrs["width"]) if "width" in attrs else None
        except ValueError:
            continue
        g = Geometry(length, width, vc, attrs.get("guiShape"))
        if g not in index:
            index[g] = len(groups)
            groups.append(g)
        out[v] = index[g]
    return out, tuple(groups)


def net_boundary(net_file: Path) -> tuple[float, float, float, float]:
    """convBoundary of a SUMO net (xmin, ymin, xmax, ymax), read from its <location> element."""
    opener = gzip.open if net_file.suffix == ".gz" else open
    pattern = re.compile(rb'convBoundary="([^"]+)"')
    try:
        with opener(net_file, "rb") as fh:
            for _ in range(200):
                line = fh.readline()
                if not line:
                    break
                m = pattern.search(line)
                if m:
                    vals = [float(s) for s in m.group(1).split(b",")]
                    if len(vals) == 4:
                        return vals[0], vals[1], vals[2], vals[3]
    except (OSError, ValueError) as exc:
        raise PlatoonctlError(f"{net_file}: cannot read the net: {exc}") from None
    raise PlatoonctlError(f"{net_file}: not a SUMO net (no <location convBoundary=...>)")


def _attr_strings(key: str, values: NDArray[np.float64], fmt: str) -> list[str]:
    """' key="value"' per record, '' where the value is NaN (the attribute was absent)."""
    return [f' {key}="{v:{fmt}}"' if v == v else "" for v in values.tolist()]


def write_fcd_replay(fcd: Fcd, cls: NDArray[np.int16], path: Path,
                     veh_group: NDArray[np.int32] | None = None) -> None:
    """The FCD with replay vType ids and only the attributes the replay device accepts.

    Built column-wise (one string list per attribute, then one join per record): about 10x
    faster than formatting record by record, which matters for 10^6-record runs."""
    ids = [quoteattr(s) for s in fcd.veh_ids]
    lanes = [f" lane={quoteattr(s)}" for s in fcd.lanes] + [""]  # index -1 -> no lane
    col_id = [ids[i] for i in fcd.veh.tolist()]
    col_x = [f"{v:.2f}" for v in fcd.x.tolist()]
    col_y = [f"{v:.2f}" for v in fcd.y.tolist()]
    col_angle = _attr_strings("angle", fcd.angle, ".2f")
    if veh_group is None or not veh_group.any():
        types = [quoteattr(replay_type_id(i)) for i in range(len(CLASSES))]
        col_type = [types[i] for i in cls.tolist()]
    else:
        grp = veh_group[fcd.veh].tolist()
        col_type = [quoteattr(replay_type_id(c, g)) for c, g in zip(cls.tolist(), grp,
                                                                     strict=True)]
    col_speed = _attr_strings("speed", fcd.speed, ".2f")
    col_pos = _attr_strings("pos", fcd.pos, ".2f")
    col_lane = [lanes[i] for i in fcd.lane.tolist()]
    t_idx = fcd.t_idx.tolist()
    times = fcd.times.tolist()
    with atomic.replacing(path) as tmp, open(tmp, "w", encoding="utf-8") as out:
        out.write('<?xml version="1.0" encoding="UTF-8"?>\n')
        out.write("<!-- generated by platoonctl replay from the run's fcd.xml -->\n<fcd-export>\n")
        lines: list[str] = []
        t_prev = -1
        for r, t in enumerate(t_idx):
            if t != t_prev:
                if t_prev >= 0:
                    lines.append("    </timestep>\n")
                    if len(lines) > 50_000:
                        out.write("".join(lines))
                        lines.clear()
                lines.append(f'    <timestep time="{times[t]:.3f}">\n')
                t_prev = t
            lines.append(
                f'        <vehicle id={col_id[r]} x="{col_x[r]}" y="{col_y[r]}"{col_angle[r]} '
                f"type={col_type[r]}{col_speed[r]}{col_pos[r]}{col_lane[r]}/>\n"
            )
        if t_prev >= 0:
            lines.append("    </timestep>\n")
        lines.append("</fcd-export>\n")
        out.write("".join(lines))


def types_additional(step_s: float, groups: tuple[Geometry, ...] = (DEFAULT_GEOMETRY,)) -> str:
    """One vType per colour class (and geometry group: the vehicles' own length, width, vClass
    and shape).  Huge decel and zero minGap so the device can insert the vehicles at their
    recorded (tight) spacing; their own dynamics are never used."""
    lines = ['<?xml version="1.0" encoding="UTF-8"?>', "<additional>"]
    for k, geo in enumerate(groups):
        extra = ""
        if k:
            extra = f' vClass={quoteattr(geo.vclass)}'
            if geo.width is not None:
                extra += f' width="{geo.width:g}"'
            if geo.shape:
                extra += f" guiShape={quoteattr(geo.shape)}"
        for i in range(len(CLASSES)):
            r, g, b = class_colour(i)
            lines.append(
                f'    <vType id="{replay_type_id(i, k)}" color="{r},{g},{b}" '
                f'length="{geo.length:g}" minGap="0" tau="{step_s:g}" accel="1000" '
                f'decel="1000" emergencyDecel="1000" maxSpeed="100" speedFactor="1" '
                f'sigma="0"{extra}/>'
            )
    lines.append("</additional>")
    return "\n".join(lines) + "\n"


@dataclass(frozen=True)
class View:
    """What the GUI shows: a boundary [m] and vehicle / lane exaggeration."""

    xmin: float
    ymin: float
    xmax: float
    ymax: float
    exaggeration: float = 1.0

    @property
    def centre(self) -> tuple[float, float]:
        return (self.xmin + self.xmax) / 2, (self.ymin + self.ymax) / 2


def view_settings(view: View | None, delay_ms: float) -> str:
    ex = 1.0 if view is None else view.exaggeration
    vp = ""
    if view is not None:
        cx, cy = view.centre
        vp = f'    <viewport x="{cx:.2f}" y="{cy:.2f}"/>\n'
    return (
        '<?xml version="1.0" encoding="UTF-8"?>\n<viewsettings>\n'
        f'    <delay value="{delay_ms:g}"/>\n{vp}'
        '    <scheme name="platoonctl">\n'
        '        <background backgroundColor="1.00,1.00,1.00" showGrid="0"/>\n'
        f'        <edges laneEdgeMode="0" laneWidthExaggeration="{ex:.2f}"/>\n'
        f'        <vehicles vehicleMode="0" vehicleQuality="2" vehicle_minSize="1.00" '
        f'vehicle_exaggeration="{ex:.2f}" vehicle_constantSize="0" showBlinker="0"/>\n'
        "    </scheme>\n</viewsettings>\n"
    )


@dataclass(frozen=True)
class ReplayFiles:
    directory: Path
    sumocfg: Path
    fcd: Path
    types: Path
    view: Path
    begin: float
    end: float
    step: float


def write_replay_files(
    fcd: Fcd,
    cls: NDArray[np.int16],
    net_file: Path,
    out_dir: Path,
    *,
    view: View | None = None,
    delay_ms: float = 0.0,
    end: float | None = None,
    geometry: tuple[NDArray[np.int32], tuple[Geometry, ...]] | None = None,
) -> ReplayFiles:
    """Write the replay inputs into ``out_dir``; the replay runs from the first FCD time to
    ``end`` (default: one period after the last FCD time)."""
    out_dir.mkdir(parents=True, exist_ok=True)
    step = fcd.period()
    if not (math.isfinite(step) and step > 0):
        raise PlatoonctlError(f"FCD timesteps are not increasing (period {step})")
    begin = float(fcd.times[0])
    stop = float(fcd.times[-1]) + step if end is None else float(end)
    paths = ReplayFiles(
        directory=out_dir,
        sumocfg=out_dir / "replay.sumocfg",
        fcd=out_dir / "fcd_replay.xml",
        types=out_dir / "types.add.xml",
        view=out_dir / "view.xml",
        begin=begin,
        end=stop,
        step=step,
    )
    veh_group, groups = geometry if geometry is not None else (None, (DEFAULT_GEOMETRY,))
    write_fcd_replay(fcd, cls, paths.fcd, veh_group)
    atomic.write_text(paths.types, types_additional(step, groups), encoding="utf-8")
    atomic.write_text(paths.view, view_settings(view, delay_ms), encoding="utf-8")
    cfg = f"""<?xml version="1.0" encoding="UTF-8"?>
<!-- generated by platoonctl replay: sumo-gui -c {paths.sumocfg.name} -->
<configuration>
    <input>
        <net-file value={quoteattr(str(net_file.resolve()))}/>
        <additional-files value="{paths.types.name}"/>
    </input>
    <time>
        <begin value="{begin:g}"/>
        <end value="{stop:g}"/>
        <step-length value="{step:g}"/>
    </time>
    <fcd_replay_device>
        <device.fcd-replay.files value="{paths.fcd.name}"/>
    </fcd_replay_device>
    <report>
        <no-warnings value="true"/>
        <no-step-log value="true"/>
    </report>
    <gui_only>
        <gui-settings-file value="{paths.view.name}"/>
    </gui_only>
</configuration>
"""
    atomic.write_text(paths.sumocfg, cfg, encoding="utf-8")
    return paths
