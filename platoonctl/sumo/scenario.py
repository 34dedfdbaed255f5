"""Scenario files for the disturbance experiment (SPEC §8.2): one straight single-lane road,
one vType per vehicle type, vehicles inserted at t = 0 at equilibrium spacing.

Pure file writing (no libsumo): used by ``tools/make_scenario.py`` and the tests.  netconvert
(from the installed eclipse-sumo wheel, see ``netconvert_binary``) turns the plain .nod/.edg
files into the .net.xml SUMO reads.

These are ordinary SUMO scenarios: ``platoonctl run`` treats them like any user's scenario.
- vTypes ``cav``, ``chv``, ``av``, ``hv`` carry ``<param key="platoonctl.type" .../>``; each
  is the Appendix B model of its type's no-platoon pattern (CAV/AV: ACC 1.4 s, CHV/HV: IDM
  1.8 s).  The per-pattern vTypes are derived at run time (``platoonctl.sumo.vtypes``).
- the front vehicle uses vType ``leader`` (Krauss, sigma 0, maxSpeed 20) and its own
  ``platoonctl.type`` param (its drawn type); scenario.json names it as the disturbance vehicle.
"""

from __future__ import annotations

import json
import shutil
import subprocess
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from platoonctl.core.models import ModelParams, equilibrium_gap
from platoonctl.core.sampling import Penetration, sample_types
from platoonctl.core.topology import build_topology
from platoonctl.core.types import (
    PATTERN_MODEL,
    TYPE_NAMES,
    Model,
    Pattern,
    VehicleType,
)
from platoonctl.sumo.inputs import TYPE_PARAM

LEADER_VTYPE = "leader"
EDGE_ID = "road"
#: the pattern each type's base vType drives (its pattern without platoons)
BASE_PATTERN: dict[VehicleType, Pattern] = {
    VehicleType.CAV: Pattern.A, VehicleType.CHV: Pattern.H,
    VehicleType.AV: Pattern.A, VehicleType.HV: Pattern.H,
}
_MODEL_NAME = {Model.IDM: "IDM", Model.ACC: "ACC", Model.CACC: "CACC"}


def base_vtype(vtype: int) -> str:
    """vType id of a vehicle type in the shipped scenarios, e.g. CAV -> ``cav``."""
    return TYPE_NAMES[vtype].lower()


def netconvert_binary() -> str:
    """netconvert of the installed eclipse-sumo wheel (``sumo.SUMO_HOME``), else PATH."""
    try:
        import sumo  # the eclipse-sumo package: data only, no simulation API

        exe = Path(sumo.SUMO_HOME) / "bin" / "netconvert"
        if exe.is_file():
            return str(exe)
    except ImportError:
        pass
    found = shutil.which("netconvert")
    if found is None:
        raise RuntimeError("netconvert not found (pip install eclipse-sumo)")
    return found


@dataclass(frozen=True)
class ScenarioSpec:
    n_vehicles: int = 100
    p_cav: float = 0.25
    p_chv: float = 0.25
    p_av: float = 0.25
    p_hv: float = 0.25
    seed: int = 1  # seed of the type draw (numpy default_rng)
    step_length_s: float = 0.01
    end_s: float = 900.0
    v_init_mps: float = 20.0  # insertion speed and spacing speed [m/s]
    road_length_m: float | None = None  # None: long enough for end_s at 20 m/s (>= 25 km)
    disturbance_start_s: float = 600.0  # suggested default for `platoonctl run`
    sumo_seed: int = 42

    def __post_init__(self) -> None:
        if int(self.n_vehicles) != self.n_vehicles or self.n_vehicles < 2:
            raise ValueError(f"n_vehicles: need an integer >= 2, got {self.n_vehicles!r}")
        Penetration(self.p_cav, self.p_chv, self.p_av, self.p_hv)
        if not (0.001 <= self.step_length_s <= 1.0) or abs(
            round(self.step_length_s * 1000) - self.step_length_s * 1000
        ) > 1e-9:
            raise ValueError(
                f"step_length_s: must be whole milliseconds in [0.001, 1], got {self.step_length_s!r}"
            )
        if not self.end_s > 0:
            raise ValueError(f"end_s: must be > 0, got {self.end_s!r}")
        if not 0 < self.v_init_mps < 33.3:
            raise ValueError(f"v_init_mps: must be in (0, 33.3), got {self.v_init_mps!r}")


