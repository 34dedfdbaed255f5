"""Every bad input: one line on stderr, exit code 2, no traceback (real CLI, real files)."""

from __future__ import annotations

from pathlib import Path

import pytest
from _sumo_helpers import TINY, cli

pytestmark = pytest.mark.sumo


@pytest.fixture(autouse=True)
def _cwd_in_tmp(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """A run that fails after its default run directory was made keeps it (runs/….partial):
    in the test's temporary folder, not in the checkout."""
    monkeypatch.chdir(tmp_path)


def _fails(capsys, *argv: str, match: str) -> str:
    rc = cli("run", *argv, "--no-progress")
    err = capsys.readouterr().err
    assert rc == 2, err
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1, err
    assert "Traceback" not in err
    assert match in lines[0], lines[0]
    return lines[0]


def test_missing_sumocfg(tmp_path, capsys):
    _fails(capsys, str(tmp_path / "nope.sumocfg"), match="not found")


def test_malformed_sumocfg(tiny_copy: Path, capsys):
    cfg = tiny_copy / "scenario.sumocfg"
    cfg.write_text(cfg.read_text().replace("</input>", "</inpt>"))
    line = _fails(capsys, str(cfg), match="malformed XML")
    assert "scenario.sumocfg:" in line  # file:line:col


def test_missing_net(tiny_copy: Path, capsys):
    (tiny_copy / "net.net.xml").unlink()
    _fails(capsys, str(tiny_copy / "scenario.sumocfg"), match="net.net.xml not found")


def test_malformed_route(tiny_copy: Path, capsys):
    r = tiny_copy / "routes.rou.xml"
    r.write_text(r.read_text()[:-40])
    _fails(capsys, str(tiny_copy / "scenario.sumocfg"), match="routes.rou.xml:")


def test_route_attribute_typo_caught_by_sumo(tiny_copy: Path, capsys):
    r = tiny_copy / "routes.rou.xml"
    r.write_text(r.read_text().replace('departSpeed="20"', 'departSpeeed="20"', 1))
    _fails(capsys, str(tiny_copy / "scenario.sumocfg"), match="SUMO rejects the scenario")


def test_unknown_policy(capsys):
    _fails(capsys, str(TINY), "--policy", "ps3", match="unknown policy 'ps3'")


def test_unreadable_policy_file(tmp_path, capsys):
    f = tmp_path / "policy.safetensors"
    f.write_bytes(b"\x00garbage\xff" * 10)
    _fails(capsys, str(TINY), "--policy", str(f), match="policy:")


def test_missing_policy_file(tmp_path, capsys):
    _fails(capsys, str(TINY), "--policy", str(tmp_path / "p.pt"), match="no such file")


@pytest.mark.parametrize(
    "opts, match",
    [
        (("--control-interval", "-0.1"), "control_interval"),
        (("--control-interval", "0.15"), "control_interval"),
        (("--sample-interval", "0"), "sample_interval"),
        (("--end", "-5"), "end"),
        (("--seed", "-1"), "seed"),
        (("--l-max", "1"), "l_max"),
        (("--fcd-period", "0.05"), "fcd_period"),
        (("--disturbance-decel", "-1"), "disturbance_decel"),
        (("--v-ref", "0"), "v_ref"),
        (("--control-interval", "abc"), "not a number"),
    ],
)
def test_invalid_option_values(opts, match, capsys):
    _fails(capsys, str(TINY), *opts, match=match)
