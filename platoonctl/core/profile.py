"""Model profiles: the traffic model the analytic core uses, as data (pure numpy).

The analytic core scores a topology by two numbers per headway pattern: the stability term
lambda of its car-following law (G_h, SPEC §6) and its equilibrium front-to-front spacing
(capacity).  A *profile* holds, per pattern and on a grid of equilibrium speeds v_e, the law's
linearisation and what follows from it:

- ``f_s, f_v, f_dv`` = da/ds, da/dv (dv held), da/d(dv) [1/s^2, 1/s, 1/s], and ``f_a`` =
  da/da_prev [-] for laws that read their own last acceleration (SUMO's CACC does);
- lambda = (f_v^2 - 2 f_s - 2 f_v f_dv) / f_s^2 of the coefficients with f_a folded in
  (f / (1 - f_a): the steady-state effect of the own-acceleration feedback), > 0 string stable;
- |H(iw)| from leader speed to follower speed (discrete-time at the profile's step length when
  it has one: the law is linearised around SUMO's update v_{k+1} = F(v_k, s_k, u_k, a_k),
  x_{k+1} = x_k + dt v_{k+1}), its maximum over w and the w where it peaks;
- the equilibrium spacing used for capacity and the law's own equilibrium spacing.

Piecewise laws get one ``Linearisation`` per regime (e.g. SUMO's ACC on either side of zero
spacing error, SUMO's CACC beyond about 0.2 m of spacing error).  Each operating point says which
regime G_h uses and why; the others are what the profile predicts for larger disturbances.

Two built-ins: ``paper`` is the paper's own model (``analytic``: G_h and capacity are computed
from ``ModelParams`` exactly as before, so every result stays bit-identical; its grid is for
reading), and ``sumo``, derived by ``platoonctl calibrate`` from SUMO's own models for the
bundled vTypes (``platoonctl/data/profiles/sumo.json``).  A user's calibrated profile is a JSON
file of the same schema.  Every profile has a content hash that goes into result identities.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from platoonctl.core.models import ModelParams, derivatives, equilibrium_gap, stability_term
from platoonctl.core.types import N_PATTERNS, PATTERN_MODEL, PATTERN_NAMES, Model

#: schema of the profile JSON files
PROFILE_SCHEMA = 1
#: the v_e grid of the built-ins [m/s]
DEFAULT_V_GRID: tuple[float, ...] = tuple(float(x) for x in np.round(np.arange(14.0, 26.01, 0.25), 2))
#: frequencies the maximum of |H(iw)| is searched over [rad/s] (upper end: pi / dt when discrete)
_W_MIN, _W_MAX_CONT, _N_W = 1e-3, 20.0, 4000


class ProfileError(ValueError):
    """A profile that cannot be used (file, schema, values, speed outside its grid)."""


# --------------------------------------------------------------------------- linearisation


def folded(f_s: float, f_v: float, f_dv: float, f_a: float) -> tuple[float, float, float]:
    """Coefficients with the own-acceleration feedback folded in: a (1 - f_a) = f_s s + ..."""
    k = 1.0 - f_a
    return f_s / k, f_v / k, f_dv / k


def freq_response(f_s: float, f_v: float, f_dv: float, f_a: float, w: NDArray[np.float64],
                  dt: float | None) -> NDArray[np.float64]:
    """|H(iw)| from leader speed to follower speed of the linearised law.

    Continuous (dt None): H = (f_s + f_dv p) / ((1 - f_a) p^2 + (f_dv - f_v) p + f_s), p = iw.
    Discrete (step dt, SUMO's update): with F_s = dt f_s, F_u = dt f_dv, F_v = 1 + dt (f_v -
    f_dv) and the gap S = dt z (U - V) / (z - 1),
    H(z) = (F_u + F_s dt z/(z-1)) / (z - F_v - f_a (1 - 1/z) + F_s dt z/(z-1)), z = e^{iw dt}."""
    w = np.asarray(w, dtype=np.float64)
    if dt is None:
        p = 1j * w
        h = (f_s + f_dv * p) / ((1.0 - f_a) * p * p + (f_dv - f_v) * p + f_s)
        return np.abs(h)
    z = np.exp(1j * w * dt)
    F_s, F_u, F_v = dt * f_s, dt * f_dv, 1.0 + dt * (f_v - f_dv)
    g = F_s * dt * z / (z - 1.0)
    h = (F_u + g) / (z - F_v - f_a * (1.0 - 1.0 / z) + g)
    return np.abs(h)


def peak_gain(f_s: float, f_v: float, f_dv: float, f_a: float,
              dt: float | None) -> tuple[float, float]:
    """(max over w of |H(iw)|, the w where it peaks [rad/s])."""
    w_max = np.pi / dt * 0.999 if dt else _W_MAX_CONT
    w = np.geomspace(_W_MIN, w_max, _N_W)
    g = freq_response(f_s, f_v, f_dv, f_a, w, dt)
    i = int(np.argmax(g))
    if g[i] <= 1.0:  # |H(0)| = 1: the supremum of a string-stable law is its w -> 0 limit
        return 1.0, 0.0
    # refine around the grid maximum (the peak of a weakly unstable law is narrow)
    lo, hi = w[max(i - 1, 0)], w[min(i + 1, len(w) - 1)]
    wf = np.linspace(lo, hi, 401)
    gf = freq_response(f_s, f_v, f_dv, f_a, wf, dt)
    j = int(np.argmax(gf))
    return float(gf[j]), float(wf[j])


@dataclass(frozen=True)
class Linearisation:
    """One regime of a pattern's law at one v_e: coefficients and what follows from them."""

    regime: str  # e.g. "linear", "spacing error < 0", "spacing error in [0.2, 2] m"
    f_s: float  # da/ds [1/s^2]
    f_v: float  # da/dv with dv held [1/s]
    f_dv: float  # da/d(v_leader - v) [1/s]
    f_a: float = 0.0  # da/d(own last acceleration) [-]
    error_range_m: tuple[float, float] = (-np.inf, np.inf)  # spacing errors it holds for [m]
    lam: float = field(init=False)
    max_gain: float = field(init=False)
    omega_peak: float = field(init=False)
    step_length_s: float | None = None

    def __post_init__(self) -> None:
        for k in ("f_s", "f_v", "f_dv", "f_a"):
            v = getattr(self, k)
            if not np.isfinite(v):
                raise ProfileError(f"{self.regime}: {k} must be finite, got {v!r}")
        if not self.f_s >= 0:
            raise ProfileError(f"{self.regime}: f_s must be >= 0, got {self.f_s!r}")
        if not self.f_a < 1:
            raise ProfileError(f"{self.regime}: f_a must be < 1, got {self.f_a!r}")
        fs, fv, fdv = folded(self.f_s, self.f_v, self.f_dv, self.f_a)
        # f_s = 0: a regime without gap response (the desired speed binds): the law ignores
        # the gap, its gain is its response to the leader's speed alone (|H| <= 1 for f_v <=
        # 0), and lambda's limit f_s -> 0+ is +inf: never the G_h regime (docs/model.md)
        lam = float(stability_term(fs, fv, fdv)) if fs > 0 else np.inf
        object.__setattr__(self, "lam", lam)
        g, w = peak_gain(self.f_s, self.f_v, self.f_dv, self.f_a, self.step_length_s)
        object.__setattr__(self, "max_gain", g)
        object.__setattr__(self, "omega_peak", w)

    def gain(self, w: NDArray[np.float64] | float) -> NDArray[np.float64]:
        return freq_response(self.f_s, self.f_v, self.f_dv, self.f_a, np.atleast_1d(w),
                             self.step_length_s)

    def to_json(self) -> dict:
        lo, hi = self.error_range_m
        return {"regime": self.regime, "f_s": self.f_s, "f_v": self.f_v, "f_dv": self.f_dv,
                "f_a": self.f_a, "error_range_m": [_num(lo), _num(hi)],
                "lambda": _num(self.lam), "max_gain": self.max_gain, "omega_peak": self.omega_peak}


