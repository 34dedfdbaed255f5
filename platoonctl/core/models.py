"""Car-following models of the paper's Appendix B (SPEC §5) and their equilibrium derivatives.

Conventions: s is the gap to the leader [m], v the follower's speed [m/s] and
dv = v_leader - v_follower [m/s].  For IDM, s is the bumper-to-bumper gap (s0 included).
For ACC and CACC, s is the gap *net of* the standstill distance s0 (so s - T v = 0 at
equilibrium), which is what SUMO's getLeader distance is for these models.

The derivatives f_s, f_v, f_dv are taken at equilibrium (dv = 0, acceleration 0) at the
reference speed v_e; G_h uses them through the stability term
(f_v^2 - 2 f_s - 2 f_v f_dv) / f_s^2 (SPEC §6).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from platoonctl.core.types import N_PATTERNS, PATTERN_HEADWAY_S, PATTERN_MODEL, Model


def _positive(name: str, value: float) -> None:
    if not (np.isfinite(value) and value > 0):
        raise ValueError(f"{name}: must be a positive finite number, got {value!r}")


@dataclass(frozen=True)
class IDMParams:
    v0: float = 33.3  # desired speed [m/s]
    s0: float = 2.0  # standstill gap [m]
    a: float = 1.0  # maximum acceleration [m/s^2]
    b: float = 2.0  # comfortable deceleration [m/s^2]
    delta: float = 4.0  # acceleration exponent [-]

    def __post_init__(self) -> None:
        for k in ("v0", "s0", "a", "b", "delta"):
            _positive(f"idm.{k}", getattr(self, k))


@dataclass(frozen=True)
class ACCParams:
    k1: float = 0.23  # gap gain [1/s^2]
    k2: float = 0.07  # speed-difference gain [1/s]

    def __post_init__(self) -> None:
        _positive("acc.k1", self.k1)
        _positive("acc.k2", self.k2)


@dataclass(frozen=True)
class CACCParams:
    kp: float = 0.45  # gap gain [1/s]
    kd: float = 0.25  # gap-rate gain [-]
    dt: float = 0.01  # controller time step of the Taylor form [s]

    def __post_init__(self) -> None:
        for k in ("kp", "kd", "dt"):
            _positive(f"cacc.{k}", getattr(self, k))


@dataclass(frozen=True)
class ModelParams:
    """All car-following parameters plus vehicle length and the pattern headways."""

    idm: IDMParams = field(default_factory=IDMParams)
    acc: ACCParams = field(default_factory=ACCParams)
    cacc: CACCParams = field(default_factory=CACCParams)
    length_m: float = 5.0  # vehicle length L [m] (the paper is silent; SUMO's passenger default)
    headways_s: tuple[float, ...] = tuple(PATTERN_HEADWAY_S.tolist())  # T per Pattern [s]

    def __post_init__(self) -> None:
        _positive("length_m", self.length_m)
        if len(self.headways_s) != N_PATTERNS:
            raise ValueError(f"headways_s: need {N_PATTERNS} values, got {len(self.headways_s)}")
        for h in self.headways_s:
            _positive("headways_s", h)

    @property
    def s0(self) -> float:
        """Standstill gap, shared by all models [m]."""
        return self.idm.s0

    def headways(self) -> NDArray[np.float64]:
        return np.asarray(self.headways_s, dtype=np.float64)


# --------------------------------------------------------------------------- accelerations


def idm_accel(s: ArrayLike, v: ArrayLike, dv: ArrayLike, T: ArrayLike, p: IDMParams) -> NDArray:
    """IDM acceleration [m/s^2]; s bumper-to-bumper gap [m]."""
    s, v, dv, T = (np.asarray(x, dtype=np.float64) for x in (s, v, dv, T))
    s_star = p.s0 + np.maximum(0.0, v * T - v * dv / (2.0 * np.sqrt(p.a * p.b)))
    return p.a * (1.0 - (v / p.v0) ** p.delta - (s_star / np.maximum(s, 1e-9)) ** 2)


def acc_accel(s: ArrayLike, v: ArrayLike, dv: ArrayLike, T: ArrayLike, p: ACCParams) -> NDArray:
    """Linear ACC: k1 (s - T v) + k2 dv; s net of s0 [m]."""
    s, v, dv, T = (np.asarray(x, dtype=np.float64) for x in (s, v, dv, T))
    return p.k1 * (s - T * v) + p.k2 * dv


def cacc_accel(s: ArrayLike, v: ArrayLike, dv: ArrayLike, T: ArrayLike, p: CACCParams) -> NDArray:
    """CACC, Taylor form: (kp (s - T v) + kd dv) / (kd T + dt); s net of s0 [m]."""
    s, v, dv, T = (np.asarray(x, dtype=np.float64) for x in (s, v, dv, T))
    return (p.kp * (s - T * v) + p.kd * dv) / (p.kd * T + p.dt)


def pattern_accel(
    model: ArrayLike, s: ArrayLike, v: ArrayLike, dv: ArrayLike, T: ArrayLike, params: ModelParams
) -> NDArray[np.float64]:
    """Acceleration per vehicle by its model family (Model codes).  For IDM, s is the bumper
    gap; for ACC/CACC the same bumper gap is given and s0 is subtracted here."""
    model = np.asarray(model)
    s = np.asarray(s, dtype=np.float64)
    out = np.zeros(np.broadcast(model, s, v, dv, T).shape)
    m_idm, m_acc, m_cacc = model == Model.IDM, model == Model.ACC, model == Model.CACC
    b = [np.broadcast_to(np.asarray(x, dtype=np.float64), out.shape) for x in (s, v, dv, T)]
    if m_idm.any():
        out[m_idm] = idm_accel(*(x[m_idm] for x in b), params.idm)
    if m_acc.any():
        sa, va, dva, Ta = (x[m_acc] for x in b)
        out[m_acc] = acc_accel(sa - params.s0, va, dva, Ta, params.acc)
    if m_cacc.any():
        sc, vc, dvc, Tc = (x[m_cacc] for x in b)
        out[m_cacc] = cacc_accel(sc - params.s0, vc, dvc, Tc, params.cacc)
    return out


# --------------------------------------------------------------------------- equilibria


def idm_equilibrium_gap(v: float, T: float, p: IDMParams) -> float:
    """Bumper-to-bumper equilibrium gap s_e = (s0 + v T) / sqrt(1 - (v/v0)^delta) [m]."""
    if not (0 <= v < p.v0):
        raise ValueError(f"v_e: must be in [0, v0={p.v0}) m/s for IDM, got {v!r}")
    return (p.s0 + v * T) / np.sqrt(1.0 - (v / p.v0) ** p.delta)


def equilibrium_gap(pattern: int, v: float, params: ModelParams) -> float:
    """Bumper-to-bumper equilibrium gap of a pattern at speed v [m]."""
    T = params.headways_s[pattern]
    if PATTERN_MODEL[pattern] == Model.IDM:
        return float(idm_equilibrium_gap(v, T, params.idm))
    return params.s0 + v * T


def derivatives(pattern: int, v_e: float, params: ModelParams) -> tuple[float, float, float]:
    """(f_s, f_v, f_dv) of a pattern's model at equilibrium at speed v_e (analytic)."""
    T = params.headways_s[pattern]
    model = PATTERN_MODEL[pattern]
    if model == Model.IDM:
        p = params.idm
        se = idm_equilibrium_gap(v_e, T, p)
        sstar = p.s0 + v_e * T
        f_s = 2.0 * p.a * sstar**2 / se**3
        f_v = -p.a * (p.delta * v_e ** (p.delta - 1.0) / p.v0**p.delta + 2.0 * T * sstar / se**2)
        f_dv = v_e * sstar * np.sqrt(p.a / p.b) / se**2
        return float(f_s), float(f_v), float(f_dv)
    if model == Model.ACC:
        k1, k2 = params.acc.k1, params.acc.k2
        return k1, -k1 * T, k2
    c = params.cacc
    D = c.kd * T + c.dt
    return c.kp / D, -c.kp * T / D, c.kd / D


def stability_term(f_s: float, f_v: float, f_dv: float) -> float:
    """(f_v^2 - 2 f_s - 2 f_v f_dv) / f_s^2: > 0 is string stable (SPEC §6)."""
    return (f_v * f_v - 2.0 * f_s - 2.0 * f_v * f_dv) / (f_s * f_s)


def stability_terms(v_e: float, params: ModelParams) -> NDArray[np.float64]:
    """The stability term of each of the six patterns at v_e, shape (6,)."""
    return np.array([stability_term(*derivatives(j, v_e, params)) for j in range(N_PATTERNS)])