def vtypes_xml(params: ModelParams | None = None, human_sigma: float = 0.0,
               human_speed_dev: float = 0.0, human_awareness: float = 1.0) -> str:
    """The leader's and one base vType per vehicle type: Appendix B parameters.

    Imperfect human drivers (the IDM base vTypes, i.e. CHV and HV; defaults = the paper's
    deterministic ones; the run-time derived CHV pattern vTypes copy them): ``human_sigma`` is
    SUMO's ``sigma`` (SUMO 1.28's IDM ignores it: measured), ``human_speed_dev`` the
    desired-speed spread ``speedDev``, and ``human_awareness`` < 1 gives them SUMO's
    driver-state device (perception errors in gap and speed difference, an Ornstein-Uhlenbeck
    process scaled by 1 - awareness)."""
    p = params or ModelParams()
    idm = p.idm
    common = (
        f'length="{p.length_m:g}" minGap="{idm.s0:g}" accel="{idm.a:g}" decel="{idm.b:g}" '
        f'emergencyDecel="9" maxSpeed="{idm.v0:g}" speedFactor="1" speedDev="0"'
    )
    lines = [
        # the front vehicle drives its own Krauss at maxSpeed 20 (the bare `sumo` binary runs
        # the same steady state) and the disturbance profile by setSpeed.  decel must equal
        # the followers': SUMO's safe-speed cap uses the leader's (apparent) decel, and a
        # leader braking harder than its followers makes ACC/CACC followers brake at 9 m/s^2
        f'    <vType id="{LEADER_VTYPE}" carFollowModel="Krauss" sigma="0" tau="1" '
        f'length="{p.length_m:g}" minGap="{idm.s0:g}" accel="2.6" decel="{idm.b:g}" '
        f'emergencyDecel="9" maxSpeed="20" speedFactor="1" speedDev="0" color="white"/>'
    ]
    colors = {VehicleType.CAV: "0,0.6,1", VehicleType.CHV: "0,0.8,0.2",
              VehicleType.AV: "1,0.6,0", VehicleType.HV: "0.6,0.6,0.6"}
    for t, pat in BASE_PATTERN.items():
        model = Model(PATTERN_MODEL[pat])
        tau = p.headways_s[pat]
        extra, attrs, params_xml = "", common, ""
        if model == Model.IDM:
            extra = f' delta="{idm.delta:g}" stepping="0.25"'
            if human_sigma or human_speed_dev:  # imperfect human drivers
                extra += f' sigma="{human_sigma:g}"'
                attrs = common.replace('speedDev="0"', f'speedDev="{human_speed_dev:g}"')
            if human_awareness < 1.0:
                params_xml = "".join(
                    f'        <param key="{k}" value="{v}"/>\n' for k, v in (
                        ("has.driverstate.device", "true"),
                        ("device.driverstate.initialAwareness", f"{human_awareness:g}"),
                        ("device.driverstate.minAwareness", f"{human_awareness:g}")))
        lines.append(
            f'    <vType id="{base_vtype(t)}" carFollowModel="{_MODEL_NAME[model]}" '
            f'tau="{tau:g}" {attrs}{extra} color="{colors[t]}">\n'
            f'        <param key="{TYPE_PARAM}" value="{TYPE_NAMES[t]}"/>\n{params_xml}    </vType>'
        )
    return "\n".join(lines)


def draw_types(spec: ScenarioSpec) -> np.ndarray:
    pen = Penetration(spec.p_cav, spec.p_chv, spec.p_av, spec.p_hv)
    return sample_types(np.random.default_rng(spec.seed), 1, spec.n_vehicles, pen)[0]


def initial_layout(types: np.ndarray, v: float, params: ModelParams | None = None):
    """Patterns without platoons (policy none) and front-to-front spacing at equilibrium for v.

    Starting loose is safe for every policy: joining a platoon only shortens headways.
    Returns (pattern (N,), spacing_m (N,), spacing[0] = 0).
    """
    p = params or ModelParams()
    topo = build_topology(types, actions=np.zeros_like(types))
    pattern = topo.pattern
    spacing = np.zeros(len(types))
    for i in range(1, len(types)):
        spacing[i] = p.length_m + equilibrium_gap(int(pattern[i]), v, p)
    return pattern, spacing


