"""MADDPG with a relaxed-Bernoulli (binary Gumbel-softmax) action (the paper's second comparison).

* Actor mu(o_i): the same shared MLP as PPO-CTDE (11 -> hidden -> hidden -> 1 logit), so the
  export is the same file format; deterministic execution = join iff P(join) > 0.5 (logit > 0).
* The binary action is made differentiable with the relaxed Bernoulli (the two-class
  Gumbel-softmax, which with one logit is logistic noise on it):
  ``y = sigmoid((logit + log u - log(1 - u)) / temperature)``, u ~ U(0, 1), used
  straight-through: the critic sees the hard action ``1[y > 0.5]`` forward and the gradient of
  ``y`` backward.  Why this one: the actor already outputs one logit (sigmoid = P(join)), and
  ``1[y > 0.5]`` is *exactly* a Bernoulli(P(join)) sample whatever the temperature, so the
  behaviour policy, the exported policy's P(join) and the actor gradient all refer to the same
  quantity; the hard forward pass keeps the critic on the {0, 1} actions it was trained on
  (it never has to extrapolate to fractional joins, which have no meaning in the topology).
* Exploration: the rollout samples a_i ~ Bernoulli(P(join)) (the relaxed sample, hardened);
  a small penalty ``logit_reg * mean(logit^2)`` (as in the MADDPG reference code) keeps the
  logits from saturating so exploration does not vanish.
* Centralised critic Q(s, a): the joint observation-action of an (episode, round) enters as the
  mean over its C agents of phi(o_i, a_i), with the share of C vehicles and round / K -> MLP.
  One critic serves every agent: the agents are homogeneous and share the reward, so their
  per-agent MADDPG critics Q_i(o_1..o_n, a_1..a_n) are the same function.  Mean pooling makes it
  permutation invariant and independent of the (variable) number of agents.
* Replay buffer of (episode, round) transitions (padded to N rows with the agent mask);
  TD target ``r + gamma (1 - done) Q'(s', a')`` with a' a relaxed sample of the target actor.
* Target actor and critic, soft (Polyak) updates with ``polyak`` after every gradient step.

Call ``train(Args(...))`` or ``platoonctl train --algo maddpg``.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn

from platoonctl.core.observation import OBS_DIM
from platoonctl.core.speeds import V_E_DEFAULT_MS
from platoonctl.train import common, marl, ppo
from platoonctl.train.env import EnvConfig, TopoVecEnv
from platoonctl.train.ippo import init_bias

LOG_FIELDS = (*common.LOG_FIELDS, "env_steps", "buffer_units")


@dataclass(frozen=True)
class Args:
    """MADDPG settings.  Environment fields and meanings as in ``platoonctl.train.ppo.Args``."""

    out: str = "runs/maddpg"  # output folder
    seed: int = 1  # seeds the env sequences, network init, sampling and replay
    iterations: int = 300  # iterations (each = episodes_per_iter episodes of K rounds)
    time_budget_s: float = 0.0  # stop after this much training wall time [s]; 0 = no limit
    # --- environment (SPEC §6-7), as PPO-CTDE
    n_vehicles: int = 1000
    episodes_per_iter: int = 32
    rounds: int = 4
    p_cav: float = 0.25
    p_chv: float = 0.25
    p_av: float = 0.25
    p_hv: float = 0.25
    random_penetration: bool = False
    v_e: float = V_E_DEFAULT_MS
    l_max: int | None = None
    comm_range_m: float = 300.0
    bridging: str = "table2"
    # --- MADDPG
    gamma: float = 0.99
    lr: float = 3e-4  # actor Adam learning rate (the CLI's --lr)
    critic_lr: float = 1e-3
    polyak: float = 0.01  # soft target update: target <- (1 - polyak) target + polyak online
    temperature: float = 1.0  # relaxed-Bernoulli temperature (gradient only; see module doc)
    logit_reg: float = 1e-3  # weight of mean(logit^2) in the actor loss
    explore_offset: float = 2.0  # per-episode logit offset ~ U(-x, x) in rollouts (see doc)
    explore_random: float = 0.25  # share of rollout episodes acting with P(join) = q ~ U(0, 1)
    buffer_units: int = 512  # replay capacity in (episode, round) transitions
    batch_units: int = 16  # transitions per gradient step (each with all its agents)
    updates_per_iter: int = 16  # gradient steps per iteration
    learning_starts: int = 64  # transitions in the buffer before the first update
    critic_warmup: int = 100  # critic-only gradient steps before the actor starts to move
    max_grad_norm: float = 0.5  # actor
    critic_max_grad_norm: float = 10.0
    hidden: int = 32  # width of the actor's two hidden layers
    init_join_prob: float = 0.5  # P(join) of the initial actor (output bias = its logit)
    critic_hidden: int = 64  # width of the critic's agent embedding and Q head
    # --- infrastructure
    threads: int = 2
    checkpoint_every: int = 10
    resume: bool = False
    progress: bool = True
    val_every: int = 5  # iterations between validations of the deterministic policy
    val_episodes: int = 64  # validation sequences (own stream, never trained on)
    select_best: bool = True  # policy.* = best validated deterministic policy (else: last)
    plot: bool = True  # write curves.png at the end

    def __post_init__(self) -> None:
        positive = ("iterations", "n_vehicles", "episodes_per_iter", "rounds", "buffer_units",
                    "batch_units", "updates_per_iter", "hidden", "critic_hidden", "threads",
                    "checkpoint_every", "val_every", "val_episodes")
        for k in positive:
            if int(getattr(self, k)) < 1:
                raise ValueError(f"{k}: must be >= 1, got {getattr(self, k)!r}")
        for k in ("gamma", "polyak"):
            if not 0.0 <= getattr(self, k) <= 1.0:
                raise ValueError(f"{k}: must be in [0, 1], got {getattr(self, k)!r}")
        for k in ("lr", "critic_lr", "temperature", "max_grad_norm",
                  "critic_max_grad_norm"):
            if not getattr(self, k) > 0:
                raise ValueError(f"{k}: must be > 0, got {getattr(self, k)!r}")
        if not 0.0 < self.init_join_prob < 1.0:
            raise ValueError(f"init_join_prob: must be in (0, 1), got {self.init_join_prob!r}")
        if not 0.0 <= self.explore_random <= 1.0:
            raise ValueError(f"explore_random: must be in [0, 1], got {self.explore_random!r}")
        if min(self.explore_offset, self.logit_reg, self.learning_starts, self.critic_warmup,
               self.time_budget_s) < 0:
            raise ValueError("explore_offset, logit_reg, learning_starts, critic_warmup, "
                             "time_budget_s: must be >= 0")
        if self.batch_units > self.buffer_units:
            raise ValueError(f"batch_units: must be <= buffer_units ({self.buffer_units})")
        self.env_config()

    def env_config(self) -> EnvConfig:
        return marl.env_config_of(self)


# ============================================================================ networks
class JointCritic(nn.Module):
    """Q(s, a) of an (episode, round): mean_i phi(o_i, a_i), C share, round / K -> MLP."""

    def __init__(self, hidden: int, gen: torch.Generator) -> None:
        super().__init__()
        self.embed = ppo.mlp([OBS_DIM + 1, hidden], gen, float(np.sqrt(2)))
        self.head = mlp_head(hidden + 2, hidden, gen)

    def forward(self, x: torch.Tensor, a: torch.Tensor, unit: torch.Tensor, n_units: int,
                glob: torch.Tensor) -> torch.Tensor:
        """x (M, 11), a (M,), unit (M,) in [0, n_units), glob (n_units, 2) -> (n_units,)."""
        e = torch.relu(self.embed(torch.cat([x, a[:, None]], dim=1)))
        pooled = torch.zeros(n_units, e.shape[1]).index_add_(0, unit, e)
        cnt = torch.zeros(n_units).index_add_(0, unit, torch.ones_like(a))
        pooled = pooled / cnt.clamp(min=1.0)[:, None]
        return self.head(torch.cat([pooled, glob], dim=1)).squeeze(-1)


def mlp_head(n_in: int, hidden: int, gen: torch.Generator) -> nn.Sequential:
    return ppo.mlp([n_in, hidden, hidden, 1], gen, 1.0)


def relaxed_bernoulli_st(logit: torch.Tensor, temperature: float,
                         gen: torch.Generator) -> torch.Tensor:
    """Straight-through relaxed Bernoulli: hard {0, 1} forward (a Bernoulli(sigmoid(logit))
    sample), gradient of sigmoid((logit + logistic noise) / temperature) backward."""
    u = torch.rand(logit.shape, generator=gen).clamp(1e-6, 1 - 1e-6)
    y = torch.sigmoid((logit + torch.log(u) - torch.log1p(-u)) / temperature)
    hard = (y > 0.5).float()
    return hard + (y - y.detach())  # exactly hard forward (x - x == 0), dy backward


# ============================================================================ replay
class Replay:
    """Ring buffer of (episode, round) transitions, padded to N agent rows with a mask."""

    def __init__(self, cap: int, n: int) -> None:
        self.cap, self.n, self.size, self.pos = cap, n, 0, 0
        self.obs = torch.zeros(cap, n, OBS_DIM)
        self.next_obs = torch.zeros(cap, n, OBS_DIM)
        self.act = torch.zeros(cap, n)
        self.mask = torch.zeros(cap, n, dtype=torch.bool)
        self.glob = torch.zeros(cap, 2)  # C share, round / K
        self.next_glob = torch.zeros(cap, 2)
        self.reward = torch.zeros(cap)
        self.done = torch.zeros(cap)

    def add(self, obs: np.ndarray, act: np.ndarray, mask: np.ndarray, glob: np.ndarray,
            reward: np.ndarray, done: np.ndarray, next_obs: np.ndarray,
            next_glob: np.ndarray) -> None:
        """Add E transitions (arrays with a leading E axis)."""
        for e in range(obs.shape[0]):
            i = self.pos
            self.obs[i] = torch.from_numpy(obs[e])
            self.next_obs[i] = torch.from_numpy(next_obs[e])
            self.act[i] = torch.from_numpy(act[e].astype(np.float32))
            self.mask[i] = torch.from_numpy(mask[e])
            self.glob[i] = torch.from_numpy(glob[e])
            self.next_glob[i] = torch.from_numpy(next_glob[e])
            self.reward[i] = float(reward[e])
            self.done[i] = float(done[e])
            self.pos = (self.pos + 1) % self.cap
            self.size = min(self.size + 1, self.cap)

    def sample(self, b: int, gen: torch.Generator) -> dict[str, torch.Tensor]:
        idx = torch.randint(0, self.size, (b,), generator=gen)
        m = self.mask[idx]  # (b, n)
        unit = torch.arange(b)[:, None].expand(b, self.n)[m]
        return {"x": self.obs[idx][m], "xn": self.next_obs[idx][m], "a": self.act[idx][m],
                "unit": unit, "glob": self.glob[idx], "next_glob": self.next_glob[idx],
                "r": self.reward[idx], "done": self.done[idx]}

    def state_dict(self) -> dict[str, Any]:
        return {"obs": self.obs, "next_obs": self.next_obs, "act": self.act, "mask": self.mask,
                "glob": self.glob, "next_glob": self.next_glob, "reward": self.reward,
                "done": self.done, "size": self.size, "pos": self.pos}

    def load_state_dict(self, s: dict[str, Any]) -> None:
        for k in ("obs", "next_obs", "act", "mask", "glob", "next_glob", "reward", "done"):
            getattr(self, k).copy_(s[k])
        self.size, self.pos = int(s["size"]), int(s["pos"])


# ============================================================================ trainer
class MADDPG:
    algo = "maddpg"
    log_fields = LOG_FIELDS

    def __init__(self, args: Args) -> None:
        self.args = args
        self.env = TopoVecEnv(args.env_config(), seed=args.seed)
        self.gen = torch.Generator().manual_seed(args.seed)
        self.actor = ppo.Actor(args.hidden, self.gen)
        init_bias(self.actor, args.init_join_prob)
        self.critic = JointCritic(args.critic_hidden, self.gen)
        self.actor_t = copy.deepcopy(self.actor).requires_grad_(False)
        self.critic_t = copy.deepcopy(self.critic).requires_grad_(False)
        self.opt_a = torch.optim.Adam(self.actor.parameters(), lr=args.lr, eps=1e-5)
        self.opt_c = torch.optim.Adam(self.critic.parameters(), lr=args.critic_lr, eps=1e-5)
        self.buf = Replay(args.buffer_units, args.n_vehicles)
        self.n_updates = 0  # gradient steps so far (the actor waits for critic_warmup)

    # ------------------------------------------------------------ state
    def state_dict(self) -> dict[str, Any]:
        return {"actor": self.actor.state_dict(), "critic": self.critic.state_dict(),
                "actor_t": self.actor_t.state_dict(), "critic_t": self.critic_t.state_dict(),
                "opt_a": self.opt_a.state_dict(), "opt_c": self.opt_c.state_dict(),
                "buffer": self.buf.state_dict(), "torch_gen": self.gen.get_state(),
                "np_rng": common.rng_state(self.env.rng), "n_updates": self.n_updates}

    def load_state_dict(self, s: dict[str, Any]) -> None:
        self.n_updates = int(s["n_updates"])
        for k in ("actor", "critic", "actor_t", "critic_t", "opt_a", "opt_c"):
            getattr(self, k).load_state_dict(s[k])
        self.buf.load_state_dict(s["buffer"])
        self.gen.set_state(s["torch_gen"])
        common.set_rng_state(self.env.rng, s["np_rng"])

    def actor_layers(self) -> tuple[list[np.ndarray], list[np.ndarray]]:
        return self.actor.numpy_layers()

    # ------------------------------------------------------------ iteration
    def rollout(self) -> tuple[list[dict[str, np.ndarray]], np.ndarray, int, float, np.ndarray]:
        """E episodes x K rounds with a_i ~ Bernoulli(P(join)); transitions into the buffer."""
        a_, env = self.args, self.env
        K, E = a_.rounds, a_.episodes_per_iter
        obs, _ = env.reset()
        mask = env.agent_mask
        share = mask.mean(axis=1)
        rewards = np.zeros((K, E))
        infos, n_dec, ents = [], 0, []
        # one logit offset per episode: spreads the episodes' join shares so the critic sees
        # both sides of the 5 % capacity-loss step (independent per-agent noise alone averages
        # out over ~N/2 agents and leaves the critic blind to it)
        # and a share of episodes ignores the actor (join with probability q ~ U(0, 1)): the
        # actor's logits may saturate, the critic must still see every join share
        offset = (torch.rand(E, generator=self.gen) * 2.0 - 1.0) * a_.explore_offset
        rnd = torch.rand(E, generator=self.gen) < a_.explore_random
        q = torch.rand(E, generator=self.gen)
        ep = torch.from_numpy(np.nonzero(mask)[0])
        off_agents, rnd_agents, q_agents = offset[ep], rnd[ep], q[ep]
        for k in range(K):
            x = torch.from_numpy(obs[mask])
            with torch.no_grad():
                logit = self.actor(x)
                p = torch.where(rnd_agents, q_agents, torch.sigmoid(logit + off_agents))
                a = (torch.rand(p.shape, generator=self.gen) < p).numpy().astype(np.int8)
                p0 = torch.sigmoid(logit)
                ents.append(float(nn.functional.binary_cross_entropy_with_logits(
                    logit, p0, reduction="mean")))
            full = np.zeros(mask.shape, dtype=np.int8)
            full[mask] = a
            prev = obs.copy()
            obs, r, term, trunc, info = env.step(full)
            glob = np.stack([share, np.full(E, k / K)], axis=1).astype(np.float32)
            nglob = np.stack([share, np.full(E, (k + 1) / K)], axis=1).astype(np.float32)
            self.buf.add(prev, full, mask, glob, r, term | trunc, obs, nglob)
            rewards[k] = r
            infos.append(info)
            n_dec += len(a)
        return infos, rewards, n_dec, float(np.mean(ents)), ~rnd.numpy()

    def critic_step(self, s: dict[str, torch.Tensor]) -> float:
        """One TD step of the critic on batch ``s``; returns its loss before the step."""
        a_, B = self.args, len(s["r"])
        with torch.no_grad():
            an = relaxed_bernoulli_st(self.actor_t(s["xn"]), a_.temperature, self.gen)
            qn = self.critic_t(s["xn"], an, s["unit"], B, s["next_glob"])
            y = s["r"] + a_.gamma * (1.0 - s["done"]) * qn
        q = self.critic(s["x"], s["a"], s["unit"], B, s["glob"])
        c_loss = 0.5 * ((q - y) ** 2).mean()
        self.opt_c.zero_grad()
        c_loss.backward()
        nn.utils.clip_grad_norm_(self.critic.parameters(), a_.critic_max_grad_norm)
        self.opt_c.step()
        return float(c_loss.detach())

    def actor_loss(self, s: dict[str, torch.Tensor]) -> torch.Tensor:
        """-Q(s, a_ST(mu(o))) + logit_reg * mean(logit^2) on batch ``s``."""
        logit = self.actor(s["x"])
        a_st = relaxed_bernoulli_st(logit, self.args.temperature, self.gen)
        q_pi = self.critic(s["x"], a_st, s["unit"], len(s["r"]), s["glob"])
        return -q_pi.mean() + self.args.logit_reg * (logit**2).mean()

    def actor_step(self, s: dict[str, torch.Tensor]) -> float:
        a_loss = self.actor_loss(s)
        self.opt_a.zero_grad()
        a_loss.backward()
        nn.utils.clip_grad_norm_(self.actor.parameters(), self.args.max_grad_norm)
        self.opt_a.step()
        return float(a_loss.detach())

    def soft_update(self) -> None:
        with torch.no_grad():
            for net, tgt in ((self.actor, self.actor_t), (self.critic, self.critic_t)):
                for p, pt in zip(net.parameters(), tgt.parameters(), strict=True):
                    pt.mul_(1.0 - self.args.polyak).add_(p, alpha=self.args.polyak)

    def update(self) -> dict[str, float]:
        """A critic step (and, after the warm-up, an actor step) on one replay minibatch,
        then the soft target updates."""
        s = self.buf.sample(self.args.batch_units, self.gen)
        out = {"value_loss": self.critic_step(s)}
        self.n_updates += 1
        if self.n_updates > self.args.critic_warmup:
            out["policy_loss"] = self.actor_step(s)
        self.soft_update()
        return out

    def iteration(self) -> dict[str, float]:
        infos, rewards, n_dec, ent, actor_eps = self.rollout()
        stats: dict[str, list[float]] = {"policy_loss": [], "value_loss": []}
        if self.buf.size >= max(self.args.learning_starts, self.args.batch_units):
            for _ in range(self.args.updates_per_iter):
                for k, v in self.update().items():
                    stats[k].append(v)
        # logged metrics: the episodes the actor played (not the random-exploration ones)
        row = marl.episode_row(infos, rewards, n_dec, actor_eps)
        row |= {k: float(np.mean(v)) if v else float("nan") for k, v in stats.items()}
        row |= {"entropy": ent, "buffer_units": float(self.buf.size)}
        return row


def train(args: Args) -> Path:
    return marl.run(args, lambda: MADDPG(args),
                    f"MADDPG, v_e = {args.v_e} m/s, N = {args.n_vehicles}")
