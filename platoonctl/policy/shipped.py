"""The shipped trained policies: their names, their files and which generalist ``drl`` stands
for under each dynamics (a leaf: policy/base.py's resolver and policy/identity.py use it)."""

from __future__ import annotations

from pathlib import Path

from platoonctl.errors import PolicyError
from platoonctl.resources import policies_dir

#: the shipped policies' folder (platoonctl.resources: a checkout's policies/ or the installed
#: package's copy, whatever the working directory)
POLICY_DIR = policies_dir()
#: names of the shipped trained policies -> file in POLICY_DIR
SHIPPED_POLICIES = {
    "drl-paper": "drl_paper.safetensors",  # generalist on the paper's analytic model
    "drl-sumo": "drl_sumo.safetensors",  # generalist on the profile of SUMO's own laws
    # the same weights with the thresholds of its analytic validation (drl-sumo's are SUMO's)
    "drl-sumo-analytic": "drl_sumo_analytic.safetensors",
    "drl-general": "drl_general.safetensors",  # the first generalist (issue 11; paper model)
    "drl-v1": "drl_v1.safetensors",  # PPO-CTDE at v_e = 20 m/s, 25 % each (the old "drl")
    "drl-ve20.87": "drl_v1_ve20.87.safetensors",
    "drl-v2-ve20.87": "drl_v2_ve20.87.safetensors",  # oracle BC + validated threshold
}


#: every name of a shipped policy: ``drl`` stands for DRL_BY_DYNAMICS[the run's dynamics]
SHIPPED_NAMES = ("drl", *SHIPPED_POLICIES)
#: the dynamics a model profile describes -> the generalist trained on it
DRL_BY_DYNAMICS = {"paper": "drl-paper", "sumo": "drl-sumo"}
#: ``drl`` where nothing says which dynamics will run: SUMO's own (run's default)
DEFAULT_DYNAMICS = "sumo"


def shipped_name(spec: str, dynamics: str | None = None) -> str:
    """The shipped policy a name stands for: ``drl`` -> the generalist of ``dynamics`` ("paper"
    or "sumo"; a profile's family, ``profile_dynamics``); every other name is itself."""
    if spec != "drl":
        return spec
    d = dynamics or DEFAULT_DYNAMICS
    if d not in DRL_BY_DYNAMICS:
        raise PolicyError(f"policy: drl: no shipped generalist for dynamics {d!r} (expected "
                          f"{', '.join(DRL_BY_DYNAMICS)})")
    return DRL_BY_DYNAMICS[d]



def shipped_policy_path(name: str, dynamics: str | None = None) -> Path:
    """Path of a shipped policy by name; PolicyError if it is not installed here."""
    name = shipped_name(name, dynamics)
    path = POLICY_DIR / SHIPPED_POLICIES[name]
    if not path.is_file():
        raise PolicyError(f"policy: {name}: shipped policy file {path} is not installed")
    return path
