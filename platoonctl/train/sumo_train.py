"""The SUMO side of PPO-CTDE (``train/ppo.py`` with ``env="sumo"``): one training loop, another env.

* the env: ``envs.workers.SumoVecEnv`` (W spawned SUMO workers in lock step); an iteration's
  ``episodes_per_iter`` episodes are ``episodes_per_iter / W`` groups of W, whose rollouts are
  merged into one (``merge``) before GAE and the update, exactly as one batch of the analytic
  env;
* the start: fresh, or ``init`` = a trained policy file whose weights the actor takes, with its
  deployment threshold at ``init_v_e`` folded into the output bias (so "P(join) > 0.5", what
  the exported policy deploys, is the init policy's own rule, and PPO samples around it);
* validation: the deterministic policy (P(join) > 0.5) on fixed draws of the validation stream,
  mean episode return (the measured reward summed over the rounds);
* the sidecar's ``trained_in``: the env, its scenarios, dynamics and the whole env config.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

import numpy as np
import torch

from platoonctl.envs.sumo_config import VAL_STREAM, Draw, SumoEnvConfig, draw_episode
from platoonctl.errors import PolicyError
from platoonctl.train.rollout import SharedRollout as Rollout

if TYPE_CHECKING:
    from platoonctl.envs.workers import SumoVecEnv

#: progress.csv columns of a SUMO training (the analytic LOG_FIELDS plus these)
SUMO_LOG_FIELDS = ("d_flow_pct", "d_sd_pct", "flow", "flow_base", "sd_int", "sd_int_base",
                   "n_agents")
#: the env info keys logged (mean over episodes, the final round's, or summed over rounds)
SUMO_ROW_KEYS = ("r_capacity", "r_stability", "flow", "flow_base", "join_rate", "n_agents")
#: curves.png of a SUMO training: (column, PS2 column or None, label)
SUMO_PANELS = (
    ("episode_return", None, "return [measured reward, % vs PS2]"),
    ("d_flow_pct", None, "flow vs PS2, last round [%]"),
    ("d_sd_pct", None, "speed-SD integral vs PS2 [% of PS2's]"),
    ("capacity", "capacity_base", "followers' flow, last round [veh/h]"),
    ("join_rate", None, "join rate"),
    ("n_agents", None, "agents per episode"),
)


def init_layers(path: str) -> tuple[list[np.ndarray], list[np.ndarray], dict[str, Any]]:
    """The weights, biases and sidecar (with ``label`` and ``identity``) of the policy file
    or shipped name ``path`` (PolicyError if it is no trained policy)."""
    from platoonctl.policy.base import resolve_policy

    pol = resolve_policy(path, "sumo")
    if not hasattr(pol, "weights"):
        raise PolicyError(f"init: {path} is not a trained policy (give a policy file or a "
                          "shipped drl-* name)")
    return ([np.asarray(w) for w in pol.weights], [np.asarray(b) for b in pol.biases],
            dict(getattr(pol, "meta", {}), label=pol.label, identity=pol.identity))


def init_threshold_logit(meta: dict[str, Any], v_e: float) -> float:
    """The init policy's deployment threshold at ``v_e`` as a logit (its per-v_e table, else
    ``join_threshold``; 0.5 -> 0)."""
    table = meta.get("join_threshold_by_ve")
    if table and int(meta.get("obs_version", 1)) >= 2:
        return float(np.interp(v_e, table["v_e"], table["logit"]))
    t = float(meta.get("join_threshold", 0.5))
    return float(math.log(t / (1.0 - t)))


def load_init(actor: torch.nn.Module, path: str, v_e: float) -> dict[str, Any]:
    """Copy the init policy into ``actor`` (shapes must match), its threshold folded into the
    output bias; returns the record for the sidecar."""
    w, b, meta = init_layers(path)
    lins = [m for m in actor.net if isinstance(m, torch.nn.Linear)]
    shapes = [tuple(x.shape) for x in w]
    if shapes != [tuple(m.weight.shape) for m in lins]:
        raise PolicyError(f"init: {path} has layers {shapes}, the actor "
                          f"{[tuple(m.weight.shape) for m in lins]} (match --hidden and "
                          "--obs-version to it)")
    z = init_threshold_logit(meta, v_e)
    with torch.no_grad():
        for m, wi, bi in zip(lins, w, b, strict=True):
            m.weight.copy_(torch.from_numpy(wi.astype(np.float32)))
            m.bias.copy_(torch.from_numpy(bi.astype(np.float32)))
        lins[-1].bias -= z
    return {"policy": str(path), "label": meta["label"], "identity": meta["identity"],
            "threshold_logit_folded": z, "at_v_e": v_e}


def val_draws(cfg: SumoEnvConfig, seed: int, n: int) -> list[Draw]:
    """The validation episodes: draws of the validation stream (never trained on)."""
    rng = np.random.default_rng(np.random.SeedSequence([seed, VAL_STREAM]))
    return [draw_episode(rng, cfg.with_(n_orders=None)) for _ in range(n)]


def validate(env: SumoVecEnv, actor: torch.nn.Module, draws: list[Draw]) -> dict[str, float]:
    """The deterministic policy (logit > 0) on ``draws``, W at a time: mean return and its
    capacity part."""
    W = env.n_episodes
    rets, caps = [], []
    for s in range(0, len(draws), W):
        chunk = draws[s : s + W]
        chunk = chunk + [chunk[-1]] * (W - len(chunk))  # pad: the extra ones are not counted
        obs, _ = env.reset(draws=chunk)
        ret = np.zeros(W)
        cap = np.zeros(W)
        for _ in range(env.cfg.rounds):
            mask = env.agent_mask
            with torch.no_grad():
                a = (actor(torch.from_numpy(obs[mask])) > 0).numpy().astype(np.int8)
            full = np.zeros(mask.shape, np.int8)
            full[mask] = a
            obs, r, _, _, info = env.step(full)
            ret += r
            cap += info["r_capacity"]
        n = min(W, len(draws) - s)
        rets += list(ret[:n])
        caps += list(cap[:n])
    return {"val_reward": float(np.mean(rets)), "val_r_capacity": float(np.mean(caps)),
            "val_penalty_rate": 0.0}


def merge(rolls: list[Any], W: int) -> Rollout:
    """G rollouts of W episodes each -> one of G * W episodes: unit k * W + e of group g
    becomes k * (G W) + g W + e; per-round arrays and infos are concatenated by episode."""
    G = len(rolls)
    units = []
    for g, r in enumerate(rolls):
        k, e = r.unit // W, r.unit % W
        units.append(k * (G * W) + g * W + e)
    infos = [{key: np.concatenate([r.infos[k][key] for r in rolls]) for key in rolls[0].infos[k]}
             for k in range(len(rolls[0].infos))]
    return Rollout(torch.cat([r.x for r in rolls]), torch.cat(units),
                   torch.cat([r.act for r in rolls]), torch.cat([r.logp for r in rolls]),
                   np.concatenate([r.values for r in rolls], axis=1),
                   np.concatenate([r.rewards for r in rolls], axis=1),
                   np.concatenate([r.dones for r in rolls], axis=1), infos)


def log_row(infos: list[dict[str, np.ndarray]], rewards: np.ndarray) -> dict[str, float]:
    """The SUMO columns of an iteration's row: the last round's flow and SD changes, the
    return's parts summed over the rounds, the mean join rate and agent count."""
    fin = infos[-1]
    row = {k: float(np.mean(fin[k])) for k in ("d_flow_pct", "d_sd_pct", "sd_int",
                                                "sd_int_base")}
    row["reward"] = float(rewards.sum(axis=0).mean())  # the measured reward of the episode
    row["r_capacity"] = float(np.mean(sum(i["r_capacity"] for i in infos)))
    row["r_stability"] = float(np.mean(sum(i["r_stability"] for i in infos)))
    row["r_penalty"] = 0.0
    row["penalty_rate"] = 0.0
    row["capacity"] = float(np.mean(fin["flow"]))
    row["capacity_base"] = float(np.mean(fin["flow_base"]))
    row["join_rate"] = float(np.mean([np.mean(i["join_rate"]) for i in infos]))
    row["n_agents"] = float(np.mean([np.mean(i["n_agents"]) for i in infos]))
    row["gh"] = math.nan
    return row


def trained_in(cfg: SumoEnvConfig, workers: int, init: dict[str, Any] | None) -> dict[str, Any]:
    """The sidecar's record of where the policy was trained."""
    return {"env": "sumo", "scenarios": list(cfg.scenarios), "dynamics": cfg.dynamics,
            "type_map": cfg.type_map, "rounds": cfg.rounds, "round_s": cfg.round_s,
            "workers": workers, "init": init, "config": cfg.to_json()}
