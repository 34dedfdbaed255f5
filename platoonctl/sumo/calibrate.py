"""Calibrate a model profile from SUMO's own car-following laws (``platoonctl calibrate``).

For each pattern, the vTypes that drive it in the user's scenario (the derived pattern vTypes
of CAV/CHV vTypes, the AV/HV vTypes as written) are probed through libsumo without simulating
the demand: one probe vehicle per vType is inserted alone on the scenario's first road edge,
and its law is read with ``getFollowSpeed`` (the next speed for a given gap, own speed and
leader speed; no state changes).  Per v_e on the grid:

1. equilibrium gap: bisection on the gap until the follow speed returns v_e (no bracket: the
   vType cannot follow at v_e, e.g. its desired speed is lower; a one-line error says where);
2. coefficients by finite differences of the follow speed, divided by the step length:
   F_s, F_u (leader speed), F_v (own speed), and F_a (the own last acceleration, set with
   setPreviousSpeed) -> f_s = F_s/dt, f_dv = F_u/dt, f_v = (F_v + F_u - 1)/dt, f_a = F_a/dt;
   each at small spacing-error offsets on either side of the equilibrium (the laws are
   piecewise) with central differences, and again with a 10x smaller step: the two must agree
   (``step_check``) or the vType is reported as not linearisable there;
3. regimes: the two sides of the equilibrium are one regime when their coefficients agree,
   else two ("spacing error < 0" / ">= 0"); a scan outward to +-2 m of spacing error adds the
   regimes of larger disturbances (a coefficient changing by > 10 % starts one).

G_h uses the least stable of the regimes a small disturbance visits (both sides of the
equilibrium): the conservative choice for a string-stability score.  Several vTypes on one
pattern: their coefficients and spacings are averaged (equal weights); each member's own
figures are kept in the profile's source.
"""

from __future__ import annotations

import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from platoonctl.core.models import ModelParams
from platoonctl.core.profile import (
    Linearisation,
    MixMember,
    ModelProfile,
    OperatingPoint,
    paper_point,
)
from platoonctl.core.types import N_PATTERNS, PATTERN_NAMES, VehicleType
from platoonctl.errors import ScenarioError
from platoonctl.sumo.inputs import Scenario, read_scenario
from platoonctl.sumo.scenario import LEADER_VTYPE
from platoonctl.sumo.vtypes import (
    TYPE_PATTERNS,
    TypeMap,
    derived_id,
    derived_vtypes_xml,
    resolve_types,
)
from platoonctl.xml_text import quoteattr

#: spacing-error offsets the regime scan probes [m] (each side of the equilibrium)
SCAN_OFFSETS_M = (0.02, 0.1, 0.15, 0.3, 0.5, 1.0, 2.0)
#: finite-difference steps: gap [m], speeds [m/s], acceleration [m/s^2] (a tenth of the
#: smallest offset, so a difference never crosses the equilibrium's kink)
FD_STEPS = {"gap": 2e-3, "speed": 1e-3, "accel": 1e-2}
#: relative jump of a coefficient between neighbouring scan offsets that starts a new regime
#: (smooth laws such as IDM drift by less between neighbours; piecewise ones jump by 10-100x)
REGIME_TOL = 0.25
#: relative difference between the sides of the equilibrium for one smooth regime
SIDE_TOL = 0.01
#: agreement required between the FD step and a 10x smaller one (relative)
STEP_CHECK_TOL = 1e-3


@dataclass(frozen=True)
class CalibrateConfig:
    scenario: Path
    type_map: str | None = None
    unmapped: str = "error"
    #: None: from the scenario (``default_grid``: up to the highest speed every probed vType
    #: holds on the probe lane, down to half of it, every 0.25 m/s)
    v_grid: tuple[float, ...] | None = None
    step_length_s: float | None = None  # None: the scenario's
    name: str = "calibrated"
    #: user vTypes not probed; None: the disturbance leader's vType of platoonctl's own
    #: generated scenarios (it never follows), nothing in other scenarios
    exclude: tuple[str, ...] | None = None

    def __post_init__(self) -> None:
        if self.v_grid is None:
            return self._check_step()
        v = np.asarray(self.v_grid, dtype=np.float64)
        if v.size < 1 or not np.all(np.isfinite(v)) or np.any(v <= 0):
            raise ValueError("v-e: need positive speeds [m/s]")
        if v.size > 1 and np.any(np.diff(v) <= 0):
            raise ValueError("v-e: speeds must be increasing")
        self._check_step()

    def _check_step(self) -> None:
        if self.step_length_s is not None and not (0 < self.step_length_s <= 1.0):
            raise ValueError(f"step-length: must be in (0, 1] s, got {self.step_length_s!r}")


