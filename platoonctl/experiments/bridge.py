"""The experiments' bridge to the rest of platoonctl: a DRL policy's decisions, the oracle's,
and one SUMO run, one function each, so that a change in those APIs is fixed in one place:

- ``_drl_rollout`` / ``_drl_actions`` -> ``platoonctl.train.evaluation.rollout_policy`` +
  ``platoonctl.policy.drl.load_policy``
- ``_oracle``       -> ``platoonctl.core.oracle.solve_oracle``
- ``_run_sumo``     -> ``platoonctl.sumo.runner.run`` (the runner's Python API, not the CLI)

``available(name)`` says whether a target is importable (the optional extras: torch for the
DRL, libsumo for SUMO), with a one-line reason when it is not; experiments then skip that
column and say so instead of failing.
"""

from __future__ import annotations

import importlib
import importlib.util
from functools import lru_cache
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from platoonctl.core import MetricConfig, RewardConfig, Topology, TopologyConfig
from platoonctl.policy.base import Policy

if TYPE_CHECKING:
    from platoonctl.core.profile import ModelProfile

_TARGETS: dict[str, tuple[tuple[str, str], ...]] = {
    "drl": (("platoonctl.policy.drl", "load_policy"),
            ("platoonctl.train.evaluation", "rollout_policy")),
    "sumo": (("platoonctl.sumo.runner", "run"), ("platoonctl.sumo.adapter", "__name__")),
}


def available(name: str) -> tuple[bool, str]:
    """(True, "") when the target API of ``name`` can be imported, else (False, why)."""
    for mod, attr in _TARGETS[name]:
        try:
            if importlib.util.find_spec(mod) is None:
                return False, f"module {mod} not present"
            m = importlib.import_module(mod)
        except ImportError as exc:
            return False, f"cannot import {mod} ({exc})"
        if not hasattr(m, attr):
            return False, f"{mod} has no {attr}"
    return True, ""


# --------------------------------------------------------------------------- DRL


@lru_cache(maxsize=4)
def _load_policy(path: str, identity: str) -> Any:
    """The loaded policy, memoised by its path and content identity (policy_identity: weights
    and sidecar, so a changed threshold alone is a new policy)."""
    from platoonctl.policy.drl import load_policy

    return load_policy(path)


def policy_rounds(policy: Policy) -> int:
    """Decision rounds K the policy was trained with (sidecar ``training_args.rounds``)."""
    if policy.trained_on is not None and policy.trained_on.rounds is not None:
        return policy.trained_on.rounds
    from platoonctl.train.env import EnvConfig

    return EnvConfig().rounds


def _drl_actions(
    types: NDArray[np.int8], policy_path: str | Path, topo_cfg: TopologyConfig, v_e: float,
    profile: ModelProfile | None = None,
) -> NDArray[np.int8]:
    """(E, N) types -> (E, N) 0/1 join actions of the DRL policy in its last decision round
    (``_drl_rollout``)."""
    return _drl_rollout(types, policy_path, topo_cfg, v_e, profile)[1]


def _drl_rollout(
    types: NDArray[np.int8], policy_path: str | Path, topo_cfg: TopologyConfig, v_e: float,
    profile: ModelProfile | None = None,
) -> tuple[Topology, NDArray[np.int8]]:
    """(E, N) types -> (the topology of the DRL policy's last decision round, its 0/1 join
    actions (E, N)).

    ``platoonctl.train.evaluation.rollout_policy(act, types, EvalSetting)``
    runs the policy's K rounds as in training (round 0 sees no platoons, each next round the
    topology of the round before) and returns (final topology, final actions); K comes from
    the policy's sidecar, so evaluation and training cannot drift apart.  ``profile``: the
    traffic model of the rounds (None: the paper's); a calibrated one puts the road each round
    is decided on at the last topology's equilibrium, as the SUMO controller measures it.
    """
    from platoonctl.policy.identity import policy_identity
    from platoonctl.train.evaluation import EvalSetting, rollout_policy

    p = Path(policy_path)
    policy = _load_policy(str(p), policy_identity(p))
    setting = EvalSetting(v_e=v_e, rounds=policy_rounds(policy), topology=topo_cfg,
                          profile=profile)
    topo, act = rollout_policy(policy.act, np.asarray(types, dtype=np.int8), setting)
    return topo, np.asarray(act, dtype=np.int8)


# --------------------------------------------------------------------------- oracle


def _oracle(
    types: NDArray[np.int8],
    topo_cfg: TopologyConfig,
    metric_cfg: MetricConfig,
    reward_cfg: RewardConfig,
) -> NDArray[np.int8]:
    """(E, N) types -> (E, N) 0/1 actions maximising the reward (exact optimum per sequence).

    ``solve_oracle(types, topo_cfg, metric_cfg, reward_cfg)`` is batched
    over sequences and returns an ``OracleResult`` with ``actions``; the metrics are recomputed
    from the actions by the core, like every other policy's.
    """
    from platoonctl.core.oracle import solve_oracle

    res = solve_oracle(np.asarray(types, dtype=np.int8), topo_cfg, metric_cfg, reward_cfg)
    return np.asarray(res.actions, dtype=np.int8)


# --------------------------------------------------------------------------- SUMO


def _run_sumo(
    scenario: str | Path,
    policy: str,
    dynamics: str,
    seed: int,
    out_dir: str | Path,
    settings: dict[str, Any] | None = None,
) -> Path:
    """Run one SUMO co-simulation (``platoonctl.sumo.runner.run``) in this process into
    ``out_dir`` -> ``out_dir`` (summary.json, the time series, config.json).

    ``settings`` are further RunConfig fields, JSON values (they are part of a task's
    identity); ``faults`` as ``FaultConfig.to_dict()``.  Called in a worker process (the
    executor uses spawn), so each run has its own libsumo.  The caller owns the directory's
    life cycle (a ``.partial`` it renames when complete).
    """
    from platoonctl.core.faults import FaultConfig
    from platoonctl.errors import Interrupted
    from platoonctl.sumo.runner import RunConfig, run

    out = Path(out_dir)
    kw = dict(settings or {})
    faults = FaultConfig(**kw.pop("faults")) if "faults" in kw else FaultConfig()
    cfg = RunConfig(scenario=Path(scenario), policy=policy, dynamics=dynamics, seed=seed,
                    out=out, faults=faults, **kw)
    try:
        res = run(cfg, progress=False, out_dir=out)
    except Interrupted:
        raise
    except KeyboardInterrupt:  # pass the interruption on as the executor expects it
        raise Interrupted() from None
    if not res.summary.get("complete"):
        raise RuntimeError(f"SUMO run {out} incomplete: {res.summary.get('error')} "
                           f"(see {out}/summary.json)")
    return out
