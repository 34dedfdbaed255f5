"""Model profiles (core/profile.py): the paper profile is today's model (bit for bit within one
process; against the outputs recorded before profiles existed within tools/golden.py's stated
tolerance, so on any CPU); the built-in sumo profile is what calibrate derives; files are
checked at load."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from platoonctl.core.analytic_metrics import MetricConfig
from platoonctl.core.models import ModelParams, stability_terms
from platoonctl.core.profile import (
    Linearisation,
    OperatingPoint,
    ProfileError,
    freq_response,
    paper_profile,
    profile_from_json,
    resolve_profile,
)
from platoonctl.core.types import N_PATTERNS
from platoonctl.train.env import EnvConfig, TopoVecEnv
from tests.contract._contract import cli, one_error_line
from tests.golden._tool import golden

GOLDEN = Path(__file__).resolve().parents[1] / "core" / "data" / "golden_paper"


def test_paper_metric_config_is_the_analytic_model_exactly():
    for v in (18.0, 20.0, 20.87, 21.5):
        a, b = MetricConfig(v), MetricConfig(v, profile=paper_profile())
        assert np.array_equal(a.terms(), b.terms())
        assert np.array_equal(a.pair_spacing(), b.pair_spacing())
        assert np.array_equal(a.terms(), stability_terms(v, ModelParams()))


def test_paper_profile_env_rewards_bit_identical():
    cfg = EnvConfig(n_episodes=4, n_vehicles=60)
    outs = []
    for prof in (None, paper_profile()):
        env = TopoVecEnv(cfg.with_(profile=prof), seed=3)
        env.reset()
        rng = np.random.default_rng(0)
        r = [env.step(rng.integers(0, 2, env.types.shape))[1] for _ in range(cfg.rounds)]
        outs.append(np.stack(r))
    assert np.array_equal(outs[0], outs[1])


def test_analyze_paper_equals_the_pre_profile_golden(capsys):
    assert cli("analyze", "--json", "--seeds", "3", "--n", "200", "--v-ref", "20.87",
               "--model", "paper") == 0
    got = json.loads(capsys.readouterr().out)["results"]
    want = json.loads((GOLDEN / "analyze_ve20.87_seeds3_n200.json").read_text())
    bad, new = golden.compare_values(golden.flatten(got), golden.flatten(want), "analyze")
    assert not bad and not new, bad + new


@pytest.mark.slow
def test_evaluate_paper_equals_the_pre_profile_golden(tmp_path, capsys):
    out = tmp_path / "ev"
    assert cli("evaluate", "--policy", "drl", "--seeds", "4", "--n", "200", "--v-ref", "20.87",
               "--model", "paper", "--out", str(out)) == 0
    got = pd.read_csv(out / "per_sequence.csv")
    want = pd.read_csv(GOLDEN / "evaluate_drl_ve20.87_seeds4_n200.csv")
    bad = golden.compare_frames(got, want, "per_sequence", "per_sequence.csv")
    assert not bad, "\n".join(bad)
    doc = json.loads((out / "evaluation.json").read_text())
    assert doc["model_profile"]["name"] == "paper"


def test_sumo_profile_differs_where_sumo_does():
    sumo, paper = resolve_profile("sumo"), resolve_profile("paper")
    assert sumo.hash != paper.hash and not sumo.analytic
    lam_s, lam_p = sumo.terms(20.0), paper.terms(20.0)
    # SUMO's ACC is string stable where the paper's linear ACC is not; CACC PA weakly unstable
    assert lam_p[4] < 0 < lam_s[4]
    assert lam_s[0] < 0 < lam_p[0]
    # IDM patterns: the same law
    assert np.allclose(lam_s[[1, 3, 5]], lam_p[[1, 3, 5]], rtol=1e-3)
    # capacity spacing: IDM's own equilibrium in SUMO, v T + s0 + L in the paper
    assert sumo.spacings(20.0)[5] == pytest.approx(45.743, abs=1e-3)
    assert paper.spacings(20.0)[5] == pytest.approx(43.0)
    m = MetricConfig(20.0, profile=sumo)
    assert np.array_equal(m.terms(), lam_s)


def test_profile_json_round_trip_and_tamper_check():
    sumo = resolve_profile("sumo")
    d = sumo.to_json()
    again = profile_from_json(json.loads(json.dumps(d)), "x")
    assert again.hash == sumo.hash
    d["patterns"]["PA"][0]["regimes"][0]["f_s"] *= 1.01
    with pytest.raises(ProfileError, match="hash does not match"):
        profile_from_json(d, "x")


@pytest.mark.parametrize(("content", "match"), [
    ("not json", "not JSON"),
    ("[]", "JSON object"),
    ('{"schema": 1, "name": "x"}', "not a valid model profile"),
    ('{"schema": 7}', "schema 7"),
])
def test_bad_profile_files_one_line_exit_2(tmp_path, capsys, content, match):
    f = tmp_path / "p.json"
    f.write_text(content)
    assert cli("analyze", "--seeds", "1", "--n", "10", "--model", str(f)) == 2
    one_error_line(capsys.readouterr().err, match)


def test_speed_outside_the_profile_grid(capsys):
    assert cli("analyze", "--seeds", "1", "--n", "10", "--model", "sumo", "--v-ref", "30") == 2
    one_error_line(capsys.readouterr().err, "outside the grid")


def test_discrete_response_tends_to_continuous():
    w = np.geomspace(0.01, 2.0, 50)
    c = freq_response(0.23, -0.322, 0.07, 0.0, w, None)
    d = freq_response(0.23, -0.322, 0.07, 0.0, w, 1e-4)
    assert np.allclose(c, d, rtol=1e-3)


def test_linearisation_rejects_what_cannot_be_a_law():
    with pytest.raises(ProfileError, match="f_s must be >= 0"):
        Linearisation("x", -0.1, -1.0, 0.1)
    # f_s = 0: a regime without gap response (issue 28): the leader's speed alone, lambda +inf
    free = Linearisation("free", 0.0, -10.0, 0.0, step_length_s=0.1)
    assert np.isinf(free.lam) and free.max_gain == 1.0 and free.gain(0.1)[0] == 0.0
    # ... never a point's G_h regime
    with pytest.raises(ProfileError, match="gap response"):
        OperatingPoint((free,), 0, 30.0, 30.0)
    with pytest.raises(ProfileError, match="finite"):
        Linearisation("x", 1.0, float("nan"), 0.1)


def test_paper_max_gain_matches_the_models_note():
    p = paper_profile()
    g = [p.point(j, 20.0).max_gain for j in range(N_PATTERNS)]
    assert g == pytest.approx([1.0, 1.0073, 1.0, 1.0040, 1.350, 1.0007], abs=1e-4)


def test_train_records_the_profile_in_the_sidecar(tmp_path):
    out = tmp_path / "tr"
    assert cli("train", "--iterations", "1", "--n", "40", "--episodes-per-iter", "4",
               "--val-episodes", "4", "--model", "sumo", "--no-progress", "--out", out) == 0
    meta = json.loads((out / "policy.json").read_text())
    assert meta["model_profile"]["hash"] == resolve_profile("sumo").hash
    assert json.loads((out / "args.json").read_text())["model"] == "sumo"


def test_train_other_algorithms_refuse_a_profile(tmp_path, capsys):
    assert cli("train", "--algo", "ippo", "--model", "sumo", "--out", tmp_path / "x") == 2
    one_error_line(capsys.readouterr().err, "--model needs --algo ppo")
    assert not (tmp_path / "x").exists()


@pytest.mark.slow
def test_generalization_paper_equals_the_pre_profile_golden(tmp_path):
    out = tmp_path / "gen"
    assert cli("experiment", "generalization", "--trials", "40", "--n", "200", "--chunk", "20",
               "--workers", "1", "--no-progress", "--model", "paper", "--out", out) == 0
    got = pd.read_csv(out / "generalization" / "trials.csv")
    want = pd.read_csv(GOLDEN / "generalization_trials40_n200.csv")
    bad = golden.compare_frames(got, want, "trials", "trials.csv")
    assert not bad, "\n".join(bad)
