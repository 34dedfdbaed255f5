"""The disturbance grid end to end on real libsumo (the tiny 10-vehicle scenario, 60 s)."""

import json
from pathlib import Path

import pandas as pd
import pytest

from platoonctl.cli import main
from platoonctl.experiments import bridge

ROOT = Path(__file__).resolve().parents[2]
TINY = ROOT / "sumo_scenarios" / "tiny"
POL_A = ROOT / "policies" / "drl_v1_ve20.87.safetensors"
POL_B = ROOT / "policies" / "drl_v2_ve20.87.safetensors"

pytestmark = [
    pytest.mark.sumo,
    pytest.mark.skipif(not bridge.available("sumo")[0], reason="SUMO co-simulation not merged"),
    pytest.mark.skipif(not (TINY / "scenario.sumocfg").is_file(), reason="no tiny scenario"),
]


def _argv(scen, out, *extra):
    return ["experiment", "disturbance", "--scenarios", str(scen), "--penetrations", "0.1",
            "--out", str(out), "--workers", "1", "--no-progress", *extra]


def _summary(out):
    return json.loads((out / "disturbance" / "summary.json").read_text())


def _runs(out):
    return sorted(p.name for p in (out / "disturbance" / "runs").iterdir())


def test_replicated_grid_on_tiny_scenario(tmp_path, scen):
    out = tmp_path / "out"
    argv = _argv(scen, out, "--policies", "ps2,ps1", "--replications", "3")
    assert main(argv) == 0
    d = out / "disturbance"
    pk = pd.read_csv(d / "peaks_sumo.csv")
    assert set(pk["family"]) == {"peak", "peak_x", "int", "int_x", "string"}
    peak = pk[pk["family"] == "peak"]
    assert set(peak["column"]) >= {"ttci_mean", "speed_sd", "fuel_mL_s_mean", "nox_mg_s_mean"}
    assert (peak["ps2.mean"] > 0).all() and (peak["ps1.n"] == 3).all()
    ev = pd.read_csv(d / "events_sumo.csv")
    assert list(ev["strategy"]) == ["ps2", "ps1"] and (ev["replications"] == 3).all()
    # the safety-flagged runs per cell (docs/metrics.md, Safety flags): none on tiny
    assert (ev["flagged_runs"] == 0).all() and (ev["standstill_runs"] == 0).all()
    runs = _runs(out)
    assert len(runs) == 6 and not [r for r in runs if r.endswith(".partial")]
    # each replication has its own type order (its own scenario), shared by the strategies
    types = {}
    for r in runs:
        spec = json.loads((d / "runs" / r / "scenario" / "scenario.json").read_text())
        types.setdefault(r.split("_r")[1][:2], set()).add(spec["types"])
    assert all(len(v) == 1 for v in types.values()) and len({*map(min, types.values())}) > 1
    # the task's paper-metric numbers are the run's own summary.json numbers
    r0 = next(r for r in runs if "_ps1_r00_" in r)
    run = json.loads((d / "runs" / r0 / "summary.json").read_text())
    row = peak[peak["column"] == "speed_sd"].iloc[0]
    vals = [json.loads((d / "runs" / r / "summary.json").read_text())
            ["peaks_after_disturbance"]["speed_sd"] for r in runs if "_ps1_" in r]
    assert row["ps1.mean"] == pytest.approx(sum(vals) / 3)
    assert run["peaks_after_disturbance"]["speed_sd"] in vals
    for png in ("fig7_speed_heatmaps_sumo.png", "ttci_mean_sumo.png", "nox_sumo.png",
                "recovery_safety_sumo.png", "string_amplification_sumo.png"):
        assert (d / png).stat().st_size > 10_000
    assert "average TTCI" in (d / "tables_sumo.md").read_text()
    assert "| flagged runs |" in (d / "tables_sumo.md").read_text()
    assert _summary(out)["executor"]["computed"] == 6
    assert main([*argv, "--no-plots"]) == 0  # rerun: from the cache, no SUMO
    s = _summary(out)
    assert (s["executor"]["computed"], s["executor"]["cached"]) == (0, 6)


