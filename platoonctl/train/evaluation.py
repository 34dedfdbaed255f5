"""Evaluation of join policies on the analytic model (pure numpy; no torch).

``rollout_policy`` runs a policy's own decision rounds as in training: round 0 observes the
empty topology (no platoons), each next round observes the topology of the round before; the
result is the topology of the final round.  ``scheme_metrics`` gives PS1 / PS2 / any fixed
actions.  ``evaluate_sequences`` puts DRL, PS2, PS1 and (when importable) the oracle side by
side, every metric per sequence, rewards against PS2 on the same sequence.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import NDArray

from platoonctl.core.analytic_metrics import (
    MetricConfig,
    RewardConfig,
    reward_terms,
    road_metrics,
    sequence_metrics,
)
from platoonctl.core.equilibrium import equilibrium_spacings
from platoonctl.core.observation import build_observations
from platoonctl.core.profile import ModelProfile
from platoonctl.core.speeds import V_E_DEFAULT_MS
from platoonctl.core.topology import Scheme, Topology, TopologyConfig, build_topology
from platoonctl.core.types import IS_CONNECTED
from platoonctl.train.env import topology_metrics

METRICS = ("reward", "r_capacity", "r_stability", "r_penalty", "capacity", "gh",
           "mean_size", "max_size", "n_platoons")

ActFn = Callable[[NDArray[np.float32]], NDArray[np.integer]]


@dataclass(frozen=True)
class EvalSetting:
    v_e: float = V_E_DEFAULT_MS
    rounds: int = 4
    topology: TopologyConfig = TopologyConfig()
    reward: RewardConfig = RewardConfig()
    #: the traffic model capacity and G_h come from (None: the paper's)
    profile: ModelProfile | None = None
    #: lanes of a road: the sequences are roads of ``lanes`` consecutive rows (independent
    #: lanes; capacity and G_h summed, ``core.analytic_metrics.road_metrics``), and every
    #: metric and reward is the road's
    lanes: int = 1

    def __post_init__(self) -> None:
        if int(self.rounds) != self.rounds or self.rounds < 1:
            raise ValueError(f"rounds: must be an integer >= 1, got {self.rounds!r}")
        if int(self.lanes) != self.lanes or self.lanes < 1:
            raise ValueError(f"lanes: must be an integer >= 1, got {self.lanes!r}")
        MetricConfig(self.v_e, profile=self.profile)

    @property
    def metric(self) -> MetricConfig:
        return MetricConfig(self.v_e, profile=self.profile)


def rollout_policy(act: ActFn, types: NDArray, s: EvalSetting,
                   obs_version: int | None = None) -> tuple[Topology, NDArray]:
    """Final-round topology and actions (E, N) of a policy acting for K rounds on observations
    of ``obs_version`` (2: with v_e = s.v_e and the local mix within the comm range; None =
    the ``obs_version`` of the object ``act`` is bound to, e.g. ``DRLPolicy.act``, else 1)."""
    if obs_version is None:
        obs_version = int(getattr(getattr(act, "__self__", None), "obs_version", 1))
    t = np.asarray(types, dtype=np.int8)
    t = t[None] if t.ndim == 1 else t
    mask = IS_CONNECTED[t]
    cfg = TopologyConfig(Scheme.PS2, s.topology.l_max, s.topology.comm_range_m,
                         s.topology.bridging)
    a = np.zeros(t.shape, dtype=np.int8)
    topo = build_topology(t, a, cfg, v_e=s.v_e)
    for _ in range(s.rounds):
        road = equilibrium_road(topo, s)
        obs = build_observations(t, topo.z, topo.headway_s,
                                 **obs_kwargs(s, obs_version, road))  # type: ignore[arg-type]
        a = np.zeros(t.shape, dtype=np.int8)
        a[mask] = np.asarray(act(obs[mask]), dtype=np.int8)
        topo = build_topology(t, a, cfg, v_e=s.v_e, spacing_m=road)
    return topo, a


def equilibrium_road(topo: Topology, s: EvalSetting) -> NDArray[np.float64] | None:
    """(E, N) the road ``topo`` settles at under the setting's calibrated profile (each
    vehicle's pattern spacing, ``core.equilibrium``): what the next round observes and is
    range-checked on, as in the env and the SUMO controller.  None in the paper's model (its
    analytic conventions: ``build_observations``' and ``build_topology``'s own)."""
    prof = s.metric.calibrated
    return None if prof is None else equilibrium_spacings(topo.pattern, prof.spacings(s.v_e))


def obs_kwargs(s: EvalSetting, obs_version: int,
               road: NDArray[np.float64] | None) -> dict[str, object]:
    """``build_observations``' context keywords of a round on ``road`` (``equilibrium_road``)."""
    if obs_version == 1:
        return {}
    return {"version": obs_version, "v_e": s.v_e, "spacing_m": road,
            "comm_range_m": s.topology.comm_range_m}




