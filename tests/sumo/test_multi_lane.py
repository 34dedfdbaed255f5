"""Multi-lane corridors on real SUMO (issue 30): a user's own network (written here, not a
bundled one) runs with a type map; lane changes keep every vehicle in exactly one lane order,
a vehicle that changed lane is never in two platoons, platoon sizes stay <= l_max per lane
(hypothesis over random forced lane-change times); the bundled cut-in splits and re-forms."""

from __future__ import annotations

import json
import subprocess
from pathlib import Path

import numpy as np
import pytest
from _sumo_helpers import ROOT, cli, run_fails
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

pytestmark = pytest.mark.sumo

NODES = """<nodes>
  <node id="a" x="0" y="0"/><node id="b" x="900" y="0" type="priority"/>
  <node id="c" x="1500" y="0" type="priority"/><node id="d" x="2600" y="0"/>
  <node id="x" x="1800" y="-150"/>
</nodes>"""
# two lanes, a third added on the left for 600 m, an off-ramp at its end
EDGES = """<edges>
  <edge id="in" from="a" to="b" numLanes="2" speed="27"/>
  <edge id="wide" from="b" to="c" numLanes="3" speed="27"/>
  <edge id="out" from="c" to="d" numLanes="2" speed="27"/>
  <edge id="exit" from="c" to="x" numLanes="1" speed="20"/>
</edges>"""
ROUTES = """<routes>
  <vType id="car" carFollowModel="IDM" sigma="0.3" tau="1.5" length="4.5" minGap="2" accel="1.5" decel="3"/>
  <vType id="smart" carFollowModel="IDM" sigma="0.3" tau="1.5" length="4.5" minGap="2" accel="1.5" decel="3"/>
  <vType id="acc" carFollowModel="ACC" tau="1.3" length="4.5" minGap="2" accel="1.5" decel="3"/>
  <vType id="coop" carFollowModel="CACC" tau="1.0" length="4.5" minGap="2" accel="1.5" decel="3"/>
  <vTypeDistribution id="mix" vTypes="car smart acc coop" probabilities="0.2 0.2 0.2 0.4"/>
  <route id="through" edges="in wide out"/>
  <route id="leaving" edges="in wide exit"/>
  <flow id="t" type="mix" route="through" begin="0" end="60" number="36" departLane="random" departSpeed="desired"/>
  <flow id="l" type="mix" route="leaving" begin="0" end="60" number="8" departLane="random" departSpeed="desired"/>
</routes>"""
CFG = """<configuration><input><net-file value="net.net.xml"/><route-files value="demand.rou.xml"/>
</input><time><begin value="0"/><end value="{end}"/><step-length value="0.1"/></time>
<processing><collision.action value="warn"/><time-to-teleport value="-1"/></processing>
<random_number><seed value="5"/></random_number><report><no-step-log value="true"/></report>
</configuration>"""
TYPES = "car=HV,smart=CHV,acc=AV,coop=CAV"


def _corridor(folder: Path, end: float = 200.0) -> Path:
    from platoonctl.sumo.scenario import netconvert_binary

    folder.mkdir(parents=True, exist_ok=True)
    (folder / "n.nod.xml").write_text(NODES)
    (folder / "e.edg.xml").write_text(EDGES)
    subprocess.run([netconvert_binary(), "-n", "n.nod.xml", "-e", "e.edg.xml", "-o",
                    "net.net.xml", "--no-turnarounds", "true"], cwd=folder, check=True,
                   capture_output=True)
    (folder / "demand.rou.xml").write_text(ROUTES)
    cfg = folder / "own.sumocfg"
    cfg.write_text(CFG.format(end=end))
    return cfg


def test_corridor_is_read_with_lane_keys(tmp_path: Path) -> None:
    from platoonctl.sumo.inputs import read_scenario

    road = read_scenario(_corridor(tmp_path)).road
    assert road.multi_lane and road.edges == ("in", "wide", "out")
    k = road.lane_keys
    # one key per corridor lane: a lane keeps its key across the widening and the narrowing
    assert k["in_1"] == 0 and k["in_0"] == 1 and k["in_0"] == k["wide_0"]
    assert k["in_1"] in (k["wide_1"], k["wide_2"])
    assert len({k[f"wide_{i}"] for i in range(3)}) == 3 and road.main_lanes == 3
    assert {k["out_0"], k["out_1"]} < {k[f"wide_{i}"] for i in range(3)}
    assert all(v < 100 for v in k.values())  # the exit continues wide's right lane
    # the off-ramp starts where the main edge it leaves ends
    assert road.offsets["exit"] >= road.offsets["wide"] + 590


