"""The training loop shared by the IPPO and MADDPG trainers (PPO-CTDE has its own in ppo.py).

Same outputs and guarantees as ``platoonctl.train.ppo.train``, built on ``platoonctl.train.common``:

* ``args.json`` (the resolved settings), ``progress.csv`` (one flushed row per iteration, the
  PPO columns plus ``env_steps`` and the algorithm's own), ``curves.png``, ``checkpoint.pt``
  (atomic: temp file + ``os.replace``, loaded with ``weights_only=True``), and the exported actor
  ``policy.safetensors`` + ``policy.json`` (``platoonctl.policy.drl`` format, so ``evaluate`` and
  ``run --policy`` take it);
* validation of the deterministic policy every ``val_every`` iterations (PPO-CTDE's
  ``validate`` on its separate stream), ``policy.*`` = best validated, ``policy_last.*`` = last;
* ``resume=True`` continues from ``checkpoint.pt`` bit for bit (the checkpoint holds the
  networks, optimizers, target networks, replay buffer and both RNG states); Ctrl-C writes the
  last completed iteration's checkpoint.

An *environment step* here is one decision round of one sequence (an episode of K rounds is K
steps); every trainer consumes ``episodes_per_iter * rounds`` of them per iteration, which is
what the comparison holds equal.
"""

from __future__ import annotations

import copy
import dataclasses
import json
from collections.abc import Callable
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from platoonctl import atomic
from platoonctl.core.analytic_metrics import RewardConfig
from platoonctl.core.sampling import Penetration
from platoonctl.core.topology import TopologyConfig
from platoonctl.train import common
from platoonctl.train.env import EnvConfig

#: metrics copied from the final round's info into every log row (per-episode mean)
ROW_METRICS = (
    "reward", "r_capacity", "r_stability", "r_penalty", "capacity", "capacity_base", "gh",
    "gh_base", "mean_size", "mean_size_base", "max_size", "max_size_base", "n_platoons",
    "n_platoons_base", "join_rate",
)


def env_config_of(a: Any) -> EnvConfig:
    """EnvConfig from any Args with the PPO-CTDE environment fields (the same mapping)."""
    return EnvConfig(
        n_episodes=a.episodes_per_iter,
        n_vehicles=a.n_vehicles,
        rounds=a.rounds,
        penetration=Penetration(a.p_cav, a.p_chv, a.p_av, a.p_hv),
        random_penetration=a.random_penetration,
        v_e=a.v_e,
        topology=TopologyConfig("ps2", a.l_max, a.comm_range_m, a.bridging),
        reward=RewardConfig(),
    )


def episode_row(infos: list[dict[str, np.ndarray]], rewards: np.ndarray, n_decisions: int,
                episodes: np.ndarray | None = None) -> dict[str, float]:
    """Log row of one rollout: final-round metrics (mean over the selected ``episodes``, a
    boolean (E,) mask; all if None), return, decisions."""
    fin = infos[-1]
    sel = np.ones(rewards.shape[1], bool) if episodes is None or not episodes.any() else episodes
    row = {k: float(np.mean(fin[k][sel])) for k in ROW_METRICS if k in fin}
    row["penalty_rate"] = float(np.mean(fin["r_penalty"][sel] < 0))
    row["episode_return"] = float(rewards[:, sel].sum(axis=0).mean())
    row["agent_decisions"] = float(n_decisions)
    return row


class Trainer(Protocol):
    """What ``run`` drives: one algorithm's state and its iteration."""

    algo: str  # name written to the policy sidecar
    log_fields: tuple[str, ...]
    actor: Any  # the shared torch actor (validated and exported)

    def iteration(self) -> dict[str, float]: ...
    def state_dict(self) -> dict[str, Any]: ...
    def load_state_dict(self, state: dict[str, Any]) -> None: ...
    def actor_layers(self) -> tuple[list[np.ndarray], list[np.ndarray]]: ...


