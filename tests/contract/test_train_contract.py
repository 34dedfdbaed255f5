"""``platoonctl train``: output directory, --resume/--overwrite, checkpoints, signals (issue 13).

Each error case asserts exit code 2, exactly one stderr line, no traceback, and that the
previous training is byte-identical afterwards."""

from __future__ import annotations

import csv
import pickle
import shutil
import signal
from pathlib import Path

import pytest

from tests.contract._contract import cli, interrupt, one_error_line, popen, snapshot, wait_for

TINY = ("--n", "20", "--episodes-per-iter", "2", "--rounds", "2", "--val-episodes", "2",
        "--threads", "1", "--no-progress")


@pytest.fixture(scope="module")
def previous(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("prev") / "prev"
    assert cli("train", "--out", out, "--iterations", "3", *TINY) == 0
    return out



def _ckpt(content: bytes | None):
    def make(t: Path, p: Path) -> list:
        d = t / "bad"
        d.mkdir()
        shutil.copy(p / "args.json", d / "args.json")
        if content is not None:
            (d / "checkpoint.pt").write_bytes(content)
        return ["--out", d, "--resume"]
    return make


def _truncated(t: Path, p: Path) -> list:
    argv = _ckpt(b"")(t, p)
    (t / "bad" / "checkpoint.pt").write_bytes((p / "checkpoint.pt").read_bytes()[:300])
    return argv


CASES = [
    ("existing-out", lambda t, p: ["--out", p], "already holds a result"),
    ("existing-out-names-resume", lambda t, p: ["--out", p], "or --resume"),
    ("resume-nothing", lambda t, p: ["--out", t / "none", "--resume"], "nothing to resume"),
    ("resume-no-checkpoint", _ckpt(None), "no checkpoint to resume from"),
    ("resume-truncated", _truncated, "truncated or not a torch file"),
    ("resume-empty", _ckpt(b""), "empty file"),
    ("resume-random", _ckpt(bytes(range(256)) * 20), "unreadable checkpoint"),
    ("resume-pickle", _ckpt(pickle.dumps({"iteration": 3})), "pickle (refused)"),
    ("resume-other-settings", lambda t, p: ["--out", p, "--resume", "--lr", "0.1"],
     "settings differ from the checkpointed run: lr"),
    ("resume-other-algo", lambda t, p: ["--out", p, "--resume", "--algo", "ippo"],
     "is a ppo checkpoint, not ippo"),
    ("resume-and-overwrite", lambda t, p: ["--out", p, "--resume", "--overwrite"],
     "exclude each other"),
    ("unwritable-out", lambda t, p: ["--out", p / "args.json" / "x"], "cannot create"),
    ("unwritable-export", lambda t, p: ["--out", t / "n", "--export", p / "args.json" / "pol"],
     "export: cannot create"),
    ("resume-without-out", lambda t, p: ["--resume"], "give --out DIR"),
    ("bad-value", lambda t, p: ["--out", t / "n", "--iterations", "0"], "iterations"),
]


@pytest.mark.parametrize("make, match", [c[1:] for c in CASES], ids=[c[0] for c in CASES])
def test_train_error_cases(prev: Path, tmp_path: Path, capsys, monkeypatch, make, match):
    monkeypatch.chdir(tmp_path)  # a default output would land here
    before = snapshot(prev)
    argv = make(tmp_path, prev)
    bad = snapshot(tmp_path / "bad") if (tmp_path / "bad").exists() else None
    rc = cli("train", "--iterations", "3", *TINY, *argv)
    out, err = capsys.readouterr()
    assert rc == 2, err
    one_error_line(err, match)
    assert out == ""  # nothing was trained
    assert snapshot(prev) == before
    if bad is not None:
        assert snapshot(tmp_path / "bad") == bad
    assert {p.name for p in tmp_path.iterdir()} <= {"prev", "bad"}


def _rows(d: Path) -> list[dict]:
    with (d / "progress.csv").open() as f:
        return list(csv.DictReader(f))


def test_default_out_is_new_each_time(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    for _ in range(2):
        assert cli("train", "--iterations", "1", *TINY) == 0
    capsys.readouterr()
    dirs = sorted((tmp_path / "runs").iterdir())
    assert len(dirs) == 2 and all(d.name.startswith("ppo_") for d in dirs)
    import json

    for d in dirs:  # args.json names the final directory (as given), not the .partial one
        assert json.loads((d / "args.json").read_text())["out"] == f"runs/{d.name}"


def test_overwrite_replaces_and_resume_continues(prev: Path, capsys):
    assert len(_rows(prev)) == 3
    assert cli("train", "--out", prev, "--iterations", "1", "--overwrite", *TINY) == 0
    assert len(_rows(prev)) == 1
    assert cli("train", "--out", prev, "--iterations", "2", "--resume", *TINY) == 0
    capsys.readouterr()
    assert [r["iteration"] for r in _rows(prev)] == ["0", "1"]
    assert sorted(p.name for p in prev.parent.iterdir()) == ["prev"]


@pytest.mark.parametrize("sig, code", [(signal.SIGTERM, 143), (signal.SIGINT, 130)])
def test_signal_writes_a_checkpoint_then_resume_finishes(tmp_path, sig, code, capsys):
    out = tmp_path / "t"
    part = tmp_path / "t.partial"
    proc = popen("train", "--out", out, "--iterations", "100000", *TINY, cwd=tmp_path)
    wait_for(lambda: (part / "progress.csv").exists() and len(_rows(part)) >= 2, proc)
    rc, _o, err = interrupt(proc, sig)
    assert rc == code, err
    one_error_line(err, f"interrupted by {signal.Signals(sig).name}; partial outputs kept in")
    assert (part / "checkpoint.pt").is_file() and not out.exists()
    assert '"complete": false' in (part / "status.json").read_text()
    done = len(_rows(part))
    from platoonctl.train.common import load_checkpoint

    it = int(load_checkpoint(part / "checkpoint.pt")["iteration"])
    assert it >= done - 1 >= 1  # the final checkpoint, not only the periodic one (every 10)
    assert cli("train", "--out", out, "--iterations", str(done + 1), "--resume", *TINY) == 0
    capsys.readouterr()
    assert len(_rows(out)) == done + 1 and not part.exists()
    assert not (out / "status.json").exists()
