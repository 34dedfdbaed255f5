"""``platoonctl train --env sumo``: PPO-CTDE through the SUMO workers on the tiny scenario,
fresh and fine-tuned from a shipped policy; the sidecar says where it was trained; a resume
continues the log exactly; --ray without a cluster is one line."""

from __future__ import annotations

import csv
import json
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
#: tiny, 2 rounds of 15 s, 2 workers, 4 episodes per iteration
BASE = ["train", "--env", "sumo", "--scenario", "tiny", "--rounds", "2", "--round", "15",
        "--workers", "2", "--episodes-per-iter", "4", "--orders", "2", "--val-every", "1",
        "--val-episodes", "2", "--no-progress"]


def _cli(*argv: str) -> int:
    sys.path.insert(0, str(ROOT / "tests" / "sumo"))
    from _sumo_helpers import cli

    return cli(*argv)


def _rows(d: Path) -> list[dict[str, str]]:
    with (d / "progress.csv").open(newline="") as f:
        return list(csv.DictReader(f))


def test_fine_tune_writes_the_sidecar_and_resumes_exactly(tmp_path: Path) -> None:
    out = tmp_path / "ft"
    init = ["--init", "drl-sumo-analytic", "--fallback", "drl-sumo-analytic"]
    assert _cli(*BASE, *init, "--iterations", "1", "--out", str(out)) == 0
    meta = json.loads((out / "policy.json").read_text())
    t = meta["trained_in"]
    assert t["env"] == "sumo" and t["scenarios"] == ["tiny"] and t["dynamics"] == "sumo"
    assert t["init"]["label"] == "drl-sumo-analytic" and meta["obs_version"] == 2
    assert meta["model_profile"]["name"] == "sumo" and meta["hidden"] == [64, 64]
    assert (out / "curves.png").is_file() and (out / "checkpoint.pt").is_file()
    # resume to 2 iterations == a straight 2-iteration run (same rows, tolerance-free: one
    # machine, the same processes' arithmetic)
    assert _cli(*BASE, *init, "--iterations", "2", "--out", str(out), "--resume") == 0
    straight = tmp_path / "straight"
    assert _cli(*BASE, *init, "--iterations", "2", "--out", str(straight)) == 0
    keys = ("reward", "r_capacity", "r_stability", "join_rate", "val_reward", "policy_loss")
    got, want = _rows(out), _rows(straight)
    assert len(got) == len(want) == 2
    assert [[r[k] for k in keys] for r in got] == [[r[k] for k in keys] for r in want]


def test_ray_flag_without_a_cluster_is_one_line(tmp_path: Path, capsys) -> None:
    rc = _cli(*BASE, "--ray", "127.0.0.1:1", "--out", str(tmp_path / "r"))
    err = capsys.readouterr().err
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert rc == 2 and len(lines) == 1 and lines[0].startswith("platoonctl train: error: ray:")
    assert not (tmp_path / "r").exists()
