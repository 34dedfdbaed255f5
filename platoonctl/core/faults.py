"""The core's faults: communication and sensing faults, and the platoon integrity rule under
them.  Pure numpy.

The paper's PS2 "enforces strict platoon integrity conditions: if the state of any vehicle
becomes unobservable to a connected platoon member, immediate platoon dissolution and dynamic
reorganization are triggered".  This module draws, per control interval, which states are
unobservable and turns that into a join mask for ``build_topology(..., observable=...)``.

Fault model (``FaultConfig``; every probability is per control interval):

- **V2V message loss** on the link e <- f from a C vehicle f to the C vehicle e behind it (its
  CTV, SPEC §3): Bernoulli(``v2v_loss``) per link, or bursty with a two-state Gilbert-Elliott
  chain per link (good -> bad with ``p_good_to_bad``, bad -> good with ``p_bad_to_good``; loss
  ``v2v_loss`` in the good state, ``loss_bad`` in the bad state; each chain starts in its
  stationary distribution).
- **V2V latency** ``v2v_latency`` = d control intervals: the neighbour fields of a member's
  observation (and, under the paper dynamics in SUMO, the CACC leader speed) are d intervals old.
- **CAV sensor dropout** ``sensor_dropout``: per CAV and interval its sensing of the H vehicles
  next to it fails, so it cannot relay their state.  A bridged H vehicle is observable while at
  least one CAV adjacent to it senses it (CAV-H-CAV has two; CAV-H-CHV and CAV-H-H-CAV one).
- **Observation noise**: Gaussian errors on measured distances (``obs_noise_m`` [m]) and
  speeds (``obs_noise_mps`` [m/s]): the distance of the range check, and the gap / speed
  difference the paper-dynamics ACC/CACC laws see.

Integrity rule: a C vehicle e joins its CTV f (across k H vehicles) only if every state in the
segment is observable to it this interval: its link from f is up and every bridged H vehicle's
state was relayed.  Otherwise the platoon splits at e for this interval (e and the k H fall back
to their non-platoon patterns, SPEC §4); the next interval re-forms by the normal join rules.

Defaults are the paper's ideal case: no faults, and then no random numbers are drawn at all.
"""

from __future__ import annotations

from collections import deque
from dataclasses import asdict, dataclass

import numpy as np
from numpy.typing import NDArray

from platoonctl.core.speeds import V_E_DEFAULT_MS
from platoonctl.core.types import IS_CONNECTED, VehicleType

#: observation fields that describe the neighbours (i+2, i+1, i-1, i-2): all come over V2V
NEIGHBOUR_FIELDS = slice(3, 11)


def _prob(name: str, v: float) -> None:
    if not (isinstance(v, int | float) and np.isfinite(v) and 0.0 <= v <= 1.0):
        raise ValueError(f"{name}: must be a probability in [0, 1], got {v!r}")


