"""``platoonctl experiment validate``: where the analytic model predicts the simulator.

For each dynamics (``paper`` = the Appendix-B laws applied in SUMO, ``sumo`` = SUMO's own laws)
and each of the six patterns, with the profile that describes that dynamics (``paper`` profile
<-> paper dynamics, ``sumo`` / ``--model`` profile <-> sumo dynamics):

(a) gains: a homogeneous string of n followers of the pattern's vType behind a front vehicle
    driven by a multisine (tones at integer multiples of 0.025 rad/s, 0.025-0.8 rad/s, small
    amplitude so the small-disturbance regime holds); per tone the per-vehicle gain is the
    geometric mean of the follower-to-leader amplitude ratios (least-squares sine fit over the
    last base period), beside the profile's |H(iw)|; the measured verdict (unstable where some
    tone's gain > 1 + ``VERDICT_TOL``) beside the sign of lambda.  A 0.5 m/s dip gives the
    peak-based per-vehicle amplification (information: a dip's energy lies where |H| < 1).
(b) spacing: one follower started 3 m off the profile's spacing settles behind a front vehicle
    at v_e for 400 s: measured equilibrium spacing beside the profile's.

(c) throughput and (d) strategy order (``experiments/orders.py``): the replicated disturbance
    grid per dynamics x penetration x drivers; the settled string's flow beside the profile's
    capacity of the topology the strategy forms (flagged beyond ``orders.CAPACITY_TOL``, 1 %),
    and Kendall tau between the profile's G_h and the measured speed SD.
(e) the reward measured in SUMO on the same grid (``experiments/dist_reward.py``): settled
    flow and speed SD vs PS2 combined with the reward's weights, paired by replication, beside
    the profile's ``reward_terms`` on the same type orders.

Tables (gains.csv, spacing.csv, summary.csv, orders_runs.csv, orders.csv, reward.csv), (c)'s
cells and flags (throughput.json), a figure per dynamics (gains_<dyn>.png), a report
(validate.md) and the resolved config (config.json) go to --out.
"""

from __future__ import annotations

import tempfile
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from platoonctl import atomic
from platoonctl.core.profile import ModelProfile, resolve_profile
from platoonctl.core.speeds import V_E_DEFAULT_MS
from platoonctl.core.types import N_PATTERNS, PATTERN_NAMES
from platoonctl.experiments.common import pyplot, save_fig, write_csv, write_json
from platoonctl.experiments.orders import OrdersConfig

#: base frequency of the multisine [rad/s]; tones are integer multiples of it
BASE_W = 0.025
#: tones (multiples of BASE_W): 0.025, 0.05, 0.1, 0.2, 0.3, 0.5, 0.8 rad/s
TONES = (1, 2, 4, 8, 12, 20, 32)
#: a measured per-vehicle gain above 1 + this is "unstable"
VERDICT_TOL = 2e-4
#: the gain target of the issue: |measured - predicted| per pattern
GAIN_TOL = 0.005
#: spacing target (relative)
SPACING_TOL = 0.01


@dataclass(frozen=True)
class ValidateConfig:
    out: Path
    dynamics: tuple[str, ...] = ("paper", "sumo")
    model: str = "sumo"  # the profile for the sumo dynamics (paper dynamics: always "paper")
    scenario: Path | None = None  # vTypes to validate (default: the bundled default scenario)
    type_map: str | None = None
    unmapped: str = "error"
    patterns: tuple[int, ...] = tuple(range(N_PATTERNS))
    n_followers: int = 30
    v_e: float = V_E_DEFAULT_MS
    step_length_s: float = 0.1
    amplitude_mps: float = 0.02  # per tone
    dip_mps: float = 0.5
    periods: int = 2  # base periods simulated (the last is analysed)
    seed: int = 0  # tone phases
    orders: OrdersConfig | None = None  # (c) + (d); None = not run
    keep_runs: bool = False  # keep the grid's SUMO run directories (large)
    extra: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        for d in self.dynamics:
            if d not in ("paper", "sumo"):
                raise ValueError(f"dynamics: {d!r} is not paper or sumo")
        if self.n_followers < 2:
            raise ValueError(f"n_followers: need at least 2, got {self.n_followers}")
        if not (0 < self.step_length_s <= 0.5):
            raise ValueError(f"step_length: must be in (0, 0.5] s, got {self.step_length_s}")
        if not (0 < self.amplitude_mps <= 1.0 and 0 < self.dip_mps <= 5.0):
            raise ValueError("amplitude / dip: must be small positive speeds [m/s]")
        if self.periods < 2:
            raise ValueError(f"periods: need at least 2, got {self.periods}")
        for p in self.patterns:
            if not 0 <= p < N_PATTERNS:
                raise ValueError(f"patterns: unknown pattern code {p}")


