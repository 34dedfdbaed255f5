"""Faults in real SUMO runs (tiny scenario) and the command lines' bad-value handling."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

from platoonctl.cli import main
from platoonctl.core.faults import FaultConfig

ROOT = Path(__file__).resolve().parents[2]
TINY = ROOT / "sumo_scenarios" / "tiny"


def cli(*argv: str) -> int:
    try:
        return main(list(argv))
    except SystemExit as exc:
        return int(exc.code or 0)


@pytest.mark.parametrize(("args", "word"), [
    (["--v2v-loss", "1.5"], "v2v_loss"),
    (["--v2v-loss", "abc"], "--v2v-loss"),
    (["--v2v-burst", "0.1"], "--v2v-burst"),
    (["--v2v-burst", "0.1,0"], "p_bad_to_good"),
    (["--v2v-latency", "-2"], "v2v_latency"),
    (["--sensor-dropout", "-0.5"], "sensor_dropout"),
    (["--obs-noise", "-1"], "obs_noise_m"),
])
def test_run_bad_fault_values_exit_2(args, word, capsys, tmp_path):
    assert cli("run", str(TINY), "--out", str(tmp_path / "r"), *args) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and word in err[0] and "Traceback" not in err[0]


@pytest.mark.parametrize("args", [["--losses", "0,1.2"], ["--burst-length", "0.5"],
                                  ["--policies", "ps3"]])
def test_experiment_bad_values_exit_2(args, capsys, tmp_path):
    assert cli("experiment", "faults", "--out", str(tmp_path), "--no-sumo", *args) == 2
    assert len(capsys.readouterr().err.strip().splitlines()) == 1


def _run(tmp: Path, name: str, faults, end: float = 30.0, dynamics: str = "sumo"):
    from platoonctl.sumo.runner import RunConfig, run

    cfg = RunConfig(scenario=TINY, policy="ps2", out=tmp / name, end_s=end, fcd_period_s=0,
                    faults=faults, dynamics=dynamics, write_wide=False)
    res = run(cfg, progress=False)
    return res.summary, (tmp / name / "timeseries.csv").read_bytes()


def _strip(summary: dict) -> dict:
    return {k: v for k, v in summary.items() if k != "faults"}


@pytest.mark.sumo
@pytest.mark.parametrize("dynamics", ["sumo", "paper"])
def test_loss_zero_equals_fault_free_bit_for_bit(tmp_path, dynamics):
    s0, ts0 = _run(tmp_path, "none", None, dynamics=dynamics)  # no fault machinery at all
    s1, ts1 = _run(tmp_path, "zero", FaultConfig(v2v_loss=0.0), dynamics=dynamics)
    assert ts0 == ts1
    assert _strip(s0) == _strip(s1)
    assert s0["faults"] is None and s1["faults"]["enabled"] is False
    assert s1["faults"]["blocked_joins"] == 0 and s1["platoons"]["max_size"] >= 2


@pytest.mark.sumo
def test_loss_one_no_platoon_in_sumo(tmp_path):
    s, _ = _run(tmp_path, "one", FaultConfig(v2v_loss=1.0), end=10.0)
    assert s["platoons"]["max_size"] == 0
    f = s["faults"]
    assert f["blocked_joins"] > 0 and f["links_lost"] >= f["blocked_joins"]
    assert f["dissolutions"] == 0  # no platoon ever existed to dissolve
    assert f["fault_fallback_vehicle_s"] > 0


@pytest.mark.sumo
def test_seeded_sumo_faults_reproducible_and_counted(tmp_path):
    fc = FaultConfig(v2v_loss=0.3, sensor_dropout=0.2, seed=4)
    a, ta = _run(tmp_path, "a", fc, end=15.0)
    b, tb = _run(tmp_path, "b", fc, end=15.0)
    c, _ = _run(tmp_path, "c", FaultConfig(v2v_loss=0.3, sensor_dropout=0.2, seed=5), end=15.0)
    assert a == b and ta == tb
    assert a["faults"] != c["faults"]
    f = a["faults"]
    assert f["dissolutions"] > 0 and f["relays_lost"] > 0
    assert 0 < f["dissolutions"] <= f["blocked_joins"]
    # the run's config records the faults
    cfg = json.loads((tmp_path / "a" / "config.json").read_text())
    assert cfg["run"]["faults"]["v2v_loss"] == 0.3


@pytest.mark.sumo
def test_cli_fault_options_reach_the_summary(tmp_path, capsys):
    out = tmp_path / "cli"
    rc = cli("run", str(TINY), "--out", str(out), "--end", "5", "--fcd-period", "0",
             "--no-progress", "--v2v-loss", "0.5", "--v2v-burst", "0.2,0.5",
             "--v2v-latency", "1", "--obs-noise", "0.5", "--fault-seed", "3")
    assert rc == 0
    s = json.loads((out / "summary.json").read_text())
    fc = s["faults"]["config"]
    assert (fc["v2v_loss"], fc["p_good_to_bad"], fc["p_bad_to_good"], fc["loss_bad"],
            fc["v2v_latency"], fc["obs_noise_m"], fc["seed"]) == (0.5, 0.2, 0.5, 1.0, 1, 0.5, 3)
    assert "fault dissolutions" in capsys.readouterr().out
    shutil.rmtree(out)


@pytest.mark.sumo
def test_paper_dynamics_feel_noise_and_latency(tmp_path):
    fc = FaultConfig(obs_noise_m=0.5, obs_noise_mps=0.2, v2v_latency=3, seed=1)
    _s0, ts0 = _run(tmp_path, "p0", None, end=30.0, dynamics="paper")
    _s1, ts1 = _run(tmp_path, "p1", fc, end=30.0, dynamics="paper")
    _s2, ts2 = _run(tmp_path, "p2", fc, end=30.0, dynamics="paper")
    assert ts1 != ts0  # the ACC/CACC laws saw the perturbed inputs
    assert ts1 == ts2  # seeded


def test_experiment_faults_analytic(tmp_path, capsys):
    import pandas as pd

    from platoonctl.core import TopologyConfig, build_topology
    from platoonctl.core.analytic_metrics import MetricConfig, sequence_metrics
    from platoonctl.experiments.faults import FaultsExperimentConfig, _types

    rc = cli("experiment", "faults", "--out", str(tmp_path), "--no-sumo", "--workers", "1",
             "--no-progress", "--losses", "0,0.3,0.99", "--policies", "ps2,ps1",
             "--sequences", "6", "--n", "200", "--rounds", "2")
    assert rc == 0
    df = pd.read_csv(tmp_path / "faults" / "analytic.csv")
    assert (tmp_path / "faults" / "faults.png").stat().st_size > 10_000
    assert len(df) == 6
    # loss 0 is the fault-free strategy on the same sequences
    c = {"seed": 0, "p_cav": 0.3, "sequences": 6, "n_veh": 200}
    t = _types(c)
    for s in ("ps1", "ps2"):
        ref = sequence_metrics(build_topology(t, None, TopologyConfig(scheme=s)), MetricConfig())
        row = df[(df.strategy == s) & (df.loss == 0)].iloc[0]
        assert row["capacity"] == pytest.approx(ref.capacity.mean(), rel=1e-12)
        d = df[df.strategy == s].sort_values("loss")
        assert d["c_in_platoon"].is_monotonic_decreasing
        assert d["c_in_platoon"].iloc[-1] < 0.05
    assert FaultsExperimentConfig(burst_length=4, policies=("ps2",)).fault(0.2).mean_loss == pytest.approx(0.2)


@pytest.mark.sumo
def test_experiment_faults_sumo_half(tmp_path):
    import pandas as pd

    argv = ["experiment", "faults", "--out", str(tmp_path), "--no-analytic", "--workers", "1",
            "--no-progress", "--losses", "0,0.99", "--policies", "ps2",
            "--scenario", str(TINY), "--end", "8", "--disturbance-start", "4"]
    assert cli(*argv) == 0
    df = pd.read_csv(tmp_path / "faults" / "sumo.csv").sort_values("loss")
    assert list(df["loss"]) == [0.0, 0.99]
    assert df["max_platoon"].iloc[0] >= 2 and df["dissolutions"].iloc[0] == 0
    assert df["blocked_joins"].iloc[1] > 0 and df["fault_fallback_vehicle_s"].iloc[1] > 0
    # a rerun is served from the cache and gives the same table
    assert cli(*argv) == 0
    pd.testing.assert_frame_equal(df.reset_index(drop=True), pd.read_csv(
        tmp_path / "faults" / "sumo.csv").sort_values("loss").reset_index(drop=True))
