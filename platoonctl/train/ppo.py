"""PPO with centralized training and decentralized execution (CTDE), CleanRL style, one file.

* Agents: every C vehicle of every episode; one shared actor (parameter sharing).
* Actor: MLP over the 11-dim local observation, ReLU, sigmoid output = P(join).
* Critic (training only): per-agent embedding (Linear + ReLU), mean-pooled over the C agents of an
  episode, concatenated with round / K, MLP -> V(s) for that episode and round.
* The reward is global and shared, so the advantage of an (episode, round) from GAE over the
  K rounds applies to every agent's action in it; losses average over agent samples.
* Seeding: the env's np.random.Generator and one torch.Generator (init, sampling, minibatch
  permutations); no global RNG.  ``torch.set_num_threads(args.threads)`` (default 2).
* Outputs in ``args.out``: ``args.json``, ``progress.csv`` (one row per iteration),
  ``curves.png``, ``checkpoint.pt`` (atomic), ``policy.safetensors`` + ``policy.json`` (the
  deterministic policy with the best validation reward, checked every ``val_every``
  iterations on ``val_episodes`` sequences of a separate stream) and ``policy_last.*``.
  ``resume=True`` continues from ``checkpoint.pt`` bit for bit; Ctrl-C writes a checkpoint.

Call ``train(Args(...))`` in-process (tests) or ``platoonctl train`` (CLI).
"""

from __future__ import annotations

import copy
import dataclasses
import json
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
import torch
from torch import nn

from platoonctl import atomic
from platoonctl.core.analytic_metrics import RewardConfig
from platoonctl.core.faults import FaultConfig
from platoonctl.core.observation import OBS_DIM, check_version, obs_dim
from platoonctl.core.profile import ModelProfile, resolve_profile
from platoonctl.core.sampling import Penetration
from platoonctl.core.speeds import V_E_DEFAULT_MS, VeSpec
from platoonctl.core.topology import TopologyConfig
from platoonctl.envs.sumo_config import SumoEnvConfig
from platoonctl.schema import check_same_settings
from platoonctl.train import bc, common
from platoonctl.train.credit import FlipModel, Objective, flip_model, flip_values
from platoonctl.train.distribution import TrainDistribution
from platoonctl.train.env import EnvConfig, TopoVecEnv, draw_context
from platoonctl.train.evaluation import EvalSetting, policy_rows
from platoonctl.train.rollout import SharedRollout

#: validation sequences: SeedSequence([seed, VAL_STREAM]); training uses default_rng(seed),
#: evaluation SeedSequence([seed, 0xE7A1])
VAL_STREAM = 0x7A1
#: behaviour-cloning sequences (oracle-labelled): SeedSequence([seed, BC_STREAM])
BC_STREAM = 0xBC


