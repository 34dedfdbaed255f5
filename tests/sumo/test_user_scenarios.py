"""A user's scenario unlike the shipped ones (tests/sumo/data/trucks: four single-lane edges
with limits 16.7-30 m/s, trucks with accel 0.7-0.8 m/s^2, emergencyDecel 6 and maxSpeed 25,
Krauss humans with sigma 0.6, <trip>s with departSpeed max/desired, vehicle-level
platoonctl.type overrides) runs right in every mode (issue 18): paper dynamics within each
vehicle's limits, the disturbance semantics, vTypes created while the simulation runs."""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from _sumo_helpers import ROOT, cli

pytestmark = pytest.mark.sumo
TRUCKS = ROOT / "tests" / "sumo" / "data" / "trucks"
CFG = TRUCKS / "trucks.sumocfg"
MAP = f"@{TRUCKS / 'types.toml'}"
#: SUMO's passenger defaults where the vTypes leave them out
DEFAULTS = {"accel": 2.6, "emergencyDecel": 9.0, "maxSpeed": 55.56}


def _vtype_limits() -> dict[str, dict[str, float]]:
    text = (TRUCKS / "routes.rou.xml").read_text()
    out = {}
    for m in re.finditer(r'<vType id="(\w+)"([^>]*)/>', text):
        attrs = dict(re.findall(r'(\w+)="([^"]*)"', m.group(2)))
        out[m.group(1)] = {k: float(attrs.get(k, d)) for k, d in DEFAULTS.items()}
    return out


def _trip_types() -> dict[str, str]:
    return dict(re.findall(r'<trip id="(\w+)" type="(\w+)"', (TRUCKS / "routes.rou.xml")
                           .read_text()))


def _run(tmp: Path, name: str, *extra: str) -> tuple[Path, dict]:
    out = tmp / name
    assert cli("run", str(CFG), "--type-map", MAP, "--out", str(out), "--no-progress",
               "--fcd-period", "0", *extra) == 0
    return out, json.loads((out / "summary.json").read_text())


@pytest.mark.parametrize("policy", ["ps1", "ps2", "none", "drl"])
def test_paper_dynamics_within_each_vehicles_limits(tmp_path: Path, policy: str) -> None:
    """0 collisions; no vehicle above its vType's maxSpeed, accel or emergencyDecel, read from
    the speed table (every 0.1 s step).  Before issue 18: 4-6 collisions, 64 m/s trucks."""
    out, s = _run(tmp_path, policy, "--dynamics", "paper", "--policy", policy)
    assert s["complete"] and s["collisions"]["count"] == 0
    lim, vt = _vtype_limits(), _trip_types()
    spd = pd.read_parquet(out / "speeds.parquet")
    dt = np.diff(spd["t"].to_numpy())
    assert np.allclose(dt, 0.1)
    tol = 2e-3  # float32 speeds / 0.1 s
    trucks_seen = 0
    for vid in spd.columns[1:]:
        v = spd[vid].to_numpy(np.float64)
        acc = np.diff(v) / dt
        L = lim[vt[vid]]
        trucks_seen += L["maxSpeed"] == 25.0
        assert np.nanmax(v) <= L["maxSpeed"] + 1e-4, (vid, np.nanmax(v))
        assert np.nanmax(acc) <= L["accel"] + tol, (vid, np.nanmax(acc))
        assert np.nanmin(acc) >= -L["emergencyDecel"] - tol, (vid, np.nanmin(acc))
    assert trucks_seen >= 10
    c = s["control"]
    assert c["paper_speed_capped"] >= 0 and c["paper_safety_capped"] >= 0
    # the vehicle-level override (every 11th trip: platoonctl.type=CAV) is counted
    counts = s["vehicle_counts"]
    assert sum(counts["by_type"].values()) == s["vehicles"]["seen"]
    assert counts["by_vtype"]["car"].get("CAV", 0) + counts["by_vtype"]["truck"].get(
        "CAV", 0) + counts["by_vtype"]["acc_car"].get("CAV", 0) >= 1