@dataclass(frozen=True)
class FaultConfig:
    """Faults of one run or training env.  Frozen and validated; the default has no faults."""

    v2v_loss: float = 0.0  # P(message on a link lost) per interval (good state if bursty) [-]
    p_good_to_bad: float = 0.0  # Gilbert-Elliott good -> bad per interval; 0 = no bursts [-]
    p_bad_to_good: float = 1.0  # Gilbert-Elliott bad -> good per interval [-]
    loss_bad: float = 1.0  # P(loss) in the bad state [-]
    v2v_latency: int = 0  # age of V2V information [control intervals]
    sensor_dropout: float = 0.0  # P(a CAV's sensing of adjacent H fails) per interval [-]
    obs_noise_m: float = 0.0  # SD of measured distances [m]
    obs_noise_mps: float = 0.0  # SD of measured speeds [m/s]
    seed: int = 0  # seed of the fault draws (SUMO runs; the env derives its own from its rng)

    def __post_init__(self) -> None:
        for k in ("v2v_loss", "p_good_to_bad", "p_bad_to_good", "loss_bad", "sensor_dropout"):
            _prob(k, getattr(self, k))
        if self.p_good_to_bad > 0 and self.p_bad_to_good <= 0:
            raise ValueError("p_bad_to_good: must be > 0 when p_good_to_bad > 0 (else the "
                             "link never leaves the bad state)")
        lat = self.v2v_latency
        if isinstance(lat, bool) or not isinstance(lat, int | np.integer) or lat < 0:
            raise ValueError(f"v2v_latency: must be an integer >= 0 [intervals], got {lat!r}")
        for k in ("obs_noise_m", "obs_noise_mps"):
            v = getattr(self, k)
            if not (isinstance(v, int | float) and np.isfinite(v) and v >= 0):
                raise ValueError(f"{k}: must be finite and >= 0, got {v!r}")
        s = self.seed
        if isinstance(s, bool) or not isinstance(s, int | np.integer) or s < 0:
            raise ValueError(f"seed: must be an integer >= 0, got {s!r}")

    @property
    def bursty(self) -> bool:
        return self.p_good_to_bad > 0

    @property
    def lossy(self) -> bool:
        return self.v2v_loss > 0 or (self.bursty and self.loss_bad > 0)

    @property
    def noisy(self) -> bool:
        return self.obs_noise_m > 0 or self.obs_noise_mps > 0

    @property
    def enabled(self) -> bool:
        """Any fault at all?  False = the ideal case: callers skip the fault path entirely."""
        return self.lossy or self.v2v_latency > 0 or self.sensor_dropout > 0 or self.noisy

    @property
    def pi_bad(self) -> float:
        """Stationary probability of the Gilbert-Elliott bad state (0 without bursts)."""
        if not self.bursty:
            return 0.0
        return float(self.p_good_to_bad / (self.p_good_to_bad + self.p_bad_to_good))

    @property
    def mean_loss(self) -> float:
        """Long-run message loss rate (stationary Gilbert-Elliott mix)."""
        pi = self.pi_bad
        return float((1 - pi) * self.v2v_loss + pi * self.loss_bad)

    def to_dict(self) -> dict:
        return asdict(self)


# ------------------------------------------------------------------------------ pure parts


def ctv_index(types: NDArray[np.int8]) -> NDArray[np.int64]:
    """(E, N) index of each vehicle's CTV (the nearest C vehicle strictly ahead), -1 if none."""
    E, N = types.shape
    pos = np.arange(N)
    last_c = np.maximum.accumulate(np.where(IS_CONNECTED[types], pos, -1), axis=1)
    ctv = np.full((E, N), -1, dtype=np.int64)
    ctv[:, 1:] = last_c[:, :-1]
    return ctv


def observable_mask(
    types: NDArray[np.int8],
    link_ok: NDArray[np.bool_] | None,
    sensor_ok: NDArray[np.bool_] | None,
) -> NDArray[np.bool_]:
    """The integrity rule's join mask: (E, N), True where vehicle e may join its CTV f.

    link_ok[e]: e received f's message this interval (None = every link up).
    sensor_ok[c]: CAV c sensed its adjacent H vehicles (None = every sensor up; non-CAV rows
    are ignored).  A segment f, k*H, e is observable to e iff link_ok[e] and every bridged H is
    relayed: for k = 1 by f or e (whichever is a working CAV), for k = 2 the first H by f and
    the second by e (each by the other end when its own neighbour is a CHV, the loose bridge).
    Rows without a CTV, and H rows, are True (nothing to observe).
    """
    t = np.asarray(types)
    ok = np.ones(t.shape, dtype=bool) if link_ok is None else np.asarray(link_ok, bool).copy()
    if sensor_ok is None:
        return ok
    ctv = ctv_index(t)
    has = ctv >= 0
    f = np.maximum(ctv, 0)
    k = np.where(has, np.arange(t.shape[1]) - ctv - 1, 0)
    cav = t == VehicleType.CAV
    s = np.asarray(sensor_ok, bool) & cav  # a working CAV sensor
    s_f = np.take_along_axis(s, f, axis=1)
    cav_f = np.take_along_axis(cav, f, axis=1)
    relay1 = s_f | s
    relay2 = (~cav_f | s_f) & (~cav | s)
    relay = np.where(k == 1, relay1, np.where(k == 2, relay2, True))
    return ok & (relay | ~has | ~IS_CONNECTED[t])


def gilbert_elliott_step(
    rng: np.random.Generator,
    bad: NDArray[np.bool_],
    cfg: FaultConfig,
) -> tuple[NDArray[np.bool_], NDArray[np.bool_]]:
    """One interval of the per-link chain: (received, bad state after the transition)."""
    u = rng.random(bad.shape)
    bad = np.where(bad, u >= cfg.p_bad_to_good, u < cfg.p_good_to_bad)
    loss = np.where(bad, cfg.loss_bad, cfg.v2v_loss)
    return rng.random(bad.shape) >= loss, bad