def tone_freqs() -> NDArray[np.float64]:
    return BASE_W * np.asarray(TONES, dtype=np.float64)


def multisine(t: NDArray[np.float64], amp: float, seed: int) -> NDArray[np.float64]:
    """Sum of the tones with Schroeder-like fixed random phases (low crest factor)."""
    ph = np.random.default_rng(seed).uniform(0, 2 * np.pi, len(TONES))
    w = tone_freqs()
    # ramped in over the first 20 s so the start is smooth
    ramp = np.clip(t / 20.0, 0.0, 1.0)
    return ramp * amp * np.sin(np.outer(t, w) + ph).sum(axis=1)


def tone_amplitudes(x: NDArray[np.float64], t: NDArray[np.float64]) -> NDArray[np.float64]:
    """Least-squares amplitude of each tone in each column of x (steps x vehicles)."""
    w = tone_freqs()
    basis = np.concatenate([np.sin(np.outer(t, w)), np.cos(np.outer(t, w)),
                            np.ones((len(t), 1))], axis=1)
    coef, *_ = np.linalg.lstsq(basis, x, rcond=None)
    k = len(w)
    return np.hypot(coef[:k], coef[k:2 * k])  # (tones, vehicles)


def string_gain(amp: NDArray[np.float64], valid: int) -> NDArray[np.float64]:
    """Per-vehicle gain per tone: (a_valid / a_0)^(1/valid), a geometric mean of the ratios."""
    if valid < 1:  # the first follower already left the small-disturbance range
        return np.full(amp.shape[0], np.nan)
    return (amp[:, valid] / amp[:, 0]) ** (1.0 / valid)


def _valid_followers(speeds: NDArray[np.float64], v_e: float, limit: float = 0.5) -> int:
    """How many followers stay within ``limit`` m/s of v_e (a growing unstable string leaves
    the small-disturbance regime; the gain is measured before that)."""
    dev = np.abs(speeds - v_e).max(axis=0)
    bad = np.flatnonzero(dev[1:] > limit)
    return int(bad[0]) if bad.size else speeds.shape[1] - 1


def _members(cfg: ValidateConfig):
    """(scenario, {pattern: its members (vType, share, own model)}, the vType file writer)."""
    from platoonctl.sumo.calibrate import _vtypes_file, members_of
    from platoonctl.sumo.inputs import read_scenario
    from platoonctl.sumo.run_types import DEFAULT_SCENARIO
    from platoonctl.sumo.scenario import LEADER_VTYPE

    sc = read_scenario(cfg.scenario or DEFAULT_SCENARIO)
    excl = (LEADER_VTYPE,) if sc.meta and LEADER_VTYPE in sc.vtypes else ()
    by: dict[int, list] = {}
    for m in members_of(sc, cfg.type_map, cfg.unmapped, excl):
        by.setdefault(m.pattern, []).append(m)
    return sc, by, _vtypes_file


def interleave(weights: list[float], n: int) -> list[int]:
    """n picks of the members in their shares, spread along the string (largest deficit
    first: every prefix is as close to the shares as whole vehicles allow)."""
    w = np.asarray(weights, dtype=np.float64) / np.sum(weights)
    cnt = np.zeros(len(w))
    out = []
    for k in range(n):
        i = int(np.argmax(w * (k + 1) - cnt))
        cnt[i] += 1
        out.append(i)
    return out


def _member_point(prof: ModelProfile, j: int, v_e: float, vtype: str | None):
    """The profile's point of one member vType of pattern j (the pattern's own point when the
    profile holds no mix for it, e.g. one vType, or another scenario's profile)."""
    pt = prof.point(j, v_e)
    if vtype is None:
        return pt
    return next((m.point for m in pt.mix if m.vtype == vtype), pt)


