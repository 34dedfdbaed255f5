"""Safety flags on real SUMO runs (issue 27 part 4; platoonctl.metrics.run_flags): a vehicle
that stops on the road (a route <stop>) while the front vehicle drives on is a standstill, a
Krauss follower with minGap 0 that closes up behind it is a close gap, an ACC follower under
the paper law is held by the safe speed (a law override) and stops at its minGap; the same
road without the stop has no flag.  The summary is read back; the warnings are printed."""

from __future__ import annotations

import json
import re
from pathlib import Path

import pandas as pd
import pytest
from _sumo_helpers import ROOT, cli

pytestmark = pytest.mark.sumo
#: a 1500 m single-lane edge "main", limit 25 m/s (an existing test network)
NET = ROOT / "tests" / "sumo" / "data" / "own_flows" / "road.net.xml"


def _scenario(d: Path, *, stop: bool, follower: str) -> Path:
    """Three vehicles 110 m apart at 20 m/s: front ``f`` drives on, ``s`` stops at 700 m for
    20 s (``stop``), ``b`` follows ``s`` (vType ``follower``: ``krauss0`` = Krauss with
    minGap 0, ``acc`` = an AV on the paper law with minGap 2)."""
    d.mkdir(parents=True, exist_ok=True)
    halt = '<stop lane="main_0" endPos="700" duration="20"/>' if stop else ""
    (d / "r.rou.xml").write_text(f"""<routes>
    <vType id="car" carFollowModel="Krauss" sigma="0" speedDev="0" minGap="2.5" length="5"
        maxSpeed="20"><param key="platoonctl.type" value="HV"/></vType>
    <vType id="krauss0" carFollowModel="Krauss" sigma="0" speedDev="0" minGap="0" length="5"
        maxSpeed="20"><param key="platoonctl.type" value="HV"/></vType>
    <vType id="acc" carFollowModel="ACC" tau="1.4" speedDev="0" minGap="2" length="5"
        accel="1" emergencyDecel="9" maxSpeed="20"><param key="platoonctl.type" value="AV"/>
    </vType>
    <route id="r" edges="main"/>
    <vehicle id="f" type="car" route="r" depart="0" departPos="330" departSpeed="20"/>
    <vehicle id="s" type="car" route="r" depart="0" departPos="220" departSpeed="20">{halt}</vehicle>
    <vehicle id="b" type="{follower}" route="r" depart="0" departPos="110" departSpeed="20"/>
</routes>
""")
    cfg = d / "s.sumocfg"
    cfg.write_text(f"""<configuration>
    <input><net-file value="{NET}"/><route-files value="r.rou.xml"/></input>
    <time><begin value="0"/><end value="70"/><step-length value="0.1"/></time>
</configuration>
""")
    return cfg


def _run(tmp: Path, capsys, name: str, *, stop: bool, follower: str = "krauss0",
         dynamics: str = "sumo") -> tuple[dict, str, Path]:
    cfg = _scenario(tmp / f"scen_{name}", stop=stop, follower=follower)
    out = tmp / name
    assert cli("run", str(cfg), "--policy", "none", "--dynamics", dynamics, "--disturbance",
               "none", "--out", str(out), "--no-progress", "--fcd-period", "0") == 0
    return json.loads((out / "summary.json").read_text()), capsys.readouterr().out, out


def test_stop_behind_a_moving_front_is_flagged(tmp_path: Path, capsys) -> None:
    s, printed, out = _run(tmp_path, capsys, "stop", stop=True)
    saf = s["safety"]
    assert saf["flagged"] and saf["flags"] == ["close_gap", "standstill"]
    st = saf["standstill"]
    # s stands ~20 s at 700 m while f (front, 20 m/s) drives on; b stands behind it
    assert st["episodes"] == 1 and 15.0 <= st["longest_s"] <= 25.0
    ts = pd.read_parquet(out / "timeseries.parquet")
    # the episode's samples (each stands for one 0.1 s sample interval)
    at = ts[(ts["t"] >= st["first_s"] - 0.05) & (ts["t"] < st["first_s"] + st["longest_s"]
                                                  - 0.05)]
    assert len(at) == round(st["longest_s"] / 0.1)
    assert (at["speed_min"] <= 1.39).all() and (at["leader_speed"] >= 5.0).all()
    cg = saf["close_gap"]
    # minGap 0 (krauss0) -> the threshold is the floor, 0.1 m; b closes to under it
    assert cg["smallest_vtype_min_gap_m"] == 0.0 and cg["threshold_m"] == pytest.approx(0.1)
    assert cg["min_gap_m"] == pytest.approx(s["min_gap_m"]) and cg["min_gap_m"] < 0.1
    assert cg["samples"] == int((ts["gap_min"] < 0.1).sum()) > 0
    assert saf["law_override"] is None  # sumo dynamics: no paper law
    # warned: in summary.json and on stdout, and the printed summary line names the flags
    warns = [w for w in s["warnings"] if w.startswith("safety:")]
    assert len(warns) == 2
    assert all(f"note: {w}" in printed for w in warns)
    assert re.search(r"^  safety flags {2,}close_gap, standstill$", printed, flags=re.M)


def test_same_road_without_the_stop_has_no_flag(tmp_path: Path, capsys) -> None:
    s, printed, _out = _run(tmp_path, capsys, "free", stop=False)
    saf = s["safety"]
    assert not saf["flagged"] and saf["flags"] == []
    assert saf["standstill"]["episodes"] == 0 and saf["close_gap"]["samples"] == 0
    assert s["min_gap_m"] > 50.0
    assert not [w for w in s["warnings"] if w.startswith("safety:")]
    assert re.search(r"^  safety flags {2,}none$", printed, flags=re.M)


def test_paper_law_held_by_the_safe_speed_stops_at_its_min_gap(tmp_path: Path,
                                                                capsys) -> None:
    """The linear ACC closing on a standing vehicle overshoots; the safe speed (minGap kept,
    as SUMO's models keep it) holds it: flagged as a law override, never a close gap."""
    s, printed, _out = _run(tmp_path, capsys, "paper", stop=True, follower="acc",
                            dynamics="paper")
    saf = s["safety"]
    law = saf["law_override"]
    assert law is not None and law["law_steps"] > 0
    assert law["safety_capped"] == s["control"]["paper_safety_capped"] > 0
    assert law["override_share"] == pytest.approx(
        (law["brake_clipped"] + law["safety_capped"]) / law["law_steps"])
    assert "law_override" in saf["flags"] and "close_gap" not in saf["flags"]
    # b stops behind s at its minGap (2 m), not at bumper contact (before: ~1e-9 m)
    assert 1.9 <= s["min_gap_m"] <= 2.5
    assert "law_override" in printed