@dataclass(frozen=True)
class Args:
    """PPO-CTDE settings; defaults = the paper's Table 4 where it gives one."""

    out: str = "runs/ppo"  # output folder
    seed: int = 1  # seeds the env sequences, network init and action sampling
    iterations: int = 300  # PPO iterations (each = episodes_per_iter episodes of K rounds)
    time_budget_s: float = 0.0  # stop after this much training wall time [s]; 0 = no limit
    # --- environment (SPEC §6-7)
    n_vehicles: int = 1000  # N vehicles per sequence
    episodes_per_iter: int = 32  # E episodes rolled out per iteration
    rounds: int = 4  # K decision rounds per episode
    p_cav: float = 0.25
    p_chv: float = 0.25
    p_av: float = 0.25
    p_hv: float = 0.25
    random_penetration: bool = False  # P_CAV = P_CHV ~ U[0, 0.5] per episode
    v_e: float = V_E_DEFAULT_MS  # operating speed v_e [m/s] (when v_e_range is None)
    #: traffic model of capacity and G_h: "paper", "sumo" or a profile JSON (core/profile.py)
    model: str = "paper"
    # --- training distribution (platoonctl/train/distribution.py); "fixed" + no range = the above
    mix: str = "fixed"  # fixed | paper | dirichlet | general | uniform
    p_range: tuple[float, float] = (0.05, 0.45)  # paper family P_CAV = P_CHV range
    dirichlet_alpha: float = 1.0
    dirichlet_share: float = 0.3  # general: share of episodes with a Dirichlet mix
    v_e_range: tuple[float, float] | None = None  # v_e ~ U[range] per episode [m/s]
    v_e_step: float = 0.05  # grid of the drawn v_e [m/s]
    obs_version: int = 1  # 1 = the paper's 11 fields, 2 = + v_e and the local mix
    l_max: int | None = None  # maximum platoon size; None = unbounded
    comm_range_m: float = 300.0  # V2V range [m]
    bridging: str = "table2"
    faults: FaultConfig | None = None  # train under V2V/sensing faults (issue 7); None = ideal
    # --- PPO (Table 4)
    gamma: float = 0.99
    gae_lambda: float = 0.95
    lr: float = 3e-4
    clip_coef: float = 0.2
    vf_coef: float = 0.5  # c1
    ent_coef: float = 0.01  # c2
    update_epochs: int = 4
    minibatches: int = 4  # minibatches of (episode, round) units per epoch
    max_grad_norm: float = 0.5
    norm_adv: bool = True
    hidden: int = 32  # width of the actor's two hidden layers
    init_join_prob: float = 0.5  # P(join) of the initial actor (output bias = its logit)
    critic_hidden: int = 64  # width of the critic's agent embedding and value head
    # --- credit assignment / constraint (platoonctl/train/credit.py)
    credit: str = "shared"  # shared: GAE on the episode reward; difference: exact counterfactual
    margin: float = 0.005  # difference: capacity-loss margin below the 5 % cliff (fraction)
    hinge_weight: float = 20.0  # difference: points per %-point of loss beyond 5 % - margin
    temperature: float = 1.0  # difference: behaviour policy sigmoid(logit / T); < 1 = closer
    #                           to the deployed deterministic rule
    # --- oracle-guided initialisation (platoonctl/train/bc.py); 0 / False = off (the paper)
    bc_warmstart: int = 0  # DAgger rounds of behaviour cloning on the oracle's actions
    bc_sequences: int = 256  # training sequences the oracle labels for BC
    bc_steps: int = 300  # full-batch Adam steps per DAgger round
    bc_lr: float = 3e-3  # BC learning rate
    bc_budgets: tuple[float, ...] = ()  # extra capacity-loss budgets for soft oracle targets
    bc_margin: float = 0.0  # oracle labels with the penalty threshold lowered by this (fraction)
    bc_canonical: bool = False  # relabel the optimum within decision classes by a local priority
    tune_threshold: bool = False  # deploy with the P(join) threshold best on validation
    threshold_by_ve: bool = False  # + one threshold per v_e bin (version 2), chosen on validation
    select_margin: float = 0.003  # threshold choice: cliff moved this much closer (fraction)
    # --- the env (platoonctl/train/sumo_train.py): analytic, or SUMO through the run's loop
    env: str = "analytic"  # analytic | sumo
    sumo: SumoEnvConfig | None = None  # env sumo: scenarios, rounds, reward window, draws
    workers: int = 2  # env sumo: SUMO worker processes (episodes stepped side by side)
    ray: str | None = None  # env sumo: a Ray address; workers are Ray actors there
    init: str | None = None  # start from this policy file's weights (its threshold folded in)
    init_v_e: float = 20.0  # the v_e of the init policy's threshold that is folded in [m/s]
    # --- infrastructure
    threads: int = 2  # torch.set_num_threads
    checkpoint_every: int = 10  # iterations between checkpoints
    resume: bool = False
    progress: bool = True  # tqdm bar
    val_every: int = 5  # iterations between validations of the deterministic policy
    val_episodes: int = 64  # validation sequences (own stream, never trained on)
    select_best: bool = True  # policy.* = best validated deterministic policy (else: last)
    plot: bool = True  # write curves.png at the end

    def __post_init__(self) -> None:
        if self.iterations < (0 if self.bc_warmstart else 1):
            raise ValueError(f"iterations: must be >= 1 (>= 0 with bc_warmstart), "
                             f"got {self.iterations!r}")
        if self.bc_warmstart < 0:
            raise ValueError(f"bc_warmstart: must be >= 0, got {self.bc_warmstart!r}")
        positive = ("n_vehicles", "episodes_per_iter", "rounds", "update_epochs",
                    "minibatches", "hidden", "critic_hidden", "threads", "val_every", "val_episodes", "checkpoint_every",
                    "bc_sequences", "bc_steps")
        for k in positive:
            if int(getattr(self, k)) < 1:
                raise ValueError(f"{k}: must be >= 1, got {getattr(self, k)!r}")
        for k in ("gamma", "gae_lambda"):
            if not 0.0 <= getattr(self, k) <= 1.0:
                raise ValueError(f"{k}: must be in [0, 1], got {getattr(self, k)!r}")
        for k in ("lr", "clip_coef", "bc_lr"):
            if not getattr(self, k) > 0:
                raise ValueError(f"{k}: must be > 0, got {getattr(self, k)!r}")
        if not 0.0 < self.init_join_prob < 1.0:
            raise ValueError(f"init_join_prob: must be in (0, 1), got {self.init_join_prob!r}")
        if self.time_budget_s < 0:
            raise ValueError(f"time_budget_s: must be >= 0, got {self.time_budget_s!r}")
        if not (np.isfinite(self.temperature) and self.temperature > 0):
            raise ValueError(f"temperature: must be > 0, got {self.temperature!r}")
        if self.credit not in ("shared", "difference"):
            raise ValueError(f"credit: must be shared or difference, got {self.credit!r}")
        if not 0.0 <= self.bc_margin < 0.05:
            raise ValueError(f"bc_margin: must be in [0, 0.05), got {self.bc_margin!r}")
        check_version(self.obs_version)
        self._check_env()
        self.objective()  # validates margin / hinge_weight
        self.env_config()  # validates the env fields

    def _check_env(self) -> None:
        """The env fields: a SUMO env has its config and workers, and trains the parts of
        PPO-CTDE that need no analytic model (shared credit, no BC, no threshold tuning)."""
        if self.env not in ("analytic", "sumo"):
            raise ValueError(f"env: must be analytic or sumo, got {self.env!r}")
        if self.env == "analytic":
            if self.sumo is not None or self.ray is not None:
                raise ValueError("sumo / ray: only with env sumo")
            return
        if self.sumo is None:
            raise ValueError("sumo: env sumo needs its SumoEnvConfig")
        if self.workers < 1 or self.episodes_per_iter % self.workers:
            raise ValueError(f"episodes_per_iter: must be a multiple of workers "
                             f"({self.workers}), got {self.episodes_per_iter}")
        if self.rounds != self.sumo.rounds or self.obs_version != self.sumo.obs_version:
            raise ValueError("rounds / obs_version: must equal the SUMO env's")
        bad = [k for k, on in (("credit difference", self.credit != "shared"),
                               ("bc_warmstart", self.bc_warmstart > 0),
                               ("tune_threshold", self.tune_threshold),
                               ("threshold_by_ve", self.threshold_by_ve),
                               ("faults", self.faults is not None)) if on]
        if bad:
            raise ValueError(f"env sumo: {', '.join(bad)} need(s) the analytic model; train "
                             "in SUMO with the shared credit")

    def objective(self) -> Objective:
        return Objective(RewardConfig(), self.margin, self.hinge_weight)

    @property
    def ve_spec(self) -> VeSpec:
        """The v_e trained on: one speed, or the range drawn per episode."""
        return VeSpec.of(self.v_e, self.v_e_range, self.v_e_step)

    def distribution(self) -> TrainDistribution | None:
        if self.mix == "fixed" and self.v_e_range is None:
            return None
        return TrainDistribution(
            mix=self.mix, fixed=(self.p_cav, self.p_chv, self.p_av, self.p_hv),
            p_range=tuple(self.p_range), dirichlet_alpha=self.dirichlet_alpha,  # type: ignore[arg-type]
            dirichlet_share=self.dirichlet_share, ve=self.ve_spec)

    def env_config(self) -> EnvConfig:
        return EnvConfig(
            n_episodes=self.episodes_per_iter,
            n_vehicles=self.n_vehicles,
            rounds=self.rounds,
            penetration=Penetration(self.p_cav, self.p_chv, self.p_av, self.p_hv),
            random_penetration=self.random_penetration,
            v_e=self.v_e,
            topology=TopologyConfig("ps2", self.l_max, self.comm_range_m, self.bridging),
            reward=RewardConfig(),
            faults=self.faults,
            distribution=self.distribution(),
            obs_version=self.obs_version,
            profile=self.profile(),
        )

    def profile(self) -> ModelProfile | None:
        """The --model profile; None = the paper's analytic model (the exact old path)."""
        prof = resolve_profile(self.model)
        return None if prof.analytic else prof


