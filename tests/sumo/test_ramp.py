"""Headway increases are ramped: a platoon that dissolves (PA 0.6 s -> CA/A 1.0-1.4 s) makes
SUMO's ACC/CACC brake at the full 9 m/s^2 when the headway jumps, and not when it is ramped."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from _sumo_helpers import TINY

from platoonctl.core.topology import Scheme
from platoonctl.sumo.runner import RunConfig, run

pytestmark = pytest.mark.sumo


class JoinThenLeave:
    """Everyone joins for the first 15 s (150 rounds), then everyone leaves."""

    name = "join-then-leave"
    scheme = Scheme.PS2
    deterministic = False  # time-varying: the controller must ask every round

    def __init__(self) -> None:
        self.rounds = 0

    def act(self, obs: np.ndarray) -> np.ndarray:
        self.rounds += 1
        return np.full(obs.shape[0], 1 if self.rounds < 150 else 0, dtype=np.int8)


@pytest.mark.parametrize("ramp, expect_eb", [(0.05, False), (0.0, True)])
def test_headway_ramp_prevents_emergency_braking(tmp_path: Path, ramp: float,
                                                  expect_eb: bool) -> None:
    cfg = RunConfig(scenario=TINY, out=tmp_path / "r", headway_ramp_s_per_s=ramp,
                    fcd_period_s=0, end_s=50, disturbance_start_s=45)
    s = run(cfg, progress=False, policy=JoinThenLeave()).summary
    assert s["collisions"]["count"] == 0
    assert s["control"]["pattern_commands"] >= 8  # C vehicles joined, then left
    if expect_eb:
        assert s["emergency_brakings"]["count"] > 0
        assert s["emergency_brakings"]["max_decel_mps2"] == pytest.approx(9.0)
    else:
        assert s["emergency_brakings"]["count"] == 0