def validate(cfg: ValidateConfig, progress=None, opts=None) -> dict:
    """Run (a) and (b); write the tables, figures, report; return the summary."""
    from platoonctl.sumo.strings import StringSetup, run_string, settle_spacing

    sc, members, vtypes_file = _members(cfg)
    profiles = {"paper": resolve_profile("paper"), "sumo": resolve_profile(cfg.model)}
    w = tone_freqs()
    dt = cfg.step_length_s
    n_steps = int(round(cfg.periods * 2 * np.pi / BASE_W / dt))
    t = np.arange(1, n_steps + 1) * dt
    lead_ms = cfg.v_e + multisine(t, cfg.amplitude_mps, cfg.seed)
    win = t >= t[-1] - 2 * np.pi / BASE_W  # the last base period
    dip_t = np.arange(1, int(round(200.0 / dt)) + 1) * dt
    dip = cfg.v_e - cfg.dip_mps * np.where((dip_t > 10) & (dip_t < 20),
                                           0.5 * (1 - np.cos(2 * np.pi * (dip_t - 10) / 10)), 0)
    gains, spacing, summary = [], [], []

    def measure(dyn: str, j: int, label: str, setup, sp_meas: float, pt, lam: float,
                sp_rel: float, n_members: int) -> None:
        speeds, hit = run_string(setup, sp_meas, cfg.n_followers, cfg.v_e, lead_ms)
        nv = _valid_followers(speeds, cfg.v_e)
        amp = tone_amplitudes(speeds[win] - cfg.v_e, t[win])
        g = string_gain(amp, nv)
        h = pt.gain(w)
        for k in range(len(w)):
            gains.append({"dynamics": dyn, "pattern": PATTERN_NAMES[j], "vtype": label,
                          "omega": w[k], "gain_measured": g[k], "gain_profile": h[k],
                          "diff": g[k] - h[k], "followers_used": nv})
        dspeeds, dhit = run_string(setup, sp_meas, cfg.n_followers, cfg.v_e, dip)
        dv = np.abs(dspeeds - cfg.v_e).max(axis=0)
        nd = _valid_followers(dspeeds, cfg.v_e)
        unstable = bool(np.max(g) > 1.0 + VERDICT_TOL)
        summary.append({
            "dynamics": dyn, "pattern": PATTERN_NAMES[j], "vtype": label,
            # the pattern's own verdict: its mix (several vTypes) or its one vType
            "pattern_row": n_members == 1 and not any(
                r["dynamics"] == dyn and r["pattern"] == PATTERN_NAMES[j] for r in summary)
            or label.startswith("mix"),
            "profile": profiles[dyn].name, "lambda": lam,
            "max_gain_profile": pt.max_gain, "omega_peak_profile": pt.omega_peak,
            "max_gain_profile_tones": float(h.max()),
            "max_gain_measured_tones": float(g.max()),
            "omega_max_measured": float(w[int(np.argmax(g))]),
            "gain_diff": float(g.max() - h.max()),
            "gain_within_tol": bool(abs(g.max() - h.max()) <= GAIN_TOL),
            "verdict_profile": "unstable" if lam < 0 else "stable",
            "verdict_measured": "unstable" if unstable else "stable",
            "verdict_agrees": (lam < 0) == unstable,
            "dip_peak_gain": float((dv[nd] / dv[0]) ** (1.0 / nd)) if nd else np.nan,
            "followers_used": nv, "collision": bool(hit or dhit),
            "spacing_rel_error": sp_rel,
        })

    road = float(profiles["sumo"].source.get("lane_speed_mps", 40.0) or 40.0)
    with tempfile.TemporaryDirectory(prefix="platoonctl-validate-") as tmp:
        add = Path(tmp) / "vtypes.add.xml"
        vtypes_file(sc, cfg.type_map, cfg.unmapped, add)
        for dyn in cfg.dynamics:
            prof = profiles[dyn]
            for j in cfg.patterns:
                ms = members.get(j, [])
                if not ms:
                    continue
                # sumo dynamics: every member vType against its own point, then the mix;
                # paper dynamics: the pattern's first vType against the paper's law
                ms = ms if dyn == "sumo" else ms[:1]
                # the profile holds a mix (else its members share one law: the first member's
                # row is the pattern's)
                mixed = bool(prof.point(j, cfg.v_e).mix)
                own_sp: dict[str, float] = {}
                for m in ms:
                    if progress:
                        progress(f"{dyn} {PATTERN_NAMES[j]} {m.vtype}")
                    setup = StringSetup(add, m.vtype, j, dyn, dt,
                                        road_speed=road if dyn == "sumo" else 40.0,
                                        cacc_mode=2 if m.own_model else None)
                    pt = _member_point(prof, j, cfg.v_e, m.vtype if dyn == "sumo" else None)
                    # (b) equilibrium spacing, from 3 m off the profile's
                    several = dyn == "sumo" and len(ms) > 1
                    sp_prof = float(pt.spacing_m if several else prof.spacings(cfg.v_e)[j])
                    sp_meas, drift = settle_spacing(setup, cfg.v_e, sp_prof + 3.0)
                    own_sp[m.vtype] = sp_meas
                    spacing.append({"dynamics": dyn, "pattern": PATTERN_NAMES[j],
                                    "vtype": m.vtype, "profile": prof.name,
                                    "spacing_profile_m": sp_prof,
                                    "law_spacing_profile_m": pt.law_spacing_m,
                                    "spacing_measured_m": sp_meas, "drift_last10pct_m": drift,
                                    "rel_error": sp_meas / sp_prof - 1.0})
                    lam = float(pt.lam if several else prof.terms(cfg.v_e)[j])
                    measure(dyn, j, m.vtype, setup, sp_meas, pt, lam,
                            spacing[-1]["rel_error"], len(ms) if mixed else 1)
                if len(ms) > 1 and mixed:  # the pattern as the profile's mix, in its shares
                    if progress:
                        progress(f"{dyn} {PATTERN_NAMES[j]} mix of {len(ms)} vTypes")
                    pick = interleave([m.weight for m in ms], cfg.n_followers + 1)
                    kinds = [ms[i] for i in pick]
                    setup = StringSetup(add, kinds[0].vtype, j, dyn, dt, road_speed=road,
                                        followers=tuple(m.vtype for m in kinds[1:]),
                                        own_spacing=tuple(own_sp[m.vtype] for m in kinds[1:]),
                                        cacc_mode=None)
                    pt = prof.point(j, cfg.v_e)
                    shares = ", ".join(f"{m.vtype} {sum(k is m for k in kinds[1:])}"
                                       for m in ms)
                    measure(dyn, j, f"mix ({shares})", _mixed_modes(setup, kinds), 0.0, pt,
                            float(prof.terms(cfg.v_e)[j]), float("nan"), len(ms))
    out = cfg.out
    out.mkdir(parents=True, exist_ok=True)
    runs: list[dict] = []
    orders: list[dict] = []
    rewards: list[dict] = []
    if cfg.orders is not None:
        import shutil

        from platoonctl.experiments.orders import reward_rows, run_orders

        if progress:
            progress("strategy grid (c, d)")
        runs, orders = run_orders(cfg.orders, out / "orders", profiles, opts)
        if not cfg.keep_runs:
            for d in (out / "orders").glob("drivers_*/disturbance/runs"):
                shutil.rmtree(d, ignore_errors=True)
        _write_csv(out / "orders_runs.csv", runs)
        _write_csv(out / "orders.csv", orders)
        rewards = reward_rows(runs, cfg.orders.strategies)
        if rewards:
            _write_csv(out / "reward.csv", rewards)
    _write_csv(out / "gains.csv", gains)
    _write_csv(out / "spacing.csv", spacing)
    _write_csv(out / "summary.csv", summary)
    conf = {k: (str(v) if isinstance(v, Path) else v) for k, v in asdict(cfg).items()}
    if conf.get("orders") and conf["orders"].get("policy_file"):
        conf["orders"]["policy_file"] = Path(conf["orders"]["policy_file"]).name
    conf["out"] = "."
    conf["profiles"] = {d: profiles[d].record(cfg.model if d == "sumo" else "paper")
                        for d in cfg.dynamics}
    conf["tones_rad_s"] = w.tolist()
    write_json(out / "config.json", conf)
    for dyn in cfg.dynamics:
        _plot(out / f"gains_{dyn}.png", [g for g in gains if g["dynamics"] == dyn], dyn,
              profiles[dyn])
    text = report(summary, spacing, cfg, profiles)
    if orders:
        from platoonctl.experiments.orders import (
            orders_markdown,
            reward_markdown,
            throughput_json,
            throughput_markdown,
        )

        write_json(out / "throughput.json", throughput_json(orders, cfg.orders.strategies))
        text += "\n" + throughput_markdown(orders, cfg.orders.strategies)
        text += "\n" + orders_markdown(orders, cfg.orders.strategies)
        text += reward_markdown(rewards, cfg.orders.strategies,
                                {d: profiles[d] for d in cfg.dynamics}, cfg.orders.v_e)
    atomic.write_text(out / "validate.md", text)
    return {"summary": summary, "spacing": spacing, "gains": gains, "orders": orders,
            "runs": runs, "reward": rewards}


