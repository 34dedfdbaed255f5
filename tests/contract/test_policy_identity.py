"""Issue 20, item 1: a policy's identity is its whole content (weights + sidecar), however it is
named, in every cache key and run identity.

Table-driven: (change: thresholds only / weights only / model profile only) x (spelling:
stem, .safetensors, .json) x (experiment), each asserting that the change is a recomputation
and that the unchanged policy is a cache hit."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from platoonctl.policy.base import POLICY_DIR
from platoonctl.policy.identity import policy_identity
from tests.contract._contract import cli

SRC = POLICY_DIR / "drl_v1_ve20.87"


def _copy(t: Path) -> Path:
    stem = t / "pol"
    for ext in (".safetensors", ".json"):
        shutil.copy(SRC.with_name(SRC.name + ext), stem.with_name(stem.name + ext))
    return stem


def _side(stem: Path, edit) -> None:
    p = stem.with_name(stem.name + ".json")
    d = json.loads(p.read_text())
    edit(d)
    p.write_text(json.dumps(d, indent=1))


def thresholds(stem: Path) -> None:  # deployment threshold only: the weights are untouched
    _side(stem, lambda d: d.__setitem__("join_threshold", 0.97))


def weights(stem: Path) -> None:  # one weight only: the sidecar is untouched
    from safetensors.numpy import load, save

    p = stem.with_name(stem.name + ".safetensors")
    t = load(p.read_bytes())
    t["layers.2.bias"] = (t["layers.2.bias"] - 3.0).astype(np.float32)
    p.write_bytes(save(t, metadata={"format": "platoonctl-drl-actor"}))


def profile(stem: Path) -> None:  # a model profile recorded in the sidecar (issue: profiles)
    _side(stem, lambda d: d.__setitem__("model_profile", {"name": "calibrated",
                                                          "sha256": "ab" * 32}))


CHANGES = {"thresholds": thresholds, "weights": weights, "profile": profile}
SPELLINGS = {"stem": "", "safetensors": ".safetensors", "json": ".json"}


def _spell(stem: Path, how: str) -> str:
    return str(stem) + SPELLINGS[how]


# ------------------------------------------------------------------------ the function itself


def test_one_identity_for_every_spelling():
    ids = {policy_identity(SRC.with_name(SRC.name + e)) for e in ("", ".safetensors", ".json")}
    assert ids == {policy_identity("drl-ve20.87")} and len(next(iter(ids))) == 64


@pytest.mark.parametrize("change", CHANGES)
@pytest.mark.parametrize("spelling", SPELLINGS)
def test_every_change_is_another_identity(tmp_path, change, spelling):
    stem = _copy(tmp_path)
    before = policy_identity(_spell(stem, spelling))
    CHANGES[change](stem)
    after = policy_identity(_spell(stem, spelling))
    assert after != before
    assert after == policy_identity(_spell(stem, "json")) == policy_identity(stem)


def test_formatting_and_records_are_not_the_policy(tmp_path):
    stem = _copy(tmp_path)
    before = policy_identity(stem)
    _side(stem, lambda d: d.__setitem__("evaluation", {"anything": 1}))  # evaluate --record
    assert policy_identity(stem) == before  # a record about the policy; json re-indented too


# ------------------------------------------------------------------------ every experiment

SMALL = ("--workers", "1", "--no-progress")
EXPERIMENTS = {
    "generalization": ["generalization", "--trials", "6", "--n", "20", "--chunk", "6",
                       "--policies", "drl,ps2"],
    "sensitivity": ["sensitivity", "--v-values", "20.87", "--l-values", "none", "--sequences",
                    "3", "--n", "20", "--policies", "drl,ps2"],
    "faults": ["faults", "--losses", "0,0.2", "--sequences", "3", "--n", "20", "--no-sumo",
               "--policies", "drl,ps2"],
}


def _computed(out: Path, name: str) -> int:
    return json.loads((out / name / "summary.json").read_text())["executor"]["computed"]


# generalization: every change through every spelling; the others: every change, each
# through another spelling (the spellings meet the same policy_identity call)
CASES = [("generalization", sp, ch) for sp in SPELLINGS for ch in CHANGES] + [
    (exp, sp, ch) for exp in ("sensitivity", "faults")
    for sp, ch in zip(SPELLINGS, CHANGES, strict=True)]


@pytest.mark.parametrize("exp, spelling, change", CASES, ids=["-".join(c) for c in CASES])
def test_experiments_recompute_a_changed_policy(tmp_path, capsys, exp, spelling, change):
    stem, out = _copy(tmp_path), tmp_path / "out"
    argv = [*EXPERIMENTS[exp], "--policy", _spell(stem, spelling), "--out", out, *SMALL]
    assert cli("experiment", *argv) == 0
    n_drl = _computed(out, exp)
    assert cli("experiment", *argv) == 0 and _computed(out, exp) == 0  # unchanged: all cached
    CHANGES[change](stem)
    assert cli("experiment", *argv) == 0
    capsys.readouterr()
    # recomputed; where a task holds one strategy only the DRL's (the references' stay cached)
    assert 0 < _computed(out, exp) <= n_drl
    if exp != "sensitivity":  # a sensitivity task holds every strategy of its point
        assert _computed(out, exp) < n_drl


@pytest.mark.parametrize("change", CHANGES)
@pytest.mark.parametrize("spelling", SPELLINGS)
def test_disturbance_run_identity_follows_the_content(tmp_path, spelling, change):
    """The SUMO run directories are named by the identity: a changed policy is a new run."""
    from platoonctl.experiments import dist_design
    from platoonctl.experiments import disturbance as D

    stem = _copy(tmp_path)
    cfg = D.DisturbanceConfig(penetrations=(0.1,), replications=1, policies=("drl", "ps2"),
                              policy_file=_spell(stem, spelling),
                              scenarios_dir=str(dist_design.default_scenarios_dir()))

    def runs() -> dict[str, str]:
        return {pol: t.config["run_dir"] for _d, _p, pol, _r, t in D.make_tasks(cfg, tmp_path)}

    before = runs()
    CHANGES[change](stem)
    after = runs()
    assert after["drl"] != before["drl"] and after["ps2"] == before["ps2"]


def test_report_and_evaluate_record_the_identity(tmp_path, capsys):
    from platoonctl.experiments import report as R
    from platoonctl.experiments.executor import ExecOptions

    stem = _copy(tmp_path)
    opts = ExecOptions(workers=1, progress=False)
    s1 = R.run_training_eval(tmp_path / "o", str(stem) + ".json", opts, sequences=3, n_veh=20)
    thresholds(stem)
    s2 = R.run_training_eval(tmp_path / "o", str(stem) + ".json", opts, sequences=3, n_veh=20)
    assert s1["config"]["policy_identity"] != s2["config"]["policy_identity"]
    assert s2["metrics"] != s1["metrics"]  # recomputed, not the old table
    assert cli("evaluate", "--policy", str(stem) + ".safetensors", "--seeds", "2", "--n", "20",
               "--no-oracle", "--out", tmp_path / "ev", "--record") == 0
    capsys.readouterr()
    doc = json.loads((tmp_path / "ev" / "evaluation.json").read_text())
    assert doc["policy_identity"] == policy_identity(stem)  # --record does not change it
    rec = json.loads(stem.with_name("pol.json").read_text())["evaluation"]
    assert rec["policy_identity"] == doc["policy_identity"]
