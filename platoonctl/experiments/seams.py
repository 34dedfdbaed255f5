"""The three seams to the other parts of platoonctl: DRL rollout, oracle, SUMO run.

Every experiment reaches the DRL policy, the oracle and the SUMO co-simulation only through the
functions here, one each, so that a change in those APIs is fixed in one place:

- ``_drl_actions``  -> ``platoonctl.train.evaluation.rollout_policy`` + ``platoonctl.policy.drl.load_policy`` (branch drl)
- ``_oracle``       -> ``platoonctl.core.oracle.solve_oracle``                           (branch oracle)
- ``_run_sumo``     -> the ``platoonctl run`` command                                     (branch sumo)

``available(name)`` says whether a seam's target is importable, with a one-line reason when it
is not; experiments then skip that column and say so instead of failing.
"""

from __future__ import annotations

import importlib
import importlib.util
from functools import lru_cache
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from platoonctl.core import MetricConfig, RewardConfig, TopologyConfig

_TARGETS: dict[str, tuple[tuple[str, str], ...]] = {
    "drl": (("platoonctl.policy.drl", "load_policy"),
            ("platoonctl.train.evaluation", "rollout_policy")),
    "oracle": (("platoonctl.core.oracle", "solve_oracle"),),
    "sumo": (("platoonctl.commands.run", "register"), ("platoonctl.sumo.adapter", "__name__")),
}


def available(name: str) -> tuple[bool, str]:
    """(True, "") when the seam's target API can be imported, else (False, why)."""
    for mod, attr in _TARGETS[name]:
        try:
            if importlib.util.find_spec(mod) is None:
                return False, f"module {mod} not present (its branch is not merged)"
            m = importlib.import_module(mod)
        except ImportError as exc:
            return False, f"cannot import {mod} ({exc})"
        if not hasattr(m, attr):
            return False, f"{mod} has no {attr}"
    return True, ""


# --------------------------------------------------------------------------- DRL (branch drl)


@lru_cache(maxsize=4)
def _load_policy(path: str, identity: str) -> Any:
    """The loaded policy, memoised by its path and content identity (policy_identity: weights
    and sidecar, so a changed threshold alone is a new policy)."""
    from platoonctl.policy.drl import load_policy

    return load_policy(path)


def policy_rounds(policy: Any) -> int:
    """Decision rounds K the policy was trained with (sidecar ``training_args.rounds``)."""
    meta = getattr(policy, "meta", {}) or {}
    for d in (meta.get("training_args", {}), meta, meta.get("env", {})):
        if isinstance(d, dict) and isinstance(d.get("rounds"), int) and d["rounds"] >= 1:
            return int(d["rounds"])
    from platoonctl.train.env import EnvConfig

    return EnvConfig().rounds


def _drl_actions(
    types: NDArray[np.int8], policy_path: str | Path, topo_cfg: TopologyConfig, v_e: float
) -> NDArray[np.int8]:
    """(E, N) types -> (E, N) 0/1 join actions of the DRL policy in its last decision round.

    SEAM (branch drl): ``platoonctl.train.evaluation.rollout_policy(act, types, EvalSetting)``
    runs the policy's K rounds as in training (round 0 sees no platoons, each next round the
    topology of the round before) and returns (final topology, final actions); K comes from
    the policy's sidecar, so evaluation and training cannot drift apart.
    """
    from platoonctl.policy.identity import policy_identity
    from platoonctl.train.evaluation import EvalSetting, rollout_policy

    p = Path(policy_path)
    policy = _load_policy(str(p), policy_identity(p))
    setting = EvalSetting(v_e=v_e, rounds=policy_rounds(policy), topology=topo_cfg)
    _, act = rollout_policy(policy.act, np.asarray(types, dtype=np.int8), setting)
    return np.asarray(act, dtype=np.int8)


# --------------------------------------------------------------------------- oracle (branch oracle)


def _oracle(
    types: NDArray[np.int8],
    topo_cfg: TopologyConfig,
    metric_cfg: MetricConfig,
    reward_cfg: RewardConfig,
) -> NDArray[np.int8]:
    """(E, N) types -> (E, N) 0/1 actions maximising the reward (exact optimum per sequence).

    SEAM (branch oracle): ``solve_oracle(types, topo_cfg, metric_cfg, reward_cfg)`` is batched
    over sequences and returns an ``OracleResult`` with ``actions``; the metrics are recomputed
    from the actions by the core, like every other policy's.
    """
    from platoonctl.core.oracle import solve_oracle

    res = solve_oracle(np.asarray(types, dtype=np.int8), topo_cfg, metric_cfg, reward_cfg)
    return np.asarray(res.actions, dtype=np.int8)


# --------------------------------------------------------------------------- SUMO (branch sumo)


def _run_sumo(
    scenario: str | Path,
    policy: str,
    dynamics: str,
    seed: int,
    out_dir: str | Path,
    extra_args: tuple[str, ...] = (),
) -> Path:
    """Run one SUMO co-simulation with ``platoonctl run`` in this process -> its run directory.

    SEAM (branch sumo): the command line is the stable interface
    ``platoonctl run SCENARIO --policy P --dynamics D --seed N --out DIR``; the run directory
    holds summary.json, the time series and config.json.  Called in a worker process (the
    executor uses spawn), so each run has its own libsumo.
    """
    from platoonctl.cli import main

    out = Path(out_dir)
    argv = [
        "run", str(scenario), "--policy", policy, "--dynamics", dynamics, "--seed", str(seed),
        "--out", str(out), "--overwrite", "--no-progress", *extra_args,
    ]
    import contextlib
    import os

    # the run's printed summary goes to a file in its run dir, not into the progress bars;
    # the run writes OUT.partial/ and renames it to OUT when complete (docs/errors.md)
    out.parent.mkdir(parents=True, exist_ok=True)
    log_path = out.with_name(out.name + ".stdout.log")
    with log_path.open("w") as log, contextlib.redirect_stdout(log):
        rc = main(argv)
    if rc in (130, 143):  # SIGINT/SIGTERM reached the run: pass the interruption on
        from platoonctl.errors import Interrupted

        raise Interrupted(rc - 128)
    if rc != 0:
        raise RuntimeError(f"platoonctl {' '.join(argv)} exited with {rc} "
                           f"(see {out}.partial/summary.json)")
    os.replace(log_path, out / "run_stdout.log")
    return out
