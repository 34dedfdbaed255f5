"""Reference values of the VT-Micro coefficients file and the TTCI definition (pure)."""

from __future__ import annotations

import json
from importlib import resources

import numpy as np
import pytest

from platoonctl.metrics.safety import speed_sd, ttci
from platoonctl.metrics.vtmicro import vtmicro_rates


def test_vtmicro_reference_points() -> None:
    ref = json.loads(resources.files("platoonctl.data").joinpath(
        "vt_micro_coefficients.json").read_text())["reference_points"]
    cases = {"v20_a0": (20, 0), "v0_a0": (0, 0), "v20_a+1": (20, 1), "v20_a-1": (20, -1)}
    for key, (v, a) in cases.items():
        r = vtmicro_rates(np.array([float(v)]), np.array([float(a)]))
        assert r["fuel_mL_s"][0] == pytest.approx(ref[key]["fuel_mL_per_s"], abs=1e-3)
        assert r["co2_mg_s"][0] / 1000 == pytest.approx(ref[key]["CO2_g_per_s"], rel=1e-3)
        if "NOx_mg_per_s" in ref[key]:
            assert r["nox_mg_s"][0] == pytest.approx(ref[key]["NOx_mg_per_s"], abs=0.05)


def test_vtmicro_shapes_and_chunking() -> None:
    rng = np.random.default_rng(0)
    v = rng.uniform(0, 30, (300, 70))
    a = rng.uniform(-3, 3, (300, 70))
    big = vtmicro_rates(v, a)  # > one internal block
    row = vtmicro_rates(v[7], a[7])
    assert big["fuel_mL_s"].shape == (300, 70)
    np.testing.assert_allclose(big["nox_mg_s"][7], row["nox_mg_s"], rtol=1e-12)


def test_ttci_definition() -> None:
    x = np.array([100.0, 80.0, 50.0])  # front bumpers, front first
    v = np.array([10.0, 12.0, 11.0])  # #1 closes in on #0 at 2 m/s over 20 m; #2 does not
    np.testing.assert_allclose(ttci(x, v), [0.0, 0.1, 0.0])
    assert speed_sd(np.array([1.0, 3.0])) == pytest.approx(1.0)
