"""End-to-end `platoonctl run` on the tiny scenario with real libsumo; outputs read back."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from _sumo_helpers import TINY, cli

from platoonctl.sumo.recorder import TS_COLUMNS

pytestmark = pytest.mark.sumo


def test_run_end_to_end(tmp_path: Path, capsys) -> None:
    out = tmp_path / "run"
    rc = cli("run", str(TINY / "scenario.sumocfg"), "--out", str(out), "--no-progress",
             "--policy", "ps2")
    assert rc == 0
    printed = capsys.readouterr().out
    assert f"platoonctl replay {out}" in printed and "collisions" in printed
    for f in ("timeseries.parquet", "timeseries.csv", "speeds.parquet", "positions.parquet",
              "summary.json", "config.json", "sumo.log", "fcd.xml", "collisions.xml"):
        assert (out / f).is_file(), f
    ts = pd.read_parquet(out / "timeseries.parquet")
    csv = pd.read_csv(out / "timeseries.csv")
    assert list(ts.columns) == list(TS_COLUMNS) == list(csv.columns)
    # tiny: 60 s at 0.1 s, sampled every step
    assert len(ts) == len(csv) == 600
    np.testing.assert_allclose(ts["t"].to_numpy(), np.arange(1, 601) * 0.1, atol=1e-9)
    np.testing.assert_allclose(csv["speed_sd"], ts["speed_sd"], rtol=1e-6, atol=1e-9)
    s = json.loads((out / "summary.json").read_text())
    assert s["complete"] is True and s["n_samples"] == 600 and s["n_vehicles"] == 10
    assert s["collisions"]["count"] == 0
    # the disturbance reaches the followers: speed spread and TTCI rise after it
    pk = s["peaks_after_disturbance"]
    assert pk["speed_sd"] > 0.5 and pk["ttci_mean"] > 0
    assert ts["leader_speed"].min() == pytest.approx(17.0, abs=0.02)
    # PS2 forms platoons on this sequence
    assert ts["platoon_max_size"].max() >= 2
    spd = pd.read_parquet(out / "speeds.parquet")
    assert spd.shape == (600, 11) and spd.columns[0] == "t"
    # per-vehicle speeds agree with the aggregate columns
    np.testing.assert_allclose(spd.iloc[:, 1:].mean(axis=1), ts["speed_mean"], atol=1e-4)
    # FCD carries the pattern parameters of the controller
    fcd = (out / "fcd.xml").read_text()
    assert 'pattern="PA"' in fcd or 'pattern="PH"' in fcd
    assert 'platoonctl.type="CAV"' in fcd
    cfg = json.loads((out / "config.json").read_text())
    assert cfg["run"]["policy"] == "ps2" and cfg["resolved"]["step_length_s"] == 0.1


def test_policy_none_has_no_platoons(tmp_path: Path) -> None:
    out = tmp_path / "none"
    assert cli("run", str(TINY), "--out", str(out), "--no-progress", "--policy", "none",
               "--end", "5", "--fcd-period", "0") == 0
    ts = pd.read_parquet(out / "timeseries.parquet")
    assert (ts["n_platoons"] == 0).all() and len(ts) == 50
    assert not (out / "fcd.xml").exists()


def test_same_seed_same_summary(tmp_path: Path) -> None:
    a, b = tmp_path / "a", tmp_path / "b"
    for o in (a, b):
        assert cli("run", str(TINY), "--out", str(o), "--no-progress", "--seed", "7",
                   "--end", "40", "--fcd-period", "0", "--sample-interval", "0.2") == 0
    assert (a / "summary.json").read_bytes() == (b / "summary.json").read_bytes()
    ta = pd.read_parquet(a / "timeseries.parquet")
    tb = pd.read_parquet(b / "timeseries.parquet")
    pd.testing.assert_frame_equal(ta, tb)
    assert len(ta) == 200


def test_interrupt_flushes_and_marks_incomplete(tmp_path: Path) -> None:
    from platoonctl.sumo.runner import RunConfig, run

    out = tmp_path / "int"

    def boom(t: float) -> None:
        if t >= 12.0 - 1e-9:
            raise KeyboardInterrupt

    cfg = RunConfig(scenario=TINY, out=out, chunk_samples=32, fcd_period_s=0.1)
    with pytest.raises(KeyboardInterrupt):
        run(cfg, listeners=[boom], progress=False)
    s = json.loads((out / "summary.json").read_text())
    assert s["complete"] is False and "interrupted" in s["error"]
    assert s["simulated_until_s"] == pytest.approx(12.0)
    ts = pd.read_parquet(out / "timeseries.parquet")  # footer written: readable
    csv = pd.read_csv(out / "timeseries.csv")
    assert len(ts) == len(csv) == 120 == s["n_samples"]  # 3 full chunks of 32 + the rest
    assert len(pd.read_parquet(out / "speeds.parquet")) == 120
    assert (out / "fcd.xml").read_text().rstrip().endswith("</fcd-export>")  # SUMO closed


def test_listener_adapter_in_foreign_loop(tmp_path: Path) -> None:
    """The controller runs as a libsumo StepListener inside somebody else's loop."""
    import libsumo

    from platoonctl.sumo.adapter import ListenerAdapter
    from platoonctl.sumo.plugin import prepare

    plugin = prepare(TINY, tmp_path / "work")
    libsumo.start(["sumo", "-c", str(TINY / "scenario.sumocfg"), *plugin.sumo_args,
                   "--no-step-log"])
    try:
        ctrl = plugin.controller("ps2")
        lid = libsumo.addStepListener(ListenerAdapter(ctrl))
        for _ in range(20):
            libsumo.simulationStep()
        types = {v: libsumo.vehicle.getTypeID(v) for v in libsumo.vehicle.getIDList()}
        libsumo.removeStepListener(lid)
    finally:
        libsumo.close()
    assert ctrl.n_rounds >= 19
    assert any(t.startswith("cav.PA") for t in types.values())
    assert (tmp_path / "work" / "platoonctl.vtypes.add.xml").is_file()
