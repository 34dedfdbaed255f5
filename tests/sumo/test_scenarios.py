"""Shipped scenarios: valid for SUMO's strict schema check, complete, and reproducible."""

from __future__ import annotations

import json
import subprocess
from pathlib import Path

import pytest
from _sumo_helpers import ROOT

from platoonctl.sumo.scenario import ScenarioSpec, write_scenario

pytestmark = pytest.mark.sumo
SHIPPED = sorted((ROOT / "sumo_scenarios").glob("*/scenario.sumocfg"))


def test_expected_scenarios_shipped() -> None:
    names = {p.parent.name for p in SHIPPED}
    assert {"paper_p10", "paper_p20", "paper_p30", "paper_p40", "default", "tiny"} <= names


@pytest.mark.parametrize("cfg", SHIPPED, ids=lambda p: p.parent.name)
def test_sumo_strict_validation(cfg: Path) -> None:
    r = subprocess.run(["sumo", "-c", str(cfg), "-X", "always", "--xml-validation.net", "always",
                        "--end", "0", "--no-step-log"], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    meta_file = cfg.parent / "scenario.json"
    meta = json.loads(meta_file.read_text()) if meta_file.is_file() else {}
    if "spec" in meta:  # written by tools/make_scenario.py (cut_in's has lane changes only)
        assert meta["road_length_m"] >= 25000


def test_paper_scenarios_follow_the_paper_family() -> None:
    for p in (10, 20, 30, 40):
        meta = json.loads((ROOT / "sumo_scenarios" / f"paper_p{p:02d}" / "scenario.json")
                          .read_text())
        spec = meta["spec"]
        assert spec["n_vehicles"] == 100 and spec["step_length_s"] == 0.01
        assert spec["end_s"] == 900 and spec["p_cav"] == spec["p_chv"] == pytest.approx(p / 100)
        assert spec["p_av"] == spec["p_hv"] == pytest.approx(0.5 - p / 100)
        assert len(meta["types"].split()) == 100


def test_generator_reproduces_shipped_tiny(tmp_path: Path) -> None:
    meta = json.loads((ROOT / "sumo_scenarios" / "tiny" / "scenario.json").read_text())
    write_scenario(tmp_path, ScenarioSpec(**meta["spec"]))
    for f in ("routes.rou.xml", "scenario.sumocfg", "scenario.json"):
        assert (tmp_path / f).read_text() == (ROOT / "sumo_scenarios" / "tiny" / f).read_text()


def test_euler_state_derivation_is_exact() -> None:
    """The run loop derives x += v dt and a = dv/dt between control rounds instead of calling
    getters: check that this reproduces SUMO's own values bit for bit (0.01 s step)."""
    import libsumo
    import numpy as np

    cfg = ROOT / "sumo_scenarios" / "tiny" / "scenario.sumocfg"
    libsumo.start(["sumo", "-c", str(cfg), "--no-step-log", "--step-length", "0.01"])
    try:
        libsumo.simulationStep()
        ids = list(libsumo.vehicle.getIDList())
        libsumo.vehicle.setSpeed(ids[0], 15.0)  # a braking leader, so speeds change
        x = np.array([libsumo.vehicle.getLanePosition(i) for i in ids])
        v0 = np.array([libsumo.vehicle.getSpeed(i) for i in ids])
        for _ in range(500):
            libsumo.simulationStep()
            v = np.array([libsumo.vehicle.getSpeed(i) for i in ids])
            x = x + v * 0.01
            np.testing.assert_array_equal(
                x, [libsumo.vehicle.getLanePosition(i) for i in ids])
            np.testing.assert_array_equal(
                (v - v0) / 0.01, [libsumo.vehicle.getAcceleration(i) for i in ids])
            v0 = v
    finally:
        libsumo.close()
