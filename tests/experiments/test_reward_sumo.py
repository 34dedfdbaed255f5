"""The reward measured in SUMO on the disturbance grid, end to end on real libsumo (the tiny
10-vehicle scenario, 60 s): the files' numbers are the hand computation from the runs."""

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from platoonctl.cli import main
from platoonctl.core.analytic_metrics import MetricConfig
from platoonctl.core.speeds import V_E_DEFAULT_MS
from platoonctl.core.types import parse_types
from platoonctl.experiments import bridge
from platoonctl.experiments.common import model_profile

ROOT = Path(__file__).resolve().parents[2]
TINY = ROOT / "sumo_scenarios" / "tiny"

pytestmark = [
    pytest.mark.sumo,
    pytest.mark.skipif(not bridge.available("sumo")[0], reason="SUMO co-simulation not merged"),
    pytest.mark.skipif(not (TINY / "scenario.sumocfg").is_file(), reason="no tiny scenario"),
]


def _argv(scen, out, *extra):
    return ["experiment", "disturbance", "--scenarios", str(scen), "--penetrations", "0.1",
            "--out", str(out), "--workers", "1", "--no-progress", "--no-plots", *extra]


def test_measured_reward_from_the_runs(tmp_path, scen, capsys):
    from platoonctl.experiments import report as REP
    from platoonctl.experiments.dist_metrics import settled_flow
    from platoonctl.experiments.dist_reward import predicted_terms

    out = tmp_path / "out"
    assert main(_argv(scen, out, "--policies", "ps2,ps1,none", "--replications", "2")) == 0
    printed = capsys.readouterr().out
    d = out / "disturbance"
    runs = pd.read_csv(d / "reward_runs_sumo.csv")
    cells = pd.read_csv(d / "reward_sumo.csv")
    assert len(runs) == 6 and set(cells["strategy"]) == {"ps2", "ps1", "none"}
    # per run: the flow is the run directory's settled flow, the SD the task's int_x speed SD
    prof = model_profile("sumo")
    mcfg = MetricConfig(V_E_DEFAULT_MS, profile=prof)  # the runs' v_recovery
    for rd in sorted((d / "runs").iterdir()):
        ident = json.loads((rd / "identity.json").read_text())["identity"]
        s, rep = ident["policy"], int(rd.name.split("_r")[1][:2])
        row = runs[(runs["strategy"] == s) & (runs["rep"] == rep)].iloc[0]
        t0 = ident["disturbance_start_s"]
        assert row["settled_flow_veh_h"] == pytest.approx(settled_flow(rd, t0), rel=1e-12)
        assert np.isfinite(row["speed_sd_int_x"]) and row["speed_sd_int_x"] > 0
        # the prediction: reward_terms on this replication's own type order
        types = parse_types(json.loads((rd / "scenario" / "scenario.json").read_text())["types"])
        want = predicted_terms(types, s, None, mcfg)
        assert row["reward_predicted"] == pytest.approx(want["reward_predicted"], rel=1e-12)
    # per replication: the hand computation from the flows and SDs
    base = runs[runs["strategy"] == "ps2"].set_index("rep")
    for _, r in runs.iterrows():
        b = base.loc[r["rep"]]
        df = 100 * (r["settled_flow_veh_h"] / b["settled_flow_veh_h"] - 1)
        ds = 100 * (r["speed_sd_int_x"] / b["speed_sd_int_x"] - 1)
        assert r["reward_measured"] == pytest.approx(0.5 * df - 0.5 * ds, rel=1e-9, abs=1e-12)
    assert (runs[runs["strategy"] == "ps2"]["reward_measured"] == 0.0).all()
    # per cell: mean and paired CI of the per-replication rewards
    for s in ("ps1", "none"):
        m = runs[runs["strategy"] == s].sort_values("rep")["reward_measured"].to_numpy()
        c = cells[cells["strategy"] == s].iloc[0]
        half = 12.706204736174707 * m.std(ddof=1) / np.sqrt(2)  # t_{1, 0.975}
        assert c["reward_measured.mean"] == pytest.approx(m.mean())
        assert c["reward_measured.ci"] == pytest.approx(half)
        assert c["verdict"] in ("agrees", "sign", "magnitude", "unresolved")
        assert f"P_CAV 0.1 {s}: measured" in printed
    ps2 = cells[cells["strategy"] == "ps2"].iloc[0]
    assert (ps2["reward_measured.mean"], ps2["reward_predicted"], ps2["verdict"]) == (
        0.0, 0.0, "baseline")
    # JSON, markdown and the report carry the same rows
    head = json.loads((d / "summary.json").read_text())["headline"]["sumo"]
    assert [r["strategy"] for r in head["reward"]] == ["ps2", "ps1", "none"]
    assert head["reward"][1]["reward_measured.mean"] == pytest.approx(
        cells[cells["strategy"] == "ps1"].iloc[0]["reward_measured.mean"])
    assert "The reward measured in SUMO" in (d / "tables_sumo.md").read_text()
    assert "The reward measured in SUMO" in REP.section_disturbance(out)


def test_without_ps2_the_measured_reward_is_skipped_and_said(tmp_path, scen, capsys):
    out = tmp_path / "out"
    assert main(_argv(scen, out, "--policies", "ps1", "--replications", "1")) == 0
    out_text = capsys.readouterr().out  # a note: on stdout (docs/errors.md)
    assert "PS2 is not in the grid" in out_text
    d = out / "disturbance"
    s = json.loads((d / "summary.json").read_text())
    assert "PS2 is not in the grid" in s["headline"]["sumo"]["reward_note"]
    assert any("PS2 is not in the grid" in n for n in s["notes"])
    assert not (d / "reward_sumo.csv").exists()
    assert "PS2 is not in the grid" in (d / "tables_sumo.md").read_text()
