"""Batched pure-numpy training environment on the paper's analytic model (SPEC §6-7).  Pure.

E episodes run in lock step.  Each episode is one random sequence of N vehicles (front to back)
and K decision rounds:

* round 0 observes the empty topology (every C vehicle acted 0: no platoons);
* in round k every C vehicle picks a_i in {0, 1} from its 11-dim observation of the topology of
  round k-1; the env builds the PS2-rule topology of those actions (``build_topology``), and
  the shared reward of that round is SPEC §7's, baseline = PS2 (all ones) on the same sequence;
* after K rounds every episode terminates (no truncation).

Arrays are (E, N) with an agent mask (C vehicles); H rows of the action are ignored.  The
observation, topology, metric and reward code is the pure core's, the same the SUMO controller
uses.  All randomness comes from one ``np.random.Generator``.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np
from numpy.typing import ArrayLike, NDArray

from platoonctl.core.analytic_metrics import (
    MetricConfig,
    RewardConfig,
    pattern_counts,
    platoon_stats,
    reward_terms,
    sequence_metrics,
    stability_scale,
)
from platoonctl.core.equilibrium import equilibrium_spacings, loose_spacings, spacing_table
from platoonctl.core.faults import FaultConfig, FaultProcess, faulted_topology
from platoonctl.core.models import ModelParams, stability_terms
from platoonctl.core.observation import OBS_DIM, build_observations, check_version, obs_dim
from platoonctl.core.profile import ModelProfile, is_paper
from platoonctl.core.sampling import Penetration, sample_types
from platoonctl.core.speeds import V_E_DEFAULT_MS
from platoonctl.core.topology import Scheme, Topology, TopologyConfig, build_topology
from platoonctl.core.types import IS_CONNECTED
from platoonctl.train.distribution import TrainDistribution

#: keys of the per-episode ``info`` arrays (each shaped (E,))
INFO_KEYS: tuple[str, ...] = (
    "reward",
    "r_capacity",
    "r_stability",
    "r_penalty",
    "capacity",
    "gh",
    "capacity_base",
    "gh_base",
    "n_platoons_base",
    "mean_size_base",
    "max_size_base",
    "n_platoons",
    "mean_size",
    "max_size",
    "n_agents",
    "join_rate",
    "round",
)


@dataclass(frozen=True)
class EnvConfig:
    """Everything that defines the training task.  Frozen, validated; saved with every result."""

    n_episodes: int = 64  # E: episodes run in lock step
    n_vehicles: int = 1000  # N: vehicles per sequence
    rounds: int = 4  # K: decision rounds per episode (round 0 sees no platoons)
    penetration: Penetration = field(default_factory=Penetration)  # used if not random
    random_penetration: bool = False  # P_CAV = P_CHV ~ U[0, 0.5], P_AV = P_HV = 0.5 - P_CAV
    v_e: float = V_E_DEFAULT_MS  # reference speed v_e for capacity, G_h and the range check [m/s]
    topology: TopologyConfig = field(default_factory=TopologyConfig)  # scheme must be ps2
    reward: RewardConfig = field(default_factory=RewardConfig)
    params: ModelParams = field(default_factory=ModelParams)
    faults: FaultConfig | None = None  # V2V/sensing faults per round; None = ideal (the paper)
    #: per-sequence mix and v_e (overrides penetration / random_penetration / v_e); None = those
    distribution: TrainDistribution | None = None
    obs_version: int = 1  # observation version (platoonctl.core.observation)
    #: the traffic model capacity and G_h come from (None: the paper's, from ``params``)
    profile: ModelProfile | None = None

    def __post_init__(self) -> None:
        for k, lo in (("n_episodes", 1), ("n_vehicles", 2), ("rounds", 1)):
            v = getattr(self, k)
            if int(v) != v or v < lo:
                raise ValueError(f"{k}: must be an integer >= {lo}, got {v!r}")
        if self.topology.scheme != Scheme.PS2:
            raise ValueError("topology.scheme: the DRL acts under the PS2 (hybrid) rules")
        MetricConfig(self.v_e, self.params, self.profile)  # validates v_e
        check_version(self.obs_version)
        d = self.distribution
        if d is not None and not d.ve.is_fixed:
            for v in d.ve.bounds:
                MetricConfig(float(v), self.params, self.profile)

    @property
    def metric(self) -> MetricConfig:
        return MetricConfig(self.v_e, self.params, self.profile)

    def with_(self, **kw: object) -> EnvConfig:
        return replace(self, **kw)  # type: ignore[arg-type]


@dataclass(frozen=True)
class StepMetrics:
    """Per-episode metrics of one topology (all (E,))."""

    capacity: NDArray[np.float64]
    gh: NDArray[np.float64]
    n_platoons: NDArray[np.int64]
    mean_size: NDArray[np.float64]
    max_size: NDArray[np.int64]


def topology_metrics(topo: Topology, mcfg: MetricConfig) -> StepMetrics:
    m = sequence_metrics(topo, mcfg)
    return StepMetrics(m.capacity, m.gh, m.n_platoons, m.mean_size, m.max_size)


def row_metrics(topo: Topology, v: NDArray[np.float64], params: ModelParams,
                profile: ModelProfile | None = None) -> StepMetrics:
    """``topology_metrics`` with one reference speed per sequence (v (E,))."""
    counts = pattern_counts(topo.pattern).astype(np.float64)
    total = np.maximum(counts.sum(axis=1), 1.0)
    spacing = spacing_rows(v, params, profile)
    cap = 3600.0 * v / ((counts * spacing).sum(axis=1) / total)
    gh = (counts * terms_rows(v, params, profile)).sum(axis=1) / total
    st = platoon_stats(topo)
    return StepMetrics(cap, gh, st.n_platoons, st.mean_size, st.max_size)


def terms_rows(v: NDArray[np.float64], params: ModelParams,
               profile: ModelProfile | None = None) -> NDArray[np.float64]:
    """(E, 6) G_h terms of the six patterns at each row's v_e."""
    u, inv = np.unique(v, return_inverse=True)
    if is_paper(profile):
        tab = np.stack([stability_terms(float(x), params) for x in u])
    else:
        assert profile is not None
        tab = np.stack([profile.terms(float(x)) for x in u])
    return tab[inv.reshape(-1)]