def write_scenario(out_dir: Path, spec: ScenarioSpec, params: ModelParams | None = None,
                   human_sigma: float = 0.0, human_speed_dev: float = 0.0,
                   human_awareness: float = 1.0) -> Path:
    """Write net, routes, sumocfg and scenario.json into out_dir; returns the sumocfg path.

    ``human_sigma`` / ``human_speed_dev``: see ``vtypes_xml`` (0 = deterministic drivers)."""
    p = params or ModelParams()
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    types = draw_types(spec)
    _pattern, spacing = initial_layout(types, spec.v_init_mps, p)
    offsets = np.cumsum(spacing)  # distance behind the front vehicle [m]
    margin = 100.0
    front_pos = float(offsets[-1] + margin)
    length = spec.road_length_m or max(25000.0, front_pos + 20.0 * spec.end_s + 2000.0)
    length = float(np.ceil(length / 1000.0) * 1000.0)
    if front_pos + 10 > length:
        raise ValueError(f"road_length_m: {length} m is too short for {spec.n_vehicles} vehicles")

    (out_dir / "road.nod.xml").write_text(
        '<?xml version="1.0" encoding="UTF-8"?>\n'
        '<nodes xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance" '
        'xsi:noNamespaceSchemaLocation="http://sumo.dlr.de/xsd/nodes_file.xsd">\n'
        '    <node id="start" x="0" y="0"/>\n'
        f'    <node id="end" x="{length:g}" y="0"/>\n'
        "</nodes>\n"
    )
    (out_dir / "road.edg.xml").write_text(
        '<?xml version="1.0" encoding="UTF-8"?>\n'
        '<edges xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance" '
        'xsi:noNamespaceSchemaLocation="http://sumo.dlr.de/xsd/edges_file.xsd">\n'
        f'    <edge id="{EDGE_ID}" from="start" to="end" numLanes="1" '
        f'speed="{p.idm.v0:g}" priority="1"/>\n'
        "</edges>\n"
    )
    subprocess.run(
        [netconvert_binary(), "--node-files", "road.nod.xml", "--edge-files", "road.edg.xml",
         "--output-file", "net.net.xml", "--no-turnarounds", "true", "--no-warnings",
         "--output.street-names", "false"],
        cwd=out_dir, check=True, capture_output=True, text=True,
    )

    width = len(str(spec.n_vehicles - 1))
    veh_lines = []
    for i, t in enumerate(types):
        pos = front_pos - offsets[i]
        head = (f'    <vehicle id="v{i:0{width}d}" type="{{}}" route="r0" depart="0" '
                f'departPos="{pos:.3f}" departSpeed="{spec.v_init_mps:g}" insertionChecks="none"')
        if i == 0:  # the leader: its own vType, its drawn type as a vehicle param
            veh_lines.append(head.format(LEADER_VTYPE) + ">\n"
                             f'        <param key="{TYPE_PARAM}" value="{TYPE_NAMES[int(t)]}"/>\n'
                             "    </vehicle>")
        else:
            veh_lines.append(head.format(base_vtype(int(t))) + "/>")
    (out_dir / "routes.rou.xml").write_text(
        '<?xml version="1.0" encoding="UTF-8"?>\n'
        "<!-- generated by tools/make_scenario.py; vehicle order = road order, front first -->\n"
        '<routes xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance" '
        'xsi:noNamespaceSchemaLocation="http://sumo.dlr.de/xsd/routes_file.xsd">\n'
        + vtypes_xml(p, human_sigma, human_speed_dev, human_awareness)
        + f'\n    <route id="r0" edges="{EDGE_ID}"/>\n'
        + "\n".join(veh_lines)
        + "\n</routes>\n"
    )
    cfg = out_dir / "scenario.sumocfg"
    cfg.write_text(
        '<?xml version="1.0" encoding="UTF-8"?>\n'
        '<configuration xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance" '
        'xsi:noNamespaceSchemaLocation="http://sumo.dlr.de/xsd/sumoConfiguration.xsd">\n'
        "    <input>\n"
        '        <net-file value="net.net.xml"/>\n'
        '        <route-files value="routes.rou.xml"/>\n'
        "    </input>\n"
        "    <time>\n"
        '        <begin value="0"/>\n'
        f'        <end value="{spec.end_s:g}"/>\n'
        f'        <step-length value="{spec.step_length_s:g}"/>\n'
        "    </time>\n"
        "    <processing>\n"
        '        <collision.action value="warn"/>\n'
        '        <collision.mingap-factor value="0"/>\n'
        '        <time-to-teleport value="-1"/>\n'
        "    </processing>\n"
        "    <random_number>\n"
        f'        <seed value="{spec.sumo_seed}"/>\n'
        "    </random_number>\n"
        "    <report>\n"
        '        <no-step-log value="true"/>\n'
        "    </report>\n"
        "</configuration>\n"
    )
    meta = {
        "spec": asdict(spec),
        "road_length_m": length,
        "types": " ".join(TYPE_NAMES[int(t)] for t in types),
        "disturbance_start_s": spec.disturbance_start_s,
        "disturbance_vehicle": f"v{0:0{width}d}",
    }
    if human_sigma or human_speed_dev or human_awareness < 1.0:
        meta["human_drivers"] = {"sigma": human_sigma, "speed_dev": human_speed_dev,
                                 "awareness": human_awareness}
    (out_dir / "scenario.json").write_text(json.dumps(meta, indent=2) + "\n")
    return cfg