def test_paper_speeds_unchanged_where_no_bound_binds() -> None:
    """The shipped paper scenarios' vTypes (accel 1, emergencyDecel 9, maxSpeed 33.3 on a
    33.3 m/s road): the bounded law gives bit for bit the SPEC's fixed-clip law."""
    from platoonctl.core.types import Model
    from platoonctl.sumo.controller import ControllerConfig, PaperLimits, paper_speeds

    rng = np.random.default_rng(3)
    n = 400
    model = rng.choice([Model.ACC, Model.CACC], n).astype(np.int8)
    tau = np.where(model == Model.ACC, 1.4, 0.6)
    speed = rng.uniform(18.0, 22.0, n)  # platoons near v_e, closing up or opening
    gap = 2.0 + tau * speed + rng.uniform(-3.0, 10.0, n)  # bumper gaps near s0 + T v
    pos = 20000.0 - np.cumsum(5.0 + gap)
    cfg = ControllerConfig(dynamics="paper")
    ones = np.ones(n)
    lim = PaperLimits(ones * 1.0, ones * 9.0, ones * 33.3, ones * 33.3)
    free = paper_speeds(model, pos, speed, tau, 0.01, cfg, length=ones * 5, min_gap=ones * 2)
    bound = paper_speeds(model, pos, speed, tau, 0.01, cfg, length=ones * 5, min_gap=ones * 2,
                         limits=lim)
    assert free.n_clipped > 0  # the clip is active somewhere (closing up)
    np.testing.assert_array_equal(free.v_next, bound.v_next)
    assert (bound.n_clipped, bound.n_speed_capped, bound.n_safety_capped) == (
        free.n_clipped, 0, 0)


def test_paper_speeds_bounds_bind() -> None:
    """maxSpeed, the free-road law toward v_des and the safe speed behind a slow leader."""
    from platoonctl.core.types import Model
    from platoonctl.sumo.controller import (
        ControllerConfig,
        PaperLimits,
        paper_speeds,
        safe_speed,
    )

    cfg = ControllerConfig(dynamics="paper")
    # 0: the front vehicle (free road) just below its maxSpeed; 1: 500 m behind it, faster
    # than its v_des (lane limit 16.7); 2: slow; 3: 8 m behind 2 at 14 m/s
    pos = np.array([1000.0, 500.0, 300.0, 300.0 - 12.0 - 8.0])
    speed = np.array([24.9, 20.0, 2.0, 14.0])
    model = np.array([Model.ACC, Model.ACC, Model.ACC, Model.CACC], dtype=np.int8)
    tau = np.array([1.4, 1.4, 1.4, 0.6])
    n4 = np.ones(4)
    lim = PaperLimits(n4 * 0.7, n4 * 6.0, n4 * 25.0, np.array([25.0, 16.7, 25.0, 25.0]))
    st = paper_speeds(model, pos, speed, tau, 0.1, cfg, idx=np.arange(4), length=n4 * 12,
                      min_gap=n4 * 3, limits=lim)
    assert st.v_next[0] == pytest.approx(24.9 + 0.1 * 0.4 * 0.1)  # free-road law, < maxSpeed
    assert st.accel[1] == pytest.approx(0.4 * (16.7 - 20.0))  # toward the lane limit
    v_safe = float(safe_speed(np.array([8.0]), np.array([2.0]), np.array([6.0]),
                              np.array([6.0]), 0.1)[0])
    assert v_safe < 14.0 - 0.6  # cannot be reached: braking stops at emergencyDecel
    assert st.v_next[3] == pytest.approx(14.0 - 0.6) and st.n_safety_capped == 1


def test_disturbance_first_is_the_front_vehicle_at_the_start(tmp_path: Path) -> None:
    out, s = _run(tmp_path, "first", "--disturbance", "first", "--disturbance-start", "150",
                  "--end", "200")
    d = s["disturbance"]
    assert d["ran"] and d["start_s"] == 150
    pos = pd.read_parquet(out / "positions.parquet")
    row = pos[np.isclose(pos["t"], 149.8)].iloc[0, 1:].astype(float)
    assert d["vehicle"] == row.idxmax()  # the front vehicle on the road then
    # the recovery reference is its measured speed before the dip (not a fixed 20 m/s)
    r = s["recovery"]
    assert r["v_ref_mps"] == pytest.approx(d["speed_at_start_mps"])
    assert r["v_ref_from"].startswith(f"speed of {d['vehicle']}")
    _out, s2 = _run(tmp_path, "vref", "--disturbance", "first", "--disturbance-start", "150",
                    "--end", "200", "--v-ref", "18")
    assert s2["recovery"]["v_ref_mps"] == 18.0 and s2["recovery"]["v_ref_from"] == "--v-ref"


def _fails(capsys, *argv: str) -> str:
    rc = cli("run", str(CFG), "--type-map", MAP, "--no-progress", *argv)
    err = capsys.readouterr().err
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert rc == 2 and len(lines) == 1 and "Traceback" not in err, err
    return lines[0]


BULK = ("fcd.xml", "speeds.parquet", "positions.parquet", "timeseries.parquet",
        "timeseries.csv")