# ============================================================================ networks
def mlp(sizes: list[int], gen: torch.Generator, out_std: float) -> nn.Sequential:
    """Linear/ReLU stack, orthogonal init (CleanRL) drawn from ``gen``."""
    layers: list[nn.Module] = []
    for i in range(len(sizes) - 1):
        lin = nn.Linear(sizes[i], sizes[i + 1])
        last = i == len(sizes) - 2
        nn.init.orthogonal_(lin.weight, out_std if last else float(np.sqrt(2)), generator=gen)
        nn.init.zeros_(lin.bias)
        layers.append(lin)
        if not last:
            layers.append(nn.ReLU())
    return nn.Sequential(*layers)


class Actor(nn.Module):
    """o_i (11, or 16 for observation version 2) -> logit of P(join); shared by all agents,
    runs decentralized."""

    def __init__(self, hidden: int, gen: torch.Generator, n_in: int = OBS_DIM) -> None:
        super().__init__()
        self.net = mlp([n_in, hidden, hidden, 1], gen, 0.01)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.net(x).squeeze(-1)

    def numpy_layers(self) -> tuple[list[np.ndarray], list[np.ndarray]]:
        lins = [m for m in self.net if isinstance(m, nn.Linear)]
        return (
            [m.weight.detach().numpy().copy() for m in lins],
            [m.bias.detach().numpy().copy() for m in lins],
        )


class Critic(nn.Module):
    """Centralized V(s): mean over an episode's agents of phi(o_i), with round / K -> value."""

    def __init__(self, hidden: int, gen: torch.Generator, n_in: int = OBS_DIM) -> None:
        super().__init__()
        # one layer per agent: the embedding runs on every agent sample, the head once per unit
        self.embed = mlp([n_in, hidden], gen, float(np.sqrt(2)))
        self.head = mlp([hidden + 1, hidden, 1], gen, 1.0)

    def forward(self, x: torch.Tensor, unit: torch.Tensor, n_units: int,
                round_frac: torch.Tensor) -> torch.Tensor:
        """x (M, 11) agent observations, unit (M,) in [0, n_units): their (episode, round)."""
        e = torch.relu(self.embed(x))
        pooled = torch.zeros(n_units, e.shape[1]).index_add_(0, unit, e)
        cnt = torch.zeros(n_units).index_add_(0, unit, torch.ones_like(unit, dtype=torch.float32))
        pooled = pooled / cnt.clamp(min=1.0)[:, None]
        return self.head(torch.cat([pooled, round_frac[:, None]], dim=1)).squeeze(-1)


# ============================================================================ GAE
def gae(rewards: np.ndarray, values: np.ndarray, dones: np.ndarray, last_value: np.ndarray,
        gamma: float, lam: float) -> tuple[np.ndarray, np.ndarray]:
    """Advantages and returns; arrays (T, E); dones[t] = episode ended after step t."""
    T = rewards.shape[0]
    adv = np.zeros_like(rewards)
    last = np.zeros(rewards.shape[1:])
    for t in reversed(range(T)):
        nxt = last_value if t == T - 1 else values[t + 1]
        nonterm = 1.0 - dones[t]
        delta = rewards[t] + gamma * nxt * nonterm - values[t]
        last = delta + gamma * lam * nonterm * last
        adv[t] = last
    return adv, adv + values


# ============================================================================ training
@dataclass(frozen=True)
class _Run:
    """One training run's fixed parts: its folder, env, networks, optimiser and torch RNG."""

    args: Args
    out: Path
    cfg: EnvConfig
    env: Any  # TopoVecEnv, or envs.workers.SumoVecEnv (env sumo)
    gen: torch.Generator
    actor: Actor
    critic: Critic
    opt: torch.optim.Optimizer

    @property
    def ckpt_path(self) -> Path:
        return self.out / "checkpoint.pt"


class _ValSet(NamedTuple):
    """The fixed validation sequences (own stream, never trained on) and their setting."""

    types: np.ndarray
    v: np.ndarray
    setting: EvalSetting
    sumo_draws: list | None = None  # env sumo: the validation episodes (sumo_train.val_draws)


class _Start(NamedTuple):
    """Where the PPO iterations start: deployment threshold, wall time so far, the BC record."""

    threshold: float
    wall: float
    bc_info: dict[str, Any]


def train(args: Args) -> Path:
    run = _set_up(args)
    try:
        val = _validation_set(args, run.cfg)
        start, wall, best = _resume(run)
        warm = _warm_start(run, val, start, wall)
        it, wall = _iterate(run, val, start, warm, best)
        _export_final(run, val, best, it, wall, warm)
    finally:
        if args.env == "sumo":
            run.env.close()  # the SUMO workers
    if args.plot:
        _plot(run)
    return run.out