@dataclass(frozen=True)
class OperatingPoint:
    """A pattern at one v_e: its regimes, the one G_h uses, and its equilibrium spacing.

    A pattern several vTypes drive holds each member's own point in ``mix`` (with its share of
    the pattern's vehicles): its lambda is the share-weighted mean of the members' (G_h sums
    ln|H|^2 over the vehicles, so a pattern's term is the mean of its vehicles' terms), its
    gain the share-weighted geometric mean of theirs (a long random string multiplies the
    members' gains), its spacing the weighted mean (capacity sums the spacings).  ``regimes``
    then lists the members' regimes (prefixed with the vType) for reading."""

    regimes: tuple[Linearisation, ...]
    gh_regime: int  # index into regimes
    spacing_m: float  # front-to-front spacing capacity uses [m]
    law_spacing_m: float  # the law's own equilibrium front-to-front spacing [m]
    mix: tuple[MixMember, ...] = ()

    def __post_init__(self) -> None:
        if not self.regimes:
            raise ProfileError("an operating point needs at least one regime")
        if not 0 <= self.gh_regime < len(self.regimes):
            raise ProfileError(f"gh_regime {self.gh_regime} out of range")
        for k in ("spacing_m", "law_spacing_m"):
            v = getattr(self, k)
            if not (np.isfinite(v) and v > 0):
                raise ProfileError(f"{k} must be a positive finite number, got {v!r}")
        if self.mix:
            w = np.array([m.weight for m in self.mix])
            if not (np.all(w > 0) and abs(w.sum() - 1.0) < 1e-9):
                raise ProfileError("mix: member weights must be positive and sum to 1")
        elif not np.isfinite(self.gh.lam):
            raise ProfileError(f"{self.gh.regime}: the G_h regime must have a gap response")

    @property
    def gh(self) -> Linearisation:
        return self.regimes[self.gh_regime]

    @property
    def lam(self) -> float:
        """The pattern's G_h term: its G_h regime's lambda, or the members' weighted mean."""
        if self.mix:
            return float(sum(m.weight * m.point.lam for m in self.mix))
        return self.gh.lam

    @property
    def regime_label(self) -> str:
        if self.mix:
            return "mix: " + ", ".join(f"{m.vtype} {m.weight:.0%}" for m in self.mix)
        return self.gh.regime

    def gain(self, w: NDArray[np.float64] | float) -> NDArray[np.float64]:
        """|H(iw)| a small disturbance sees: the largest of the small regimes' (a mix: the
        members' weighted geometric mean)."""
        w = np.atleast_1d(np.asarray(w, dtype=np.float64))
        if self.mix:
            return np.exp(sum(m.weight * np.log(np.maximum(m.point.gain(w), 1e-300))
                              for m in self.mix))
        return np.max([r.gain(w) for r in self.small_regimes()], axis=0)

    @property
    def max_gain(self) -> float:
        """The largest per-vehicle gain of the regimes a small disturbance visits."""
        if self.mix:
            return self._mix_peak()[0]
        return max(r.max_gain for r in self.small_regimes())

    @property
    def omega_peak(self) -> float:
        return self._mix_peak()[1] if self.mix else self.gh.omega_peak

    def _mix_peak(self) -> tuple[float, float]:
        cached = self.__dict__.get("_peak")
        if cached is None:
            dts = [r.step_length_s for m in self.mix for r in m.point.regimes]
            dt = next((d for d in dts if d), None)
            w = np.geomspace(_W_MIN, np.pi / dt * 0.999 if dt else _W_MAX_CONT, _N_W)
            g = self.gain(w)
            i = int(np.argmax(g))
            cached = (1.0, 0.0) if g[i] <= 1.0 else (float(g[i]), float(w[i]))
            object.__setattr__(self, "_peak", cached)
        return cached

    def small_regimes(self) -> tuple[Linearisation, ...]:
        """Regimes whose spacing-error range touches 0 (the equilibrium's neighbourhood)."""
        out = tuple(r for r in self.regimes if r.error_range_m[0] <= 0 <= r.error_range_m[1])
        return out or (self.gh,)

    def to_json(self, v_e: float) -> dict:
        d = {"v_e": v_e, "gh_regime": self.gh_regime, "spacing_m": self.spacing_m,
             "law_spacing_m": self.law_spacing_m, "max_gain": self.max_gain,
             "regimes": [r.to_json() for r in self.regimes]}
        if self.mix:
            d["lambda"] = self.lam
            d["mix"] = [{"vtype": m.vtype, "weight": m.weight, **m.point.to_json(v_e)}
                        for m in self.mix]
        return d

    def identity(self) -> dict:
        d = {"gh": self.gh_regime, "s": repr(self.spacing_m), "ls": repr(self.law_spacing_m),
             "r": [[r.regime, repr(r.f_s), repr(r.f_v), repr(r.f_dv), repr(r.f_a),
                    repr(r.error_range_m[0]), repr(r.error_range_m[1])]
                   for r in self.regimes]}
        if self.mix:  # only then: the hashes of profiles without mixes stay as they were
            d["mix"] = [[m.vtype, repr(m.weight), m.point.identity()] for m in self.mix]
        return d


