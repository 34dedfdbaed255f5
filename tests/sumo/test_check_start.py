"""SUMO's check started in the background (platoonctl.sumo.check.start_check): the same
verdicts as sumo_check, a cancelled check leaves no process behind."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest

from platoonctl.errors import ScenarioError
from platoonctl.sumo.check import start_check

TINY = Path(__file__).resolve().parents[2] / "sumo_scenarios" / "tiny"


@pytest.fixture()
def tiny_copy(tmp_path: Path) -> Path:
    dst = tmp_path / "tiny"
    shutil.copytree(TINY, dst)
    return dst


@pytest.mark.sumo
def test_a_started_check_passes_a_good_scenario(tiny_copy: Path, monkeypatch) -> None:
    monkeypatch.setenv("PLATOONCTL_NO_CHECK_CACHE", "1")
    check = start_check(tiny_copy / "scenario.sumocfg")
    check.wait()
    check.wait()  # a second wait has nothing to wait for
    check.cancel()


@pytest.mark.sumo
def test_a_started_check_rejects_with_sumos_line(tiny_copy: Path, monkeypatch) -> None:
    monkeypatch.setenv("PLATOONCTL_NO_CHECK_CACHE", "1")
    r = tiny_copy / "routes.rou.xml"  # a typo only SUMO's schema check catches
    r.write_text(r.read_text().replace('departSpeed="20"', 'departSpeeed="20"', 1))
    with pytest.raises(ScenarioError, match="SUMO rejects the scenario"):
        start_check(tiny_copy / "scenario.sumocfg").wait()


@pytest.mark.sumo
def test_a_cancelled_check_is_gone(tiny_copy: Path, monkeypatch) -> None:
    monkeypatch.setenv("PLATOONCTL_NO_CHECK_CACHE", "1")
    check = start_check(tiny_copy / "scenario.sumocfg")
    proc = check._proc
    assert proc is not None
    check.cancel()
    assert proc.returncode is not None  # killed and reaped
    check.wait()  # nothing left to wait for