def _plot(run: _Run) -> None:
    args = run.args
    if args.env == "sumo":
        from platoonctl.train.sumo_train import SUMO_PANELS

        assert args.sumo is not None
        common.plot_curves(run.out / "progress.csv", run.out / "curves.png",
                           f"PPO-CTDE in SUMO ({args.sumo.dynamics} dynamics), "
                           f"{', '.join(args.sumo.scenarios)}", panels=SUMO_PANELS)
        return
    common.plot_curves(run.out / "progress.csv", run.out / "curves.png",
                       f"PPO-CTDE, v_e = {args.ve_spec.describe()}, N = {args.n_vehicles}")


def _make_env(args: Args, cfg: EnvConfig, out: Path) -> Any:
    """The analytic batched env, or (env sumo) the SUMO workers, their scratch folder and
    PS2 baseline cache inside the run's folder (a resume reuses the baselines)."""
    if args.env != "sumo":
        return TopoVecEnv(cfg, seed=args.seed)
    from platoonctl.envs.workers import SumoVecEnv

    assert args.sumo is not None
    return SumoVecEnv(args.sumo, workers=args.workers, seed=args.seed, work=out / "sumo_work",
                      cache=out / "sumo_baselines", ray_address=args.ray)


def _set_up(args: Args) -> _Run:
    """Output folder, determinism and the run record first; then the env, the networks (init
    drawn from the one torch generator, actor before critic) and the joint Adam optimiser."""
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    common.make_deterministic(args.threads)
    common.start_record(out, args.threads)  # before any work: the commit training starts from
    cfg = args.env_config()
    gen = torch.Generator().manual_seed(args.seed)
    n_in = obs_dim(args.obs_version)
    actor, critic = Actor(args.hidden, gen, n_in), Critic(args.critic_hidden, gen, n_in)
    with torch.no_grad():  # start near PS2 (all join) if asked: p -> logit
        actor.net[-1].bias.fill_(float(np.log(args.init_join_prob / (1 - args.init_join_prob))))
    if args.init is not None:  # fine-tune: the init policy's weights, its threshold folded in
        from platoonctl.train.sumo_train import load_init

        load_init(actor, args.init, args.init_v_e)
    env = _make_env(args, cfg, out)
    params = list(actor.parameters()) + list(critic.parameters())
    opt = torch.optim.Adam(params, lr=args.lr, eps=1e-5)
    return _Run(args, out, cfg, env, gen, actor, critic, opt)


def _validation_set(args: Args, cfg: EnvConfig) -> _ValSet:
    """Validation: the deterministic policy (P(join) > 0.5, as deployed) on fixed sequences."""
    vrng = np.random.default_rng(np.random.SeedSequence([args.seed, VAL_STREAM]))
    val_types, val_v = draw_context(vrng, cfg, args.val_episodes)
    spec = cfg.distribution.ve_spec if cfg.distribution is not None else None
    if spec is not None and not spec.is_fixed:
        # every 0.1 m/s of the trained range in turn, not a random draw: the selection sees
        # each speed (a zone like 21.0-21.3 m/s cannot go unvisited)
        val_v = np.resize(np.asarray(spec.visited(), dtype=np.float64), args.val_episodes)
    val_setting = EvalSetting(args.v_e, args.rounds, cfg.topology, cfg.reward,
                              cfg.profile)
    draws = None
    if args.sumo is not None:
        from platoonctl.train.sumo_train import val_draws

        draws = val_draws(args.sumo, args.seed, args.val_episodes)
    return _ValSet(val_types, val_v, val_setting, draws)


def _resume(run: _Run) -> tuple[int, float, dict[str, Any]]:
    """Start iteration, wall time and the best validated actor so far: fresh, or (``resume``)
    restored from the checkpoint with the networks, optimiser and both RNG states in place."""
    args = run.args
    start, wall = 0, 0.0
    best: dict[str, Any] = {"reward": -np.inf, "iteration": -1, "actor": None, "wall_s": 0.0}
    if args.resume and run.ckpt_path.exists():
        check_resume_args(args, run.out / "args.json")
        ck = common.load_checkpoint(run.ckpt_path)
        run.actor.load_state_dict(ck["actor"])
        run.critic.load_state_dict(ck["critic"])
        run.opt.load_state_dict(ck["opt"])
        run.gen.set_state(ck["torch_gen"])
        common.set_rng_state(run.env.rng, ck["np_rng"])
        start, wall = int(ck["iteration"]), float(ck["wall_s"])
        best = {"reward": float(ck["best_reward"]), "iteration": int(ck["best_iteration"]),
                "actor": ck["best_actor"] or None, "wall_s": float(ck["best_wall_s"])}
    return start, wall, best


def _warm_start(run: _Run, val: _ValSet, start: int, wall: float) -> _Start:
    """The optional BC/DAgger warm start, the starting deployment threshold and, after a warm
    start, its own validation figure and ``policy_bc`` export: what PPO has to improve on."""
    args, actor = run.args, run.actor
    threshold = 0.5
    bc_info: dict[str, Any] = {}
    if args.bc_warmstart and start == 0:  # a resumed run has its warm start in the checkpoint
        t0 = time.perf_counter()
        bc_info = bc_warmstart(args, run.cfg, actor, run.gen, val.setting)
        wall += time.perf_counter() - t0
        bc_info["wall_s"] = wall
    if args.tune_threshold:
        threshold, _ = bc.choose_threshold(actor, val.types, val.setting, v_rows=val.v,
                                           obs_version=args.obs_version)
    if bc_info:  # the warm start's own validation figure: what PPO has to improve on
        bc_info["threshold"] = threshold
        bc_info |= {f"start_{k}": v for k, v in validate(
            actor, val.types, val.setting, None, threshold, v_rows=val.v,
            obs_version=args.obs_version).items()}
        export(actor, args, run.out / "policy_bc", {"iterations": 0, "bc": bc_info,
                                                    "note": "the BC/DAgger start, before PPO"},
               threshold, by_ve(actor, args, val.types, val.setting, val.v))
    return _Start(threshold, wall, bc_info)


