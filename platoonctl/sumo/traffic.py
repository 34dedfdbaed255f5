"""A user's traffic as the disturbance grid's string (``experiment validate --scenario``'s
(c)-(e), issue 28): the scenario's own vTypes in their demand shares on one straight road.

``traffic_of`` reads the scenario (pure XML): its vTypes as written (model, geometry, limits,
params), the vehicles of each platoonctl type per vType (``calibrate.demand_counts``: flows by
their expected number, a vehicle's own ``platoonctl.type`` first), and the type shares.  The
result is JSON (it goes into every run's identity).  ``write_traffic_scenario`` writes one
replication: the types drawn as the bundled scenarios draw them (``scenario.draw_types`` of
the spec, so the profile's predictions see the same order), each vehicle's vType drawn within
its type in the demand's shares (its own seed stream), every vehicle carrying its own
``platoonctl.type`` param (a vType may stand for two types, e.g. a robotaxi driven as AV),
on a single-lane road at the profile's probe-lane limit (IDM's desired speed is limit x
speedFactor), each inserted at its own equilibrium spacing without platoons (the profile's,
at v_e); the front vehicle is the grid's Krauss leader (length 5) at maxSpeed v_e.
"""

from __future__ import annotations

import hashlib
import json
import subprocess
from pathlib import Path

import numpy as np

from platoonctl.core.types import TYPE_NAMES, VehicleType
from platoonctl.errors import ScenarioError
from platoonctl.sumo.inputs import TYPE_PARAM
from platoonctl.sumo.scenario import EDGE_ID, LEADER_VTYPE, ScenarioSpec, draw_types
from platoonctl.xml_text import quoteattr

#: the seed stream of the within-type vType draw (apart from the type draw's)
VTYPE_STREAM = 28


def traffic_of(scenario: str | Path, type_map: str | None, unmapped: str, profile, v_e: float
               ) -> dict:
    """The scenario's traffic as the grid's JSON description (see the module doc); each
    (vType, type) inserted at its equilibrium spacing without platoons (pattern A for CAV/AV,
    H for CHV/HV) in ``profile`` at ``v_e``, on a road at the profile's probe-lane limit."""
    from platoonctl.core.types import Pattern
    from platoonctl.sumo.vtypes import derived_id

    road_speed = float(profile.source.get("lane_speed_mps") or 40.0)
    from platoonctl.sumo.calibrate import demand_counts
    from platoonctl.sumo.inputs import read_scenario

    sc = read_scenario(scenario)
    counts = demand_counts(sc, type_map, unmapped)
    if sc.meta and LEADER_VTYPE in sc.vtypes:
        counts = {k: v for k, v in counts.items() if k[0] != LEADER_VTYPE}
    total = sum(counts.values())
    if total <= 0:
        raise ScenarioError(f"{scenario}: its demand holds no typed vehicle")
    by_type = {TYPE_NAMES[t]: [[vt, n] for (vt, tt), n in sorted(counts.items()) if tt == t]
               for t in VehicleType}
    vtypes = {}
    for vt in sorted({vt for vt, _ in counts}):
        v = sc.vtypes[vt]
        vtypes[vt] = {"attrs": dict(v.attrs), "params": {k: x for k, x in v.params.items()
                                                         if k != TYPE_PARAM}}
    shares = [sum(n for (_, tt), n in counts.items() if tt == t) / total for t in VehicleType]
    spacing = {}
    for vt, t in counts:
        pat = Pattern.A if t in (VehicleType.CAV, VehicleType.AV) else Pattern.H
        member = derived_id(vt, pat) if t in (VehicleType.CAV, VehicleType.CHV) else vt
        pt = profile.point(int(pat), v_e)
        sp = next((m.point.spacing_m for m in pt.mix if m.vtype == member), pt.spacing_m)
        spacing[f"{vt}|{TYPE_NAMES[t]}"] = float(sp)
    d = {"scenario": str(sc.cfg), "by_type": by_type, "vtypes": vtypes,
         "shares": shares, "road_speed_mps": float(road_speed), "spacing_m": spacing,
         "step_length_s": sc.step_length_s}
    d["sha256"] = hashlib.sha256(json.dumps({k: d[k] for k in d if k != "scenario"},
                                            sort_keys=True).encode()).hexdigest()
    return d


def traffic_spec(traffic: dict, v_e: float) -> tuple[dict, str]:
    """(the grid's base spec of this traffic, its identity hash) -- as ``base_spec``."""
    s = traffic["shares"]
    spec = ScenarioSpec(p_cav=s[0], p_chv=s[1], p_av=s[2], p_hv=s[3], v_init_mps=v_e,
                        step_length_s=float(traffic["step_length_s"]))
    from dataclasses import asdict

    return asdict(spec), traffic["sha256"]


def _vtype_xml(vid: str, attrs: dict, params: dict) -> str:
    a = " ".join(f"{k}={quoteattr(v)}" for k, v in attrs.items() if k != "id")
    kids = "".join(f'\n        <param key={quoteattr(k)} value={quoteattr(v)}/>'
                   for k, v in params.items())
    return f"    <vType id={quoteattr(vid)} {a}>{kids}\n    </vType>"