@dataclass
class Member:
    """One vType probed for one pattern."""

    vtype: str  # the SUMO vType id probed (derived pattern vType or the user's AV/HV vType)
    base: str  # the user's vType it comes from
    pattern: int
    #: vehicles of the demand it stands for (the base vType's vehicles of the member's type):
    #: the member's share of its pattern
    weight: float = 1.0
    own_model: bool = False  # an AV/HV vType as written (not a derived pattern vType)
    points: list[OperatingPoint] = field(default_factory=list)
    step_check: float = 0.0  # largest relative FD-step disagreement seen


def demand_counts(sc: Scenario, type_map: str | None, unmapped: str
                  ) -> dict[tuple[str, VehicleType], float]:
    """Vehicles of the demand per (vType, platoonctl type): flows by their expected number, a
    vTypeDistribution's vehicles split equally among its members, a vehicle's own
    platoonctl.type param first (as ``run`` types them)."""
    res = resolve_types(sc, TypeMap.parse(type_map), unmapped)
    out: dict[tuple[str, VehicleType], float] = {}
    for d in sc.demand:
        vts = sc.members(d.vtype)
        own = d.ptype.strip().upper() if d.ptype is not None else None
        for vt in vts:
            t = VehicleType[own] if own in VehicleType.__members__ else res.vtype_class.get(vt)
            if t is None and unmapped != "error":  # (CAV is 0: no `or` here)
                t = VehicleType[unmapped]
            if t is not None:
                out[(vt, t)] = out.get((vt, t), 0.0) + d.count / len(vts)
    return out


def members_of(sc: Scenario, type_map: str | None, unmapped: str,
               exclude: tuple[str, ...] = ()) -> list[Member]:
    """The vTypes that drive each pattern in the scenario (``exclude``: user vTypes left out),
    each with its number of vehicles in the demand."""
    res = resolve_types(sc, TypeMap.parse(type_map), unmapped)
    counts = demand_counts(sc, type_map, unmapped)
    out = []
    for b, pats in res.bases:
        if b in exclude:
            continue
        for p in pats:
            t = VehicleType.CAV if p in TYPE_PATTERNS[VehicleType.CAV] else VehicleType.CHV
            out.append(Member(derived_id(b, p), b, p, max(counts.get((b, t), 0.0), 1e-6)))
    for (vt, t), n in sorted(counts.items(), key=lambda kv: (kv[0][0], int(kv[0][1]))):
        if t in (VehicleType.AV, VehicleType.HV) and vt not in exclude:
            out.append(Member(vt, vt, 4 if t == VehicleType.AV else 5, n, own_model=True))
    return out


def _vtypes_file(sc: Scenario, type_map: str | None, unmapped: str, path: Path) -> None:
    """The scenario's vTypes and their derived pattern vTypes in one additional file."""
    res = resolve_types(sc, TypeMap.parse(type_map), unmapped)
    lines = derived_vtypes_xml(sc, res).rstrip().splitlines()[:-1]
    for vid, vt in sorted(sc.vtypes.items()):
        a = " ".join(f"{k}={quoteattr(v)}" for k, v in vt.attrs.items())
        kids = "".join(f"<param key={quoteattr(k)} value={quoteattr(v)}/>"
                       for k, v in vt.params.items())
        lines.append(f"    <vType id={quoteattr(vid)} {a}>{kids}</vType>")
    lines.append("</additional>")
    path.write_text("\n".join(lines) + "\n")


# ------------------------------------------------------------------------------ probing


Follow = Callable[[float, float, float, float], float]  # (gap, v, u, a_prev) -> next speed


def equilibrium_gap(follow: Follow, v: float, where: str, hint: str = "") -> float:
    """The gap (net of minGap) at which the law keeps speed v [m] (the smallest such gap: a
    law at its desired speed keeps v at every larger gap)."""
    lo, hi = 0.0, 10.0
    if follow(lo, v, v, 0.0) >= v:
        raise ScenarioError(f"{where}: no equilibrium at v_e {v:g} m/s (the law does not brake "
                            f"even at zero gap){hint}")
    while follow(hi, v, v, 0.0) < v:
        hi *= 2.0
        if hi > 5000.0:
            raise ScenarioError(f"{where}: no equilibrium at v_e {v:g} m/s (it never keeps "
                                f"that speed, at any gap: its desired speed is lower?){hint}")
    for _ in range(80):
        mid = 0.5 * (lo + hi)
        if follow(mid, v, v, 0.0) >= v:
            hi = mid
        else:
            lo = mid
    return 0.5 * (lo + hi)