def _iterate(run: _Run, val: _ValSet, start: int, warm: _Start,
             best: dict[str, Any]) -> tuple[int, float]:
    """The PPO iterations (``common.run_iterations``, which updates ``best`` in place) with
    ``args.json``, the progress log and checkpoints of all a bit-for-bit resume needs.
    Returns the iteration count and the training wall time [s]."""
    args, out, env, actor, critic = run.args, run.out, run.env, run.actor, run.critic
    opt, gen, threshold = run.opt, run.gen, warm.threshold
    atomic.write_text(out / "args.json", json.dumps(dataclasses.asdict(args), indent=2))
    fields = common.LOG_FIELDS
    if args.env == "sumo":
        from platoonctl.train.sumo_train import SUMO_LOG_FIELDS

        fields = (*fields, *SUMO_LOG_FIELDS)
    log = common.CsvLog(out / "progress.csv", fields, keep=start)
    args_json = json.dumps(dataclasses.asdict(args))

    def snapshot(iteration: int, wall_s: float) -> dict[str, Any]:
        return {
            "actor": copy.deepcopy(actor.state_dict()), "critic": copy.deepcopy(critic.state_dict()),
            "opt": copy.deepcopy(opt.state_dict()), "torch_gen": gen.get_state(),
            "np_rng": common.rng_state(env.rng), "iteration": iteration, "wall_s": wall_s,
            "best_reward": float(best["reward"]), "best_iteration": int(best["iteration"]),
            "best_actor": best["actor"] or {}, "best_wall_s": float(best["wall_s"]),
            "args_json": args_json,  # the settings, for a resume whose args.json is gone
        }

    return common.run_iterations(
        desc="ppo", args=args, start=start, wall=warm.wall,
        step=lambda: (iteration_difference(args, env, actor, opt, gen, threshold)
                      if args.credit == "difference"
                      else iteration(args, env, actor, critic, opt, gen)),
        validate=lambda: _validate(run, val, threshold),
        actor=actor, best=best, snapshot=snapshot,
        export_last=lambda it, w: export(actor, args, out / "policy_last",
                                         {"iterations": it, "wall_s": w}, threshold),
        log=log, ckpt_path=run.ckpt_path,
    )


def _validate(run: _Run, val: _ValSet, threshold: float) -> dict[str, float]:
    """The deterministic policy on the validation set: analytic sequences, or SUMO draws."""
    if val.sumo_draws is not None:
        from platoonctl.train.sumo_train import validate as validate_sumo

        return validate_sumo(run.env, run.actor, val.sumo_draws)
    return validate(run.actor, val.types, val.setting, None, threshold, v_rows=val.v,
                    obs_version=run.args.obs_version)


def _export_final(run: _Run, val: _ValSet, best: dict[str, Any], it: int, wall: float,
                  warm: _Start) -> None:
    """``policy_last`` = the final weights; ``policy`` = the best validated ones (select_best),
    with the deployment threshold(s) chosen on validation for them when asked."""
    args, actor, out = run.args, run.actor, run.out
    threshold, bc_info = warm.threshold, warm.bc_info
    info = {"iterations": it, "wall_s": wall, "bc": bc_info}
    export(actor, args, out / "policy_last", info, threshold)
    if args.select_best and best["actor"] is not None:
        actor.load_state_dict(best["actor"])
        info = {"iterations": it, "wall_s": wall, "bc": bc_info,
                "selected": "best validation reward",
                "selected_iteration": best["iteration"], "selected_wall_s": best["wall_s"],
                "val_reward": best["reward"], "val_episodes": args.val_episodes}
    if args.tune_threshold:  # the threshold of the exported weights, on the validation set
        t0 = time.perf_counter()
        threshold, table = bc.choose_threshold(actor, val.types, val.setting, v_rows=val.v,
                                               obs_version=args.obs_version)
        info |= {"threshold_val": table[threshold],
                 "wall_s_with_threshold": wall + time.perf_counter() - t0}
    t0 = time.perf_counter()
    table = by_ve(actor, args, val.types, val.setting, val.v)
    if table is not None:
        info["wall_s_with_threshold"] = info.get("wall_s_with_threshold", wall) \
            + time.perf_counter() - t0
    export(actor, args, out / "policy", info, threshold, table)


def by_ve(actor: Actor, args: Args, types: np.ndarray, s: EvalSetting,
          v: np.ndarray) -> dict[str, Any] | None:
    """The per-v_e deployment thresholds (``bc.choose_threshold_by_ve``) if asked for."""
    if not (args.threshold_by_ve and args.obs_version >= 2):
        return None
    return bc.choose_threshold_by_ve(actor, types, s, v, args.obs_version,
                                     select_margin=args.select_margin)


def check_resume_args(args: Args, path: Path) -> None:
    """A resumed run must use the settings of the checkpointed one (else: ValueError)."""
    if not path.exists():
        return
    saved = json.loads(path.read_text())
    if not isinstance(saved, dict):
        raise ValueError(f"resume: {path}: the settings must be a JSON object")
    check_same_settings(saved, args, path)


