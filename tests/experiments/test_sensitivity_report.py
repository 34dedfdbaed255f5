import json

import numpy as np
import pandas as pd

from platoonctl.cli import main
from platoonctl.experiments import disturbance as D


def test_sensitivity_quick(tmp_path):
    argv = ["experiment", "sensitivity", "--v-values", "19,20,21", "--l-values", "2,none",
            "--sequences", "3", "--n", "200", "--policies", "ps2,ps1", "--out", str(tmp_path),
            "--workers", "1", "--no-progress"]
    assert main(argv) == 0
    df = pd.read_csv(tmp_path / "sensitivity" / "points.csv")
    assert len(df) == 5 and set(df["axis"]) == {"v_e", "l_max"}
    v = df[df["axis"] == "v_e"].sort_values("v_e")
    # SPEC §6: G_h increases with v_e near 20 m/s (the IDM terms change fast)
    assert np.all(np.diff(v["ps2.gh.mean"].to_numpy()) > 0)
    lm = df[df["axis"] == "l_max"]
    two = lm[lm["l_max"] == 2].iloc[0]
    free = lm[lm["l_max"].isna()].iloc[0]
    assert two["ps2.max_size.mean"] <= 2 < free["ps2.max_size.mean"]
    assert (tmp_path / "sensitivity" / "fig_sensitivity.png").stat().st_size > 20_000


def test_report_on_quick_outputs(tmp_path):
    out = tmp_path / "o"
    assert main(["experiment", "generalization", "--trials", "40", "--chunk", "20", "--n", "200",
                 "--policies", "ps2,ps1", "--out", str(out), "--workers", "1",
                 "--no-progress"]) == 0
    assert main(["experiment", "report", "--out", str(out)]) == 0
    md = (out / "report.md").read_text()
    assert "51.08" in md  # the paper's G_h claim is quoted beside ours
    assert "generalization/fig6_generalization.png" in md
    assert "## 3. Disturbance" in md and "not run" in md
    te = json.loads((out / "training_eval" / "summary.json").read_text())
    assert "ps2" in te["metrics"] and te["metrics"]["ps2"]["reward"] == 0.0
    # the quoted G_h gain of PS1 vs PS2 in the summary is what the trial table gives
    df = pd.read_csv(out / "generalization" / "trials.csv")
    s = json.loads((out / "generalization" / "summary.json").read_text())
    sel = df[df["p_cav"] > 0.1]
    want = ((sel["ps1.gh"] - sel["ps2.gh"]) / sel["ps2.gh"].abs() * 100).mean()
    assert np.isclose(s["headline"]["gh_gain_ps1_vs_ps2_pct"], want)


def test_all_quick_runs_end_to_end(tmp_path):
    out = tmp_path / "all"
    assert main(["experiment", "all", "--quick", "--out", str(out), "--workers", "1",
                 "--skip", "disturbance", "--no-progress"]) == 0
    md = (out / "report.md").read_text()
    for sec in ("## 1. Training", "## 2. Generalization", "## 4. Sensitivity"):
        assert sec in md
    for png in ("generalization/fig6_generalization.png", "sensitivity/fig_sensitivity.png"):
        assert (out / png).is_file() and png in md


def test_recovery_time_and_peaks_on_a_known_series():
    t = np.arange(0, 100, 0.5)
    dev = np.where((t >= 50) & (t < 80), 1.0, 0.01)
    assert D.recovery_time(t, dev, 40.0, 0.1) == 40.0  # back in the band at t = 80
    assert D.recovery_time(t, np.ones_like(t), 40.0, 0.1) is None  # never recovers
    assert D.recovery_time(t, np.zeros_like(t), 40.0, 0.1) == 0.0
    ts = {"t": t, "ttci_mean": np.where(t == 10, 9.0, np.where(t == 60, 2.0, 0.0))}
    assert D.peaks(ts, 40.0)["ttci_mean"] == 2.0  # the pre-disturbance spike is ignored
    assert D.pct(90.0, 100.0) == -10.0
    tr, v = D.resample(t, t * 2, 2.0)
    assert np.allclose(np.diff(tr), 2.0) and np.allclose(v, tr * 2)
