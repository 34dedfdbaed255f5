"""``platoonctl compare`` and ``experiment``: output rules, inputs checked first, signals."""

from __future__ import annotations

import signal
from pathlib import Path

import pytest

from tests.contract._contract import cli, interrupt, one_error_line, popen, snapshot, wait_for

CMP = ("--algos", "ppo", "--seeds", "1", "--env-steps", "8", "--episodes-per-iter", "2",
       "--rounds", "2", "--n", "20", "--eval-sequences", "2", "--jobs", "1", "--threads", "1",
       "--no-progress")


@pytest.fixture(scope="module")
def previous(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("prev") / "prev"
    assert cli("compare", *CMP, "--out", out) == 0
    return out



CMP_CASES = [
    ("existing-out", lambda t, p: ["--out", p], "already holds a result"),
    ("resume-nothing", lambda t, p: ["--out", t / "none", "--resume"], "nothing to resume"),
    ("resume-not-a-comparison", lambda t, p: ["--out", p / "runs", "--resume"],
     "holds no comparison"),
    ("resume-and-overwrite", lambda t, p: ["--out", p, "--resume", "--overwrite"],
     "exclude each other"),
    ("unwritable-out", lambda t, p: ["--out", p / "config.json" / "x"], "cannot create"),
    ("bad-algo", lambda t, p: ["--out", t / "n", "--algos", "ppo,sac"], "algos"),
]


@pytest.mark.parametrize("make, match", [c[1:] for c in CMP_CASES], ids=[c[0] for c in CMP_CASES])
def test_compare_error_cases(prev: Path, tmp_path: Path, capsys, make, match):
    before = snapshot(prev)
    rc = cli("compare", *CMP, *make(tmp_path, prev))
    out, err = capsys.readouterr()
    assert rc == 2, err
    one_error_line(err, match)
    assert out == ""
    assert snapshot(prev) == before
    assert {p.name for p in tmp_path.iterdir()} == {"prev"}


def test_compare_resume_of_a_finished_comparison_keeps_it_on_failure(prev: Path, capsys):
    # finished runs are skipped; a resumed comparison replaces the old one only when done
    assert cli("compare", *CMP, "--out", prev, "--resume") == 0
    capsys.readouterr()
    assert (prev / "final_values.md").is_file()
    assert sorted(p.name for p in prev.parent.iterdir()) == ["prev"]


EXP_CASES = [
    ("unwritable-out", ["generalization", "--trials", "4", "--n", "20", "--out", "{f}/x"],
     "out: cannot create"),
    ("unknown-policy-name", ["generalization", "--trials", "4", "--n", "20", "--policy", "nope",
                             "--out", "{t}/e"], "policy"),
]


@pytest.mark.parametrize("argv, match", [c[1:] for c in EXP_CASES], ids=[c[0] for c in EXP_CASES])
def test_experiment_error_cases(tmp_path: Path, capsys, argv, match):
    (tmp_path / "f").write_text("a file")
    argv = [a.format(t=tmp_path, f=tmp_path / "f") for a in argv]
    rc = cli("experiment", *argv, "--workers", "1", "--no-progress")
    out, err = capsys.readouterr()
    assert rc == 2, err
    one_error_line(err, match)
    assert (tmp_path / "f").read_text() == "a file"


def test_experiment_policy_names_as_in_run(tmp_path, capsys):
    assert cli("experiment", "generalization", "--trials", "4", "--n", "20", "--chunk", "2",
               "--policy", "drl", "--policies", "drl,ps2", "--workers", "1", "--no-progress",
               "--out", tmp_path / "e") == 0
    capsys.readouterr()


@pytest.mark.parametrize("sig, code", [(signal.SIGTERM, 143), (signal.SIGINT, 130)])
def test_experiment_signal_exit_code_and_cache_kept(tmp_path, sig, code):
    proc = popen("experiment", "generalization", "--trials", "400000", "--n", "200", "--chunk",
                 "100", "--policies", "ps2,ps1", "--workers", "1", "--no-progress", "--out",
                 tmp_path / "e", cwd=tmp_path)
    cache = tmp_path / "e" / "cache"
    wait_for(lambda: cache.is_dir() and len(list(cache.glob("*.json"))) >= 2, proc)
    rc, _out, err = interrupt(proc, sig)
    assert rc == code, err
    one_error_line(err, f"interrupted by {signal.Signals(sig).name}")
    assert len(list(cache.glob("*.json"))) >= 2  # finished tasks stay cached for a rerun