def bc_warmstart(args: Args, cfg: EnvConfig, actor: Actor, gen: torch.Generator,
                 s: EvalSetting) -> dict[str, Any]:
    """Oracle-guided initialisation: ``bc_warmstart`` DAgger rounds of behaviour cloning on the
    oracle's actions for ``bc_sequences`` sequences of a separate stream (BC_STREAM)."""
    rng = np.random.default_rng(np.random.SeedSequence([args.seed, BC_STREAM]))
    types, v = draw_context(rng, cfg, args.bc_sequences)
    lab = dataclasses.replace(s, reward=dataclasses.replace(
        s.reward, penalty_threshold=s.reward.penalty_threshold - args.bc_margin))
    groups = [(np.flatnonzero(v == val), dataclasses.replace(lab, v_e=float(val)))
              for val in np.unique(v)]
    labels = [bc.oracle_labels(types[idx], sg, args.bc_budgets) for idx, sg in groups]
    if args.bc_canonical:
        labels = [(c, c.astype(np.float32)) for c in
                  (bc.canonical_labels(types[idx], h, sg)
                   for (idx, sg), (h, _) in zip(groups, labels, strict=True))]
    xs, ys, losses = [], [], []
    for r in range(args.bc_warmstart):
        for (idx, sg), (hard, soft) in zip(groups, labels, strict=True):
            x, y = bc.dagger_dataset(actor if r else None, types[idx], hard, soft, sg,
                                     args.obs_version)
            xs.append(x)
            ys.append(y)
        losses.append(bc.bc_fit(actor, np.concatenate(xs), np.concatenate(ys), gen,
                                args.bc_steps, args.bc_lr))
    hard_all = np.concatenate([h for h, _ in labels])
    t_all = np.concatenate([types[idx] for idx, _ in groups])
    return {"rounds": args.bc_warmstart, "sequences": args.bc_sequences,
            "label_margin": args.bc_margin, "canonical_labels": args.bc_canonical,
            "loss_first": losses[0][0], "loss_last": losses[-1][-1],
            "oracle_join_rate": float(hard_all[t_all < 2].mean())}


def validate(actor: Actor, types: np.ndarray, s: EvalSetting,
             base: dict[str, np.ndarray] | None = None, threshold: float = 0.5, *,
             v_rows: np.ndarray | None = None, obs_version: int = 1) -> dict[str, float]:
    """Deterministic policy (join iff P(join) > threshold) on the validation sequences, final
    round (``v_rows``: each sequence's v_e; default s.v_e; ``base`` is recomputed)."""
    zt = float(np.log(threshold / (1.0 - threshold)))

    def act(obs: np.ndarray) -> np.ndarray:
        with torch.no_grad():
            return (actor(torch.from_numpy(obs)) > zt).numpy()

    v = np.full(len(types), s.v_e) if v_rows is None else v_rows
    m = policy_rows(act, types, v, s, obs_version)
    return {"val_reward": float(np.mean(m["reward"])),
            "val_r_capacity": float(np.mean(m["r_capacity"])),
            "val_penalty_rate": float(np.mean(m["r_penalty"] < 0))}


def export(actor: Actor, args: Args, stem: Path, extra: dict[str, Any],
           threshold: float = 0.5, by_ve: dict[str, Any] | None = None) -> Path:
    from platoonctl.policy.drl import save_policy

    w, b = actor.numpy_layers()
    meta = {
        "algo": "ppo-ctde",
        "training_args": dataclasses.asdict(args),
        "training": extra,
        "git_sha": common.start_sha(stem.parent),
        "reproducibility": common.run_record(stem.parent),
        "obs_version": args.obs_version,
        "obs_version_trained": args.obs_version,
        "join_threshold": float(threshold),
        "model_profile": resolve_profile(args.model).record(args.model),
    }
    if args.env == "sumo":  # where it was trained: scenarios, dynamics, the env's config
        from platoonctl.train.sumo_train import trained_in

        assert args.sumo is not None
        init = None
        if args.init is not None:
            from platoonctl.train.sumo_train import init_layers, init_threshold_logit

            m = init_layers(args.init)[2]
            init = {"policy": args.init, "label": m["label"], "identity": m["identity"],
                    "threshold_logit_folded": init_threshold_logit(m, args.init_v_e),
                    "at_v_e": args.init_v_e}
        meta["trained_in"] = trained_in(args.sumo, args.workers, init)
    if by_ve is not None:
        meta["join_threshold_by_ve"] = by_ve
    return save_policy(stem, w, b, meta)


