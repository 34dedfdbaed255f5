"""tools/sumo_reward.py and tools/threshold_offset.py: the numbers the issue-26 selection and
report read, on rows whose answers are known by hand."""

from __future__ import annotations

import importlib.util
import json
import math
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

ROOT = Path(__file__).resolve().parents[2]


def _tool(name: str):
    spec = importlib.util.spec_from_file_location(name, ROOT / "tools" / f"{name}.py")
    mod = importlib.util.module_from_spec(spec)
    sys.modules[name] = mod
    spec.loader.exec_module(mod)
    return mod


def _runs(table: str) -> pd.DataFrame:
    """'strategy rep flow sd reward; ...' -> reward_runs rows of one cell."""
    rows = []
    for item in table.split(";"):
        s, rep, flow, sd, m = item.split()
        rows.append({"dynamics": "sumo", "p_cav": 0.4, "strategy": s, "rep": int(rep),
                     "settled_flow_veh_h": float(flow), "speed_sd_int_x": float(sd),
                     "reward_measured": float(m)})
    return pd.DataFrame(rows)


def test_cells_pair_by_replication_and_name_no_share_without_an_oracle_gain():
    t = _tool("sumo_reward")
    runs = _runs("ps2 0 2000 20 0; ps2 1 2100 30 0; ps2 2 2050 25 0;"
                 "drl 0 1980 19 1.0; drl 1 2080 29 2.0; drl 2 2030 24 3.0;"
                 "ps1 0 1900 19 -1.0; ps1 1 2000 28 -2.0; ps1 2 1950 24 -3.0;"
                 "oracle 0 1990 20 -0.5; oracle 1 2090 30 -0.5; oracle 2 2040 25 -0.6")
    (row,) = t.cell_rows(runs, "x")
    assert row["reward_drl"] == pytest.approx(2.0) and row["reward_ps2"] == 0.0
    assert row["drl_minus_ps1"] == pytest.approx(4.0)  # paired: 2, 4, 6
    # flow: DRL is 20 veh/h below PS2 in every replication -> -20 / 2050 of the mean
    assert row["flow_vs_ps2_pct"] == pytest.approx(-20 / 2050 * 100)
    assert row["flow_vs_ps2_verdict"] == "worse"  # constant differences: p = 0
    assert "drl_share_of_oracle" not in row and row["oracle_resolved"]
    assert "no oracle gain" in t.markdown([row])


def test_threshold_offset_moves_every_threshold_by_the_offset(tmp_path):
    t = _tool("threshold_offset")
    src = ROOT / "policies" / "drl_sumo_analytic"
    assert t.main([str(src), str(tmp_path / "p"), "--offset", "-2"]) == 0
    old = json.loads(src.with_suffix(".json").read_text())
    new = json.loads((tmp_path / "p.json").read_text())
    z = lambda p: math.log(p / (1 - p))  # noqa: E731
    assert z(new["join_threshold"]) == pytest.approx(z(old["join_threshold"]) - 2)
    assert np.allclose(new["join_threshold_by_ve"]["logit"],
                       np.asarray(old["join_threshold_by_ve"]["logit"]) - 2)
    assert new["weights_file"] == "p.safetensors" and new["threshold_offset"]["offset_logit"] == -2
    assert (tmp_path / "p.safetensors").read_bytes() == (
        ROOT / "policies" / "drl_sumo_analytic.safetensors").read_bytes()