@dataclass(frozen=True)
class MixMember:
    """One vType of a pattern several vTypes drive: its share of the pattern's vehicles."""

    vtype: str
    weight: float
    point: OperatingPoint


@dataclass(frozen=True)
class ModelProfile:
    """A typed, versioned, hashed description of the six patterns' laws on a v_e grid."""

    name: str
    v_e: tuple[float, ...]  # grid [m/s], increasing
    points: tuple[tuple[OperatingPoint, ...], ...]  # [pattern][grid index]
    step_length_s: float | None = None  # the step the coefficients are for (None: continuous)
    description: str = ""
    gh_rule: str = ""  # which regime G_h uses and why
    source: dict = field(default_factory=dict)  # provenance (SUMO version, vTypes, steps)
    analytic: bool = False  # True: G_h and capacity from ModelParams exactly (the paper)
    schema: int = PROFILE_SCHEMA

    def __post_init__(self) -> None:
        v = np.asarray(self.v_e, dtype=np.float64)
        if v.ndim != 1 or v.size < 1 or not np.all(np.isfinite(v)) or np.any(v <= 0):
            raise ProfileError(f"profile {self.name!r}: v_e grid must be positive speeds")
        if v.size > 1 and np.any(np.diff(v) <= 0):
            raise ProfileError(f"profile {self.name!r}: v_e grid must be increasing")
        if len(self.points) != N_PATTERNS or any(len(p) != v.size for p in self.points):
            raise ProfileError(f"profile {self.name!r}: need {N_PATTERNS} patterns x {v.size} "
                               "grid points")
        if self.schema != PROFILE_SCHEMA:
            raise ProfileError(f"profile {self.name!r}: schema {self.schema} (this platoonctl "
                               f"reads schema {PROFILE_SCHEMA})")

    # -- tables on the grid, (n_v, 6)
    def table(self, what: str) -> NDArray[np.float64]:
        get = {"lambda": lambda p: p.lam, "spacing": lambda p: p.spacing_m,
               "law_spacing": lambda p: p.law_spacing_m, "max_gain": lambda p: p.max_gain,
               "omega_peak": lambda p: p.omega_peak}[what]
        return np.array([[get(self.points[j][i]) for j in range(N_PATTERNS)]
                         for i in range(len(self.v_e))], dtype=np.float64)

    def check_speed(self, v: float) -> None:
        lo, hi = self.v_e[0], self.v_e[-1]
        if not (np.isfinite(v) and lo - 1e-9 <= v <= hi + 1e-9):
            raise ProfileError(f"v_e {v!r} m/s is outside the grid of model profile "
                               f"{self.name!r} ({lo:g}-{hi:g} m/s): calibrate it with --v-e")

    def _interp(self, what: str, v: float) -> NDArray[np.float64]:
        self.check_speed(v)
        tab = self.__dict__.get(f"_tab_{what}")
        if tab is None:
            tab = self.table(what)
            object.__setattr__(self, f"_tab_{what}", tab)
        if len(self.v_e) == 1:
            return tab[0].copy()
        return np.array([np.interp(v, self.v_e, tab[:, j]) for j in range(N_PATTERNS)])

    def terms(self, v: float) -> NDArray[np.float64]:
        """G_h term (lambda of the G_h regime) of each pattern at v, (6,) (linear in v)."""
        return self._interp("lambda", v)

    def spacings(self, v: float) -> NDArray[np.float64]:
        """Equilibrium front-to-front spacing of each pattern at v [m], (6,)."""
        return self._interp("spacing", v)

    def point(self, pattern: int, v: float) -> OperatingPoint:
        """The grid point nearest to v."""
        self.check_speed(v)
        i = int(np.argmin(np.abs(np.asarray(self.v_e) - v)))
        return self.points[pattern][i]

    # -- identity
    def to_json(self) -> dict:
        pats = {}
        for j in range(N_PATTERNS):
            pats[PATTERN_NAMES[j]] = [p.to_json(self.v_e[i])
                                      for i, p in enumerate(self.points[j])]
        return {"schema": self.schema, "name": self.name, "description": self.description,
                "analytic": self.analytic, "step_length_s": self.step_length_s,
                "gh_rule": self.gh_rule, "v_e": list(self.v_e), "source": self.source,
                "patterns": pats, "hash": self.hash}

    @property
    def hash(self) -> str:
        """sha256 of the profile's inputs (coefficients, spacings, grid, step, rule, name)."""
        cached = self.__dict__.get("_hash")
        if cached is None:
            d = self._identity_json()
            cached = hashlib.sha256(json.dumps(d, sort_keys=True).encode()).hexdigest()
            object.__setattr__(self, "_hash", cached)
        return cached

    def _identity_json(self) -> dict:
        pats = [[p.identity() for p in col] for col in self.points]
        return {"schema": self.schema, "name": self.name, "analytic": self.analytic,
                "dt": repr(self.step_length_s), "v_e": [repr(v) for v in self.v_e],
                "rule": self.gh_rule, "points": pats}

    def record(self, given: str | None = None) -> dict:
        """What a result records about the profile it used (name, hash, as the user gave it)."""
        return {"name": self.name, "hash": self.hash, "schema": self.schema,
                "given": given if given is not None else self.name,
                "step_length_s": self.step_length_s, "analytic": self.analytic}


