"""``platoonctl run``: every bad input and interruption (issue 13), table-driven.

Each case asserts the exit code, exactly one stderr line, no traceback, and that a previous
result in the same folder is byte-identical afterwards."""

from __future__ import annotations

import json
import shutil
import signal
import xml.etree.ElementTree as ET
from pathlib import Path

import pandas as pd
import pytest

from tests.contract._contract import (
    TINY,
    cli,
    interrupt,
    one_error_line,
    popen,
    snapshot,
    wait_for,
)

pytestmark = pytest.mark.sumo
FAST = ("--no-progress", "--end", "10", "--fcd-period", "1")


@pytest.fixture(scope="module")
def previous(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("prev") / "prev"
    assert cli("run", TINY, "--out", out, *FAST) == 0
    return out



def _bad_policy(t: Path) -> str:
    f = t / "policy.safetensors"
    f.write_bytes(b"\x00garbage\xff" * 10)
    return str(f)


def _scenario(edit):
    """A broken copy of the tiny scenario (``edit(folder)``), given as the run's scenario."""
    def make(t: Path, p: Path) -> list:
        d = t / "scen"
        shutil.copytree(TINY, d)
        edit(d)
        return [d / "scenario.sumocfg", "--out", t / "n"]
    return make


def _sub(name: str, old: str, new: str, count: int = 1):
    def edit(d: Path) -> None:
        f = d / name
        f.write_text(f.read_text().replace(old, new, count))
    return edit


def _drop_vtype(d: Path) -> None:
    r = d / "routes.rou.xml"
    s = r.read_text()
    i = s.index('type="cav"', s.index("<vehicle"))  # a vehicle of a vType nobody declares
    r.write_text(s[:i] + 'type="ghost"' + s[i + len('type="cav"'):])


# (id, argv builder (tmp, prev) -> argv, stderr match, directories expected afterwards)
SCEN = {"prev", "scen"}
CASES = [
    ("malformed-sumocfg", _scenario(_sub("scenario.sumocfg", "</input>", "</inpt>")),
     "malformed XML", SCEN),
    ("missing-net", _scenario(lambda d: (d / "net.net.xml").unlink()), "net.net.xml not found",
     SCEN),
    ("route-typo-sumo-rejects", _scenario(_sub("routes.rou.xml", 'departSpeed="20"',
                                               'departSpeeed="20"')),
     "SUMO rejects the scenario", SCEN | {"n.partial"}),  # summary.json keeps SUMO's error
    ("missing-vtype", _scenario(_drop_vtype), "vType 'ghost' is not defined", SCEN),
    *[(f"bad-value{o[0]}={o[1]}", lambda t, p, o=o: ["--out", t / "n", *o], m, {"prev"})
      for o, m in [(("--control-interval", "-0.1"), "control_interval"),
                   (("--sample-interval", "0"), "sample_interval"),
                   (("--end", "-5"), "end"), (("--l-max", "1"), "l_max"),
                   (("--fcd-period", "0.05"), "fcd_period"),
                   (("--disturbance-decel", "-1"), "disturbance_decel"),
                   (("--v-ref", "0"), "v_ref"), (("--control-interval", "abc"), "not a number")]],
    ("existing-out", lambda t, p: ["--out", p], "already holds a result", {"prev"}),
    ("overwrite-then-sumo-fails", lambda t, p: ["--out", p, "--overwrite", "--seed",
                                                "99999999999999999999"],
     "'99999999999999999999' is not a valid integer", {"prev", "prev.partial"}),
    ("partial-exists", lambda t, p: (p.with_name("new.partial").mkdir(), ["--out", t / "new"])[1],
     "new.partial exists", {"prev", "new.partial"}),
    ("out-under-a-file", lambda t, p: ["--out", p / "summary.json" / "x"], "cannot create",
     {"prev"}),
    ("disturbance-start-1e300", lambda t, p: ["--out", t / "n", "--disturbance-start", "1e300"],
     "disturbance_start: 1e+300 s is beyond any simulation", {"prev"}),
    ("disturbance-start-at-end", lambda t, p: ["--out", t / "n", "--disturbance-start", "10"],
     "disturbance_start", {"prev"}),
    ("unknown-policy", lambda t, p: ["--out", t / "n", "--policy", "ps3"], "unknown policy",
     {"prev"}),
    ("garbage-policy-file", lambda t, p: ["--out", t / "n", "--policy", _bad_policy(t)],
     "policy:", {"prev", "policy.safetensors"}),
    ("missing-scenario", lambda t, p: [t / "nope.sumocfg", "--out", t / "n"],
     "scenario file not found", {"prev"}),
    ("bad-option-value", lambda t, p: ["--out", t / "n", "--control-interval", "0.15"],
     "control_interval", {"prev"}),
    ("bad-seed", lambda t, p: ["--out", t / "n", "--seed", "-1"], "seed", {"prev"}),
]


@pytest.mark.parametrize("make, match, left", [c[1:] for c in CASES], ids=[c[0] for c in CASES])
def test_run_error_cases(prev: Path, tmp_path: Path, capsys, make, match, left):
    before = snapshot(prev)
    argv = make(tmp_path, prev)
    scenario = argv.pop(0) if str(argv[0]).endswith(".sumocfg") else TINY
    rc = cli("run", scenario, *FAST, *argv)
    err = capsys.readouterr().err
    assert rc == 2, err
    one_error_line(err, match)
    assert snapshot(prev) == before
    assert {p.name for p in tmp_path.iterdir()} == left


def test_failed_start_records_all_of_sumos_error_in_summary(prev: Path, capsys):
    assert cli("run", TINY, *FAST, "--out", prev, "--overwrite", "--seed",
               "99999999999999999999") == 2
    capsys.readouterr()
    s = json.loads((prev.with_name("prev.partial") / "summary.json").read_text())
    assert s["complete"] is False
    # both of SUMO's lines: the option and the reason
    assert "While processing option 'seed'" in s["error"]
    assert "'99999999999999999999' is not a valid integer" in s["error"]
    st = json.loads((prev.with_name("prev.partial") / "status.json").read_text())
    assert st["complete"] is False and "not a valid integer" in st["reason"]


def test_overwrite_replaces_after_success(prev: Path, capsys):
    old = json.loads((prev / "config.json").read_text())
    assert cli("run", TINY, *FAST, "--out", prev, "--overwrite", "--seed", "3") == 0
    capsys.readouterr()
    new = json.loads((prev / "config.json").read_text())
    assert old["run"]["seed"] is None and new["run"]["seed"] == 3
    assert new["run"]["out"] == str(prev)  # the final directory, not the .partial
    assert sorted(p.name for p in prev.parent.iterdir()) == ["prev"]


@pytest.mark.parametrize("sig, code", [(signal.SIGTERM, 143), (signal.SIGINT, 130)])
def test_signal_keeps_old_result_and_marks_partial(prev: Path, sig, code):
    before = snapshot(prev)
    part = prev.with_name("prev.partial")
    # a long horizon (the vehicles leave the tiny road; SUMO keeps stepping) to be interrupted
    proc = popen("run", TINY, "--no-progress", "--fcd-period", "0", "--end", "1000000",
                 "--out", prev, "--overwrite", cwd=prev.parent)
    wait_for(lambda: (part / "config.json").exists(), proc)
    rc, _out, err = interrupt(proc, sig)
    assert rc == code, err
    line = one_error_line(err, f"interrupted by {signal.Signals(sig).name} at t=")
    assert "prev.partial" in line
    s = json.loads((part / "summary.json").read_text())
    assert s["complete"] is False and s["error"].startswith(
        f"interrupted by {signal.Signals(sig).name}")
    assert snapshot(prev) == before


def test_four_concurrent_default_runs_get_four_directories(tmp_path):
    procs = [popen("run", TINY, "--no-progress", "--end", "8", "--fcd-period", "0.5",
                   *(("--v2v-loss", "0.5") if i % 2 else ()), cwd=tmp_path) for i in range(4)]
    for p in procs:
        out, err = p.communicate(timeout=300)
        assert p.returncode == 0, err
    dirs = sorted((tmp_path / "runs").iterdir())
    assert len(dirs) == 4 and not any(d.name.endswith(".partial") for d in dirs)
    for d in dirs:
        ET.parse(d / "fcd.xml")  # well-formed
        s = json.loads((d / "summary.json").read_text())
        assert s["complete"] is True
        csv_rows = len(pd.read_csv(d / "timeseries.csv"))
        assert csv_rows == len(pd.read_parquet(d / "timeseries.parquet")) == s["n_samples"]
        assert json.loads((d / "config.json").read_text())["run"]["out"] == str(
            Path("runs") / d.name)
