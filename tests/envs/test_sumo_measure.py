"""The env's per-window reward measure against issue 26's batch functions (pure numpy)."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from hypothesis import given
from hypothesis import strategies as st

from platoonctl.core.analytic_metrics import RewardConfig
from platoonctl.envs.sumo_measure import Window, WindowMeter, round_reward
from platoonctl.experiments.dist_metrics import fleet_series, integral, settled_flow_of


def _road(seed: int, m: int, n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    t = np.arange(m) * 0.1
    V = 20 + rng.normal(0, 1, (m, n))
    gaps = 20 + rng.uniform(0, 30, (m, n))
    P = 10_000 - np.cumsum(gaps, axis=1)  # front first
    return t, V, P


@given(seed=st.integers(0, 10**6), m=st.integers(3, 80), n=st.integers(3, 30),
       k=st.integers(0, 4))
def test_window_equals_the_batch_measure(seed: int, m: int, n: int, k: int) -> None:
    """One window over the whole series: the flow is settled_flow_of's over it, the SD
    integral the trapezoid integral of fleet_series' speed SD (leader + k excluded)."""
    t, V, P = _road(seed, m, n)
    meter = WindowMeter(exclude_k=k)
    for i in range(m):
        meter.sample(float(t[i]), [f"v{j}" for j in range(n)], P[i], V[i], np.zeros(n), None)
    w = meter.close()
    flow = settled_flow_of(t, V, P, t0=float(t[-1]) + 1.0, window_s=1e9)
    first = min(k + 1, max(n - 1, 0))
    sd = integral(t, fleet_series(t, V, P, first)["speed_sd"], 0.0)
    assert w.samples == m
    assert w.flow == pytest.approx(flow, rel=1e-9)
    assert w.sd_int == pytest.approx(sd, rel=1e-9, abs=1e-12)


def test_windows_add_up_and_the_sd_starts_at_the_disturbance() -> None:
    t, V, P = _road(3, 50, 8)
    whole, split = WindowMeter(sd_from_s=1.0), WindowMeter(sd_from_s=1.0)
    wins = []
    for i in range(50):
        args = (float(t[i]), [str(j) for j in range(8)], P[i], V[i], np.zeros(8), None)
        whole.sample(*args)
        split.sample(*args)
        if i in (20, 35):
            wins.append(split.close())
    wins.append(split.close())
    w = whole.close()
    assert sum(x.sd_int for x in wins) == pytest.approx(w.sd_int, rel=1e-12)
    ref = integral(t, fleet_series(t, V, P, 4)["speed_sd"], 1.0)
    assert w.sd_int == pytest.approx(ref, rel=1e-9)


@pytest.mark.parametrize("w, base, total, want", [
    # capacity part / K; stability part vs PS2's total SD integral
    (Window(2000, 10, 1), Window(2000, 10, 1), 40.0, 0.0),
    (Window(2100, 10, 1), Window(2000, 10, 1), 40.0, 0.5 * 5.0 / 2),
    (Window(2000, 6, 1), Window(2000, 10, 1), 40.0, 0.5 * 10.0),
    (Window(2000, 6, 1), Window(2000, 0, 1), 0.0, 0.0),  # PS2 without SD: nothing compared
    (Window(math.nan, 6, 1), Window(2000, 6, 1), 6.0, 0.0),  # no flow measured: 0
])
def test_round_reward(w: Window, base: Window, total: float, want: float) -> None:
    assert round_reward(w, base, total, 2, RewardConfig())["reward"] == pytest.approx(want)


def test_merge_is_one_batch_of_all_groups() -> None:
    """Two groups of W = 2 episodes merge into the unit layout of one 4-episode rollout."""
    from platoonctl.train.sumo_train import Rollout, merge

    K, W = 3, 2

    def roll(g: int) -> Rollout:
        ep = np.array([0, 0, 1])  # episode of each agent sample, every round
        unit = np.concatenate([ep + k * W for k in range(K)])
        tag = torch.tensor([100.0 * g + u for u in unit])  # which group and unit
        r = np.arange(K * W, dtype=float).reshape(K, W) + 10 * g
        return Rollout(tag[:, None], torch.from_numpy(unit), tag, tag, r, r, r * 0,
                       [{"reward": r[k]} for k in range(K)])

    m = merge([roll(0), roll(1)], W)
    E = 2 * W
    for x, u in zip(m.x[:, 0].tolist(), m.unit.tolist(), strict=True):
        g, old = divmod(int(x), 100)
        k, e = divmod(old, W)
        assert u == k * E + g * W + e
    assert m.rewards.shape == (K, E) and m.rewards[1, 2] == 10 + 2  # group 1, episode 0
    assert m.infos[1]["reward"].tolist() == m.rewards[1].tolist()