def test_bad_disturbance_cases(tmp_path: Path, capsys, monkeypatch) -> None:
    monkeypatch.chdir(tmp_path)  # a default run directory would land here
    # an id that already left: found at the start, one line naming it and when it left
    line = _fails(capsys, "--disturbance", "t010", "--disturbance-start", "300", "--out",
                  str(tmp_path / "left"))
    assert re.search(r"vehicle 't010' is not on the road at the disturbance start \(300 s\): "
                     r"it left the road at [\d.]+ s", line), line
    part = tmp_path / "left.partial"
    assert not any((part / f).exists() for f in BULK)  # nothing large left behind
    assert sum(f.stat().st_size for f in part.iterdir()) < 100_000
    assert json.loads((part / "summary.json").read_text())["complete"] is False
    # an id that departs after the start: refused before anything runs
    line = _fails(capsys, "--disturbance", "t059", "--disturbance-start", "100", "--out",
                  str(tmp_path / "late"))
    assert "vehicle 't059' departs at" in line and "not yet inserted" in line, line
    assert not (tmp_path / "late.partial").exists() and not (tmp_path / "late").exists()
    # an id no trip makes
    assert "'t999' never departs" in _fails(capsys, "--disturbance", "t999")
    # first, but no vehicle on the road yet at the start
    line = _fails(capsys, "--disturbance", "first", "--disturbance-start", "0", "--out",
                  str(tmp_path / "empty"))
    assert "no vehicle is on the road at the disturbance start (0 s)" in line, line
    assert not any((tmp_path / "empty.partial" / f).exists() for f in BULK)


def test_runtime_vtypes_in_the_plugin_loop(tmp_path: Path) -> None:
    """vTypes created while the simulation runs (vehicletype.copy, SUMO's DEFAULT_VEHTYPE of a
    vehicle.add) go through the type map and --unmapped; a CAV of a copied vType gets its
    pattern vTypes created at run time and platoons like the others."""
    import libsumo

    from platoonctl.sumo.adapter import ListenerAdapter
    from platoonctl.sumo.plugin import prepare

    plugin = prepare(CFG, tmp_path / "work", type_map="cav_*=CAV,chv_*=CHV,acc_*=AV,car=HV,"
                     "truck=HV,platoon_*=CAV", unmapped="HV")
    libsumo.start(["sumo", "-c", str(CFG), *plugin.sumo_args, "--no-step-log", "true"])
    try:
        ctrl = plugin.controller("ps2")
        lid = libsumo.addStepListener(ListenerAdapter(ctrl))
        for _ in range(50):
            libsumo.simulationStep()
        libsumo.vehicletype.copy("cav_truck", "platoon_truck")
        libsumo.vehicletype.copy("platoon_truck", "platoon_truck_v2")
        libsumo.vehicletype.setMaxSpeed("platoon_truck_v2", 22.0)
        route = libsumo.vehicle.getRouteID(libsumo.vehicle.getIDList()[0])
        for k in range(4):
            libsumo.vehicle.add(f"rt{k}", route, typeID="platoon_truck_v2", depart="now")
        libsumo.vehicle.add("dflt", route)  # DEFAULT_VEHTYPE: --unmapped HV
        types = {}
        for _ in range(600):
            libsumo.simulationStep()
            for v in ("rt1", "rt2", "rt3", "dflt"):
                if v in libsumo.vehicle.getIDList():
                    types.setdefault(v, set()).add(libsumo.vehicle.getTypeID(v).split("@")[0])
        derived = [t for t in libsumo.vehicletype.getIDList()
                   if t.startswith("platoon_truck_v2.")]
        vmax = libsumo.vehicletype.getMaxSpeed("platoon_truck_v2.PA")
        length = libsumo.vehicletype.getLength("platoon_truck_v2.CA")
        model = libsumo.vehicletype.getParameter("platoon_truck_v2.PA", "carFollowModel")
        libsumo.removeStepListener(lid)
    finally:
        libsumo.close()
    assert sorted(derived) == ["platoon_truck_v2.A", "platoon_truck_v2.CA",
                               "platoon_truck_v2.PA"]
    assert vmax == 22.0 and length == 12.0  # the run-time vType's own attributes
    assert model in ("", "CACC")  # (SUMO does not expose the model as a param)
    assert any(t.startswith("platoon_truck_v2.") for v in ("rt1", "rt2", "rt3")
               for t in types.get(v, ()))  # commanded into its patterns
    assert types["dflt"] == {"DEFAULT_VEHTYPE"}  # HV: never switched
    summary = plugin.catalog.summary()
    assert summary["platoon_truck_v2"]["type"] == "CAV"
    assert summary["platoon_truck_v2"]["from"] == "--type-map 'platoon_*' (run time)"
    assert summary["DEFAULT_VEHTYPE"]["from"] == "--unmapped HV (run time)"
    assert ctrl.vehicle_types()["rt0"] == ("CAV", "platoon_truck_v2")