@pytest.mark.skipif(not (POL_A.is_file() and POL_B.is_file()), reason="policies not shipped")
def test_changed_inputs_never_reuse_a_result(tmp_path, scen):
    """The issue's sequence: two policies, two ends, two seeds into one --out."""
    out = tmp_path / "out"
    base = ("--policies", "drl", "--replications", "1", "--drivers", "paper", "--no-plots")
    def drl_speed_sd():
        pk = pd.read_csv(out / "disturbance" / "peaks_sumo.csv")
        return pk[(pk["family"] == "peak") & (pk["column"] == "speed_sd")]["drl.mean"].item()

    assert main(_argv(scen, out, *base, "--policy", str(POL_A))) == 0
    first, sd_a = _runs(out), drl_speed_sd()
    assert main(_argv(scen, out, *base, "--policy", str(POL_B))) == 0
    s = _summary(out)
    assert s["executor"]["computed"] == 1  # a new run, not the first policy's
    # --drivers paper: the config records the noise the runs use (none), not the human defaults
    assert s["config"]["drivers"] == {"mode": "paper", "sigma": None, "speed_dev": 0.0,
                                      "awareness": None}
    (new,) = set(_runs(out)) - set(first)
    run = json.loads((out / "disturbance" / "runs" / new / "summary.json").read_text())
    assert run["policy"] == POL_B.name
    # two different results: the table is the second policy's own run, not the first's
    assert drl_speed_sd() == pytest.approx(run["peaks_after_disturbance"]["speed_sd"])
    assert drl_speed_sd() != sd_a
    ident = json.loads((out / "disturbance" / "runs" / new / "identity.json").read_text())
    assert ident["identity"]["policy_identity"] != json.loads(
        (out / "disturbance" / "runs" / first[0] / "identity.json").read_text()
    )["identity"]["policy_identity"]
    assert s["policy_file"] == str(POL_B)

    ends = []
    for end in ("40", "50"):
        assert main(_argv(scen, out, *base, "--policy", str(POL_B), "--end", end)) == 0
        assert _summary(out)["executor"]["computed"] == 1
        ends.append(max(_summary(out)["headline"]["sumo"]["events"][0]["window_s"], 0))
    assert ends[0] != ends[1]
    n = len(_runs(out))
    assert main(_argv(scen, out, *base, "--policy", str(POL_B), "--seed", "5")) == 0
    assert _summary(out)["executor"]["computed"] == 1 and len(_runs(out)) == n + 1
    # the report puts the paper's claims beside ours, with a verdict per row
    assert main(_argv(scen, out, "--policies", "drl,ps2", "--replications", "1", "--drivers",
                      "paper", "--policy", str(POL_B), "--seed", "5", "--no-plots")) == 0
    assert _summary(out)["executor"]["computed"] == 1  # DRL's run is reused, PS2's is new
    from platoonctl.experiments import report as R

    md = R.section_disturbance(out)
    assert "-23.21" in md and "In words" in md and "n/a (one replication)" in md
    assert R.policy_v_e(POL_B) == 20.87  # report --v-ref defaults to the policy's own v_e


def test_truncated_policy_fails_up_front(tmp_path, scen, capsys):
    bad = tmp_path / "cut.safetensors"
    bad.write_bytes(POL_A.read_bytes()[:100] if POL_A.is_file() else b"\x00" * 100)
    out = tmp_path / "out"
    rc = main(_argv(scen, out, "--policies", "drl,ps2", "--policy", str(bad)))
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and "policy" in err[0] and "Traceback" not in err[0]
    runs = out / "disturbance" / "runs"
    assert not runs.exists() or not list(runs.iterdir())  # no .partial, no run at all