@pytest.mark.parametrize("policy,dynamics", [("ps2", "sumo"), ("ps1", "paper")])
def test_users_corridor_runs_with_a_type_map(tmp_path: Path, policy: str, dynamics: str,
                                             capsys) -> None:
    cfg = _corridor(tmp_path / "sc")
    out = tmp_path / "run"
    rc = cli("run", str(cfg), "--type-map", TYPES, "--policy", policy, "--dynamics", dynamics,
             "--l-max", "4", "--out", str(out), "--no-progress", "--platoon-lane-change",
             "hold")
    assert rc == 0, capsys.readouterr().err
    s = json.loads((out / "summary.json").read_text())
    ln = s["lanes"]
    assert s["collisions"]["count"] == 0
    assert ln["lane_change_option"] == "hold"
    assert ln["max_platoon_size"] <= 4
    main = {k: d for k, d in ln["per_lane"].items() if int(k) < 100}
    assert len(main) >= 2 and sum(d["platooned_vehicle_s"] for d in main.values()) > 0
    assert ln["lane_changes"] >= 0 and ln["flow_veh_h_total"] > 0
    table = (out / "lanes.csv").read_text().splitlines()
    assert table[0].startswith("t,lane,n_veh") and len(table) > 100
    printed = capsys.readouterr().out
    assert "lane changes" in printed and "cut-ins into platoons" in printed


def test_oracle_and_faults_refused_on_a_corridor(tmp_path: Path, capsys) -> None:
    cfg = _corridor(tmp_path / "sc")
    run_fails(capsys, str(cfg), "--type-map", TYPES, "--policy", "oracle",
              "--out", str(tmp_path / "o"), match="multi-lane")
    run_fails(capsys, str(cfg), "--type-map", TYPES, "--v2v-loss", "0.1",
              "--out", str(tmp_path / "f"), match="multi-lane")


def _check_round(ctrl, adapter, l_max: int) -> None:
    """Every vehicle on the road in exactly one lane block, blocks contiguous and equal to
    the measured lanes; every platoon within one lane and of size <= l_max."""
    ids = ctrl.ids
    assert len(set(ids)) == len(ids)
    assert set(ids) == set(adapter.vehicle_ids())
    lane = ctrl._lane
    measured = adapter.lane_keys(ids)
    assert np.array_equal(lane, measured)
    keys = lane[np.r_[True, lane[1:] != lane[:-1]]]
    assert len(keys) == len(set(keys.tolist()))  # each lane one block
    topo = ctrl.topology
    if topo is None or len(topo.z) != len(ids):
        return
    pid = topo.platoon_id
    member = pid >= 0
    assert (lane[pid[member]] == lane[member]).all()  # a platoon never crosses lanes
    assert (topo.size <= l_max).all()


