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

from platoonctl.core.observation import build_observations
from platoonctl.core.topology import Scheme, TopologyConfig, build_topology
from platoonctl.core.types import IS_CONNECTED
from platoonctl.train.evaluation import EvalSetting, equilibrium_road, obs_kwargs, policy_rows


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
        res = solve_oracle(types, _cfg(s), s.metric, rc)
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
    topos = [build_topology(t, np.zeros(t.shape, np.int8), cfg, v_e=s.v_e),
             build_topology(t, hard, cfg, v_e=s.v_e, spacing_m=s.metric.loose_spacing(t))]
    roads = [equilibrium_road(tp, s) for tp in topos]
    if actor is not None:
        act = _actor_act(actor)
        topo = topos[0]
        for _ in range(s.rounds - 1):  # inputs of rounds 1..K-1
            road = equilibrium_road(topo, s)
            obs = build_observations(t, topo.z, topo.headway_s,
                                     **obs_kwargs(s, obs_version, road))  # type: ignore[arg-type]
            a = np.zeros(t.shape, dtype=np.int8)
            a[mask] = act(obs[mask])
            topo = build_topology(t, a, cfg, v_e=s.v_e, spacing_m=road)
            topos.append(topo)
            roads.append(equilibrium_road(topo, s))
    xs = [build_observations(t, tp.z, tp.headway_s,
                             **obs_kwargs(s, obs_version, rd))[mask]  # type: ignore[arg-type]
          for tp, rd in zip(topos, roads, strict=True)]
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
    (``v_rows``: each sequence's v_e, default s.v_e)."""
    v = np.full(len(types), s.v_e) if v_rows is None else v_rows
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


#: a fixed pseudo-random order of the 125 codes of (type of i-2, i+1, i+2; 4 = missing)
_PRIORITY = np.random.default_rng(0x11C0DE).permutation(125)


def canonical_labels(types: NDArray, hard: NDArray, s: EvalSetting) -> NDArray[np.int8]:
    """The oracle's optimum re-expressed so that a local rule can reproduce it.

    Without l_max the reward depends only on how many eligible vehicles of each of the four
    decision classes (CAV / CHV, behind a C / an H vehicle) stay out (docs/oracle.md): the
    optimum is unique only up to permutations inside a class.  The DP's choice inside a class is
    arbitrary (its tie-breaking), so BC would learn a fraction, not a rule.  Here, per sequence and
    class, the same number of vehicles stays out, but they are the ones with the highest
    priority -- a fixed pseudo-random order of the types of i-2, i+1, i+2, which the vehicle
    observes -- so "stay out iff priority > cutoff(context)" reproduces the optimum exactly.  Same
    reward as ``hard`` by construction (C vehicles that cannot join get 1: their action has no
    effect).  With l_max (classes are coupled) ``hard`` is returned."""
    if s.topology.l_max is not None:
        return np.asarray(hard, dtype=np.int8)
    t = np.asarray(types, dtype=np.int8)
    E, N = t.shape
    free = build_topology(t, None, _cfg(s), v_e=s.v_e, spacing_m=s.metric.loose_spacing(t))
    elig = free.joined & IS_CONNECTED[t]
    prev_c = np.zeros((E, N), dtype=np.int64)
    prev_c[:, 1:] = IS_CONNECTED[t[:, :-1]]
    cls = 2 * (t == 1).astype(np.int64) + (1 - prev_c)
    pad = np.full((E, N + 4), 4, dtype=np.int64)
    pad[:, 2:-2] = t
    code = pad[:, :-4] * 25 + pad[:, 3:-1] * 5 + pad[:, 4:]  # i-2, i+1, i+2
    prio = _PRIORITY[code]
    out = elig & (np.asarray(hard) == 0)
    rows = np.repeat(np.arange(E), N).reshape(E, N)
    key_cls = np.where(elig, cls, 4)  # non-eligible: their own group, never relabelled
    order = np.lexsort((np.arange(E * N), -prio.ravel(), key_cls.ravel(), rows.ravel()))
    grp = rows.ravel()[order] * 5 + key_cls.ravel()[order]
    start = np.r_[0, np.flatnonzero(np.diff(grp)) + 1]
    rank = np.arange(E * N) - np.repeat(start, np.diff(np.r_[start, E * N]))
    n_out = np.zeros(E * 5, dtype=np.int64)
    np.add.at(n_out, (rows * 5 + key_cls).ravel(), out.ravel())
    stay = np.zeros(E * N, dtype=bool)
    stay[order] = rank < n_out[grp]
    stay = stay.reshape(E, N) & elig
    labels = np.where(IS_CONNECTED[t], 1, 0).astype(np.int8)
    labels[stay] = 0
    return labels  # C vehicles that cannot join at all: 1 (no effect; the PS2 default)


def choose_threshold_by_ve(actor: nn.Module, types: NDArray, s: EvalSetting, v_rows: NDArray,
                           obs_version: int, bin_width: float = 0.25,
                           select_margin: float = 0.0, step: float = 0.25,
                           lo: float = -10.0, hi: float = 4.0) -> dict:
    """A deployment threshold per v_e bin (the vehicle is told v_e, so a per-v_e threshold is
    a local rule): every candidate logit of lo..hi (``step``) is rolled out once on all the
    validation sequences; each bin of ``bin_width`` m/s takes the candidate with its best mean
    reward, the reward computed with the cliff moved ``select_margin`` (capacity-loss fraction)
    closer, so the choice keeps that much distance to it.  Returns {"v_e": bin centres,
    "logit": chosen logits, "reward": their validation rewards, "table": ...}."""
    v = np.asarray(v_rows, dtype=np.float64)
    strict = replace(s, reward=replace(s.reward, penalty_threshold=s.reward.penalty_threshold
                                       - select_margin))
    v0 = float(v.min())
    b = np.floor((v - v0) / bin_width + 1e-9).astype(int)
    zs = np.arange(lo, hi + 1e-9, step)
    rewards = np.zeros((len(zs), len(v)))
    for j, z in enumerate(zs):
        thr = float(1.0 / (1.0 + np.exp(-z)))
        rewards[j] = policy_rows(_actor_act(actor, thr), types, v, strict, obs_version)["reward"]
    centres, logits, best_r = [], [], []
    for k in np.unique(b):
        m = b == k
        mean = rewards[:, m].mean(axis=1)
        j = int(np.argmax(np.round(mean, 9)))
        centres.append(float(v[m].mean()))
        logits.append(float(zs[j]))
        best_r.append(float(mean[j]))
    return {"v_e": centres, "logit": logits, "reward": best_r, "bin_width": bin_width,
            "select_margin": select_margin, "candidates": zs.tolist()}
