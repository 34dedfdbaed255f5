"""TTCI, speed SD and the per-sample aggregate against hand-computed values."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from platoonctl.metrics import sample_metrics, speed_sd, ttci, vtmicro_rates


def test_ttci_hand_computed() -> None:
    # front to back: leader at 100 m / 20 m/s, then 80 m / 22 m/s (closing 2 m/s over 20 m),
    # then 55 m / 21 m/s (falling behind: 0), then 45 m / 25 m/s (closing 4 m/s over 10 m)
    pos = [100.0, 80.0, 55.0, 45.0]
    spd = [20.0, 22.0, 21.0, 25.0]
    np.testing.assert_allclose(ttci(pos, spd), [0.0, 0.1, 0.0, 0.4])
    # bumper gap variant: spacing minus the length of the vehicle ahead (5 m)
    np.testing.assert_allclose(ttci(pos, spd, spacing="gap"), [0.0, 2 / 15, 0.0, 4 / 5])
    np.testing.assert_allclose(
        ttci(pos, spd, length_m=[4.0, 6.0, 5.0, 5.0], spacing="gap"), [0.0, 2 / 16, 0.0, 4 / 5]
    )


def test_ttci_no_closing_speed_is_zero() -> None:
    assert np.all(ttci([100.0, 70.0, 40.0], [20.0, 20.0, 20.0]) == 0)
    assert np.all(ttci([100.0, 70.0, 40.0], [25.0, 20.0, 15.0]) == 0)
    assert ttci([10.0], [5.0]).tolist() == [0.0]
    assert ttci([], []).shape == (0,)


def test_ttci_batched_and_overlap() -> None:
    pos = np.array([[100.0, 80.0], [50.0, 50.0]])
    spd = np.array([[20.0, 21.0], [10.0, 12.0]])
    out = ttci(pos, spd)
    assert out.shape == (2, 2)
    assert out[0, 1] == pytest.approx(0.05)
    assert np.isfinite(out[1, 1]) and out[1, 1] == pytest.approx(2 / 0.1)  # floored spacing


def test_ttci_bad_input() -> None:
    with pytest.raises(ValueError, match="speed_mps"):
        ttci([1.0, 2.0], [1.0])
    with pytest.raises(ValueError, match="spacing"):
        ttci([1.0], [1.0], spacing="centre")  # type: ignore[arg-type]


@given(
    arrays(np.float64, 12, elements=st.floats(0.5, 30.0)),
    arrays(np.float64, 12, elements=st.floats(0.0, 40.0)),
)
def test_ttci_nonnegative(gaps: np.ndarray, spd: np.ndarray) -> None:
    pos = 1000.0 - np.cumsum(gaps)
    t = ttci(pos, spd)
    assert np.all(t >= 0) and t[0] == 0
    closing = spd[1:] > spd[:-1]
    assert np.all((t[1:] > 0) == closing)


def test_speed_sd() -> None:
    assert speed_sd([20.0, 20.0, 20.0]) == 0.0
    assert speed_sd([18.0, 22.0]) == pytest.approx(2.0)  # population SD
    np.testing.assert_allclose(speed_sd([[1.0, 1.0], [0.0, 2.0]]), [0.0, 1.0])
    assert np.isnan(speed_sd([]))


def test_sample_metrics_hand_computed() -> None:
    pos = [100.0, 80.0, 55.0, 45.0]
    spd = [20.0, 22.0, 21.0, 25.0]
    acc = [0.0, 0.5, -0.5, -9.0]
    m = sample_metrics(pos, spd, acc)
    assert m["n_vehicles"] == 4
    assert m["ttci_mean"] == pytest.approx(0.5 / 3)  # over the 3 followers
    assert m["ttci_max"] == pytest.approx(0.4)
    assert m["speed_mean"] == pytest.approx(22.0)
    assert m["speed_sd"] == pytest.approx(np.std(spd))
    assert m["vtmicro_clamped"] == 1  # the -9 m/s^2 braking
    r = vtmicro_rates(spd, acc)
    for key in ("fuel_mL_s", "co2_mg_s", "nox_mg_s"):
        assert m[f"{key}_total"] == pytest.approx(r[key].sum())
        assert m[f"{key}_mean"] == pytest.approx(r[key].sum() / 4)
    assert all(isinstance(v, float) for v in m.values())


def test_sample_metrics_batched_matches_rows() -> None:
    rng = np.random.default_rng(1)
    pos = 1000.0 - np.cumsum(rng.uniform(10, 40, size=(5, 8)), axis=1)
    spd = rng.uniform(15, 25, size=(5, 8))
    acc = rng.uniform(-1, 1, size=(5, 8))
    mb = sample_metrics(pos, spd, acc)
    for t in range(5):
        mr = sample_metrics(pos[t], spd[t], acc[t])
        for k, v in mr.items():
            assert mb[k][t] == pytest.approx(v), k


def test_sample_metrics_edge_cases() -> None:
    one = sample_metrics([10.0], [20.0], [0.0])
    assert one["ttci_mean"] == 0 and one["ttci_max"] == 0 and one["speed_sd"] == 0
    empty = sample_metrics([], [], [])
    assert empty["n_vehicles"] == 0 and np.isnan(empty["ttci_mean"])
    assert empty["fuel_mL_s_total"] == 0
    with pytest.raises(ValueError, match="accel_mps2"):
        sample_metrics([1.0, 0.0], [1.0, 1.0], [0.0])