@settings(max_examples=3, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(times=st.lists(st.floats(20.0, 70.0), min_size=2, max_size=5),
       option=st.sampled_from(["free", "hold", "leave-first"]))
def test_lane_changes_keep_one_lane_order(tmp_path_factory, times, option) -> None:
    import libsumo

    from platoonctl.sumo.controller import ControllerConfig
    from platoonctl.sumo.plugin import prepare

    folder = tmp_path_factory.mktemp("corridor")
    cfg = _corridor(folder, end=90.0)
    plugin = prepare(cfg, folder / "work", type_map=TYPES)
    libsumo.start(["sumo", "-c", str(cfg), *plugin.sumo_args, "--no-warnings"])
    try:
        ctrl = plugin.controller("ps2", ControllerConfig(l_max=3, lane_change=option))
        a = ctrl.adapter
        due = sorted(times)
        flips = 0
        for k in range(1, 901):
            libsumo.simulationStep()
            t = k / 10
            while due and t >= due[0]:
                due.pop(0)
                ids = list(ctrl.ids)
                if len(ids) > 3:  # a platoon member (or any vehicle) to the other lane
                    vid = ids[len(ids) // 2]
                    n = libsumo.edge.getLaneNumber(libsumo.vehicle.getRoadID(vid)) \
                        if not libsumo.vehicle.getRoadID(vid).startswith(":") else 1
                    if n > 1:
                        lane = a.lane_index(vid)
                        a.change_lane(vid, 1 - min(lane, 1), 2.0)
                        flips += 1
            ctrl.step(t)
            if ctrl.ids:
                _check_round(ctrl, a, 3)
        assert ctrl.lanes is not None
        assert ctrl.lanes.max_per_lane_size <= 3
    finally:
        libsumo.close()


def test_cut_in_splits_opens_the_gap_and_reforms(tmp_path: Path) -> None:
    out = tmp_path / "cut"
    assert cli("run", str(ROOT / "sumo_scenarios" / "cut_in"), "--out", str(out),
               "--no-progress") == 0
    s = json.loads((out / "summary.json").read_text())
    ln = s["lanes"]
    assert ln["scripted_lane_changes"][0]["done"]
    assert ln["cut_ins"] == 1 and ln["platoon_splits"] >= 1
    assert ln["hold_offs_opened"] == 1 and ln["hold_offs_timed_out"] == 0
    assert s["collisions"]["count"] == 0 and s["emergency_brakings"]["count"] == 0
    assert s["platoons"]["final_count"] == 1  # re-formed (PS2: the human inside)


def test_each_lane_is_told_its_own_v_e(tmp_path: Path) -> None:
    """An observation-version-2 policy on a corridor is told one v_e per lane: the front
    vehicle of each lane block, on the policy's grid, held by that lane key's own state."""
    import libsumo

    from platoonctl.core.speeds import V_E_TRAIN_STEP_MS, on_grid
    from platoonctl.sumo.controller import ControllerConfig
    from platoonctl.sumo.plugin import prepare

    cfg = _corridor(tmp_path, end=60.0)
    plugin = prepare(cfg, tmp_path / "work", type_map=TYPES)
    libsumo.start(["sumo", "-c", str(cfg), *plugin.sumo_args, "--no-warnings"])
    try:
        ctrl = plugin.controller("drl", ControllerConfig())
        assert ctrl._contextual
        for k in range(1, 601):
            libsumo.simulationStep()
            ctrl.step(k / 10)
            if ctrl._lane is not None and len(ctrl._starts) >= 2 and k >= 300:
                break
        starts, lane = ctrl._starts, ctrl._lane
        assert len(starts) >= 2
        speed = ctrl._state.speed
        keys = lane[starts].tolist()
        assert set(keys) <= set(ctrl._lane_speed_states)  # every lane has its own state
        ctrl._lane_speed_states = {}  # fresh states tell the front speeds as they are
        told = ctrl._measured_v_e(speed)
        lo, step = ctrl._v_grid or (0.0, V_E_TRAIN_STEP_MS)
        assert told == tuple(on_grid(float(speed[a]), lo, step) for a in starts.tolist())
    finally:
        libsumo.close()


@pytest.mark.parametrize("grid,want", [(None, 0.05), ((20.0, 0.1), 0.1), ((20.87, 0.5), 0.37)])
def test_a_standing_front_is_told_the_smallest_positive_v_e(grid, want) -> None:
    """A lane whose front vehicle stands (a queue, the acceleration lane's end) is told the
    grid's smallest positive speed: version 2 needs v_e > 0 and encodes all v_e <= 15 m/s
    alike."""
    from platoonctl.core.observation import encode_ve
    from platoonctl.core.speeds import SpeedState
    from platoonctl.sumo.decision import told_v_e

    for v in (0.0, 0.01):
        got = told_v_e(np.array([v, 20.0]), grid, 0.0, SpeedState())
        assert got == pytest.approx(want, abs=1e-9) and got > 0
        assert encode_ve(got) == encode_ve(0.0)
    assert told_v_e(np.array([20.0]), grid, 0.0, SpeedState()) == pytest.approx(
        20.0 if grid is None or grid[0] == 20.0 else 19.87)