def write_traffic_scenario(out_dir: Path, spec: ScenarioSpec, traffic: dict) -> Path:
    """One replication of the traffic (see the module doc); returns the sumocfg."""
    from platoonctl.sumo.scenario import netconvert_binary

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    types = draw_types(spec)
    rng = np.random.default_rng([spec.seed, VTYPE_STREAM])
    vts = traffic["vtypes"]

    def num(vt: str, key: str, default: float) -> float:
        try:
            return float(vts[vt]["attrs"].get(key, default))
        except ValueError:
            return default

    chosen, kinds = [], []
    for t in types[1:]:
        cand = traffic["by_type"][TYPE_NAMES[int(t)]]
        if not cand:
            raise ScenarioError(f"traffic: no vType of type {TYPE_NAMES[int(t)]}")
        w = np.array([n for _, n in cand], dtype=np.float64)
        chosen.append(cand[int(rng.choice(len(cand), p=w / w.sum()))][0])
        kinds.append(f"{chosen[-1]}|{TYPE_NAMES[int(t)]}")
    v = spec.v_init_mps
    # each at its own equilibrium spacing (front to front, behind a leader of its own length)
    lens = [5.0] + [num(vt, "length", 5.0) for vt in chosen]
    spacing = [traffic["spacing_m"][k] - lens[i + 1] + lens[i] for i, k in enumerate(kinds)]
    offsets = np.concatenate([[0.0], np.cumsum(spacing)])
    front = float(offsets[-1] + 100.0)
    length = float(np.ceil(max(25000.0, front + v * spec.end_s + 2000.0) / 1000.0) * 1000.0)
    (out_dir / "road.nod.xml").write_text(
        f'<nodes>\n    <node id="start" x="0" y="0"/>\n    <node id="end" x="{length:g}" '
        'y="0"/>\n</nodes>\n')
    (out_dir / "road.edg.xml").write_text(
        f'<edges>\n    <edge id="{EDGE_ID}" from="start" to="end" numLanes="1" '
        f'speed="{traffic["road_speed_mps"]:g}" priority="1"/>\n</edges>\n')
    subprocess.run([netconvert_binary(), "--node-files", "road.nod.xml", "--edge-files",
                    "road.edg.xml", "--output-file", "net.net.xml", "--no-turnarounds", "true",
                    "--no-warnings", "--output.street-names", "false"],
                   cwd=out_dir, check=True, capture_output=True, text=True)
    decel = min(num(vt, "decel", 4.5) for vt in vts)
    lines = [f'    <vType id="{LEADER_VTYPE}" carFollowModel="Krauss" sigma="0" tau="1" '
             f'length="5" minGap="2.5" accel="2.6" decel="{decel:g}" emergencyDecel="9" '
             f'maxSpeed="{v:g}" speedFactor="1" speedDev="0" color="white"/>']
    lines += [_vtype_xml(vt, d["attrs"], d["params"]) for vt, d in sorted(vts.items())]
    width = len(str(spec.n_vehicles - 1))
    veh = []
    for i, t in enumerate(types):
        vt = LEADER_VTYPE if i == 0 else chosen[i - 1]
        veh.append(f'    <vehicle id="v{i:0{width}d}" type="{vt}" route="r0" depart="0" '
                   f'departPos="{front - offsets[i]:.3f}" departSpeed="{v:g}" '
                   f'insertionChecks="none">\n        <param key="{TYPE_PARAM}" '
                   f'value="{TYPE_NAMES[int(t)]}"/>\n    </vehicle>')
    (out_dir / "routes.rou.xml").write_text(
        "<routes>\n<!-- generated by platoonctl experiment validate: the vTypes of "
        f"{Path(traffic['scenario']).name} in their demand shares -->\n" + "\n".join(lines)
        + f'\n    <route id="r0" edges="{EDGE_ID}"/>\n' + "\n".join(veh) + "\n</routes>\n")
    cfg = out_dir / "scenario.sumocfg"
    cfg.write_text(
        "<configuration>\n    <input>\n        <net-file value=\"net.net.xml\"/>\n"
        "        <route-files value=\"routes.rou.xml\"/>\n    </input>\n    <time>\n"
        f'        <begin value="0"/>\n        <end value="{spec.end_s:g}"/>\n'
        f'        <step-length value="{spec.step_length_s:g}"/>\n    </time>\n'
        "    <processing>\n        <collision.action value=\"warn\"/>\n"
        "        <collision.mingap-factor value=\"0\"/>\n"
        "        <time-to-teleport value=\"-1\"/>\n    </processing>\n"
        f"    <random_number>\n        <seed value=\"{spec.sumo_seed}\"/>\n"
        "    </random_number>\n    <report>\n        <no-step-log value=\"true\"/>\n"
        "    </report>\n</configuration>\n")
    meta = {"spec": {k: getattr(spec, k) for k in spec.__dataclass_fields__},
            "road_length_m": length, "types": " ".join(TYPE_NAMES[int(t)] for t in types),
            "vtypes": " ".join([LEADER_VTYPE, *chosen]),
            "disturbance_start_s": spec.disturbance_start_s, "disturbance_vehicle": f"v{0:0{width}d}",
            "traffic": traffic["scenario"]}
    (out_dir / "scenario.json").write_text(json.dumps(meta, indent=2) + "\n")
    return cfg
