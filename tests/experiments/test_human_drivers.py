"""Imperfect human drivers make the SUMO seed matter; the paper's drivers do not (real libsumo)."""

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from platoonctl.experiments import bridge
from platoonctl.sumo.scenario import ScenarioSpec, write_scenario

TINY = Path(__file__).resolve().parents[2] / "sumo_scenarios" / "tiny" / "scenario.json"

pytestmark = [
    pytest.mark.sumo,
    pytest.mark.skipif(not bridge.available("sumo")[0], reason="SUMO co-simulation not merged"),
]


def _speeds(tmp_path, name, seed, **drivers):
    from platoonctl.sumo.runner import RunConfig, run

    spec = ScenarioSpec(**json.loads(TINY.read_text())["spec"])
    cfg = write_scenario(tmp_path / f"scen_{name}", spec, **drivers)
    out = tmp_path / f"run_{name}_{seed}"
    run(RunConfig(scenario=cfg, policy="ps2", seed=seed, out=out, end_s=40.0, fcd_period_s=0.0),
        progress=False)
    return pd.read_parquet(out / "speeds.parquet").drop(columns="t").to_numpy()


def test_human_imperfection_depends_on_the_sumo_seed(tmp_path):
    human = {"human_sigma": 0.5, "human_speed_dev": 0.1, "human_awareness": 0.9}
    a, b = (_speeds(tmp_path, "human", s, **human) for s in (1, 2))
    assert np.abs(a - b).max() > 0.05
    p1, p2 = (_speeds(tmp_path, "paper", s) for s in (1, 2))
    assert np.array_equal(p1, p2)  # deterministic drivers: the seed changes nothing
    xml = (tmp_path / "scen_human" / "routes.rou.xml").read_text()
    assert 'key="has.driverstate.device" value="true"' in xml and 'speedDev="0.1"' in xml
    assert "driverstate" not in (tmp_path / "scen_paper" / "routes.rou.xml").read_text()
