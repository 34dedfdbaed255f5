"""IPPO: independent PPO learners (the paper's first comparison, Fig. 5), CleanRL style.

The difference to PPO-CTDE (``platoonctl.train.ppo``) is only the critic, so everything else is
reused from there (``Args`` fields and defaults, the shared ``Actor``, ``gae``):

* Actor: the same shared-parameter MLP over the 11-dim local observation, sigmoid = P(join)
  (parameter sharing between independent learners is standard IPPO; de Witt et al. 2020).
* Critic: V(o_i) of each agent from its own 11-dim local observation only; no pooling, no
  round index, no other agent's information.  Each agent has its own value trajectory over the
  K rounds and its own GAE on the shared reward, so the advantage of agent i's action is judged
  from what agent i sees.
* Minibatches are random subsets of agent-steps (the samples are independent to each learner).

Call ``train(Args(...))`` or ``platoonctl train --algo ippo``.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn

from platoonctl.core.observation import OBS_DIM
from platoonctl.train import common, marl, ppo
from platoonctl.train.env import TopoVecEnv

LOG_FIELDS = (*common.LOG_FIELDS, "env_steps")


@dataclass(frozen=True)
class Args(ppo.Args):
    """IPPO settings: those of PPO-CTDE (Table 4); ``critic_hidden`` sizes the local critic."""

    out: str = "runs/ippo"


class LocalCritic(nn.Module):
    """V(o_i) from agent i's 11-dim local observation alone."""

    def __init__(self, hidden: int, gen: torch.Generator) -> None:
        super().__init__()
        self.net = ppo.mlp([OBS_DIM, hidden, hidden, 1], gen, 1.0)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.net(x).squeeze(-1)


def init_bias(actor: ppo.Actor, p: float) -> None:
    """Initial P(join) = p (as PPO-CTDE's ``init_join_prob``: output bias = its logit)."""
    with torch.no_grad():
        actor.net[-1].bias.fill_(float(np.log(p / (1 - p))))


class IPPO:
    algo = "ippo"
    log_fields = LOG_FIELDS

    def __init__(self, args: Args) -> None:
        self.args = args
        self.env = TopoVecEnv(args.env_config(), seed=args.seed)
        self.gen = torch.Generator().manual_seed(args.seed)
        self.actor = ppo.Actor(args.hidden, self.gen)
        init_bias(self.actor, args.init_join_prob)
        self.critic = LocalCritic(args.critic_hidden, self.gen)
        params = list(self.actor.parameters()) + list(self.critic.parameters())
        self.opt = torch.optim.Adam(params, lr=args.lr, eps=1e-5)

    # ------------------------------------------------------------ state
    def state_dict(self) -> dict[str, Any]:
        return {"actor": self.actor.state_dict(), "critic": self.critic.state_dict(),
                "opt": self.opt.state_dict(), "torch_gen": self.gen.get_state(),
                "np_rng": common.rng_state(self.env.rng)}

    def load_state_dict(self, s: dict[str, Any]) -> None:
        self.actor.load_state_dict(s["actor"])
        self.critic.load_state_dict(s["critic"])
        self.opt.load_state_dict(s["opt"])
        self.gen.set_state(s["torch_gen"])
        common.set_rng_state(self.env.rng, s["np_rng"])

    def actor_layers(self) -> tuple[list[np.ndarray], list[np.ndarray]]:
        return self.actor.numpy_layers()

    # ------------------------------------------------------------ iteration
    def iteration(self) -> dict[str, float]:
        """One rollout of E episodes x K rounds, then PPO epochs over agent-steps."""
        a_, env, gen = self.args, self.env, self.gen
        K = a_.rounds
        obs, _ = env.reset()
        mask = env.agent_mask  # fixed within an episode: obs[mask] rows are the same agents
        ep = np.nonzero(mask)[0]
        M = len(ep)
        X = torch.zeros(K, M, OBS_DIM)
        A = torch.zeros(K, M)
        LP = torch.zeros(K, M)
        values = np.zeros((K, M))
        rewards = np.zeros((K, a_.episodes_per_iter))
        dones = np.zeros((K, a_.episodes_per_iter))
        infos = []
        for k in range(K):
            x = torch.from_numpy(obs[mask])
            with torch.no_grad():
                logit = self.actor(x)
                a = (torch.rand(logit.shape, generator=gen) < torch.sigmoid(logit)).float()
                lp = -nn.functional.binary_cross_entropy_with_logits(logit, a, reduction="none")
                v = self.critic(x)
            full = np.zeros(mask.shape, dtype=np.int8)
            full[mask] = a.numpy().astype(np.int8)
            obs, r, term, trunc, info = env.step(full)
            X[k], A[k], LP[k], values[k] = x, a, lp, v.numpy()
            rewards[k], dones[k] = r, term | trunc
            infos.append(info)
        # each agent's own GAE on the shared reward, bootstrapped by its own local value
        adv, ret = ppo.gae(rewards[:, ep], values, dones[:, ep], np.zeros(M), a_.gamma,
                           a_.gae_lambda)
        Xf, Af, LPf = X.reshape(-1, OBS_DIM), A.reshape(-1), LP.reshape(-1)
        advf = torch.from_numpy(adv.reshape(-1)).float()
        retf = torch.from_numpy(ret.reshape(-1)).float()
        if a_.norm_adv:
            advf = (advf - advf.mean()) / (advf.std() + 1e-8)
        n = len(Xf)
        mb = max(1, n // a_.minibatches)
        stats: dict[str, list[float]] = {k: [] for k in ("policy_loss", "value_loss", "entropy",
                                                         "approx_kl", "clip_frac")}
        for _ in range(a_.update_epochs):
            perm = torch.randperm(n, generator=gen)
            for s in range(0, n, mb):
                idx = perm[s : s + mb]
                x, a, lp_old, adv_b = Xf[idx], Af[idx], LPf[idx], advf[idx]
                logit = self.actor(x)
                lp = -nn.functional.binary_cross_entropy_with_logits(logit, a, reduction="none")
                ratio = torch.exp(lp - lp_old)
                pg = torch.max(-adv_b * ratio,
                               -adv_b * ratio.clamp(1 - a_.clip_coef, 1 + a_.clip_coef)).mean()
                p = torch.sigmoid(logit)
                ent = nn.functional.binary_cross_entropy_with_logits(logit, p,
                                                                     reduction="none").mean()
                v_loss = 0.5 * ((self.critic(x) - retf[idx]) ** 2).mean()
                loss = pg - a_.ent_coef * ent + a_.vf_coef * v_loss
                self.opt.zero_grad()
                loss.backward()
                # clipped separately, as in PPO-CTDE: the critic's large (penalty) gradients
                # must not starve the actor's share of the joint norm
                nn.utils.clip_grad_norm_(self.actor.parameters(), a_.max_grad_norm)
                nn.utils.clip_grad_norm_(self.critic.parameters(), a_.max_grad_norm)
                self.opt.step()
                with torch.no_grad():
                    stats["policy_loss"].append(float(pg))
                    stats["value_loss"].append(float(v_loss))
                    stats["entropy"].append(float(ent))
                    stats["approx_kl"].append(float(((ratio - 1) - (lp - lp_old)).mean()))
                    stats["clip_frac"].append(
                        float(((ratio - 1).abs() > a_.clip_coef).float().mean()))
        row = marl.episode_row(infos, rewards, K * M)
        row |= {k: float(np.mean(v)) for k, v in stats.items()}
        return row


def train(args: Args) -> Path:
    return marl.run(args, lambda: IPPO(args),
                    f"IPPO, v_e = {args.v_e} m/s, N = {args.n_vehicles}")