def spacing_rows(v: NDArray[np.float64], params: ModelParams,
                 profile: ModelProfile | None = None) -> NDArray[np.float64]:
    """(E, 6) equilibrium front-to-front spacings of the six patterns at each row's v_e [m]."""
    if is_paper(profile):
        return v[:, None] * params.headways()[None, :] + params.s0 + params.length_m
    assert profile is not None
    return spacing_table(profile, v)


def draw_context(rng: np.random.Generator, cfg: EnvConfig,
                 n_seq: int | None = None) -> tuple[NDArray[np.int8], NDArray[np.float64]]:
    """(types (n_seq, N), v_e (n_seq,)) from the config's distribution (or its fixed fields)."""
    E = cfg.n_episodes if n_seq is None else n_seq
    if cfg.distribution is None:
        return draw_types(rng, cfg, E), np.full(E, float(cfg.v_e))
    shares, v = cfg.distribution.draw(rng, E)
    return sample_types(rng, E, cfg.n_vehicles, shares), v


def analytic_range_spacing(types: NDArray[np.int8], v: NDArray[np.float64],
                           params: ModelParams) -> NDArray[np.float64]:
    """The spacings ``build_topology``'s analytic range check uses in the paper's model, with
    one v_e per row (a calibrated profile: ``core.equilibrium``)."""
    from platoonctl.core.topology import joined_headways

    return v[:, None] * joined_headways(types, params.headways())


def draw_types(rng: np.random.Generator, cfg: EnvConfig, n_seq: int | None = None) -> NDArray:
    """(n_seq, N) vehicle types with the config's penetration (or random per sequence)."""
    E = cfg.n_episodes if n_seq is None else n_seq
    if cfg.distribution is not None:
        return draw_context(rng, cfg, E)[0]
    if cfg.random_penetration:
        p = rng.uniform(0.0, 0.5, size=E)
        pen = np.stack([p, p, 0.5 - p, 0.5 - p], axis=1)
        return sample_types(rng, E, cfg.n_vehicles, pen)
    return sample_types(rng, E, cfg.n_vehicles, cfg.penetration)


