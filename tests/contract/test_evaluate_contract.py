"""``platoonctl evaluate``: inputs checked before computing, output rules, policy names,
signals (issue 13).  Error cases: exit 2, one stderr line, no traceback, nothing printed
(nothing computed), the previous result byte-identical."""

from __future__ import annotations

import json
import signal
from pathlib import Path

import pytest

from tests.contract._contract import cli, interrupt, one_error_line, popen, snapshot, wait_for

SMALL = ("--seeds", "2", "--n", "20", "--no-oracle")


@pytest.fixture(scope="module")
def previous(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("prev") / "prev"
    assert cli("evaluate", "--policy", "drl", *SMALL, "--out", out) == 0
    return out



CASES = [
    ("existing-out", lambda t, p: ["--out", p], "already holds a result"),
    ("unwritable-out", lambda t, p: ["--out", p / "summary.csv" / "x"], "cannot create"),
    ("rounds-0", lambda t, p: ["--rounds", "0"], "rounds: need at least 1"),
    ("rounds-negative", lambda t, p: ["--rounds", "-2"], "rounds: need at least 1"),
    ("builtin-policy", lambda t, p: ["--policy", "ps2"], "built-in rule, not a trained policy"),
    ("missing-policy", lambda t, p: ["--policy", t / "nope.safetensors"], "not found"),
    ("garbage-policy", lambda t, p: ((t / "g.json").write_text("{"),
                                     ["--policy", t / "g.json"])[1], "unreadable sidecar"),
    ("bad-seeds", lambda t, p: ["--seeds", "0"], "seeds"),
    ("bad-p-cav", lambda t, p: ["--p-cav", "0.7"], "p_cav"),
]


@pytest.mark.parametrize("make, match", [c[1:] for c in CASES], ids=[c[0] for c in CASES])
def test_evaluate_error_cases(prev: Path, tmp_path: Path, capsys, make, match):
    before = snapshot(prev)
    argv = make(tmp_path, prev)
    rc = cli("evaluate", *SMALL, *argv)
    out, err = capsys.readouterr()
    assert rc == 2, err
    one_error_line(err, match)
    assert out == ""  # validated before any table is computed
    assert snapshot(prev) == before
    assert {p.name for p in tmp_path.iterdir()} <= {"prev", "g.json"}


@pytest.mark.parametrize("name", ["drl", "drl-ve20.87", "drl-v2-ve20.87"])
def test_shipped_names_resolve_from_any_directory(tmp_path, monkeypatch, capsys, name):
    monkeypatch.chdir(tmp_path)  # no policies/ here
    assert cli("evaluate", "--policy", name, *SMALL, "--out", "ev") == 0
    capsys.readouterr()
    doc = json.loads((tmp_path / "ev" / "evaluation.json").read_text())
    assert Path(doc["policy"]).is_file() and Path(doc["policy"]).parent.name == "policies"


def test_default_policy_from_another_directory(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    assert cli("evaluate", *SMALL) == 0
    assert "DRL" in capsys.readouterr().out


def test_overwrite_replaces_after_success(prev: Path, capsys):
    assert cli("evaluate", "--policy", "drl", "--seeds", "3", "--n", "20", "--no-oracle",
               "--out", prev, "--overwrite") == 0
    capsys.readouterr()
    assert json.loads((prev / "evaluation.json").read_text())["config"]["seeds"] == 3
    assert sorted(p.name for p in prev.parent.iterdir()) == ["prev"]


@pytest.mark.parametrize("sig, code", [(signal.SIGTERM, 143), (signal.SIGINT, 130)])
def test_signal_leaves_the_old_result(prev: Path, sig, code):
    before = snapshot(prev)
    part = prev.with_name("prev.partial")
    proc = popen("evaluate", "--policy", "drl", "--seeds", "4000", "--n", "1000", "--v-ref",
                 "19", "20", "21", "22", "--out", prev, "--overwrite", cwd=prev.parent)
    wait_for(part.exists, proc)  # created after the inputs were checked, before computing
    rc, _out, err = interrupt(proc, sig)
    assert rc == code, err
    one_error_line(err, f"interrupted by {signal.Signals(sig).name}")
    assert snapshot(prev) == before
    assert not part.exists()  # nothing was written yet: no partial folder left behind


def test_signal_after_a_setting_flushes_it(prev: Path):
    before = snapshot(prev)
    part = prev.with_name("prev.partial")
    proc = popen("evaluate", "--policy", "drl", "--seeds", "20", "--n", "100", "--no-oracle",
                 "--v-ref", "19", *(["20"] * 2000), "--out", prev, "--overwrite",
                 cwd=prev.parent)
    for line in proc.stdout:  # the first table is printed once its setting is evaluated
        if line.startswith("v_e = 19.0"):
            break
    rc, _out, err = interrupt(proc, signal.SIGTERM)
    assert rc == 143, err
    one_error_line(err, "interrupted by SIGTERM; partial outputs kept in")
    rows = (part / "summary.csv").read_text().splitlines()
    assert rows[1].startswith("19.0,") and len(rows) >= 4  # drl, ps2, ps1 of setting 1
    assert '"complete": false' in (part / "status.json").read_text()
    assert snapshot(prev) == before