def run(args: Any, make: Callable[[], Trainer], title: str) -> Path:
    """Train ``make()``'s algorithm for ``args.iterations``; returns the output folder.

    As PPO-CTDE: every ``val_every`` iterations the deterministic policy is validated on
    ``val_episodes`` sequences of a separate stream (``ppo.validate``, ``ppo.VAL_STREAM``);
    ``policy.*`` is the best validated policy if ``select_best``, ``policy_last.*`` the last.
    """

    from platoonctl.train import ppo
    from platoonctl.train.env import draw_types
    from platoonctl.train.evaluation import EvalSetting, scheme_metrics

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    common.make_deterministic(args.threads)
    common.start_record(out, args.threads)  # before any work: the commit training starts from
    tr = make()
    cfg = args.env_config()
    vrng = np.random.default_rng(np.random.SeedSequence([args.seed, ppo.VAL_STREAM]))
    val_types = draw_types(vrng, cfg, args.val_episodes)
    val_setting = EvalSetting(args.v_e, args.rounds, cfg.topology, cfg.reward)
    val_base = scheme_metrics(val_types, "ps2", val_setting)
    best: dict[str, Any] = {"reward": -np.inf, "iteration": -1, "actor": None, "wall_s": 0.0}
    start, wall = 0, 0.0
    ckpt_path = out / "checkpoint.pt"
    if args.resume and ckpt_path.exists():
        ppo.check_resume_args(args, out / "args.json")
        ck = common.load_checkpoint(ckpt_path)
        if ck.get("algo") != tr.algo:
            raise ValueError(f"resume: {ckpt_path} is a {ck.get('algo')!r} checkpoint, not {tr.algo}")
        tr.load_state_dict(ck["trainer"])
        start, wall = int(ck["iteration"]), float(ck["wall_s"])
        best = {"reward": float(ck["best_reward"]), "iteration": int(ck["best_iteration"]),
                "actor": ck["best_actor"] or None, "wall_s": float(ck["best_wall_s"])}
    atomic.write_text(out / "args.json",
                      json.dumps({"algo": tr.algo, **dataclasses.asdict(args)}, indent=2))
    log = common.CsvLog(out / "progress.csv", tr.log_fields, keep=start)
    args_json = json.dumps({"algo": tr.algo, **dataclasses.asdict(args)})
    steps_per_iter = args.episodes_per_iter * args.rounds

    def snapshot(it: int, wall_s: float) -> dict[str, Any]:
        return {"algo": tr.algo, "trainer": copy.deepcopy(tr.state_dict()),
                "iteration": it, "wall_s": wall_s, "best_reward": float(best["reward"]),
                "best_iteration": int(best["iteration"]), "best_actor": best["actor"] or {},
                "best_wall_s": float(best["wall_s"]), "args_json": args_json}

    it, wall = common.run_iterations(
        desc=tr.algo, args=args, start=start, wall=wall, step=tr.iteration,
        validate=lambda: ppo.validate(tr.actor, val_types, val_setting, val_base),
        actor=tr.actor, best=best, snapshot=snapshot,
        export_last=lambda it, w: export(tr, args, out / "policy_last",
                                         {"iterations": it, "wall_s": w}),
        log=log, ckpt_path=ckpt_path, steps_per_iter=steps_per_iter,
    )
    info: dict[str, Any] = {"iterations": it, "wall_s": wall}
    export(tr, args, out / "policy_last", info)
    if args.select_best and best["actor"] is not None:
        tr.actor.load_state_dict(best["actor"])  # after the last checkpoint: it keeps the last
        info = {**info, "selected": "best validation reward",
                "selected_iteration": best["iteration"], "selected_wall_s": best["wall_s"],
                "val_reward": best["reward"], "val_episodes": args.val_episodes}
    export(tr, args, out / "policy", info)
    if getattr(args, "plot", True):
        common.plot_curves(out / "progress.csv", out / "curves.png", title)
    return out


def export(tr: Trainer, args: Any, stem: Path, extra: dict[str, Any]) -> Path:
    """The deterministic actor (join iff P(join) > 0.5) in the platoonctl.policy.drl format."""
    from platoonctl.policy.drl import save_policy

    w, b = tr.actor_layers()
    meta = {
        "algo": tr.algo,
        "training_args": dataclasses.asdict(args),
        "training": extra,
        "git_sha": common.start_sha(stem.parent),
        "reproducibility": common.run_record(stem.parent),
        "obs_version_trained": 1,
    }
    return save_policy(stem, w, b, meta)
