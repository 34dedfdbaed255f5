"""Oracle-guided initialisation of the actor: behaviour cloning (DAgger) + a deployment threshold.

Why.  The reward's optimum (``platoonctl.core.oracle.solve_oracle``) sits at the 5 % capacity
cliff, and PPO with one shared reward per ~500 agents learns the weak per-vehicle signal slowly.
The oracle gives a per-vehicle label instead: its join decision on the same sequence.

* ``oracle_labels``: the oracle's actions on training sequences (once; they do not depend on the
  round or on the policy).
* ``dagger_dataset``: the observations the *current* actor produces in its own K decision rounds
  (round 0 = empty topology, as in training and deployment), plus those of the oracle's own
  topology, each labelled with the oracle's action of that vehicle.  Re-collecting with the updated
  actor (DAgger) covers the states the deployed policy really visits.
* ``bc_fit``: cross-entropy on those labels, Adam, minibatches (torch, seeded generator).
  The actor then predicts P(oracle joins | observation) per observation class.
* ``choose_threshold``: the deterministic rule is "join iff P(join) > threshold"; the threshold is
  picked on validation sequences by the mean final-round reward (it decides how many observation
  classes leave, i.e. where the policy sits relative to the capacity cliff).  Stored in the policy
  JSON as ``join_threshold`` and used by ``DRLPolicy.act``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import replace

import numpy as np
import torch
from numpy.typing import NDArray
from torch import nn

from platoonctl.core.metrics import MetricConfig
from platoonctl.core.observation import build_observations
from platoonctl.core.topology import Scheme, TopologyConfig, build_topology
from platoonctl.core.types import IS_CONNECTED
from platoonctl.train.evaluation import EvalSetting, policy_rows


def _cfg(s: EvalSetting) -> TopologyConfig:
    return TopologyConfig(Scheme.PS2, s.topology.l_max, s.topology.comm_range_m,
                          s.topology.bridging)


def oracle_labels(types: NDArray, s: EvalSetting,
                  budgets: Sequence[float] = ()) -> tuple[NDArray[np.int8], NDArray[np.float32]]:
    """The oracle's join decisions (E, N) at the setting's reward (the exact optimum per
    sequence), and the soft BC targets: the share of the capacity-loss budgets
    ``budgets`` (penalty thresholds, plus the setting's own) at which the oracle joins.  A vehicle
    that stays out already at a small budget is an efficient leaver; the soft target orders the
    observation classes by that, so the deployment threshold cuts them in the right order."""
    from platoonctl.core.oracle import solve_oracle

    def solve(rc) -> NDArray[np.int8]:
        res = solve_oracle(types, _cfg(s), MetricConfig(s.v_ref), rc)
        return np.asarray(res.actions, dtype=np.int8).reshape(types.shape)

    hard = solve(s.reward)
    soft = hard.astype(np.float32)
    for b in budgets:
        soft += solve(replace(s.reward, penalty_threshold=float(b)))
    return hard, soft / (1 + len(budgets))


def _actor_act(actor: nn.Module, threshold: float = 0.5):
    logit_thr = float(np.log(threshold / (1.0 - threshold)))

    def act(obs: NDArray) -> NDArray:
        with torch.no_grad():
            return (actor(torch.from_numpy(np.ascontiguousarray(obs))) > logit_thr).numpy()

    return act


def dagger_dataset(actor: nn.Module | None, types: NDArray, hard: NDArray, soft: NDArray,
                   s: EvalSetting, obs_version: int = 1
                   ) -> tuple[NDArray[np.float32], NDArray[np.float32]]:
    """C-vehicle observations (M, 11) and BC targets (M,) of the states the actor visits in its
    K rounds (all rounds' inputs) and of the oracle's own topology (from ``hard``).
    ``actor=None``: only the empty topology and the oracle's topology."""
    t = np.asarray(types, dtype=np.int8)
    mask = IS_CONNECTED[t]
    cfg = _cfg(s)
    topos = [build_topology(t, np.zeros(t.shape, np.int8), cfg, v_ref=s.v_ref),
             build_topology(t, hard, cfg, v_ref=s.v_ref)]
    ctx = {} if obs_version == 1 else {"version": obs_version, "v_ref": s.v_ref,
                                       "comm_range_m": s.topology.comm_range_m}
    if actor is not None:
        act = _actor_act(actor)
        topo = topos[0]
        for _ in range(s.rounds - 1):  # inputs of rounds 1..K-1
            obs = build_observations(t, topo.z, topo.headway_s, **ctx)  # type: ignore[arg-type]
            a = np.zeros(t.shape, dtype=np.int8)
            a[mask] = act(obs[mask])
            topo = build_topology(t, a, cfg, v_ref=s.v_ref)
            topos.append(topo)
    xs = [build_observations(t, tp.z, tp.headway_s, **ctx)[mask]  # type: ignore[arg-type]
          for tp in topos]
    ys = [np.asarray(soft, dtype=np.float32)[mask]] * len(topos)
    return np.concatenate(xs), np.concatenate(ys)


def unique_rows(x: NDArray, y: NDArray) -> tuple[NDArray[np.float32], NDArray[np.float32],
                                                   NDArray[np.float32]]:
    """Distinct observations (the 11 fields are discrete: a few thousand classes), their mean
    label and their count: BC on these is the same loss as on all rows, much faster."""
    u, inv, cnt = np.unique(x, axis=0, return_inverse=True, return_counts=True)
    ysum = np.bincount(inv.reshape(-1), weights=y, minlength=len(u))
    return u.astype(np.float32), (ysum / cnt).astype(np.float32), cnt.astype(np.float32)


#: above this many rows, ``bc_fit`` takes uniform minibatches of MINIBATCH rows instead of the
#: full batch of distinct rows (version-2 observations have too many distinct rows)
FULL_BATCH_MAX = 200_000
MINIBATCH = 8192


def bc_fit(actor: nn.Module, x: NDArray, y: NDArray, gen: torch.Generator, steps: int = 300,
           lr: float = 3e-3) -> list[float]:
    """Cross-entropy of the actor's P(join) on the labels (full batch over the distinct
    observations, weighted by their counts); returns the loss at every step."""
    big = len(x) > FULL_BATCH_MAX  # observation version 2: many distinct rows (the local mix)
    if big:
        X, Y = torch.from_numpy(np.ascontiguousarray(x)), torch.from_numpy(y.astype(np.float32))
    else:
        u, ym, w = unique_rows(x, y)
        X, Y, W = torch.from_numpy(u), torch.from_numpy(ym), torch.from_numpy(w / w.sum())
    opt = torch.optim.Adam(actor.parameters(), lr=lr)
    losses = []
    for _ in range(steps):
        if big:  # uniform minibatches of the raw rows: the same expected gradient
            i = torch.randint(len(X), (MINIBATCH,), generator=gen)
            loss = nn.functional.binary_cross_entropy_with_logits(actor(X[i]), Y[i])
        else:
            loss = (nn.functional.binary_cross_entropy_with_logits(
                actor(X), Y, reduction="none") * W).sum()
        opt.zero_grad()
        loss.backward()
        opt.step()
        losses.append(float(loss.detach()))
    return losses


def bc_loss(actor: nn.Module, x: NDArray, y: NDArray) -> float:
    with torch.no_grad():
        return float(nn.functional.binary_cross_entropy_with_logits(
            actor(torch.from_numpy(x)), torch.from_numpy(y)))


def threshold_rewards(actor: nn.Module, types: NDArray, s: EvalSetting,
                      thresholds: Sequence[float], v_rows: NDArray | None = None,
                      obs_version: int = 1) -> dict[float, dict[str, float]]:
    """Mean final-round reward, capacity change and penalty rate per candidate threshold
    (``v_rows``: each sequence's v_e, default s.v_ref)."""
    v = np.full(len(types), s.v_ref) if v_rows is None else v_rows
    out = {}
    for thr in thresholds:
        m = policy_rows(_actor_act(actor, thr), types, v, s, obs_version)
        out[float(thr)] = {"reward": float(np.mean(m["reward"])),
                           "r_capacity": float(np.mean(m["r_capacity"])),
                           "penalty_rate": float(np.mean(m["r_penalty"] < 0))}
    return out


#: candidate deployment thresholds on P(join): logits -12..4 in steps of 0.25 (the cliff sits
#: where the oracle's rarely-leaving classes are, i.e. at small P(join))
THRESHOLDS: tuple[float, ...] = tuple(float(1.0 / (1.0 + np.exp(-z)))
                                      for z in np.arange(-12.0, 4.001, 0.25))


def choose_threshold(actor: nn.Module, types: NDArray, s: EvalSetting,
                     thresholds: Sequence[float] = THRESHOLDS,
                     refine: float = 0.025, v_rows: NDArray | None = None,
                     obs_version: int = 1) -> tuple[float, dict]:
    """The threshold with the best mean validation reward (ties: the one closest to 0.5): a
    coarse scan of ``thresholds``, then logit steps of ``refine`` within one coarse step of the
    best (0 = no refinement)."""
    table = threshold_rewards(actor, types, s, thresholds, v_rows, obs_version)

    def best_of(tab: dict) -> float:
        return max(tab, key=lambda k: (round(tab[k]["reward"], 9), -abs(k - 0.5)))

    best = best_of(table)
    if refine > 0:
        z = float(np.log(best / (1.0 - best)))
        fine = [float(1.0 / (1.0 + np.exp(-x))) for x in np.arange(z - 0.25, z + 0.2501, refine)]
        table |= threshold_rewards(actor, types, s, fine, v_rows, obs_version)
        best = best_of(table)
    return best, table
