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
from dataclasses import dataclass, field
from pathlib import Path
from xml.sax.saxutils import quoteattr

import numpy as np

from platoonctl.core.models import ModelParams
from platoonctl.core.profile import (
    DEFAULT_V_GRID,
    Linearisation,
    ModelProfile,
    OperatingPoint,
    paper_point,
)
from platoonctl.core.types import N_PATTERNS, PATTERN_MODEL, PATTERN_NAMES, Model, VehicleType
from platoonctl.errors import ScenarioError
from platoonctl.sumo.inputs import Scenario, read_scenario
from platoonctl.sumo.scenario import LEADER_VTYPE
from platoonctl.sumo.vtypes import TypeMap, derived_id, derived_vtypes_xml, resolve_types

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
    v_grid: tuple[float, ...] = DEFAULT_V_GRID
    step_length_s: float | None = None  # None: the scenario's
    name: str = "calibrated"
    #: user vTypes not probed; None: the disturbance leader's vType of platoonctl's own
    #: generated scenarios (it never follows), nothing in other scenarios
    exclude: tuple[str, ...] | None = None

    def __post_init__(self) -> None:
        v = np.asarray(self.v_grid, dtype=np.float64)
        if v.size < 1 or not np.all(np.isfinite(v)) or np.any(v <= 0):
            raise ValueError("v-e: need positive speeds [m/s]")
        if v.size > 1 and np.any(np.diff(v) <= 0):
            raise ValueError("v-e: speeds must be increasing")
        if self.step_length_s is not None and not (0 < self.step_length_s <= 1.0):
            raise ValueError(f"step-length: must be in (0, 1] s, got {self.step_length_s!r}")


@dataclass
class Member:
    """One vType probed for one pattern."""

    vtype: str  # the SUMO vType id probed (derived pattern vType or the user's AV/HV vType)
    base: str  # the user's vType it comes from
    pattern: int
    points: list[OperatingPoint] = field(default_factory=list)
    step_check: float = 0.0  # largest relative FD-step disagreement seen


def members_of(sc: Scenario, type_map: str | None, unmapped: str,
               exclude: tuple[str, ...] = ()) -> list[Member]:
    """The vTypes that drive each pattern in the scenario (``exclude``: user vTypes left out)."""
    res = resolve_types(sc, TypeMap.parse(type_map), unmapped)
    out = [Member(derived_id(b, p), b, p) for b, pats in res.bases if b not in exclude
           for p in pats]
    own: dict[str, VehicleType] = {}
    for d in sc.demand:
        for vt in sc.members(d.vtype):
            t = (VehicleType[d.ptype.strip().upper()] if d.ptype is not None
                 and d.ptype.strip().upper() in VehicleType.__members__
                 else res.vtype_class.get(vt))
            if t in (VehicleType.AV, VehicleType.HV):
                own[vt] = t
    for vt, t in sorted(own.items()):
        if vt in exclude:
            continue
        out.append(Member(vt, vt, 4 if t == VehicleType.AV else 5))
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


def equilibrium_gap(follow: Follow, v: float, where: str) -> float:
    """The gap (net of minGap) at which the law keeps speed v [m]."""
    lo, hi = 0.0, 10.0
    if follow(lo, v, v, 0.0) >= v:
        raise ScenarioError(f"{where}: no equilibrium at v_e {v:g} m/s (the law does not brake "
                            "even at zero gap)")
    while follow(hi, v, v, 0.0) < v:
        hi *= 2.0
        if hi > 5000.0:
            raise ScenarioError(f"{where}: no equilibrium at v_e {v:g} m/s (it never keeps "
                                "that speed, at any gap: its desired speed is lower?)")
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


def operating_point(follow: Follow, v: float, dt: float, geometry: tuple[float, float],
                    where: str) -> tuple[OperatingPoint, float]:
    """The pattern's operating point at v from its law, and the FD step-check figure."""
    length, min_gap = geometry
    g = equilibrium_gap(follow, v, where)
    worst = 0.0

    def at(e: float) -> np.ndarray:
        nonlocal worst
        c = coefficients(follow, g + e, v, dt)
        c_fine = coefficients(follow, g + e, v, dt, 0.1)
        rel = float(np.max(np.abs(c - c_fine) / np.maximum(np.abs(c), 1e-6)))
        worst = max(worst, rel)
        return c

    neg, pos = at(-SCAN_OFFSETS_M[0]), at(SCAN_OFFSETS_M[0])
    regimes: list[Linearisation] = []

    def lin(name: str, c: np.ndarray, lo: float, hi: float) -> Linearisation:
        if not c[0] > 0:
            raise ScenarioError(f"{where}: cannot be linearised at v_e {v:g} m/s (its follow "
                                f"speed does not react to the gap: df/ds = {c[0]:.3g})")
        return Linearisation(name, *map(float, c), error_range_m=(lo, hi), step_length_s=dt)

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


