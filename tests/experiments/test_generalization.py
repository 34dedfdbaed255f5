import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from platoonctl.cli import main
from platoonctl.core import Penetration, TopologyConfig
from platoonctl.experiments import generalization as G


def test_trials_do_not_depend_on_chunking():
    p1, t1 = G.sample_trials(3, 0, 10, 50, 0.5)
    p2, t2 = G.sample_trials(3, 4, 6, 50, 0.5)
    assert np.array_equal(t1[4:], t2) and np.array_equal(p1[4:], p2)
    assert (p1 >= 0).all() and (p1 <= 0.5).all()


def test_sampled_shares_follow_the_paper_family():
    # P_CAV = P_CHV = p, P_AV = P_HV = 0.5 - p: check the type shares of many vehicles
    p, t = G.sample_trials(0, 0, 4, 20_000, 0.5)
    for pc, row in zip(p, t, strict=True):
        share = np.bincount(row, minlength=4) / row.size
        np.testing.assert_allclose(share, Penetration.paper(pc).as_array(), atol=0.015)


def test_baseline_reward_is_zero_and_ps1_never_beats_ps2_capacity():
    _, t = G.sample_trials(0, 0, 20, 300, 0.5)
    r = G.evaluate_policies(t, ["ps2", "ps1"], TopologyConfig(), 20.0, G.RewardConfig())
    assert np.allclose(r["ps2"]["reward"], 0.0)
    assert (r["ps1"]["capacity"] <= r["ps2"]["capacity"] + 1e-9).all()


def test_cli_writes_tables_and_figure_and_resumes(tmp_path, capsys):
    argv = ["experiment", "generalization", "--trials", "60", "--chunk", "20", "--n", "200",
            "--policies", "ps2,ps1", "--out", str(tmp_path), "--workers", "1", "--no-progress"]
    assert main(argv) == 0
    g = tmp_path / "generalization"
    df = pd.read_csv(g / "trials.csv")
    assert len(df) == 60 and df["trial"].tolist() == list(range(60))
    assert {"p_cav", "ps1.gh", "ps2.capacity", "ps1.n_platoons"} <= set(df.columns)
    b = pd.read_csv(g / "binned.csv")
    assert b["n"].sum() == 60 and "ps1.gh.sd" in b
    png = (g / "fig6_generalization.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 20_000
    s = json.loads((g / "summary.json").read_text())
    assert s["executor"]["computed"] == 6 and s["config"]["trials"] == 60
    # the same command again: everything from the cache, identical table
    assert main(argv) == 0
    s2 = json.loads((g / "summary.json").read_text())
    assert (s2["executor"]["computed"], s2["executor"]["cached"]) == (0, 6)
    pd.testing.assert_frame_equal(df, pd.read_csv(g / "trials.csv"))


@pytest.mark.parametrize(
    "args, msg",
    [
        (["--trials", "0"], "trials"),
        (["--policies", "ps3"], "policies"),
        (["--v-ref", "-1"], "v_ref"),
        (["--policy", "/nonexistent.safetensors"], "policy"),
        (["--l-max", "1"], "l_max"),
    ],
)
def test_bad_input_is_one_line_exit_2(tmp_path, capsys, args, msg):
    rc = main(["experiment", "generalization", "--out", str(tmp_path), "--no-progress", *args])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) >= 1 and msg in err[-1] and "Traceback" not in "".join(err)


@pytest.mark.parametrize(
    "args, msg",
    [
        (["--penetrations", "0.7"], "penetrations"),
        (["--penetrations", "a,b"], "penetrations"),
        (["--policies", "drl,foo"], "policies"),
        (["--dynamics", "fast"], "dynamics"),
        (["--end", "-5"], "end"),
    ],
)
def test_disturbance_bad_input_is_one_line_exit_2(tmp_path, capsys, args, msg):
    rc = main(["experiment", "disturbance", "--out", str(tmp_path), "--no-progress", *args])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and msg in err[-1] and "Traceback" not in "".join(err)


def test_truncated_policy_fails_before_any_worker(tmp_path, capsys):
    root = Path(__file__).resolve().parents[2] / "policies"
    bad = tmp_path / "cut.safetensors"
    bad.write_bytes((root / "drl_v1.safetensors").read_bytes()[:100])
    (tmp_path / "cut.json").write_text((root / "drl_v1.json").read_text())  # a valid sidecar
    rc = main(["experiment", "generalization", "--trials", "4", "--chunk", "4", "--n", "20",
               "--policy", str(bad), "--out", str(tmp_path / "o"), "--workers", "2",
               "--no-progress"])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and "policy" in err[0] and "Traceback" not in err[0]
    assert not (tmp_path / "o" / "cache").exists()  # failed before any task ran