def test_runtime_vtype_in_run(tmp_path: Path, capsys) -> None:
    """``run`` (library use, a listener adds vehicles of a new vType): the type map applies;
    a vType nothing maps with --unmapped error stops the run with one line naming it."""
    import libsumo

    from platoonctl.errors import ScenarioError
    from platoonctl.sumo.runner import RunConfig, run

    def add(new_type: str):
        def cb(t: float) -> None:
            if abs(t - 20.0) < 1e-6:
                libsumo.vehicletype.copy("cav_car", new_type)
                libsumo.route.add(f"r_{new_type}", ["e1", "e2", "e3", "e4"])
                libsumo.vehicle.add(f"{new_type}_0", f"r_{new_type}", typeID=new_type,
                                    depart="now")
        return cb

    cfg = RunConfig(scenario=CFG, type_map=MAP, end_s=60.0, fcd_period_s=0.0,
                    out=tmp_path / "ok")
    res = run(cfg, listeners=[add("cav_runtime")], progress=False)
    assert res.summary["types"]["cav_runtime"]["type"] == "CAV"
    assert res.summary["vehicle_counts"]["by_vtype"]["cav_runtime"] == {"CAV": 1}
    with pytest.raises(ScenarioError, match="vType 'odd' .* has no platoonctl type"):
        run(RunConfig(scenario=CFG, type_map=MAP, end_s=60.0, fcd_period_s=0.0,
                      out=tmp_path / "bad"), listeners=[add("odd")], progress=False)


def test_records_true_after_the_rename(tmp_path: Path, monkeypatch) -> None:
    """config.json/summary.json: paths as given or relative to the run directory, never the
    .partial folder; sumo_args resolve from the run directory; emissions per vClass (trucks
    left out of VT-Micro, with a warning)."""
    import os

    monkeypatch.chdir(tmp_path)
    rel_cfg = os.path.relpath(CFG, tmp_path)
    rel_map = "@" + os.path.relpath(TRUCKS / "types.toml", tmp_path)
    assert cli("run", rel_cfg, "--type-map", rel_map, "--out", "out", "--end", "150",
               "--no-progress") == 0
    run_dir = tmp_path / "out"
    assert not (tmp_path / "out.partial").exists()
    cfg = json.loads((run_dir / "config.json").read_text())

    def strings(x):
        if isinstance(x, dict):
            for v in x.values():
                yield from strings(v)
        elif isinstance(x, list):
            for v in x:
                yield from strings(v)
        elif isinstance(x, str):
            yield x

    for text in strings(cfg):
        assert ".partial" not in text and not text.startswith("/"), text
    assert cfg["run"]["scenario"] == rel_cfg and cfg["run"]["out"] == "out"
    assert (run_dir / cfg["resolved"]["scenario_cfg"]).resolve() == CFG.resolve()
    args = cfg["resolved"]["sumo_args"]
    for opt in ("-c", "--additional-files", "--log", "--collision-output", "--fcd-output"):
        for f in args[args.index(opt) + 1].split(","):
            assert (run_dir / f).is_file(), (opt, f)
    s = json.loads((run_dir / "summary.json").read_text())
    assert ".partial" not in json.dumps(s)
    by = s["emissions"]["by_vclass"]
    assert by["truck"]["model"].startswith("excluded") and by["passenger"]["model"] == "VT-Micro"
    assert by["passenger"]["fuel_total_mL"] == pytest.approx(s["energy"]["fuel_total_mL"])
    assert any("VT-Micro is a light-duty model" in w and "vClass truck" in w
               for w in s["warnings"])
    n_trucks = by["truck"]["vehicles"]
    assert n_trucks >= 3 and by["passenger"]["vehicles"] + n_trucks == s["vehicles"]["seen"]


def test_options_file(tmp_path: Path, monkeypatch) -> None:
    """platoonctl run @options.txt: one option per line or --option value; a type-map @file
    given as an option's value stays that value."""
    monkeypatch.chdir(tmp_path)
    (tmp_path / "opts.txt").write_text(f"# my run\n{CFG}\n--type-map {MAP}\n--policy\nps1\n"
                                       "--end 20\n\n--fcd-period 0\n")
    assert cli("run", "@opts.txt", "--out", "o", "--no-progress") == 0
    s = json.loads((tmp_path / "o" / "summary.json").read_text())
    assert s["policy"] == "ps1" and s["simulated_until_s"] == 20
    assert cli("run", "@missing.txt") == 2