def _mean_point(pts: list[OperatingPoint], dt: float) -> OperatingPoint:
    """Equal-weight mean of several vTypes' points on one pattern (their G_h regimes)."""
    if len(pts) == 1:
        return pts[0]
    c = np.mean([[p.gh.f_s, p.gh.f_v, p.gh.f_dv, p.gh.f_a] for p in pts], axis=0)
    first = pts[0]
    g = Linearisation(f"mean of {len(pts)} vTypes ({first.gh.regime})", *map(float, c),
                      error_range_m=first.gh.error_range_m, step_length_s=dt)
    others = tuple(r for i, r in enumerate(first.regimes) if i != first.gh_regime)
    sp = float(np.mean([p.spacing_m for p in pts]))
    return OperatingPoint((g, *others), 0, sp, float(np.mean([p.law_spacing_m for p in pts])))


# ------------------------------------------------------------------------------ calibrate


@dataclass(frozen=True)
class Calibration:
    profile: ModelProfile
    seconds: float
    members: tuple[str, ...]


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
    with tempfile.TemporaryDirectory(prefix="platoonctl-calibrate-") as tmp:
        add = Path(tmp) / "vtypes.add.xml"
        _vtypes_file(sc, cfg.type_map, cfg.unmapped, add)
        ad.start(["-n", str(sc.net), "-a", str(add), "--step-length", f"{dt:g}",
                  "--no-step-log", "true", "--begin", "0"], Path(tmp) / "sumo.log")
        try:
            lane_len = ad.lane_length(edge)
            lane_v = ad.lane_speed(edge)
            for k, m in enumerate(members):
                if progress:
                    progress(m.vtype)
                _probe(ad, m, k, cfg, dt, edge, lane_len, lane_v)
            version = ad.version()
        finally:
            ad.close()
    params = ModelParams()
    points, notes = [], []
    for j in range(N_PATTERNS):
        ms = [m for m in members if m.pattern == j]
        if not ms:
            notes.append(f"{PATTERN_NAMES[j]}: no vType of the scenario drives it; the paper's "
                         "law stands in")
            points.append(tuple(paper_point(j, float(v), params) for v in cfg.v_grid))
            continue
        points.append(tuple(_mean_point([m.points[i] for m in ms], dt)
                            for i in range(len(cfg.v_grid))))
    i20 = int(np.argmin(np.abs(np.asarray(cfg.v_grid) - 20.0)))
    source = {
        "calibrated_by": "platoonctl calibrate", "sumo": version,
        "scenario": str(cfg.scenario), "type_map": cfg.type_map, "unmapped": cfg.unmapped,
        "excluded": list(exclude),
        "lane_speed_mps": lane_v, "fd_steps": FD_STEPS, "scan_offsets_m": SCAN_OFFSETS_M,
        "step_check_tol": STEP_CHECK_TOL,
        "members": {m.vtype: {"pattern": PATTERN_NAMES[m.pattern], "base": m.base,
                              "step_check": m.step_check,
                              f"lambda_at_{cfg.v_grid[i20]:g}": m.points[i20].gh.lam,
                              f"spacing_m_at_{cfg.v_grid[i20]:g}": m.points[i20].spacing_m}
                    for m in members},
        "notes": notes,
    }
    prof = ModelProfile(
        cfg.name, tuple(float(v) for v in cfg.v_grid), tuple(points), dt,
        description=f"SUMO {version} car-following laws of the vTypes of {cfg.scenario}, "
        f"linearised at a {dt:g} s step",
        gh_rule="G_h uses the least stable of the regimes on either side of the equilibrium "
        "(a small disturbance visits both); further regimes hold for larger spacing errors",
        source=source)
    return Calibration(prof, time.perf_counter() - t0, tuple(m.vtype for m in members))


def _probe(ad, m: Member, k: int, cfg: CalibrateConfig, dt: float, edge: str,
           lane_len: float, lane_speed: float) -> None:
    vid = f"platoonctl.probe{k}"
    # inserted standing: its state is set per evaluation (setPreviousSpeed)
    ad.add_probe(vid, "platoonctl.probe", [edge], m.vtype, 0.0, min(50.0, lane_len / 2))
    ad.step()
    if vid not in ad.vehicle_ids():
        raise ScenarioError(f"vType {m.vtype!r}: a probe vehicle could not be inserted on edge "
                            f"{edge!r}")
    vals = ad.vtype_values(m.vtype)
    ad.set_speed_factor(vid, float(vals["speedFactor"]))
    if PATTERN_MODEL[m.pattern] == Model.CACC:
        ad.try_cacc_override(vid, 3)  # as the controller does: the CACC law behind any leader
    decel = float(vals["decel"])
    where = f"vType {m.vtype!r} (pattern {PATTERN_NAMES[m.pattern]}, from {m.base!r})"

    def follow(gap: float, v: float, u: float, a_prev: float) -> float:
        ad.set_previous_speed(vid, v, a_prev)
        return ad.follow_speed(vid, v, gap, u, decel)

    geo = (float(vals["length"]), float(vals["minGap"]))
    v_max = min(float(vals["maxSpeed"]), lane_speed * float(vals["speedFactor"]))
    for v in cfg.v_grid:
        if v >= v_max:
            raise ScenarioError(f"{where}: no equilibrium at v_e {v:g} m/s: its desired speed "
                                f"is {v_max:g} m/s (maxSpeed, lane limit x speedFactor); "
                                "give --v-e below it")
        pt, worst = operating_point(follow, float(v), dt, geo, where)
        m.points.append(pt)
        m.step_check = max(m.step_check, worst)
    ad.remove_vehicle(vid)
    ad.step()