def _num(x: float) -> float | str:
    return x if np.isfinite(x) else ("inf" if x > 0 else "-inf")


def _float(x: object, what: str) -> float:
    if isinstance(x, str) and x in ("inf", "-inf"):
        return float(x)
    if isinstance(x, bool) or not isinstance(x, int | float):
        raise ProfileError(f"{what}: expected a number, got {x!r}")
    return float(x)


# --------------------------------------------------------------------------- the paper


def paper_point(pattern: int, v_e: float, params: ModelParams) -> OperatingPoint:
    f_s, f_v, f_dv = derivatives(pattern, v_e, params)
    lin = Linearisation("linear", f_s, f_v, f_dv, 0.0)
    L = params.length_m
    return OperatingPoint((lin,), 0, v_e * params.headways_s[pattern] + params.s0 + L,
                          equilibrium_gap(pattern, v_e, params) + L)


def paper_profile(params: ModelParams | None = None,
                  v_grid: tuple[float, ...] = DEFAULT_V_GRID) -> ModelProfile:
    """The paper's model (Appendix B laws, SPEC §6 capacity v T + s0 + L): analytic."""
    p = params or ModelParams()
    pts = tuple(tuple(paper_point(j, float(v), p) for v in v_grid) for j in range(N_PATTERNS))
    return ModelProfile(
        "paper", tuple(float(v) for v in v_grid), pts, None,
        description="the paper's Appendix-B laws (IDM, linear ACC k1/k2, CACC Taylor form) in "
        "continuous time; capacity from v T + s0 + L (SPEC §6)",
        gh_rule="one linear regime per pattern (the laws are linear or smooth)",
        source={"params": {"idm": vars(p.idm), "acc": vars(p.acc), "cacc": vars(p.cacc),
                           "length_m": p.length_m, "headways_s": list(p.headways_s)}},
        analytic=True)