class TopoVecEnv:
    """The batched env.  ``reset`` -> (obs, info); ``step(actions)`` -> (obs, reward,
    terminated, truncated, info).  obs is (E, N, D) float32 for every vehicle (D = 11 for
    observation version 1, 16 for version 2; read the C rows through ``agent_mask``); actions
    are (E, N) in {0, 1} (H rows ignored).  ``v_e`` (E,) holds each episode's reference speed.

    Stepping after termination raises; call ``reset`` (the Gymnasium face auto-resets).
    """

    def __init__(self, cfg: EnvConfig | None = None, seed: int | None = None) -> None:
        self.cfg = cfg or EnvConfig()
        self._mcfg = self.cfg.metric
        self.rng = np.random.default_rng(seed)
        self.types: NDArray[np.int8] = np.zeros((0, 0), dtype=np.int8)
        self.agent_mask: NDArray[np.bool_] = np.zeros((0, 0), dtype=bool)
        self.v_e: NDArray[np.float64] = np.zeros(0)
        self.round = 0
        self._base: StepMetrics | None = None
        self._scale: NDArray[np.float64] = np.zeros(0)  # (E,) the reward's stability scale
        self._per_row = self.cfg.distribution is not None
        dim = obs_dim(self.cfg.obs_version)
        self._obs = np.zeros((self.cfg.n_episodes, self.cfg.n_vehicles, dim), np.float32)
        self._faults: FaultProcess | None = None  # per-reset fault draws (cfg.faults enabled)
        #: (E, N) the spacings the next round's range check uses: the paper's model with one v_e
        #: per row, its analytic ones (None: build_topology's own at cfg.v_e); a calibrated
        #: profile, the road at the equilibrium of the last topology (``road_spacing``)
        self._spacing: NDArray[np.float64] | None = None
        #: (E, 6) a calibrated profile's pattern spacings at each row's v_e; None: the paper's
        self._table: NDArray[np.float64] | None = None
        self.last_topology: Topology | None = None

    # ------------------------------------------------------------------ api
    def reset(
        self, seed: int | None = None, types: ArrayLike | None = None,
        v_e: ArrayLike | None = None,
    ) -> tuple[NDArray[np.float32], dict[str, NDArray]]:
        """New sequences (drawn, or given as ``types`` (E, N) and optionally ``v_e`` (E,));
        returns round-0 observations."""
        if seed is not None:
            self.rng = np.random.default_rng(seed)
        E = self.cfg.n_episodes
        if types is None:
            t, v = draw_context(self.rng, self.cfg) if self._per_row else (
                draw_types(self.rng, self.cfg), np.full(E, float(self.cfg.v_e)))
        else:
            t = np.asarray(types, dtype=np.int8)
            if t.shape != (E, self.cfg.n_vehicles):
                raise ValueError(f"types: expected shape {self._obs.shape[:2]}, got {t.shape}")
            v = np.full(E, float(self.cfg.v_e))
        if v_e is not None:
            v = np.asarray(v_e, dtype=np.float64).reshape(E)
            self._per_row = True
        self.types, self.v_e = t, v
        self.agent_mask = IS_CONNECTED[t]
        if is_paper(self.cfg.profile):
            self._table = None
            self._spacing = analytic_range_spacing(t, v, self.cfg.params) if self._per_row else None
        else:
            # what the SUMO controller measures at equilibrium (core.equilibrium): the road
            # before any platoon forms, for the PS2 baseline and round 1
            self._table = spacing_table(self.cfg.profile, v)  # type: ignore[arg-type]
            self._spacing = loose_spacings(t, self._table)
        base = self._topology(None)
        self._base = self._metrics(base)
        self._scale = self._stability_scale(self._base.gh)
        empty = self._topology(np.zeros(t.shape, np.int8))
        self.round = 0
        self.last_topology = empty
        m = self._metrics(empty)
        obs = self._observe(empty)
        fc = self.cfg.faults
        if fc is not None and fc.enabled:
            # own stream, spawned from the env's: the type draws are the same with or without faults
            self._faults = FaultProcess(fc, self.rng.spawn(1)[0])
            obs = self._faults.observe(obs)
        return obs, self._info(m, np.zeros(t.shape, bool))

    def step(
        self, actions: ArrayLike
    ) -> tuple[NDArray[np.float32], NDArray[np.float64], NDArray[np.bool_], NDArray[np.bool_], dict]:
        if self._base is None or self.round >= self.cfg.rounds:
            raise RuntimeError("step: call reset() first (the episodes have ended)")
        a = np.asarray(actions)
        if a.shape != self.types.shape:
            raise ValueError(f"actions: expected shape {self.types.shape}, got {a.shape}")
        act = (a != 0) & self.agent_mask
        fp = self._faults
        if fp is None:
            topo = self._topology(act.view(np.int8))
        else:
            topo = faulted_topology(self.types, act.view(np.int8), self.cfg.topology,
                                    fp.draw(self.types.shape), v_e=self.cfg.v_e,
                                    spacing_m=self._spacing)
        self.last_topology = topo
        if self._table is not None:  # the road settles at the new topology's equilibrium
            self._spacing = equilibrium_spacings(topo.pattern, self._table)
        m = self._metrics(topo)
        info = self._info(m, act)
        self.round += 1
        obs = self._observe(topo)
        if fp is not None:
            obs = fp.observe(obs)
        done = np.full(self.cfg.n_episodes, self.round >= self.cfg.rounds)
        return obs, info["reward"], done, np.zeros_like(done), info

    # -------------------------------------------------------------- helpers
    def _topology(self, actions: NDArray[np.int8] | None) -> Topology:
        return build_topology(self.types, actions, self.cfg.topology, v_e=self.cfg.v_e,
                              spacing_m=self._spacing)

    def _metrics(self, topo: Topology) -> StepMetrics:
        if self._per_row:
            return row_metrics(topo, self.v_e, self.cfg.params, self.cfg.profile)
        return topology_metrics(topo, self._mcfg)

    def _stability_scale(self, gh_base: NDArray[np.float64]) -> NDArray[np.float64]:
        if self._per_row:
            terms = terms_rows(self.v_e, self.cfg.params, self.cfg.profile)
            return stability_scale(gh_base, terms, calibrated=not is_paper(self.cfg.profile))
        return self._mcfg.stability_scale(gh_base)

    @property
    def road_spacing(self) -> NDArray[np.float64] | None:
        """(E, N) front-to-front spacings of the road the next round is decided on, under a
        calibrated profile: the equilibrium of the last topology (``core.equilibrium``), what
        the SUMO controller measures and hands to the observation and the range check; None
        in the paper's model (its analytic conventions, ``core.observation``)."""
        return None if self._table is None else self._spacing

    def _observe(self, topo: Topology) -> NDArray[np.float32]:
        """Observations of ``topo``; ``road_spacing`` must already be that topology's road."""
        ver = self.cfg.obs_version
        ctx = {} if ver == 1 else {"version": ver, "v_e": self.v_e,
                                   "spacing_m": self.road_spacing,
                                   "comm_range_m": self.cfg.topology.comm_range_m}
        return build_observations(self.types, topo.z, topo.headway_s, out=self._obs, **ctx)

    def _info(self, m: StepMetrics, act: NDArray[np.bool_]) -> dict[str, NDArray]:
        b = self._base
        assert b is not None
        rt = reward_terms(m.capacity, m.gh, b.capacity, b.gh, self.cfg.reward, scale=self._scale)
        n_ag = self.agent_mask.sum(axis=1)
        return {
            "reward": rt.reward,
            "r_capacity": rt.r_capacity,
            "r_stability": rt.r_stability,
            "r_penalty": rt.r_penalty,
            "capacity": m.capacity,
            "gh": m.gh,
            "capacity_base": b.capacity,
            "gh_base": b.gh,
            "n_platoons_base": b.n_platoons,
            "mean_size_base": b.mean_size,
            "max_size_base": b.max_size,
            "n_platoons": m.n_platoons,
            "mean_size": m.mean_size,
            "max_size": m.max_size,
            "n_agents": n_ag,
            "join_rate": act.sum(axis=1) / np.maximum(n_ag, 1),
            "round": np.full(self.cfg.n_episodes, self.round),
        }


def global_state(obs: NDArray[np.float32], mask: NDArray[np.bool_], round_: int, rounds: int) -> NDArray[np.float32]:
    """Global features of each episode (E, 13): mean observation over its C agents (11),
    share of C vehicles, round / K.  The PettingZoo ``state()`` and a simple critic input."""
    n = mask.sum(axis=1, keepdims=True)
    mean = (obs * mask[..., None]).sum(axis=1) / np.maximum(n, 1)
    share = n / mask.shape[1]
    r = np.full((obs.shape[0], 1), round_ / rounds)
    return np.concatenate([mean, share, r], axis=1).astype(np.float32)


STATE_DIM = OBS_DIM + 2
