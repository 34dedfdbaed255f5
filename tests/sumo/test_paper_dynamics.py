"""Paper dynamics: CACC and ACC followers in SUMO follow the Appendix B ODE integrated in numpy.

Scenarios: leader + 2 CAVs (PS2 -> both PA, CACC Taylor form T = 0.6 s, kp 0.45, kd 0.25,
dt 0.01) and leader + 2 AVs (ACC k1 0.23, k2 0.07, T = 1.4 s), 0.01 s step, leader dip
20 -> 17 -> 20 m/s at t = 5 s.  The reference integrates the
same law (semi-implicit Euler, as SUMO: v+ = v + a dt, x+ = x + v+ dt, a clipped to [-9, 1])
from the first recorded state, driven by the recorded leader trajectory.

Tolerance: 2e-3 m/s on speed and 2e-2 m on position over 30 s.  The outputs are float32, so
the initial state carries ~3e-5 m rounding; any mistake in timing (one step of lag), gains,
the s0 offset or the headway shows up as errors of 0.05 m/s or more.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from _sumo_helpers import cli

from platoonctl.core.models import ModelParams, pattern_accel
from platoonctl.core.types import Model
from platoonctl.sumo.scenario import ScenarioSpec, write_scenario

pytestmark = pytest.mark.sumo


CASES = {
    # all CAV, PS2: both followers PA (CACC Taylor form, T = 0.6 s), closing up from 1.0 s
    "cacc": (dict(p_cav=1.0, p_chv=0.0, p_av=0.0, p_hv=0.0), "ps2", Model.CACC, 0.6, 14.0),
    # all AV: both followers A (linear ACC k1 0.23, k2 0.07, T = 1.4 s)
    "acc": (dict(p_cav=0.0, p_chv=0.0, p_av=1.0, p_hv=0.0), "none", Model.ACC, 1.4, 30.0),
}


@pytest.mark.parametrize("case", list(CASES))
def test_paper_law_matches_numpy_ode(tmp_path: Path, case: str) -> None:
    pen, policy, law, headway, gap_end = CASES[case]
    cfg = write_scenario(tmp_path / "sc", ScenarioSpec(
        n_vehicles=3, **pen, step_length_s=0.01, end_s=30.0, road_length_m=25000.0))
    out = tmp_path / "run"
    assert cli("run", str(cfg), "--out", str(out), "--dynamics", "paper", "--policy", policy,
               "--disturbance-start", "5", "--fcd-period", "0", "--no-progress") == 0
    spd = pd.read_parquet(out / "speeds.parquet")
    pos = pd.read_parquet(out / "positions.parquet")
    ids = list(spd.columns[1:])
    V = spd[ids].to_numpy(np.float64)
    X = pos[ids].to_numpy(np.float64)
    assert V[:, 0].min() == pytest.approx(17.0, abs=0.02)  # the dip happened

    p = ModelParams()
    dt = 0.01
    T = np.array([headway, headway])
    model = np.array([law, law])
    x, v = X[0, 1:].copy(), V[0, 1:].copy()
    ref_v, ref_x = [v.copy()], [x.copy()]
    for k in range(len(V) - 1):
        lead_x = np.array([X[k, 0], x[0]])
        lead_v = np.array([V[k, 0], v[0]])
        gap = lead_x - x - p.length_m
        a = np.clip(pattern_accel(model, gap, v, lead_v - v, T, p), -9.0, 1.0)
        v = np.maximum(v + a * dt, 0.0)
        x = x + v * dt
        ref_v.append(v.copy())
        ref_x.append(x.copy())
    ref_v, ref_x = np.array(ref_v), np.array(ref_x)
    # the follower really reacted (not a trivially constant trajectory)
    assert V[:, 1].min() < 18.0
    np.testing.assert_allclose(V[:, 1:], ref_v, atol=2e-3)
    np.testing.assert_allclose(X[:, 1:], ref_x, atol=2e-2)
    # back to the steady gap s0 + T v (bumper) at the end (ACC: still oscillating slightly)
    assert X[-1, 0] - X[-1, 1] - p.length_m == pytest.approx(gap_end, abs=0.5)
