"""The disturbance grid end to end on real libsumo (the tiny 10-vehicle scenario, 60 s)."""

import json
import shutil
from pathlib import Path

import pandas as pd
import pytest

from platoonctl.cli import main
from platoonctl.experiments import seams

TINY = Path(__file__).resolve().parents[2] / "sumo_scenarios" / "tiny"

pytestmark = [
    pytest.mark.sumo,
    pytest.mark.skipif(not seams.available("sumo")[0], reason="SUMO co-simulation not merged"),
    pytest.mark.skipif(not (TINY / "scenario.sumocfg").is_file(), reason="no tiny scenario"),
]


def test_disturbance_grid_on_tiny_scenario(tmp_path):
    scen = tmp_path / "scen"
    shutil.copytree(TINY, scen / "paper_p10")  # the grid looks for paper_pXX/
    out = tmp_path / "out"
    argv = ["experiment", "disturbance", "--scenarios", str(scen), "--penetrations", "0.1",
            "--policies", "ps2,ps1", "--out", str(out), "--workers", "1", "--no-progress"]
    assert main(argv) == 0
    d = out / "disturbance"
    pk = pd.read_csv(d / "peaks_sumo.csv")
    assert set(pk["column"]) >= {"ttci_mean", "speed_sd", "fuel_mL_s_mean", "nox_mg_s_mean"}
    assert (pk["ps2"] > 0).all() and (pk["ps1"] > 0).all()  # the braking shows in every peak
    ev = pd.read_csv(d / "events_sumo.csv")
    assert list(ev["strategy"]) == ["ps2", "ps1"] and (ev["collisions"] == 0).all()
    # the task's numbers are the run's own summary.json numbers
    run = json.loads((d / "runs" / "sumo_paper_p10_ps1" / "summary.json").read_text())
    row = pk[pk["column"] == "speed_sd"].iloc[0]
    assert row["ps1"] == pytest.approx(run["peaks_after_disturbance"]["speed_sd"])
    for png in ("fig7_speed_heatmaps_sumo.png", "ttci_mean_sumo.png", "nox_sumo.png",
                "recovery_safety_sumo.png"):
        assert (d / png).stat().st_size > 10_000
    assert "peak average TTCI" in (d / "tables_sumo.md").read_text()
    s = json.loads((d / "summary.json").read_text())
    assert s["executor"]["computed"] == 2
    assert main(argv) == 0  # rerun: from the cache, no SUMO
    s = json.loads((d / "summary.json").read_text())
    assert (s["executor"]["computed"], s["executor"]["cached"]) == (0, 2)