def coefficients(follow: Follow, gap: float, v: float, dt: float,
                 scale: float = 1.0) -> np.ndarray:
    """(f_s, f_v, f_dv, f_a) by central differences at (gap, v, v, 0); steps x ``scale``."""
    hs, hv, ha = (FD_STEPS[k] * scale for k in ("gap", "speed", "accel"))
    F_s = (follow(gap + hs, v, v, 0.0) - follow(gap - hs, v, v, 0.0)) / (2 * hs)
    F_v = (follow(gap, v + hv, v, 0.0) - follow(gap, v - hv, v, 0.0)) / (2 * hv)
    F_u = (follow(gap, v, v + hv, 0.0) - follow(gap, v, v - hv, 0.0)) / (2 * hv)
    F_a = (follow(gap, v, v, ha) - follow(gap, v, v, -ha)) / (2 * ha)
    return np.array([F_s / dt, (F_v + F_u - 1.0) / dt, F_u / dt, F_a / dt])


def _differs(a: np.ndarray, b: np.ndarray, tol: float) -> bool:
    return bool(np.any(np.abs(a - b) > tol * np.maximum(np.abs(a), np.abs(b)) + 1e-9))


#: f_s at or below this [1/s^2] is no gap response (the law ignores the gap there)
NO_GAP_RESPONSE = 1e-9
FREE_REGIME = "no gap response (a speed or acceleration cap binds)"


def operating_point(follow: Follow, v: float, dt: float, geometry: tuple[float, float],
                    where: str, hint: str = "") -> tuple[OperatingPoint, float]:
    """The pattern's operating point at v from its law, and the FD step-check figure.

    A side of the equilibrium where the follow speed does not react to the gap (a law at its
    desired speed: Krauss's or ACC's speed cap binds beyond the smallest gap that keeps v) is
    recorded as a regime with f_s = 0 (lambda +inf: its gain is its response to the leader's
    speed alone, <= 1) and never chosen for G_h while the other side reacts; a law with no gap
    response on either side does not follow at v (refused, with ``hint``: the way out)."""
    length, min_gap = geometry
    g = equilibrium_gap(follow, v, where, hint)
    worst = 0.0

    def at(e: float) -> np.ndarray:
        nonlocal worst
        # a scan offset that lands on a kink of the law (a cap starting to bind, Krauss's
        # integer braking steps) is moved by 5-10 %: the regimes are read beside the kinks
        tries = (e,) if abs(e) <= SCAN_OFFSETS_M[0] else (e, 1.05 * e, 0.95 * e, 1.1 * e)
        for x in tries:
            c = coefficients(follow, g + x, v, dt)
            c_fine = coefficients(follow, g + x, v, dt, 0.1)
            rel = float(np.max(np.abs(c - c_fine) / np.maximum(np.abs(c), 1e-6)))
            if rel <= STEP_CHECK_TOL:
                break
        worst = max(worst, rel)
        return c

    neg, pos = at(-SCAN_OFFSETS_M[0]), at(SCAN_OFFSETS_M[0])
    regimes: list[Linearisation] = []

    def lin(name: str, c: np.ndarray, lo: float, hi: float) -> Linearisation:
        if c[0] <= NO_GAP_RESPONSE:
            if c[0] < -NO_GAP_RESPONSE:
                raise ScenarioError(f"{where}: cannot be linearised at v_e {v:g} m/s (its "
                                    f"follow speed falls as the gap grows: df/ds = {c[0]:.3g})"
                                    f"{hint}")
            c = np.array([0.0, *c[1:]])
            name = f"{name}: {FREE_REGIME}"
        return Linearisation(name, *map(float, c), error_range_m=(lo, hi), step_length_s=dt)

    if max(neg[0], pos[0]) <= NO_GAP_RESPONSE:
        raise ScenarioError(f"{where}: its law does not react to the gap at v_e {v:g} m/s on "
                            "either side of its equilibrium (df/ds = 0: it is not following "
                            f"there, e.g. it drives at its desired speed){hint}")

    def scan(sign: float, c_start: np.ndarray) -> tuple[float, list[tuple[float, np.ndarray]]]:
        """(reach of the starting regime [m], further (start offset, coefficients))."""
        prev, reach, more = c_start, SCAN_OFFSETS_M[0], []
        for e in SCAN_OFFSETS_M[1:]:
            c = at(sign * e)
            if _differs(c, prev, REGIME_TOL):
                more.append((e, c))
            elif not more:
                reach = e
            prev = c
        return reach, more

    if not _differs(neg, pos, SIDE_TOL):
        c0 = at(0.0)
        rn, more_n = scan(-1.0, c0)
        rp, more_p = scan(1.0, c0)
        regimes.append(lin("linear", c0, -rn, rp))
        gh = 0
    else:
        rn, more_n = scan(-1.0, neg)
        rp, more_p = scan(1.0, pos)
        regimes.append(lin("spacing error < 0", neg, -rn, 0.0))
        regimes.append(lin("spacing error >= 0", pos, 0.0, rp))
        gh = int(np.argmin([r.lam for r in regimes]))  # the less stable side
    offs = SCAN_OFFSETS_M
    for sign, more in ((-1.0, more_n), (1.0, more_p)):
        # a regime reaches to the offset before the next one starts (or the scan's end)
        ends = [offs[offs.index(e) - 1] for e, _ in more[1:]] + [offs[-1]] if more else []
        for (e, c), e_end in zip(more, ends, strict=True):
            lo, hi = sorted((sign * e, sign * e_end))
            regimes.append(lin(f"spacing error in [{lo:g}, {hi:g}] m", c, lo, hi))
    if worst > STEP_CHECK_TOL:
        raise ScenarioError(f"{where}: cannot be linearised at v_e {v:g} m/s: the finite "
                            f"differences change by {worst:.1%} with a 10x smaller step "
                            "(a law that is not smooth at this scale)")
    spacing = g + min_gap + length
    return OperatingPoint(tuple(regimes), gh, spacing, spacing), worst