# --------------------------------------------------------------------------- files


def profile_from_json(d: object, where: str) -> ModelProfile:
    """A profile from its JSON form; every field checked (ProfileError naming it)."""
    if not isinstance(d, dict):
        raise ProfileError(f"{where}: a model profile is a JSON object")
    try:
        schema = d.get("schema")
        if isinstance(schema, bool) or not isinstance(schema, int) or schema != PROFILE_SCHEMA:
            raise ProfileError(f"{where}: schema {d.get('schema')!r}, this platoonctl reads "
                               f"schema {PROFILE_SCHEMA}")
        name = str(d["name"])
        v_e = tuple(_float(x, f"{where}: v_e") for x in d["v_e"])
        dt = d.get("step_length_s")
        dt = None if dt is None else _float(dt, f"{where}: step_length_s")
        if dt is not None and not dt > 0:
            raise ProfileError(f"{where}: step_length_s must be > 0, got {dt!r}")
        pats = d["patterns"]
        if not isinstance(pats, dict):
            raise ProfileError(f"{where}: 'patterns' must be an object keyed by pattern name")
        points = []
        for pname in PATTERN_NAMES:
            col = pats.get(pname)
            if not isinstance(col, list) or len(col) != len(v_e):
                raise ProfileError(f"{where}: pattern {pname}: need one entry per v_e "
                                   f"({len(v_e)})")
            pts = []
            for i, e in enumerate(col):
                pts.append(_point_from_json(e, f"{where}: pattern {pname} at v_e {v_e[i]:g}",
                                            dt))
            points.append(tuple(pts))
        prof = ModelProfile(name, v_e, tuple(points), dt, str(d.get("description", "")),
                            str(d.get("gh_rule", "")), dict(d.get("source", {})),
                            bool(d.get("analytic", False)), schema)
    except ProfileError:
        raise
    except (KeyError, TypeError, ValueError) as exc:
        raise ProfileError(f"{where}: not a valid model profile ({type(exc).__name__}: "
                           f"{exc})") from None
    if prof.analytic:
        raise ProfileError(f"{where}: only the built-in 'paper' profile is analytic")
    stale = _stale_derived(d["patterns"], prof, where)
    if d.get("hash") != prof.hash:
        # a hand edit is never taken silently: the user is told, and accepts it by writing the
        # new content's hash (the hash results record then names what was really used)
        what = ("has no hash" if "hash" not in d else
                "its hash does not match its content (edited by hand?)")
        also = (" and delete its derived lambda/max_gain/omega_peak entries (recomputed from "
                "the coefficients)") if stale else ""
        raise ProfileError(f"{where}: {what}; re-run platoonctl calibrate, or, to use the file "
                           f"as it is, set its \"hash\" to \"{prof.hash}\"{also}")
    if stale:
        raise ProfileError(stale)
    return prof


