"""The oracle as a strategy of the SUMO experiment grids (``experiment disturbance`` and
``experiment validate``'s strategy order): its options, its run identity, its prediction and a
real replicated grid on the tiny scenario."""

from __future__ import annotations

import argparse
import json
import shutil
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from platoonctl.cli import main
from platoonctl.commands.experiment import _disturbance_config, register
from platoonctl.core.analytic_metrics import MetricConfig
from platoonctl.core.oracle import solve_oracle
from platoonctl.core.profile import resolve_profile
from platoonctl.experiments import bridge
from platoonctl.experiments.dist_design import STRATEGIES, DisturbanceConfig
from platoonctl.experiments.dist_predict import predicted
from platoonctl.experiments.disturbance import make_tasks
from platoonctl.experiments.orders import OrdersConfig

ROOT = Path(__file__).resolve().parents[2]
TINY = ROOT / "sumo_scenarios" / "tiny"

pytestmark = pytest.mark.skipif(not bridge.available("sumo")[0], reason="no SUMO")


def _config(*argv: str) -> DisturbanceConfig:
    parser = argparse.ArgumentParser()
    register(parser.add_subparsers())
    return _disturbance_config(parser.parse_args(["experiment", "disturbance", *argv]))[0]


def test_the_grids_accept_the_oracle() -> None:
    assert "oracle" in STRATEGIES
    cfg = _config("--policies", "ps2,oracle", "--model", "sumo")
    assert cfg.policies == ("ps2", "oracle") and cfg.model == "sumo"
    assert _config("--policies", "oracle,ps1").model is None
    with pytest.raises(ValueError, match="only the oracle strategy"):
        _config("--policies", "ps2,ps1", "--model", "sumo")
    assert OrdersConfig(strategies=("ps2", "oracle")).strategies == ("ps2", "oracle")


def test_an_oracle_run_is_identified_by_its_strategy_and_profile(tmp_path: Path) -> None:
    cfg = DisturbanceConfig(dynamics=("sumo", "paper"), penetrations=(0.1,),
                            policies=("ps2", "oracle"), replications=1,
                            scenarios_dir=str(ROOT / "sumo_scenarios"))
    items = make_tasks(cfg, tmp_path)
    by = {(d, s): t.config for d, _p, s, _r, t in items}
    for dyn, prof in (("sumo", resolve_profile("sumo")), ("paper", resolve_profile("paper"))):
        o, p = by[(dyn, "oracle")], by[(dyn, "ps2")]
        assert o["identity"]["policy"] == "oracle" and o["policy_arg"] == "oracle"
        assert o["identity"]["policy_identity"] == f"model_profile:{prof.name}:{prof.hash}"
        assert o["model"] == dyn and "model" not in p  # the run's --model; ps2 reads none
        assert p["identity"]["policy_identity"] is None
        assert o["run_dir"] != p["run_dir"] and "_oracle_" in Path(o["run_dir"]).name
    # the profile's content is part of the identity: another profile, another run
    other = make_tasks(DisturbanceConfig(
        dynamics=("sumo",), penetrations=(0.1,), policies=("oracle",), replications=1,
        scenarios_dir=str(ROOT / "sumo_scenarios"), model="paper"), tmp_path)
    assert other[0][-1].config["run_dir"] != by[("sumo", "oracle")]["run_dir"]


def test_the_oracle_prediction_is_solve_oracles_optimum() -> None:
    rng = np.random.default_rng(3)
    prof = resolve_profile("sumo")
    for _ in range(5):
        types = rng.integers(0, 4, 30).astype(np.int8)
        for profile in (prof, None):
            gh, cap = predicted(types, "oracle", None, 20.0, profile)
            want = solve_oracle(types, None, MetricConfig(20.0, profile=profile))
            assert gh == pytest.approx(float(want.gh)) and cap == pytest.approx(
                float(want.capacity))


@pytest.mark.sumo
@pytest.mark.skipif(not (TINY / "scenario.sumocfg").is_file(), reason="no tiny scenario")
def test_a_replicated_grid_with_the_oracle(tmp_path: Path) -> None:
    scen = tmp_path / "scen"
    shutil.copytree(TINY, scen / "paper_p10")  # the grid looks for paper_pXX/
    out = tmp_path / "out"
    argv = ["experiment", "disturbance", "--scenarios", str(scen), "--penetrations", "0.1",
            "--out", str(out), "--workers", "1", "--no-progress", "--policies", "ps2,oracle",
            "--replications", "2", "--drivers", "paper", "--no-plots"]
    assert main(argv) == 0
    d = out / "disturbance"
    pk = pd.read_csv(d / "peaks_sumo.csv")
    assert (pk["oracle.n"] == 2).all() and "oracle_vs_ps2.pct" in pk.columns
    ev = pd.read_csv(d / "events_sumo.csv")
    assert list(ev["strategy"]) == ["ps2", "oracle"] and (ev["collisions"] == 0).all()
    assert "oracle vs PS2" in (d / "tables_sumo.md").read_text()
    pred = pd.read_csv(d / "predicted_sumo.csv")
    assert set(pred["strategy"]) == {"ps2", "oracle"}
    runs = sorted((d / "runs").glob("*_oracle_*"))
    assert len(runs) == 2
    s = json.loads((runs[0] / "summary.json").read_text())
    assert s["policy"] == "oracle" and s["oracle"]["model_profile"]["name"] == "sumo"
    summ = json.loads((d / "summary.json").read_text())
    assert summ["oracle_profile_by_dynamics"]["sumo"]["hash"] == resolve_profile("sumo").hash
    assert main(argv) == 0  # rerun: every task from the cache
    summ = json.loads((d / "summary.json").read_text())
    assert (summ["executor"]["computed"], summ["executor"]["cached"]) == (0, 4)


@pytest.mark.sumo
@pytest.mark.slow
def test_validate_orders_the_oracle_with_the_other_strategies(tmp_path: Path) -> None:
    """(c) and (d) of ``experiment validate`` with the oracle: one replication, 90 s runs."""
    import csv

    out = tmp_path / "val"
    assert main(["experiment", "validate", "--dynamics", "sumo", "--patterns", "CA",
                 "--followers", "4", "--strategies", "ps2,oracle", "--penetrations", "0.4",
                 "--replications", "1", "--drivers", "paper", "--warmup", "60", "--end", "90",
                 "--workers", "1", "--no-progress", "--out", str(out)]) == 0
    runs = list(csv.DictReader((out / "orders_runs.csv").open()))
    assert sorted(r["strategy"] for r in runs) == ["oracle", "ps2"]
    assert all(r["collisions"] == "0" for r in runs)
    orders = list(csv.DictReader((out / "orders.csv").open()))
    assert len(orders) == 1 and "gh_oracle" in orders[0] and "sd_oracle" in orders[0]
    assert "oracle" in (out / "validate.md").read_text()