def _mixed_point(ms: list[Member], i: int) -> OperatingPoint:
    """Pattern point of several vTypes at grid index i: each member's own point with its share
    of the pattern's vehicles (``OperatingPoint.mix``: lambda the weighted mean, gain the
    weighted geometric mean, spacing the weighted mean)."""
    if len(ms) == 1:
        return ms[0].points[i]
    pts = [m.points[i] for m in ms]
    if all(p.identity() == _renamed(pts[0]).identity() for p in map(_renamed, pts)):
        # one law (e.g. a CAV's derived A vType and an AV vType of the same parameters): one
        # point, as before mixes existed (the built-in 'sumo' profile keeps its hash)
        first = pts[0]
        g = replace(first.gh, regime=f"mean of {len(pts)} vTypes ({first.gh.regime})")
        others = tuple(r for k, r in enumerate(first.regimes) if k != first.gh_regime)
        return OperatingPoint((g, *others), 0, first.spacing_m, first.law_spacing_m)
    w = np.array([m.weight for m in ms], dtype=np.float64)
    w = w / w.sum()
    mix = tuple(MixMember(m.vtype, float(x), m.points[i]) for m, x in zip(ms, w, strict=True))
    regimes = tuple(replace(r, regime=f"{m.vtype}: {r.regime}") for m in ms
                    for r in m.points[i].regimes)
    return OperatingPoint(regimes, 0, float(w @ [m.points[i].spacing_m for m in ms]),
                          float(w @ [m.points[i].law_spacing_m for m in ms]), mix)


def _renamed(p: OperatingPoint) -> OperatingPoint:
    """The point with its regimes' names blanked (to compare the laws alone)."""
    return replace(p, regimes=tuple(replace(r, regime="") for r in p.regimes))


# ------------------------------------------------------------------------------ calibrate


@dataclass(frozen=True)
class Calibration:
    profile: ModelProfile
    seconds: float
    members: tuple[str, ...]


GH_RULE = ("G_h uses the least stable of the regimes on either side of the equilibrium (a "
           "small disturbance visits both); further regimes hold for larger spacing errors")
GH_RULE_MIX = ("; a side without gap response (a speed cap binds) is never it; a pattern of "
               "several vTypes uses their share-weighted mean lambda")
#: the default grid's step and its bottom as a fraction of its top
GRID_STEP = 0.25
GRID_LOW = 0.5