def delayed_observations(
    obs_now: NDArray[np.float32], obs_old: NDArray[np.float32]
) -> NDArray[np.float32]:
    """Observations whose neighbour fields (V2V) are those of ``obs_old`` (latency)."""
    out = obs_now.copy()
    out[..., NEIGHBOUR_FIELDS] = obs_old[..., NEIGHBOUR_FIELDS]
    return out


# ------------------------------------------------------------------------------ stateful draws


@dataclass(frozen=True)
class FaultDraw:
    """What failed in one control interval (arrays (E, N); None = nothing of that kind)."""

    link_ok: NDArray[np.bool_] | None
    sensor_ok: NDArray[np.bool_] | None
    spacing_err_m: NDArray[np.float64] | None

    def observable(self, types: NDArray[np.int8]) -> NDArray[np.bool_] | None:
        if self.link_ok is None and self.sensor_ok is None:
            return None
        return observable_mask(types, self.link_ok, self.sensor_ok)


class FaultProcess:
    """The fault state of one batch of sequences (E, N) across control intervals.

    Holds the generator, the Gilbert-Elliott link states and the observation history for the
    latency.  ``draw(shape)`` once per control interval; ``reset()`` for new sequences.
    Draw order inside an interval is fixed (links, sensors, distances), so a seed gives the
    same faults on every machine.
    """

    def __init__(self, cfg: FaultConfig, rng: np.random.Generator | None = None) -> None:
        self.cfg = cfg
        self.rng = rng if rng is not None else np.random.default_rng(cfg.seed)
        self._bad: NDArray[np.bool_] | None = None
        self._obs: deque[NDArray[np.float32]] = deque(maxlen=cfg.v2v_latency + 1)

    def reset(self) -> None:
        self._bad = None
        self._obs.clear()

    def draw(self, shape: tuple[int, int]) -> FaultDraw:
        cfg, rng = self.cfg, self.rng
        link_ok = sensor_ok = err = None
        if cfg.lossy:
            if cfg.bursty:
                if self._bad is None or self._bad.shape != shape:
                    # start in the stationary mix, so a short episode sees the nominal rate
                    self._bad = rng.random(shape) < cfg.pi_bad
                link_ok, self._bad = gilbert_elliott_step(rng, self._bad, cfg)
            else:
                link_ok = rng.random(shape) >= cfg.v2v_loss
        if cfg.sensor_dropout > 0:
            sensor_ok = rng.random(shape) >= cfg.sensor_dropout
        if cfg.obs_noise_m > 0:
            err = rng.normal(0.0, cfg.obs_noise_m, shape)
        return FaultDraw(link_ok, sensor_ok, err)

    def observe(self, obs: NDArray[np.float32]) -> NDArray[np.float32]:
        """Record this interval's true observations; return what the members see (latency)."""
        if self.cfg.v2v_latency == 0:
            return obs
        if self._obs and self._obs[0].shape != obs.shape:
            self._obs.clear()  # the set of vehicles changed: no usable history
        self._obs.append(obs.copy())
        return delayed_observations(obs, self._obs[0])


def noisy_spacing(spacing_m: NDArray[np.float64], err: NDArray[np.float64] | None):
    """Measured front-to-front distances with the draw's error (clipped at 0)."""
    if err is None:
        return spacing_m
    return np.maximum(spacing_m + err.reshape(spacing_m.shape), 0.0)


def faulted_topology(types, actions, topo_cfg, draw: FaultDraw, *, v_e: float = V_E_DEFAULT_MS,
                     spacing_m: NDArray[np.float64] | None = None,
                     headways_s: NDArray[np.float64] | None = None):
    """``build_topology`` under one interval's faults: noisy distances and the integrity mask.

    spacing_m None = the analytic model (v_e times the joined headways), as build_topology.
    """
    from platoonctl.core.topology import build_topology, joined_headways
    from platoonctl.core.types import PATTERN_HEADWAY_S

    t = np.asarray(types)
    if draw.spacing_err_m is not None:
        if spacing_m is None:
            T = PATTERN_HEADWAY_S if headways_s is None else headways_s
            spacing_m = v_e * joined_headways(t, np.asarray(T, dtype=np.float64))
        spacing_m = noisy_spacing(np.asarray(spacing_m, dtype=np.float64), draw.spacing_err_m)
    return build_topology(t, actions, topo_cfg, spacing_m=spacing_m, v_e=v_e,
                          headways_s=headways_s, observable=draw.observable(t))
