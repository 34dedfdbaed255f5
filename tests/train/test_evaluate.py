"""Evaluation: rollouts of a policy's decision rounds, and the evaluate command's outputs."""

from __future__ import annotations

import csv
import json

import numpy as np

from platoonctl.cli import main
from platoonctl.core import Penetration, sample_types
from platoonctl.policy.drl import save_policy
from platoonctl.train.evaluation import EvalSetting, evaluate_sequences, rollout_policy


def test_all_join_policy_is_ps2_and_none_policy_has_no_platoons():
    t = sample_types(np.random.default_rng(0), 5, 60, Penetration())
    s = EvalSetting(v_e=20.87, rounds=3)
    res = evaluate_sequences(t, {"ones": lambda o: np.ones(len(o)),
                                 "zeros": lambda o: np.zeros(len(o))}, s, with_oracle=False)
    for k in ("capacity", "gh", "max_size"):
        np.testing.assert_array_equal(res["ones"][k], res["ps2"][k])
    np.testing.assert_array_equal(res["ones"]["reward"], 0.0)
    assert (res["zeros"]["n_platoons"] == 0).all()
    assert (res["ps1"]["capacity"] <= res["ps2"]["capacity"]).all()


def test_rollout_sees_the_previous_round():
    # a policy that joins only when it is already in a platoon (Z_i > 0): nobody ever joins,
    # because round 0 starts with no platoons
    t = sample_types(np.random.default_rng(1), 3, 50, Penetration())
    topo, a = rollout_policy(lambda o: (o[:, 1] > 0), t, EvalSetting(rounds=4))
    assert a.sum() == 0 and topo.z.max() == 0
    # one that joins iff not in a platoon alternates round by round
    flip = lambda o: (o[:, 1] == 0)  # noqa: E731
    _, a3 = rollout_policy(flip, t, EvalSetting(rounds=3))
    _, a2 = rollout_policy(flip, t, EvalSetting(rounds=2))
    assert a3.sum() > 0 and not np.array_equal(a3, a2)


def test_evaluate_command_writes_tables(tmp_path, capsys):
    # a one-layer "policy" with a large positive bias: always joins (= PS2)
    w = [np.zeros((1, 11), np.float32)]
    b = [np.full(1, 5.0, np.float32)]
    save_policy(tmp_path / "join", w, b, {"training_args": {"rounds": 2}})
    rc = main(["evaluate", "--policy", str(tmp_path / "join.safetensors"), "--seeds", "3",
               "--n", "40", "--v-ref", "20", "21", "--out", str(tmp_path / "ev"), "--record",
               "--sampled"])
    assert rc == 0
    out = capsys.readouterr().out
    assert "v_e = 21.0" in out and "PS2" in out
    rows = list(csv.DictReader((tmp_path / "ev" / "summary.csv").open()))
    drl = [r for r in rows if r["method"] == "drl"]
    assert len(drl) == 2 and all(float(r["reward"]) == 0.0 for r in drl)
    assert {r["method"] for r in rows} >= {"drl", "drl_sampled", "ps1", "ps2"}
    per = list(csv.DictReader((tmp_path / "ev" / "per_sequence.csv").open()))
    assert len(per) == 2 * 3 * len({r["method"] for r in rows})
    side = json.loads((tmp_path / "join.json").read_text())
    assert side["evaluation"]["config"]["rounds"] == 2


def test_evaluate_bad_option_exits_2(tmp_path, capsys):
    save_policy(tmp_path / "p", [np.zeros((1, 11), np.float32)], [np.zeros(1, np.float32)], {})
    assert main(["evaluate", "--policy", str(tmp_path / "p"), "--seeds", "0"]) == 2
    assert main(["evaluate", "--policy", str(tmp_path / "p"), "--p-cav", "0.7"]) == 2
    assert "p_cav" in capsys.readouterr().err


# -- evaluate --lanes N: roads of N independent lanes (road_metrics' sums)
def _lane_setting(lanes: int, profile=None) -> EvalSetting:
    return EvalSetting(v_e=20.0, rounds=2, lanes=lanes, profile=profile)


def _drl_like(o):
    return (o[:, 0] > 0.3).astype(np.int8)  # some joins, some not: not PS2's answer


def test_lanes_are_road_sums_of_the_one_lane_sequences():
    from platoonctl.core.analytic_metrics import reward_terms

    lanes, roads = 3, 4
    t = sample_types(np.random.default_rng(5), roads * lanes, 40, Penetration())
    one = evaluate_sequences(t, {"drl": _drl_like}, _lane_setting(1), with_oracle=False)
    road = evaluate_sequences(t, {"drl": _drl_like}, _lane_setting(lanes), with_oracle=False)
    for m in ("ps2", "ps1", "drl"):
        for k in ("capacity", "gh", "n_platoons"):
            np.testing.assert_allclose(road[m][k], one[m][k].reshape(roads, lanes).sum(axis=1),
                                       rtol=1e-12)
        np.testing.assert_array_equal(road[m]["max_size"],
                                      one[m]["max_size"].reshape(roads, lanes).max(axis=1))
    np.testing.assert_array_equal(road["ps2"]["reward"], 0.0)  # PS2 is its own baseline
    # the road's reward: the reward terms of the summed metrics against PS2's sums, on the
    # paper's scale |G_h(PS2)| of the road
    s1 = _lane_setting(1)
    scale = s1.metric.stability_scale(road["ps2"]["gh"] / lanes) * lanes
    want = reward_terms(road["drl"]["capacity"], road["drl"]["gh"], road["ps2"]["capacity"],
                        road["ps2"]["gh"], s1.reward, scale=scale)
    np.testing.assert_allclose(road["drl"]["reward"], want.reward, rtol=1e-12)


def test_one_lane_is_the_old_evaluation():
    t = sample_types(np.random.default_rng(6), 5, 40, Penetration())
    a = evaluate_sequences(t, {"drl": _drl_like}, EvalSetting(v_e=20.0, rounds=2),
                           with_oracle=False)
    b = evaluate_sequences(t, {"drl": _drl_like}, _lane_setting(1), with_oracle=False)
    for m in a:
        for k in a[m]:
            np.testing.assert_array_equal(a[m][k], b[m][k])


def test_evaluate_lanes_cli(tmp_path, capsys):
    save_policy(tmp_path / "p", [np.zeros((1, 11), np.float32)], [np.zeros(1, np.float32)], {})
    pol = str(tmp_path / "p")
    assert main(["evaluate", "--policy", pol, "--lanes", "0"]) == 2
    assert "lanes" in capsys.readouterr().err
    assert main(["evaluate", "--policy", pol, "--lanes", "2", "--mix-sweep"]) == 2
    assert "mix-sweep" in capsys.readouterr().err
    out = tmp_path / "ev"
    assert main(["evaluate", "--policy", pol, "--lanes", "3", "--seeds", "4", "--n", "30",
                 "--selection-seeds", "2", "--rounds", "2", "--no-oracle", "--out",
                 str(out)]) == 0
    assert "4 held-out roads of 3 independent lanes" in capsys.readouterr().out
    per = list(csv.DictReader((out / "per_sequence.csv").open()))
    assert {int(r["seq"]) for r in per} == {0, 1, 2, 3}  # one row per road and method
    doc = json.loads((out / "evaluation.json").read_text())
    assert doc["config"]["lanes"] == 3