def metrics_of(topo: Topology, base: dict[str, NDArray] | None, s: EvalSetting) -> dict[str, NDArray]:
    """Per-sequence metrics and rewards against ``base`` (None: against themselves); with
    ``s.lanes`` > 1 per road (``road_metrics``; ``base`` is then a road's too)."""
    if s.lanes == 1:
        m = topology_metrics(topo, s.metric)
    else:
        m = road_metrics(sequence_metrics(topo, s.metric), s.lanes)
    out = {"capacity": m.capacity, "gh": m.gh, "mean_size": m.mean_size,
           "max_size": m.max_size.astype(float), "n_platoons": m.n_platoons.astype(float)}
    b = out if base is None else base
    if s.lanes == 1:
        scale = s.metric.stability_scale(b["gh"])
    else:  # a road's scale: its lanes' (on the mean lane's G_h), times the lanes
        scale = s.metric.stability_scale(b["gh"] / s.lanes) * s.lanes
    rt = reward_terms(m.capacity, m.gh, b["capacity"], b["gh"], s.reward, scale=scale)
    out |= {"reward": rt.reward, "r_capacity": rt.r_capacity, "r_stability": rt.r_stability,
            "r_penalty": rt.r_penalty}
    return out


def scheme_metrics(types: NDArray, scheme: str, s: EvalSetting,
                   base: dict[str, NDArray] | None = None) -> dict[str, NDArray]:
    cfg = TopologyConfig(Scheme(scheme), s.topology.l_max, s.topology.comm_range_m,
                         s.topology.bridging)
    return metrics_of(build_topology(types, None, cfg, v_e=s.v_e,
                                     spacing_m=s.metric.loose_spacing(types)), base, s)


def oracle_metrics(types: NDArray, s: EvalSetting, base: dict[str, NDArray]) -> dict[str, NDArray]:
    """The exact optimum of the episode reward per sequence (platoonctl.core.oracle)."""
    from platoonctl.core.oracle import solve_oracle  # type: ignore[import-not-found]

    cfg = TopologyConfig(Scheme.PS2, s.topology.l_max, s.topology.comm_range_m,
                         s.topology.bridging)
    res = solve_oracle(types, cfg, s.metric, s.reward)  # batched (E, N)
    actions = np.asarray(res.actions, dtype=np.int8).reshape(types.shape)
    return metrics_of(build_topology(types, actions, cfg, v_e=s.v_e,
                                     spacing_m=s.metric.loose_spacing(types)), base, s)


def evaluate_sequences(types: NDArray, policies: dict[str, ActFn], s: EvalSetting,
                       with_oracle: bool = True,
                       obs_versions: dict[str, int] | None = None) -> dict[str, dict[str, NDArray]]:
    """{method: {metric: (E,) per-sequence values}} for PS2, PS1, each policy, oracle.
    ``obs_versions``: the observation version of each policy (default 1)."""
    t = np.asarray(types, dtype=np.int8)
    ps2 = scheme_metrics(t, "ps2", s)
    out = {"ps2": ps2, "ps1": scheme_metrics(t, "ps1", s, ps2)}
    vers = obs_versions or {}
    for name, act in policies.items():
        out[name] = metrics_of(rollout_policy(act, t, s, vers.get(name))[0], ps2, s)
    if with_oracle:
        out["oracle"] = oracle_metrics(t, s, ps2)
    return out


def by_speed(fn: Callable[[NDArray, EvalSetting, NDArray], dict[str, NDArray]], types: NDArray,
             v_rows: NDArray, s: EvalSetting) -> dict[str, NDArray]:
    """Per-row metrics when the rows have different v_e: ``fn(types_g, s_g, idx_g)`` per group
    of equal v_e (s_g = s with that v_e), scattered back into (E,) arrays."""
    t = np.asarray(types, dtype=np.int8)
    v = np.asarray(v_rows, dtype=np.float64).reshape(len(t))
    out: dict[str, NDArray] = {}
    for val in np.unique(v):
        idx = np.flatnonzero(v == val)
        res = fn(t[idx], replace(s, v_e=float(val)), idx)
        for k, x in res.items():
            if k not in out:
                out[k] = np.zeros(len(t), dtype=np.float64)
            out[k][idx] = x
    return out


def policy_rows(act: ActFn, types: NDArray, v_rows: NDArray, s: EvalSetting,
                obs_version: int | None = None) -> dict[str, NDArray]:
    """A policy's final-round metrics per row (rewards vs PS2 on the same sequence and v_e)."""
    def one(t: NDArray, sg: EvalSetting, _idx: NDArray) -> dict[str, NDArray]:
        base = scheme_metrics(t, "ps2", sg)
        return metrics_of(rollout_policy(act, t, sg, obs_version)[0], base, sg)

    return by_speed(one, types, v_rows, s)