def default_grid(tops: dict[str, float]) -> tuple[tuple[float, ...], str]:
    """(grid, why) from each probed vType's highest speed with an equilibrium on the probe
    lane: up to the lowest of them (every vType holds every speed of the grid), down to
    ``GRID_LOW`` of it, every ``GRID_STEP`` m/s."""
    vt, top = min(tops.items(), key=lambda kv: kv[1])
    hi = np.floor(top / GRID_STEP + 1e-9) * GRID_STEP
    lo = np.floor(GRID_LOW * hi / GRID_STEP) * GRID_STEP
    grid = tuple(float(round(x, 6)) for x in np.arange(lo, hi + 1e-9, GRID_STEP))
    return grid, (f"v_e grid {lo:g}-{hi:g} m/s (default: up to {top:.4g} m/s, the highest speed "
                  f"{vt!r} keeps with an equilibrium on the probe lane; every vType holds every "
                  "speed of the grid)")


def calibrate(cfg: CalibrateConfig, adapter=None,
              progress: Callable[[str], None] | None = None) -> Calibration:
    """Derive a profile from the scenario's vTypes through libsumo (see the module doc)."""
    from platoonctl.sumo.adapter import SumoAdapter  # the one module that imports libsumo

    t0 = time.perf_counter()
    sc = read_scenario(cfg.scenario)
    exclude = cfg.exclude if cfg.exclude is not None else (
        (LEADER_VTYPE,) if sc.meta and LEADER_VTYPE in sc.vtypes else ())
    unknown = [vt for vt in exclude if vt not in sc.vtypes]
    if unknown:
        raise ScenarioError(f"--exclude: unknown vType {unknown[0]!r} (the scenario has "
                            f"{', '.join(sorted(sc.vtypes))})")
    members = members_of(sc, cfg.type_map, cfg.unmapped, exclude)
    if not members:
        raise ScenarioError(f"{cfg.scenario}: no vType of the scenario drives a pattern")
    dt = float(cfg.step_length_s or sc.step_length_s)
    edge = sc.road.edges[0]
    ad = adapter or SumoAdapter()
    notes: list[str] = []
    with tempfile.TemporaryDirectory(prefix="platoonctl-calibrate-") as tmp:
        add = Path(tmp) / "vtypes.add.xml"
        _vtypes_file(sc, cfg.type_map, cfg.unmapped, add)
        ad.start(["-n", str(sc.net), "-a", str(add), "--step-length", f"{dt:g}",
                  "--no-step-log", "true", "--begin", "0"], Path(tmp) / "sumo.log")
        try:
            lane_len = ad.lane_length(edge)
            lane_v = ad.lane_speed(edge)
            grid = cfg.v_grid
            if grid is None:
                tops = {}
                for k, m in enumerate(members):
                    p = _Probe(ad, m, k + len(members), dt, edge, lane_len, lane_v)
                    tops[m.vtype] = p.top_speed()
                    p.close()
                grid, why = default_grid(tops)
                notes.append(why)
            for k, m in enumerate(members):
                if progress:
                    progress(m.vtype)
                p = _Probe(ad, m, k, dt, edge, lane_len, lane_v)
                p.run(grid)
                p.close()
            version = ad.version()
        finally:
            ad.close()
    params = ModelParams()
    points = []
    for j in range(N_PATTERNS):
        ms = [m for m in members if m.pattern == j]
        if not ms:
            notes.append(f"{PATTERN_NAMES[j]}: no vType of the scenario drives it; the paper's "
                         "law stands in")
            points.append(tuple(paper_point(j, float(v), params) for v in grid))
            continue
        points.append(tuple(_mixed_point(ms, i) for i in range(len(grid))))
        free = [f"{m.vtype} at {grid[i]:g}" for m in ms for i in range(len(grid))
                if any(FREE_REGIME in r.regime for r in m.points[i].small_regimes())]
        if free:
            notes.append(f"{PATTERN_NAMES[j]}: no gap response on one side of the equilibrium "
                         f"(its desired speed binds; G_h uses the other side): "
                         f"{', '.join(free[:4])}{' ...' if len(free) > 4 else ''}")
    i20 = int(np.argmin(np.abs(np.asarray(grid) - 20.0)))
    source = {
        "calibrated_by": "platoonctl calibrate", "sumo": version,
        "scenario": str(cfg.scenario), "type_map": cfg.type_map, "unmapped": cfg.unmapped,
        "excluded": list(exclude), "probe_edge": edge,
        "lane_speed_mps": lane_v, "fd_steps": FD_STEPS, "scan_offsets_m": SCAN_OFFSETS_M,
        "step_check_tol": STEP_CHECK_TOL, "step_length_s": dt,
        "scenario_step_length_s": sc.step_length_s,
        "members": {m.vtype: {"pattern": PATTERN_NAMES[m.pattern], "base": m.base,
                              "vehicles": m.weight, "own_model": m.own_model,
                              "step_check": m.step_check,
                              f"lambda_at_{grid[i20]:g}": _num(m.points[i20].lam),
                              f"spacing_m_at_{grid[i20]:g}": m.points[i20].spacing_m}
                    for m in members},
        "notes": notes,
    }
    prof = ModelProfile(
        cfg.name, tuple(float(v) for v in grid), tuple(points), dt,
        description=f"SUMO {version} car-following laws of the vTypes of {cfg.scenario}, "
        f"linearised at a {dt:g} s step on lane {edge}_0 ({lane_v:g} m/s)",
        gh_rule=GH_RULE + (GH_RULE_MIX if any(p.mix for col in points for p in col) else ""),
        source=source)
    return Calibration(prof, time.perf_counter() - t0, tuple(m.vtype for m in members))