#: stored derived figures must match the ones their coefficients give to this relative
#: tolerance (they are recomputed on load; a CPU's float rounding stays far below it)
DERIVED_RTOL = 1e-6
#: the figures a profile file stores for reading but that are derived from its coefficients
DERIVED = {"lambda": "lam", "max_gain": "max_gain", "omega_peak": "omega_peak"}


def _stale_derived(pats: dict, prof: ModelProfile, where: str) -> str:
    """The first stored lambda / max_gain / omega_peak that its coefficients do not give, as an
    error message ('' if none): such an edit would be ignored (they are always recomputed), so
    it is refused, naming the coefficients to edit instead.  A missing one is fine."""
    def differs(stored: object, value: float) -> bool:
        try:
            x = _float(stored, where)  # a number, or "inf"/"-inf" as to_json writes them
        except ProfileError:
            return True
        return not np.isclose(x, value, rtol=DERIVED_RTOL, atol=1e-12, equal_nan=True)

    for j, pname in enumerate(PATTERN_NAMES):
        for i, e in enumerate(pats[pname]):
            pt = prof.points[j][i]
            figures = [("max_gain", e.get("max_gain"), pt.max_gain)] if "max_gain" in e else []
            for r, lin in zip(e["regimes"], pt.regimes, strict=True):
                figures += [(k, r[k], getattr(lin, a)) for k, a in DERIVED.items() if k in r]
            for k, stored, value in figures:
                if differs(stored, value):
                    return (f"{where}: pattern {pname} at v_e {prof.v_e[i]:g}: {k} {stored!r} "
                            f"is not what its coefficients give ({value!r}); lambda, max_gain "
                            "and omega_peak are derived from f_s, f_v, f_dv, f_a (edit those; "
                            "delete or correct this entry)")
    return ""