def _mixed_modes(setup, kinds: list) -> object:
    """A mixed string's CACC mode: the CACC patterns' 3 (derived vTypes), the ACC fallback's
    2 when its members are AV/HV vTypes as written (a string mixes one or the other: a pattern's
    members are all derived, or all own, except A and H, whose CACC members are own ones)."""
    from dataclasses import replace

    own = any(m.own_model for m in kinds)
    return replace(setup, cacc_mode=2 if own else None)


def _write_csv(path: Path, rows: list[dict]) -> None:
    import pandas as pd

    write_csv(pd.DataFrame(rows), path)


def _plot(path: Path, rows: list[dict], dyn: str, prof: ModelProfile) -> None:
    plt = pyplot()
    pats = list(dict.fromkeys(r["pattern"] for r in rows))
    ncol = min(max(len(pats), 1), 3)
    nrow = -(-max(len(pats), 1) // ncol)
    fig, axes = plt.subplots(nrow, ncol, figsize=(3.6 * ncol, 3.0 * nrow), squeeze=False)
    for ax in axes.flat[len(pats):]:
        ax.set_visible(False)
    wf = np.geomspace(0.01, 1.0, 300)
    for ax, p in zip(axes.flat, pats, strict=False):
        rs = [r for r in rows if r["pattern"] == p]
        j = PATTERN_NAMES.index(p)
        pt = prof.point(j, 20.0)
        for r in pt.small_regimes():
            ax.semilogx(wf, r.gain(wf), "-", lw=1, label=f"profile: {r.regime}"[:40])
        ax.semilogx([r["omega"] for r in rs], [r["gain_measured"] for r in rs], "o", ms=4,
                    label="SUMO, measured")
        ax.axhline(1.0, color="grey", lw=0.5)
        ax.set_title(f"{p} ({dyn} dynamics)", fontsize=9)
        ax.set_xlabel("omega [rad/s]", fontsize=8)
        ax.set_ylabel("per-vehicle gain |H|", fontsize=8)
        ax.tick_params(labelsize=7)
        ax.legend(fontsize=6)
    fig.tight_layout()
    save_fig(fig, path)


def report(summary: list[dict], spacing: list[dict], cfg: ValidateConfig,
           profiles: dict[str, ModelProfile]) -> str:
    lines = ["# Model validation: the profile's predictions beside SUMO", "",
             f"Strings of {cfg.n_followers} followers per pattern at v_e = {cfg.v_e:g} m/s, "
             f"step {cfg.step_length_s:g} s; multisine {len(TONES)} tones "
             f"{tone_freqs()[0]:g}-{tone_freqs()[-1]:g} rad/s at {cfg.amplitude_mps:g} m/s "
             f"each; profile per dynamics: "
             + ", ".join(f"{d} <- {profiles[d].name} ({profiles[d].hash[:12]})"
                         for d in cfg.dynamics) + ".", "",
             "## (a) per-vehicle gain and stability verdict", "",
             "| dynamics | pattern | lambda | max\\|H\\| profile (tones) | measured (tones) | "
             "diff | verdict profile / measured | dip peak gain | followers used |",
             "|---|---|---|---|---|---|---|---|---|"]
    for r in summary:
        ok = "" if r["gain_within_tol"] else " (miss)"
        lines.append(
            f"| {r['dynamics']} | {r['pattern']} | {r['lambda']:+.3f} | "
            f"{r['max_gain_profile_tones']:.4f} | {r['max_gain_measured_tones']:.4f} | "
            f"{r['gain_diff']:+.4f}{ok} | {r['verdict_profile']} / {r['verdict_measured']}"
            f"{'' if r['verdict_agrees'] else ' (disagree)'} | {r['dip_peak_gain']:.4f} | "
            f"{r['followers_used']} |")
    n = len(summary)
    lines += ["", f"Gains within ±{GAIN_TOL} of the profile: "
              f"{sum(r['gain_within_tol'] for r in summary)}/{n}; verdicts right: "
              f"{sum(r['verdict_agrees'] for r in summary)}/{n}.", "",
              "## (b) equilibrium spacing", "",
              "| dynamics | pattern | profile [m] | law's own [m] | measured [m] | error |",
              "|---|---|---|---|---|---|"]
    for r in spacing:
        lines.append(f"| {r['dynamics']} | {r['pattern']} | {r['spacing_profile_m']:.3f} | "
                     f"{r['law_spacing_profile_m']:.3f} | {r['spacing_measured_m']:.3f} | "
                     f"{100 * r['rel_error']:+.2f} % |")
    within = sum(abs(r["rel_error"]) <= SPACING_TOL for r in spacing)
    lines += ["", f"Spacing within {100 * SPACING_TOL:g} %: {within}/{len(spacing)}. The paper "
              "profile's capacity spacing is the paper's v T + s0 + L, which IDM's own "
              "equilibrium exceeds by 1/sqrt(1 - (v/v0)^delta) (the 'law's own' column).", ""]
    return "\n".join(lines) + "\n"
