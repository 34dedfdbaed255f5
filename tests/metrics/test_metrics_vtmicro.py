"""VT-Micro against the reference points shipped in the coefficient file and a naive double sum."""

from __future__ import annotations

import json
from importlib import resources

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from platoonctl.metrics import Envelope, clamp_to_envelope, load_vtmicro, vtmicro_rates
from platoonctl.metrics.vtmicro import vtmicro_rates_naive

DOC = json.loads(
    resources.files("platoonctl.data").joinpath("vt_micro_coefficients.json").read_text()
)
# reference point key -> ours, factor from the JSON unit to ours
REF_KEYS = {
    "fuel_mL_per_s": ("fuel_mL_s", 1.0),
    "CO2_g_per_s": ("co2_mg_s", 1000.0),
    "NOx_mg_per_s": ("nox_mg_s", 1.0),
}


def _parse_point(name: str) -> tuple[float, float]:
    v, a = name.split("_")
    return float(v[1:]), float(a[1:])


POINTS = [(k, p) for k, p in DOC["reference_points"].items() if k != "note"]


@pytest.mark.parametrize(("name", "ref"), POINTS, ids=[k for k, _ in POINTS])
def test_reference_points(name: str, ref: dict) -> None:
    v, a = _parse_point(name)
    got = vtmicro_rates(v, a)
    assert ref, "reference point without values"
    for ref_key, value in ref.items():
        key, factor = REF_KEYS[ref_key]
        # the file rounds to 4 significant digits
        assert float(got[key]) == pytest.approx(value * factor, rel=2e-3), (name, ref_key)


def test_reference_points_cover_both_regimes() -> None:
    accels = {_parse_point(k)[1] for k, _ in POINTS}
    assert min(accels) < 0 <= max(accels)


def test_vectorised_matches_naive_and_shape() -> None:
    rng = np.random.default_rng(0)
    v = rng.uniform(-2, 40, size=(7, 13))
    a = rng.uniform(-10, 5, size=(7, 13))
    got = vtmicro_rates(v, a)
    assert set(got) == {"fuel_mL_s", "co2_mg_s", "nox_mg_s", "hc_mg_s", "co_mg_s"}
    for key, arr in got.items():
        assert arr.shape == (7, 13)
        want = np.array(
            [vtmicro_rates_naive(x, y)[key] for x, y in zip(v.ravel(), a.ravel(), strict=True)]
        )
        np.testing.assert_allclose(arr.ravel(), want, rtol=1e-12)


def test_regime_switch_at_zero() -> None:
    # a = 0 takes L, a < 0 takes M; the published K_i0 columns differ slightly (fuel: 0.02799 vs
    # 0.02804), so the rate jumps by about 1.5 % at 20 m/s -- a property of the data, kept small
    s = 20.0 * 3.6
    lcol = np.array(DOC["fuel"]["L"])[:, 0]
    mcol = np.array(DOC["fuel"]["M"])[:, 0]
    want_l = 1000 * np.exp(sum(lcol[i] * s**i for i in range(4)))
    want_m = 1000 * np.exp(sum(mcol[i] * s**i for i in range(4)))
    assert float(vtmicro_rates(20.0, 0.0)["fuel_mL_s"]) == pytest.approx(want_l, rel=1e-12)
    assert float(vtmicro_rates(20.0, -1e-12)["fuel_mL_s"]) == pytest.approx(want_m, rel=1e-9)
    assert want_m / want_l == pytest.approx(1.0, abs=0.03)


def test_clamp_envelope() -> None:
    env = Envelope()
    v, a, c = clamp_to_envelope([-1.0, 50.0, 20.0, 20.0, 20.0], [0.0, 0.0, -9.0, 5.0, 0.5], env)
    np.testing.assert_allclose(v, [0.0, 120 / 3.6, 20.0, 20.0, 20.0])
    assert a[2] == env.accel_min_mps2
    assert a[3] == pytest.approx(float(env.accel_max(20.0)))
    assert list(c) == [True, True, True, True, False]
    # emergency braking is evaluated at the envelope edge, not the exploding polynomial
    assert float(vtmicro_rates(20.0, -9.0)["fuel_mL_s"]) == pytest.approx(
        float(vtmicro_rates(20.0, env.accel_min_mps2)["fuel_mL_s"])
    )
    assert float(vtmicro_rates(20.0, -9.0)["fuel_mL_s"]) < 1.0


def test_nan_propagates() -> None:
    r = vtmicro_rates([np.nan, 20.0], [0.0, 0.0])
    assert np.isnan(r["fuel_mL_s"][0]) and np.isfinite(r["fuel_mL_s"][1])


@given(
    st.floats(0, 120 / 3.6, allow_nan=False),
    st.floats(-1.5, 0.5, allow_nan=False),
)
def test_rates_positive_and_plausible(v: float, a: float) -> None:
    r = vtmicro_rates(v, a)
    fuel = float(r["fuel_mL_s"])
    assert 0.0 < fuel < 30.0
    # CO2 per litre of petrol is about 2.3 kg; the fitted tables stay within a loose band
    assert 1500.0 < float(r["co2_mg_s"]) / fuel < 3000.0


def test_bad_envelope_and_file(tmp_path) -> None:
    with pytest.raises(ValueError, match="accel_min_mps2"):
        Envelope(accel_min_mps2=1.0)
    bad = tmp_path / "c.json"
    bad.write_text(json.dumps({"fuel": {"L": [[0]], "M": [[0]]}}))
    with pytest.raises(ValueError, match="fuel"):
        load_vtmicro(bad)


def test_blocks_do_not_change_results() -> None:
    from platoonctl.metrics.vtmicro import BLOCK

    rng = np.random.default_rng(2)
    n = 2 * BLOCK + 5
    v, a = rng.uniform(0, 33, n), rng.uniform(-2, 3, n)
    whole = vtmicro_rates(v, a)["nox_mg_s"]
    pieces = np.concatenate(
        [vtmicro_rates(v[i : i + 7], a[i : i + 7])["nox_mg_s"] for i in range(0, n, 7)]
    )
    np.testing.assert_allclose(whole, pieces, rtol=1e-13)