def iteration(args: Args, env: Any, actor: Actor, critic: Critic,
              opt: torch.optim.Optimizer, gen: torch.Generator) -> dict[str, float]:
    """One rollout of E episodes x K rounds, then PPO epochs; returns the log row."""
    if args.env == "sumo":  # episodes_per_iter / W groups of W SUMO episodes, one batch
        from platoonctl.train.sumo_train import log_row, merge

        W = env.n_episodes
        roll = merge([_rollout_shared(args, env, actor, critic, gen)
                      for _ in range(args.episodes_per_iter // W)], W)
    else:
        roll = _rollout_shared(args, env, actor, critic, gen)
    targets = _shared_advantages(args, roll)
    stats = _update_shared(args, actor, critic, opt, gen, roll, targets)
    # the log row (final round)
    row = _log_row(roll.infos, roll.rewards, len(roll.x), stats)
    if args.env == "sumo":
        row |= log_row(roll.infos, roll.rewards)
    return row


def _sample(logit: torch.Tensor,
            gen: torch.Generator) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """P(join), actions ~ Bernoulli(sigmoid(logit)) drawn from ``gen``, their log-probabilities."""
    p = torch.sigmoid(logit)
    a = (torch.rand(p.shape, generator=gen) < p).float()
    logp = -nn.functional.binary_cross_entropy_with_logits(logit, a, reduction="none")
    return p, a, logp


def _env_actions(mask: np.ndarray, a: torch.Tensor) -> np.ndarray:
    """The env's int8 action array: the agents' sampled actions, 0 in every other slot."""
    full = np.zeros(mask.shape, dtype=np.int8)
    full[mask] = a.numpy().astype(np.int8)
    return full


def _rollout_shared(args: Args, env: TopoVecEnv, actor: Actor, critic: Critic,
                    gen: torch.Generator) -> SharedRollout:
    """Rollout: sampled actions of every agent, round by round, and the critic's values
    (E: the episodes the env steps at once; a SUMO env's mask changes as vehicles come/go)."""
    obs, _ = env.reset()
    E, K = obs.shape[0], args.rounds
    xs, units, acts, logps = [], [], [], []
    values = np.zeros((K, E))
    rewards = np.zeros((K, E))
    dones = np.zeros((K, E))
    infos: list[dict[str, np.ndarray]] = []
    for k in range(K):
        mask = env.agent_mask
        ep = np.nonzero(mask)[0]
        x = torch.from_numpy(obs[mask])
        u = torch.from_numpy(ep + k * E)
        with torch.no_grad():
            logit = actor(x)
            _, a, logp = _sample(logit, gen)
            v = critic(x, torch.from_numpy(ep), E, torch.full((E,), k / K))
        obs, r, term, trunc, info = env.step(_env_actions(mask, a))
        xs.append(x)
        units.append(u)
        acts.append(a)
        logps.append(logp)
        values[k], rewards[k], dones[k] = v.numpy(), r, (term | trunc)
        infos.append(info)
    return SharedRollout(torch.cat(xs), torch.cat(units), torch.cat(acts), torch.cat(logps),
                          values, rewards, dones, infos)


class _UnitTargets(NamedTuple):
    """Per unit (index k * E + e): the GAE advantage (normalised if asked), the return, k / K."""

    adv: torch.Tensor
    ret: torch.Tensor
    round_frac: torch.Tensor


def _shared_advantages(args: Args, roll: SharedRollout) -> _UnitTargets:
    """Advantages: GAE over the K rounds of the shared episode reward, one per unit."""
    E, K = args.episodes_per_iter, args.rounds
    adv, ret = gae(roll.rewards, roll.values, roll.dones, np.zeros(E), args.gamma,
                   args.gae_lambda)
    adv_u = torch.from_numpy(adv.reshape(-1)).float()  # unit index = k * E + e
    ret_u = torch.from_numpy(ret.reshape(-1)).float()
    if args.norm_adv:
        adv_u = (adv_u - adv_u.mean()) / (adv_u.std() + 1e-8)
    round_frac = torch.arange(K * E).div(E, rounding_mode="floor").float() / K
    return _UnitTargets(adv_u, ret_u, round_frac)


def _update_shared(args: Args, actor: Actor, critic: Critic, opt: torch.optim.Optimizer,
                   gen: torch.Generator, roll: SharedRollout,
                   targets: _UnitTargets) -> dict[str, list[float]]:
    """Update: PPO epochs over minibatches of whole units (every agent of an (episode, round),
    as the critic pools them): clipped surrogate - entropy bonus + value loss."""
    E, K = args.episodes_per_iter, args.rounds
    n_units = K * E
    mb = max(1, n_units // args.minibatches)
    stats = _new_stats()
    order = torch.argsort(roll.unit)  # agents sorted by unit: a unit's agents are contiguous
    Xs, Us, As, LPs = roll.x[order], roll.unit[order], roll.act[order], roll.logp[order]
    bounds = torch.searchsorted(Us, torch.arange(n_units + 1))
    for _ in range(args.update_epochs):
        perm = torch.randperm(n_units, generator=gen)
        for s in range(0, n_units, mb):
            sel_units = perm[s : s + mb]
            idx = torch.cat([torch.arange(bounds[j], bounds[j + 1]) for j in sel_units.tolist()])
            local = torch.empty(n_units, dtype=torch.long)
            local[sel_units] = torch.arange(len(sel_units))
            x, uu, a, lp_old = Xs[idx], Us[idx], As[idx], LPs[idx]
            sur = _surrogate(actor(x), a, lp_old, targets.adv[uu], args.clip_coef)
            v = critic(x, local[uu], len(sel_units), targets.round_frac[sel_units])
            v_loss = 0.5 * ((v - targets.ret[sel_units]) ** 2).mean()
            loss = sur.pg - args.ent_coef * sur.ent + args.vf_coef * v_loss
            opt.zero_grad()
            loss.backward()
            # clipped separately: the critic's gradient (rewards of order 100 when penalised)
            # would otherwise dominate the joint norm and starve the actor
            nn.utils.clip_grad_norm_(actor.parameters(), args.max_grad_norm)
            nn.utils.clip_grad_norm_(critic.parameters(), args.max_grad_norm)
            opt.step()
            _record(stats, sur, v_loss, args.clip_coef)
    return stats


class _Surrogate(NamedTuple):
    """A minibatch's clipped surrogate loss, entropy, and the ratios behind them."""

    pg: torch.Tensor
    ent: torch.Tensor
    ratio: torch.Tensor
    lp: torch.Tensor
    lp_old: torch.Tensor


def _surrogate(logit: torch.Tensor, a: torch.Tensor, lp_old: torch.Tensor, adv: torch.Tensor,
               clip_coef: float) -> _Surrogate:
    """PPO's clipped surrogate (to minimise) and the Bernoulli entropy of ``logit``."""
    lp = -nn.functional.binary_cross_entropy_with_logits(logit, a, reduction="none")
    ratio = torch.exp(lp - lp_old)
    pg = torch.max(-adv * ratio, -adv * ratio.clamp(1 - clip_coef, 1 + clip_coef)).mean()
    p = torch.sigmoid(logit)
    ent = nn.functional.binary_cross_entropy_with_logits(logit, p, reduction="none").mean()
    return _Surrogate(pg, ent, ratio, lp, lp_old)


def _new_stats() -> dict[str, list[float]]:
    """The update statistics, one value per minibatch, in the log row's order."""
    return {"policy_loss": [], "value_loss": [], "entropy": [], "approx_kl": [], "clip_frac": []}


def _record(stats: dict[str, list[float]], sur: _Surrogate, value_loss: torch.Tensor | float,
            clip_coef: float) -> None:
    """Append one minibatch's statistics (approximate KL and clip fraction of its ratios)."""
    with torch.no_grad():
        stats["policy_loss"].append(float(sur.pg))
        stats["value_loss"].append(float(value_loss))
        stats["entropy"].append(float(sur.ent))
        stats["approx_kl"].append(float(((sur.ratio - 1) - (sur.lp - sur.lp_old)).mean()))
        stats["clip_frac"].append(float(((sur.ratio - 1).abs() > clip_coef).float().mean()))


#: env info keys logged (mean over episodes of the final round) in every iteration's row
_ROW_KEYS = ("reward", "r_capacity", "r_stability", "r_penalty", "capacity", "capacity_base",
             "gh", "gh_base", "mean_size", "mean_size_base", "max_size", "max_size_base",
             "n_platoons", "n_platoons_base", "join_rate")


def _log_row(infos: list[dict], rewards: np.ndarray, n_decisions: int,
             stats: dict[str, list[float]]) -> dict[str, float]:
    """One iteration's log row: the final round's metrics, the return and the update stats."""
    fin = infos[-1]
    row: dict[str, float] = {k: float(np.mean(fin[k])) for k in _ROW_KEYS if k in fin}
    if "r_penalty" in fin:
        row["penalty_rate"] = float(np.mean(fin["r_penalty"] < 0))
    row["episode_return"] = float(rewards.sum(axis=0).mean())
    row["agent_decisions"] = float(n_decisions)
    row |= {k: float(np.mean(v)) for k, v in stats.items()}
    return row


def iteration_difference(args: Args, env: TopoVecEnv, actor: Actor,
                         opt: torch.optim.Optimizer, gen: torch.Generator,
                         threshold: float = 0.5) -> dict[str, float]:
    """One PPO iteration with the exact counterfactual advantage of every agent
    (``platoonctl.train.credit``): rollout of E episodes x K rounds (sampled actions), each
    agent's advantage A_i = (1 - pi(a_i)) (J(a) - J(a with a_i flipped)) of the training
    objective J (hinge below the cliff), scaled by its standard deviation; clipped surrogate +
    entropy over minibatches of agent samples.  The centralized critic is the analytic model
    (no learned value function).  The behaviour policy is sigmoid((logit - z_thr) / T), z_thr =
    the deployment threshold's logit: its mode is the deployed deterministic rule, and T < 1
    keeps the rollouts close to it."""
    z_thr = float(np.log(threshold / (1.0 - threshold)))
    roll = _rollout_difference(args, env, actor, gen, z_thr)
    # advantages: scaled by their standard deviation (not centred)
    roll = roll._replace(adv=roll.adv / (roll.adv.std() + 1e-8))
    stats = _update_difference(args, actor, opt, gen, roll, z_thr)
    return _log_row(roll.infos, roll.rewards, len(roll.x), stats)


class _AgentRollout(NamedTuple):
    """E episodes x K rounds as agent samples (observation, action, behaviour log-probability,
    counterfactual advantage), with the rewards (K, E) and the env infos of every round."""

    x: torch.Tensor
    act: torch.Tensor
    logp: torch.Tensor
    adv: torch.Tensor
    rewards: np.ndarray
    infos: list[dict[str, np.ndarray]]


def _rollout_difference(args: Args, env: TopoVecEnv, actor: Actor, gen: torch.Generator,
                        z_thr: float) -> _AgentRollout:
    """Rollout under the behaviour policy with each agent's exact counterfactual advantage
    (unscaled), round by round."""
    K, T = args.rounds, args.temperature
    obj = args.objective()
    obs, _ = env.reset()
    fm = flip_model(env.types, env.v_e, env.cfg.topology, env.cfg.params, env._spacing,
                    env.cfg.profile)
    mask = env.agent_mask
    xs, acts, logps, advs = [], [], [], []
    rewards = np.zeros((K, env.cfg.n_episodes))
    infos: list[dict[str, np.ndarray]] = []
    for k in range(K):
        x = torch.from_numpy(obs[mask])
        with torch.no_grad():
            p, a, logp = _sample((actor(x) - z_thr) / T, gen)
        obs, r, _, _, info = env.step(_env_actions(mask, a))
        advs.append(_counterfactual_advantage(env, fm, obj, info, mask, a, p))
        xs.append(x)
        acts.append(a)
        logps.append(logp)
        rewards[k] = r
        infos.append(info)
    return _AgentRollout(torch.cat(xs), torch.cat(acts), torch.cat(logps), torch.cat(advs),
                         rewards, infos)


def _counterfactual_advantage(env: TopoVecEnv, fm: FlipModel, obj: Objective,
                              info: dict[str, np.ndarray], mask: np.ndarray, a: torch.Tensor,
                              p: torch.Tensor) -> torch.Tensor:
    """A_i = (1 - pi(a_i)) (J(a) - J(a with a_i flipped)) of the round just stepped."""
    topo = env.last_topology
    assert topo is not None
    now, flip = flip_values(fm, topo, info["capacity_base"], info["gh_base"], obj)
    ep = np.nonzero(mask)[0]
    diff = now[ep] - flip[mask]
    p_taken = torch.where(a > 0, p, 1 - p).numpy().astype(np.float64)
    return torch.from_numpy((1.0 - p_taken) * diff).float()


def _update_difference(args: Args, actor: Actor, opt: torch.optim.Optimizer,
                       gen: torch.Generator, roll: _AgentRollout,
                       z_thr: float) -> dict[str, list[float]]:
    """Update: PPO epochs over minibatches of agent samples, clipped surrogate - entropy bonus
    of the behaviour policy; no value loss (the critic is the analytic model)."""
    T = args.temperature
    n_samples = len(roll.x)
    mb = max(1, n_samples // args.minibatches)
    stats = _new_stats()
    for _ in range(args.update_epochs):
        perm = torch.randperm(n_samples, generator=gen)
        for s0 in range(0, n_samples, mb):
            idx = perm[s0 : s0 + mb]
            logit = (actor(roll.x[idx]) - z_thr) / T
            sur = _surrogate(logit, roll.act[idx], roll.logp[idx], roll.adv[idx], args.clip_coef)
            loss = sur.pg - args.ent_coef * sur.ent
            opt.zero_grad()
            loss.backward()
            nn.utils.clip_grad_norm_(actor.parameters(), args.max_grad_norm)
            opt.step()
            _record(stats, sur, 0.0, args.clip_coef)
    return stats
