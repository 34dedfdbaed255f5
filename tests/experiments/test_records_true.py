"""Records stay true (issue 27 part 5): driver noise recorded only as used, identical
comparisons named without claiming the same runs, and a Kendall tau over a constant column
reported as undefined with its reason (pure functions; the SUMO-backed ends are in
test_disturbance_sumo.py and tests/model/test_calibrate_validate.py)."""

from __future__ import annotations

import math

import pytest

from platoonctl.experiments import dist_tables, orders
from platoonctl.experiments.common import jsonable
from platoonctl.experiments.dist_design import DisturbanceConfig, DriverConfig, design_text


@pytest.mark.parametrize(("given", "recorded"), [
    (DriverConfig("paper"), {"mode": "paper", "sigma": None, "speed_dev": 0.0,
                             "awareness": None}),
    (DriverConfig("paper", 0.3, 0.2, 0.5), {"mode": "paper", "sigma": None, "speed_dev": 0.0,
                                            "awareness": None}),
    (DriverConfig("own", 0.3, 0.2, 0.5), {"mode": "own", "sigma": None, "speed_dev": None,
                                          "awareness": None}),
    (DriverConfig("human"), {"mode": "human", "sigma": 0.5, "speed_dev": 0.1,
                             "awareness": 0.9}),
    (DriverConfig("human", 0.3, 0.2, 0.5), {"mode": "human", "sigma": 0.3, "speed_dev": 0.2,
                                            "awareness": 0.5}),
])
def test_the_config_records_the_driver_noise_the_runs_use(given, recorded):
    assert jsonable(DisturbanceConfig(policies=("ps2", "ps1"), drivers=given))["drivers"] == recorded
    assert given.scenario_kwargs() == ({} if given.mode != "human" else {
        "human_sigma": recorded["sigma"], "human_speed_dev": recorded["speed_dev"],
        "human_awareness": recorded["awareness"]})
    text = design_text(DisturbanceConfig(policies=("ps2", "ps1"), drivers=given))
    assert ("sigma 0," not in text) and (("no driver-state device" in text)
                                         == (given.mode == "paper"))


@pytest.mark.parametrize(("x", "y", "value", "reason"), [
    ([1.0, 2.0, 3.0], [1.0, 2.0, 3.0], 1.0, None),
    ([1.0, 2.0, 3.0], [3.0, 2.0, 1.0], -1.0, None),
    ([1.0, 2.0], [-1.0, -1.0], None, "every strategy has the same Y (-1)"),
    ([0.5, 0.5, 0.5], [1.0, 2.0, 3.0], None, "every strategy has the same X (0.5)"),
    ([1.0, 2.0], [math.nan, 1.0], None, "Y is not measured for every strategy (NaN)"),
])
def test_tau_over_a_constant_column_is_undefined_with_its_reason(x, y, value, reason):
    tau = orders.kendall_tau(x, y)
    why = orders.tau_undefined(x, y, "X", "Y")
    if reason is None:
        assert why is None and tau == value
        assert orders.tau_text(tau, why) == f"{value:+.2f}"
    else:
        assert reason in why
        text = orders.tau_text(tau, why)
        assert text.startswith("undefined") and "nan" not in text.lower().replace("(nan)", "")


@pytest.mark.parametrize(("same", "compared", "words"), [
    ({"ps1": [], "ps2": []}, {"ps1": 3, "ps2": 3}, ""),
    ({"ps1": [], "ps2": ["string amp_max"]}, {"ps1": 3, "ps2": 3},
     ", 1 identical in every replication: string amp_max vs PS2 (equal values; the runs "
     "differ in other quantities)"),
    ({"ps1": [], "ps2": ["a", "b"]}, {"ps1": 2, "ps2": 2},
     ", 2 identical in every replication: every quantity vs PS2 (the same runs)"),
])
def test_identical_comparisons_are_named_and_same_runs_only_when_all_are(same, compared,
                                                                        words):
    assert dist_tables._identical_words(same, compared) == words
    assert "(the same runs)" not in dist_tables._identical_words(
        {"ps1": ["string amp_max"], "ps2": []}, {"ps1": 2, "ps2": 2})


def test_amp_max_is_labelled_as_the_largest_ratio_to_the_first_follower():
    label = dict(dist_tables.STRING_ROWS)["amp_max"]
    assert "largest follower / first follower" in label