def _num(x: float) -> float | str:
    return x if np.isfinite(x) else str(x)


class _Probe:
    """One probe vehicle of a member, alone on the probe lane: its law through getFollowSpeed."""

    def __init__(self, ad, m: Member, k: int, dt: float, edge: str, lane_len: float,
                 lane_speed: float) -> None:
        self.ad, self.m, self.dt = ad, m, dt
        self.vid = vid = f"platoonctl.probe{k}"
        # inserted standing: its state is set per evaluation (setPreviousSpeed)
        ad.add_probe(vid, "platoonctl.probe", [edge], m.vtype, 0.0, min(50.0, lane_len / 2))
        ad.step()
        if vid not in ad.vehicle_ids():
            raise ScenarioError(f"vType {m.vtype!r}: a probe vehicle could not be inserted on "
                                f"edge {edge!r}")
        vals = ad.vtype_values(m.vtype)
        ad.set_speed_factor(vid, float(vals["speedFactor"]))
        # CACC: the law behind any leader, as the controller sets its CACC patterns (3); an
        # AV/HV vType on SUMO's CACC as written: its ACC fallback (2), the mode it takes
        # behind a leader that is not CACC (else the probe, alone, sits in speed control)
        ad.try_cacc_override(vid, 2 if m.own_model else 3)
        self.decel = float(vals["decel"])
        self.where = (f"vType {m.vtype!r} (pattern {PATTERN_NAMES[m.pattern]}, from "
                      f"{m.base!r})")
        self.geo = (float(vals["length"]), float(vals["minGap"]))
        self.v_max = min(float(vals["maxSpeed"]), lane_speed * float(vals["speedFactor"]))
        self.limit = ("maxSpeed" if float(vals["maxSpeed"]) <= self.v_max + 1e-9
                      else f"lane limit {lane_speed:g} x speedFactor {float(vals['speedFactor']):g}")

    def follow(self, gap: float, v: float, u: float, a_prev: float) -> float:
        self.ad.set_previous_speed(self.vid, v, a_prev)
        return self.ad.follow_speed(self.vid, v, gap, u, self.decel)

    def hint(self, v: float) -> str:
        return (f"; its desired speed is {self.v_max:g} m/s ({self.limit}): give --v-e up to "
                f"{self.top_speed():g}, or --exclude {self.m.base} (docs/model.md)")

    def top_speed(self) -> float:
        """The highest speed <= its desired speed at which its law has an equilibrium (Krauss
        and ACC at the desired speed itself; IDM's gap grows without bound there: below)."""
        cached = getattr(self, "_top", None)
        if cached is None:
            cached = 0.0
            for f in (1.0, 0.99, 0.98, 0.97, 0.96, 0.95, 0.9, 0.8):
                v = float(np.floor(self.v_max * f / GRID_STEP + 1e-9) * GRID_STEP)
                try:
                    equilibrium_gap(self.follow, v, self.where)
                except ScenarioError:
                    continue
                cached = v
                break
            self._top = cached
        return cached

    def run(self, grid: tuple[float, ...]) -> None:
        m = self.m
        for v in grid:
            if v > self.v_max + 1e-9:
                raise ScenarioError(f"{self.where}: no equilibrium at v_e {v:g} m/s"
                                    f"{self.hint(v)}")
            pt, worst = operating_point(self.follow, float(v), self.dt, self.geo, self.where,
                                        self.hint(v))
            m.points.append(pt)
            m.step_check = max(m.step_check, worst)

    def close(self) -> None:
        self.ad.remove_vehicle(self.vid)
        self.ad.step()
