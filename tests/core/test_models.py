"""Car-following models (SPEC §5): analytic equilibrium derivatives against central finite
differences of the acceleration functions, and the SPEC's reference numbers."""

from __future__ import annotations

import math

import numpy as np
import pytest

from platoonctl.core.models import (
    ACCParams,
    CACCParams,
    IDMParams,
    ModelParams,
    acc_accel,
    cacc_accel,
    derivatives,
    equilibrium_gap,
    idm_accel,
    pattern_accel,
    stability_term,
    stability_terms,
)
from platoonctl.core.types import PATTERN_HEADWAY_S, PATTERN_MODEL, Model, Pattern

P = ModelParams()
SPEEDS = [5.0, 15.0, 20.0, 21.3, 28.0]


def _accel_fn(pattern: int):
    """The raw model function of a pattern and the gap it takes at equilibrium (IDM: the
    bumper gap s_e; ACC/CACC: the gap net of s0, i.e. T v)."""
    T = PATTERN_HEADWAY_S[pattern]
    model = PATTERN_MODEL[pattern]
    if model == Model.IDM:
        def f(s, v, dv):
            return idm_accel(s, v, dv, T, P.idm)

        def gap(v):
            return (P.idm.s0 + v * T) / math.sqrt(1 - (v / P.idm.v0) ** P.idm.delta)
    elif model == Model.ACC:
        def f(s, v, dv):
            return acc_accel(s, v, dv, T, P.acc)

        def gap(v):
            return T * v
    else:
        def f(s, v, dv):
            return cacc_accel(s, v, dv, T, P.cacc)

        def gap(v):
            return T * v
    return f, gap


@pytest.mark.parametrize("v", SPEEDS)
@pytest.mark.parametrize("pattern", list(Pattern), ids=[p.name for p in Pattern])
def test_derivatives_match_central_differences(pattern: Pattern, v: float) -> None:
    f, gap = _accel_fn(pattern)
    s = gap(v)
    assert abs(float(f(s, v, 0.0))) < 1e-12  # it is an equilibrium
    h = 1e-5
    fd_s = (f(s + h, v, 0.0) - f(s - h, v, 0.0)) / (2 * h)
    fd_v = (f(s, v + h, 0.0) - f(s, v - h, 0.0)) / (2 * h)
    fd_dv = (f(s, v, h) - f(s, v, -h)) / (2 * h)
    f_s, f_v, f_dv = derivatives(int(pattern), v, P)
    np.testing.assert_allclose([f_s, f_v, f_dv], [fd_s, fd_v, fd_dv], rtol=1e-6, atol=1e-9)


def test_idm_dv_derivative_is_one_sided_at_zero_gap_term() -> None:
    # IDM's s* = s0 + max(0, vT - v dv / (2 sqrt(ab))): at v = 0 the max clips at 0 and
    # the derivative in dv vanishes (the analytic formula has the factor v)
    assert derivatives(int(Pattern.H), 0.0, P)[2] == 0.0


def test_spec_reference_numbers_at_20() -> None:
    terms = stability_terms(20.0, P)
    assert terms[Pattern.H] == pytest.approx(-1.8844, abs=5e-5)  # IDM, T = 1.8 s
    assert terms[Pattern.PA] == pytest.approx(0.3156, abs=5e-5)  # CACC, T = 0.6 s
    # IDM steady gap at 20 m/s and T = 1.8 s, as SUMO measured it: 40.743 m
    assert equilibrium_gap(int(Pattern.H), 20.0, P) == pytest.approx(40.743, abs=5e-4)


def test_cacc_pa_term_by_hand() -> None:
    # D = kd T + dt = 0.25 * 0.6 + 0.01 = 0.16
    # f_s = 0.45 / 0.16 = 2.8125, f_v = -0.45 * 0.6 / 0.16 = -1.6875, f_dv = 0.25 / 0.16 = 1.5625
    # (f_v^2 - 2 f_s - 2 f_v f_dv) / f_s^2 = (2.84765625 - 5.625 + 5.2734375) / 7.91015625
    assert derivatives(int(Pattern.PA), 20.0, P) == pytest.approx((2.8125, -1.6875, 1.5625))
    assert stability_terms(20.0, P)[Pattern.PA] == pytest.approx(2.49609375 / 7.91015625)


def test_acc_term_by_hand() -> None:
    # ACC T = 1.4: f_s = k1 = 0.23, f_v = -k1 T = -0.322, f_dv = k2 = 0.07
    f = (0.322**2 - 2 * 0.23 + 2 * 0.322 * 0.07) / 0.23**2
    assert stability_terms(20.0, P)[Pattern.A] == pytest.approx(f)
    assert stability_terms(5.0, P)[Pattern.A] == pytest.approx(f)  # linear: no v_e dependence


def test_h_term_crosses_zero_near_20_9() -> None:
    # SPEC §6: the H pattern's term crosses zero near 20.9 m/s
    assert stability_terms(20.6, P)[Pattern.H] < 0 < stability_terms(21.2, P)[Pattern.H]


def test_stability_term_is_the_transfer_function_criterion() -> None:
    # |H(i w)| <= 1 for all w  <=>  f_v^2 - 2 f_s - 2 f_v f_dv >= 0, with
    # H = (f_s + f_dv l) / (l^2 + (f_dv - f_v) l + f_s): check numerically on a grid of w
    w = np.logspace(-3, 2, 2000)
    for v in (15.0, 20.0, 25.0):
        for j in Pattern:
            f_s, f_v, f_dv = derivatives(int(j), v, P)
            lam = 1j * w
            mag = np.abs((f_s + f_dv * lam) / (lam**2 + (f_dv - f_v) * lam + f_s))
            stable = bool((mag <= 1 + 1e-12).all())
            assert stable == (stability_term(f_s, f_v, f_dv) >= 0), (j.name, v)


def test_pattern_accel_dispatches_by_model_with_bumper_gaps() -> None:
    v = 20.0
    models = PATTERN_MODEL
    gaps = np.array([equilibrium_gap(j, v, P) for j in range(6)])
    acc = pattern_accel(models, gaps, v, 0.0, PATTERN_HEADWAY_S, P)
    np.testing.assert_allclose(acc, 0.0, atol=1e-12)
    # 1 m more gap: ACC accelerates by k1, CACC by kp / (kd T + dt)
    acc = pattern_accel(models, gaps + 1.0, v, 0.0, PATTERN_HEADWAY_S, P)
    assert acc[Pattern.A] == pytest.approx(0.23)
    assert acc[Pattern.PA] == pytest.approx(0.45 / 0.16)
    assert acc[Pattern.CA] == pytest.approx(0.45 / (0.25 * 1.0 + 0.01))
    assert (acc[[Pattern.PH, Pattern.CH, Pattern.H]] > 0).all()


@pytest.mark.parametrize(
    "make, field",
    [
        (lambda: IDMParams(v0=-1.0), "idm.v0"),
        (lambda: IDMParams(delta=0.0), "idm.delta"),
        (lambda: ACCParams(k1=float("nan")), "acc.k1"),
        (lambda: CACCParams(dt=0.0), "cacc.dt"),
        (lambda: ModelParams(length_m=-5.0), "length_m"),
        (lambda: ModelParams(headways_s=(0.6, 0.8)), "headways_s"),
        (lambda: equilibrium_gap(int(Pattern.H), 40.0, P), "v_e"),
        (lambda: equilibrium_gap(int(Pattern.H), -1.0, P), "v_e"),
    ],
)
def test_model_parameter_validation(make, field: str) -> None:
    with pytest.raises(ValueError, match=field.replace(".", r"\.")):
        make()