def _point_from_json(e: dict, at: str, dt: float | None) -> OperatingPoint:
    regs = tuple(
        Linearisation(str(r["regime"]), _float(r["f_s"], at), _float(r["f_v"], at),
                      _float(r["f_dv"], at), _float(r.get("f_a", 0.0), at),
                      tuple(_float(x, at) for x in r.get("error_range_m", ["-inf", "inf"])),
                      step_length_s=dt)
        for r in e["regimes"])
    mix = tuple(MixMember(str(m["vtype"]), _float(m["weight"], at),
                          _point_from_json(m, f"{at}, member {m['vtype']!r}", dt))
                for m in e.get("mix", ()))
    return OperatingPoint(regs, int(e["gh_regime"]), _float(e["spacing_m"], at),
                          _float(e["law_spacing_m"], at), mix)


def load_profile(path: Path | str) -> ModelProfile:
    p = Path(path)
    try:
        text = p.read_text()
    except FileNotFoundError:
        raise ProfileError(f"model profile {str(path)!r} not found") from None
    except OSError as exc:
        raise ProfileError(f"model profile {str(path)!r}: {exc.strerror}") from None
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise ProfileError(f"model profile {str(path)!r}: not JSON ({exc.msg}, line "
                           f"{exc.lineno})") from None
    return profile_from_json(data, f"model profile {str(path)!r}")


def builtin_profile_text(name: str) -> str:
    return resources.files("platoonctl.data").joinpath(f"profiles/{name}.json").read_text()


def resolve_profile(spec: str | ModelProfile | None,
                    params: ModelParams | None = None) -> ModelProfile:
    """``paper`` | ``sumo`` | a profile JSON file -> the profile (ProfileError if unusable)."""
    if isinstance(spec, ModelProfile):
        return spec
    if spec is None or spec == "paper":
        return paper_profile(params)
    if spec == "sumo":
        try:
            text = builtin_profile_text("sumo")
        except (FileNotFoundError, OSError):
            raise ProfileError("the built-in 'sumo' profile is not installed (platoonctl/data/"
                               "profiles/sumo.json)") from None
        return profile_from_json(json.loads(text), "built-in model profile 'sumo'")
    return load_profile(spec)


def is_paper(profile: ModelProfile | None) -> bool:
    return profile is None or profile.analytic


def describe(profile: ModelProfile, v: float) -> list[dict]:
    """One row per pattern at v: lambda (G_h regime), max gain, spacing, regimes."""
    rows = []
    lam, sp = profile.terms(v), profile.spacings(v)
    for j in range(N_PATTERNS):
        pt = profile.point(j, v)
        rows.append({"pattern": PATTERN_NAMES[j], "model": Model(PATTERN_MODEL[j]).name,
                     "lambda": float(lam[j]), "max_gain": pt.max_gain,
                     "omega_peak": pt.omega_peak, "spacing_m": float(sp[j]),
                     "law_spacing_m": pt.law_spacing_m, "gh_regime": pt.regime_label,
                     "regimes": len(pt.regimes)})
    return rows
