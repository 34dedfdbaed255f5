"""``drl`` is the generalist of the dynamics it runs under; runs say which, and warn on others."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest

from platoonctl.policy.base import (
    DRL_BY_DYNAMICS,
    dynamics_warning,
    profile_dynamics,
    resolve_policy,
    shipped_name,
    trained_policy_path,
)

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "sumo"))
from _sumo_helpers import TINY, cli  # noqa: E402


@pytest.mark.parametrize(("spec", "dynamics", "name"), [
    ("drl", "paper", "drl-paper"),
    ("drl", "sumo", "drl-sumo"),
    ("drl", None, "drl-sumo"),  # nothing said: SUMO's own dynamics, run's default
    ("drl-paper", "sumo", "drl-paper"),  # an explicit name is itself
    ("drl-general", "paper", "drl-general"),
    ("ps2", "paper", "ps2"),
])
def test_shipped_name(spec: str, dynamics: str | None, name: str) -> None:
    assert shipped_name(spec, dynamics) == name


@pytest.mark.parametrize("dynamics", sorted(DRL_BY_DYNAMICS))
def test_each_generalist_was_trained_on_the_profile_of_its_dynamics(dynamics: str) -> None:
    pol = resolve_policy("drl", dynamics)
    assert profile_dynamics(pol.meta.get("model_profile")) == dynamics
    assert pol.obs_version == 2
    assert trained_policy_path("drl", dynamics).name == DRL_BY_DYNAMICS[dynamics].replace(
        "-", "_") + ".safetensors"
    assert dynamics_warning(pol.meta, dynamics, "drl") is None
    other = "sumo" if dynamics == "paper" else "paper"
    assert f"runs under {other} dynamics" in dynamics_warning(pol.meta, other, "drl")


@pytest.mark.parametrize(("record", "dynamics"), [
    (None, "paper"),  # trained before profiles existed: the paper's model
    ({"name": "paper", "analytic": True}, "paper"),
    ({"name": "sumo", "analytic": False}, "sumo"),
    ({"name": "my_trucks", "analytic": False}, "sumo"),  # a user's calibrated profile
])
def test_profile_dynamics(record: dict | None, dynamics: str) -> None:
    assert profile_dynamics(record) == dynamics


@pytest.mark.parametrize(("policy", "dynamics", "name", "warned"), [
    ("drl", "sumo", "drl-sumo", False),
    ("drl", "paper", "drl-paper", False),
    ("drl-general", "sumo", "drl-general", True),  # a paper-model policy in SUMO's laws
])
def test_run_names_the_policy_it_used(tmp_path: Path, policy: str, dynamics: str, name: str,
                                      warned: bool) -> None:
    out = tmp_path / "r"
    assert cli("run", str(TINY / "scenario.sumocfg"), "--policy", policy, "--dynamics",
               dynamics, "--end", "20", "--fcd-period", "0", "--out", str(out)) == 0
    s = json.loads((out / "summary.json").read_text())
    used = s["policy_used"]
    assert used["name"] == name and used["given"] == policy
    assert used["matches_dynamics"] is not warned
    assert used["trained_for_dynamics"] == ("paper" if name != "drl-sumo" else "sumo")
    hits = [w for w in s["warnings"] if "was trained on model profile" in w]
    assert len(hits) == int(warned)


def test_a_builtin_rule_has_no_policy_record(tmp_path: Path) -> None:
    out = tmp_path / "r"
    assert cli("run", str(TINY / "scenario.sumocfg"), "--policy", "ps2", "--end", "10",
               "--fcd-period", "0", "--out", str(out)) == 0
    assert json.loads((out / "summary.json").read_text())["policy_used"] is None


def test_disturbance_grid_gives_each_dynamics_its_generalist() -> None:
    from platoonctl.experiments.disturbance import DisturbanceConfig, drl_policies, policy_for

    notes: list[str] = []
    first, by_dyn = drl_policies("drl", ("sumo", "paper"), notes)
    cfg = DisturbanceConfig(dynamics=("sumo", "paper"), policy_file=first,
                            policy_by_dynamics=by_dyn)
    assert Path(policy_for(cfg, "sumo")).name == "drl_sumo.safetensors"
    assert Path(policy_for(cfg, "paper")).name == "drl_paper.safetensors"
    assert notes == []
    notes = []
    first, by_dyn = drl_policies("drl-paper", ("sumo", "paper"), notes)  # one file for both
    assert by_dyn == () and Path(first).name == "drl_paper.safetensors"
    assert len(notes) == 1 and "runs under sumo dynamics" in notes[0]


@pytest.mark.parametrize(("model", "name"), [("paper", "drl-paper"), ("sumo", "drl-sumo")])
def test_evaluate_scores_the_generalist_of_its_model(tmp_path: Path, model: str,
                                                     name: str) -> None:
    out = tmp_path / "e"
    assert cli("evaluate", "--policy", "drl", "--model", model, "--seeds", "2", "--n", "30",
               "--no-oracle", "--v-ref", "20.5", "--out", str(out)) == 0
    doc = json.loads((out / "evaluation.json").read_text())
    assert doc["policy_spec"] == name
    assert Path(doc["policy"]).name == name.replace("-", "_") + ".safetensors"
    assert not [w for w in doc["warnings"] if "trained on model profile" in w]
