"""The v_e sensitivity helpers on a small batch."""

from __future__ import annotations

import numpy as np
import pytest

from platoonctl.core import Penetration, sample_types
from platoonctl.experiments.sensitivity import find_ve_for_ps2_gh, max_gh_gain, ps2_gh, ve_point


@pytest.fixture(scope="module")
def types():
    return sample_types(np.random.default_rng(11), 6, 300, Penetration())


def test_root_reproduces_target(types):
    roots = find_ve_for_ps2_gh(types, target=-2.15)
    assert len(roots) >= 1
    for r in roots:
        assert 15 <= r <= 25
        assert ps2_gh(types, r) == pytest.approx(-2.15, abs=1e-4)


def test_point_orders_schemes(types):
    pt = ve_point(types, 21.0)
    assert pt["ps2_reward"] == 0.0
    assert pt["oracle_reward"] >= 0.0 and pt["oracle_reward"] >= pt["ps1_reward"]
    assert pt["ps1_mean_size"] <= pt["ps2_mean_size"]
    assert pt["oracle_r_capacity"] >= -5.0 - 1e-9


def test_max_gh_gain_respects_limit_and_grows_with_it(types):
    a = max_gh_gain(types, 20.9, 0.02)
    b = max_gh_gain(types, 20.9, 0.046)
    assert a["r_capacity"] >= -2.0 - 1e-9 and b["r_capacity"] >= -4.6 - 1e-9
    assert b["r_stability"] >= a["r_stability"] >= 0.0
