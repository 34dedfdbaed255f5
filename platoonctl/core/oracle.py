"""The oracle: the exact centralized optimum of the episode reward over all join decisions.

Problem (SPEC §3, §6, §7).  For a sequence of vehicle types, choose the actions of the C
vehicles so that the topology ``build_topology`` gives for them maximises
r = w1 r_cap + w2 r_stab + w3 r_pen, baseline PS2 (all ones) on the same sequence.

Why it is tractable.  Only C followers have decision-dependent patterns, and a C vehicle's
pattern depends only on whether *it* joined (PA/PH) or not (CA/CH behind a C, A/H behind an H).
Whether a C vehicle *can* join (CTV exists, Table 2 structure, communication range) does not
depend on anybody's decisions; only the size limit l_max couples them.  So with
``D = sum_j n_j (v T_j + s0 + L)`` and ``S = sum_j n_j term_j`` the reward is a function of
(D, S) alone, and each eligible C vehicle that stays out adds a fixed ``u_i`` to D (an integer
number of grid steps ``v q``; q = 0.2 s with the default headways) and a fixed ``gain_i`` to S.

Method (exact).  A dynamic program along the sequence keeps, for every reachable
``b = (D - D_all_joined) / (v q)`` (and, with l_max, every current group size), the largest
achievable S.  The reward is increasing in S for fixed D, so evaluating the true reward at every
(b, max S) and taking the best is the exact optimum.  b only needs to run up to the 5 %
capacity-loss threshold (beyond it the penalty applies): the reward there is at most
``max g - w3`` where g (the reward without penalty) is convex in (D, S), so its maximum over
the box of all join/no-join counts is attained at one of the 16 vertices of that box; rows whose
bound could beat the best found are re-solved with the full range of b.  Actions are recovered
by back-tracking the DP, and the returned reward is recomputed from those actions with
``build_topology`` + ``sequence_metrics`` + ``reward_terms`` (the same code as the training
environment), so it is reproducible by construction.

The only restriction: the four headway differences ``T_CA - T_PA, T_A - T_PA, T_CH - T_PH,
T_H - T_PH`` must be >= 0 and lie on a common grid q (any headways given to 4 decimals do);
otherwise ``solve_oracle`` raises ValueError.

(A Lagrangian sweep max S - mu D over mu reaches only the convex-hull vertices of the
achievable (D, S) set.  Because g is convex that is in fact exact *without* the penalty, but the
5 % capacity threshold cuts the set and the best point below it is often not a hull vertex, so the
budgeted DP is used instead; it is both exact and fast.)
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from fractions import Fraction
from math import gcd

import numpy as np
from numpy.typing import ArrayLike, NDArray

from platoonctl.core.analytic_metrics import (
    MetricConfig,
    RewardConfig,
    reward_terms,
    sequence_metrics,
)
from platoonctl.core.topology import Scheme, TopologyConfig, build_topology
from platoonctl.core.types import (
    IS_CONNECTED,
    NO_PATTERN,
    PATTERN_TABLE,
    Pattern,
    VehicleType,
    check_types,
)

#: the four decision classes of an eligible C follower: (pattern if it stays out, if it joins)
_CLASSES: tuple[tuple[int, int], ...] = (
    (Pattern.CA, Pattern.PA),  # CAV behind a C vehicle
    (Pattern.A, Pattern.PA),  # CAV behind an H vehicle (bridged)
    (Pattern.CH, Pattern.PH),  # CHV behind a C vehicle
    (Pattern.H, Pattern.PH),  # CHV behind an H vehicle (bridged)
)
_MAX_UNITS = 1000  # largest grid steps one decision may move D by (memory guard)
_CHUNK_BYTES = 64_000_000  # DP memory per chunk of rows (back-tracking tables and values)


@dataclass(frozen=True)
class OracleResult:
    """Per-sequence optimum.  Terms as in ``reward_terms`` (baseline PS2 on the same sequence)."""

    actions: NDArray[np.int8]  # (E, N) 1 = join; 0 for H vehicles and C vehicles that stay out
    reward: NDArray[np.float64]
    r_capacity: NDArray[np.float64]  # [% of PS2 capacity]
    r_stability: NDArray[np.float64]  # [% of the stability scale]
    r_penalty: NDArray[np.float64]  # 0 or -1
    capacity: NDArray[np.float64]  # [veh/h]
    gh: NDArray[np.float64]


#: largest relative error of a spacing change on the common grid of a calibrated profile
SPACING_GRID_TOL = 1e-3


def _spacing_grid(dD: NDArray[np.float64]) -> tuple[float, NDArray[np.int64]]:
    """A common step [m] for a profile's spacing changes dD (4 classes) and each change in
    steps: the coarsest step d_min / k (k = 1 .. _MAX_UNITS) that puts every change within
    SPACING_GRID_TOL of a whole number of steps.  A profile's spacings are not multiples of one
    headway step, so the oracle is exact for the changes rounded to that grid (at most 0.1 % of
    one decision's spacing change); the reward it reports is recomputed exactly."""
    if (dD < -1e-9).any():
        raise ValueError("profile: the oracle needs joined spacings no larger than the "
                         f"non-joined ones (changes {np.round(dD, 4).tolist()} m)")
    pos = dD[dD > 1e-9]
    if pos.size == 0:
        return 1.0, np.zeros(len(dD), dtype=np.int64)
    d_min = float(pos.min())
    best: tuple[float, float, NDArray[np.int64]] | None = None
    for k in range(1, _MAX_UNITS + 1):
        step = d_min / k
        units = np.rint(dD / step).astype(np.int64)
        if units.max() > _MAX_UNITS:
            break
        err = float(np.max(np.abs(units * step - dD) / np.maximum(dD, 1e-9)))
        if best is None or err < best[0]:
            best = (err, step, units)
        if err <= SPACING_GRID_TOL:
            return step, units
    assert best is not None
    return best[1], best[2]


def _grid(dT: NDArray[np.float64]) -> tuple[float, NDArray[np.int64]]:
    """Common step q [s] of the headway differences and each difference in steps."""
    if (dT < -1e-12).any():
        raise ValueError(
            "headways_s: the oracle needs joined headways no larger than the non-joined ones "
            f"(T_CA-T_PA, T_A-T_PA, T_CH-T_PH, T_H-T_PH = {np.round(dT, 6).tolist()})"
        )
    fr = [Fraction(float(x)).limit_denominator(10_000) for x in dT]
    if any(abs(float(f) - x) > 1e-9 * max(1.0, x) for f, x in zip(fr, dT, strict=True)):
        raise ValueError("headways_s: headway differences must lie on a common grid (4 decimals)")
    den = 1
    for f in fr:
        den = den * f.denominator // gcd(den, f.denominator)
    nums = [f.numerator * (den // f.denominator) for f in fr]
    g = 0
    for n in nums:
        g = gcd(g, n)
    if g == 0:  # all differences zero: D never changes
        return 1.0, np.zeros(len(dT), dtype=np.int64)
    units = np.array([n // g for n in nums], dtype=np.int64)
    if units.max() > _MAX_UNITS:
        raise ValueError("headways_s: headway differences too fine for the exact oracle grid")
    return g / den, units


@dataclass(frozen=True)
class _Problem:
    """Everything the DP needs, per row, derived once from the sequence and the configs."""

    types: NDArray[np.int8]
    is_c: NDArray[np.bool_]
    eligible: NDArray[np.bool_]  # can join if the size limit allows (CTV, structure, range)
    k: NDArray[np.int64]  # H vehicles between a C vehicle and its CTV
    units: NDArray[np.int64]  # (E, N) grid steps D grows by if an eligible vehicle stays out
    gain: NDArray[np.float64]  # (E, N) S change if it stays out
    cls: NDArray[np.int64]  # (E, N) decision class 0..3 (valid where eligible)
    D0: NDArray[np.float64]  # (E,) D with every eligible vehicle joined
    S0: NDArray[np.float64]
    step: float  # v q [m]: D per grid step
    pairs: int
    cap_base: NDArray[np.float64]
    gh_base: NDArray[np.float64]
    gh_scale: NDArray[np.float64]  # (E,) the reward's stability scale of each row
    class_units: NDArray[np.int64]  # (4,)
    class_gain: NDArray[np.float64]  # (4,)
    class_count: NDArray[np.int64]  # (E, 4) eligible vehicles per class
    v: float
    reward_cfg: RewardConfig = field(repr=False)
    #: largest relative error of a decision's spacing change on the grid (0: exact, the paper)
    grid_err: float = 0.0

    def rewards(self, b: NDArray, S: NDArray, rows: NDArray | slice = slice(None)) -> NDArray:
        """True reward (penalty included) at D = D0 + b step and the given S, broadcast (E, B).

        On an inexact grid (a calibrated profile) the true D of a cell lies within grid_err of
        its b steps: the capacity-loss penalty is judged at the cell's largest possible D, so
        a point the DP takes as unpenalised is unpenalised (exact up to that margin)."""
        D = self.D0[rows, None] + b * self.step
        with np.errstate(divide="ignore", invalid="ignore"):
            cap = 3600.0 * self.v * self.pairs / D
            gh = S / self.pairs
            base = self.cap_base[rows, None]
            rt = reward_terms(cap, gh, base, self.gh_base[rows, None], self.reward_cfg,
                              scale=self.gh_scale[rows, None])
            r = rt.reward
            if self.grid_err > 0:
                D_hi = self.D0[rows, None] + b * self.step * (1.0 + 2.0 * self.grid_err)
                rel = (3600.0 * self.v * self.pairs / D_hi - base) / base
                r_pen = np.where(rel < -self.reward_cfg.penalty_threshold, -1.0, 0.0)
                r = r + self.reward_cfg.w_penalty * (r_pen - rt.r_penalty)
        return np.where(np.isfinite(S), r, -np.inf)


def _prepare(
    t: NDArray[np.int8],
    topo_cfg: TopologyConfig,
    metric_cfg: MetricConfig,
    reward_cfg: RewardConfig,
    spacing_m: NDArray | None,
) -> _Problem:
    E, N = t.shape
    v = metric_cfg.v_e
    hw = metric_cfg.params.headways()
    kw = {"v_e": v, "headways_s": hw, "spacing_m": spacing_m}
    free = build_topology(t, None, replace(topo_cfg, l_max=None), **kw)
    eligible = free.joined.copy()
    base = build_topology(t, None, replace(topo_cfg, scheme=Scheme.PS2), **kw)
    bm = sequence_metrics(base, metric_cfg)

    is_c = IS_CONNECTED[t]
    pos = np.arange(N)
    last_c = np.maximum.accumulate(np.where(is_c, pos, -1), axis=1)
    ctv = np.full((E, N), -1, dtype=np.int64)
    ctv[:, 1:] = last_c[:, :-1]
    k = np.where(is_c & (ctv >= 0), pos - ctv - 1, 0)

    prev_c = np.zeros((E, N), dtype=np.int8)
    prev_c[:, 1:] = is_c[:, :-1]
    out_pat = PATTERN_TABLE[t, 0, prev_c]
    in_pat = PATTERN_TABLE[t, 1, prev_c]
    pattern = np.where(eligible, in_pat, out_pat).astype(np.int8)
    pattern[:, 0] = NO_PATTERN
    spacing = metric_cfg.pair_spacing()
    terms = metric_cfg.terms()
    valid = pattern >= 0
    pc = np.maximum(pattern, 0)
    D0 = np.where(valid, spacing[pc], 0.0).sum(axis=1)
    S0 = np.where(valid, terms[pc], 0.0).sum(axis=1)

    cls = 2 * (t == VehicleType.CHV).astype(np.int64) + (1 - prev_c).astype(np.int64)
    out_c = np.array([o for o, _ in _CLASSES])
    in_c = np.array([i for _, i in _CLASSES])
    grid_err = 0.0
    if metric_cfg.calibrated is None:  # the paper's model: spacing changes are v x (T_out - T_in)
        q, class_units = _grid(hw[out_c] - hw[in_c])
        step = v * q
    else:  # a profile's spacings: their changes on a common grid (within SPACING_GRID_TOL)
        dD = spacing[out_c] - spacing[in_c]
        step, class_units = _spacing_grid(dD)
        moved = dD > 1e-9
        if moved.any():
            grid_err = float(np.max(np.abs(class_units[moved] * step - dD[moved]) / dD[moved]))
    class_gain = terms[out_c] - terms[in_c]
    cls = np.where(eligible, cls, 0)
    units = np.where(eligible, class_units[cls], 0)
    gain = np.where(eligible, class_gain[cls], 0.0)
    class_count = np.stack([(eligible & (cls == c)).sum(axis=1) for c in range(4)], axis=1)
    return _Problem(
        t, is_c, eligible, k, units, gain, cls, D0, S0, step, N - 1,
        bm.capacity, bm.gh, metric_cfg.stability_scale(bm.gh), class_units, class_gain, class_count, v, reward_cfg, grid_err,
    )  # fmt: skip


def _box_bound(p: _Problem) -> NDArray[np.float64]:
    """Max of the penalty-free reward over all 0..count stay-outs per class (convex: 16 vertices)."""
    best = np.full(p.D0.shape, -np.inf)
    cfg = replace(p.reward_cfg, w_penalty=0.0)
    q = replace(p, reward_cfg=cfg)
    for m in range(16):
        sel = np.array([(m >> c) & 1 for c in range(4)], dtype=np.int64)
        b = (p.class_count * (sel * p.class_units)).sum(axis=1)
        s = p.S0 + (p.class_count * (sel * p.class_gain)).sum(axis=1)
        best = np.maximum(best, q.rewards(b[:, None], s[:, None])[:, 0])
    return best


def _dp_free(p: _Problem, rows: NDArray, width: int) -> tuple[NDArray, NDArray]:
    """0/1 knapsack along the road (no size limit): best S per b, then back-track.

    Returns (stay_out (R, N) bool, reward (R,))."""
    R, N = len(rows), p.types.shape[1]
    V = np.full((R, width), -np.inf)
    V[:, 0] = 0.0
    bidx = np.arange(width)
    choice = np.zeros((R, N, width), dtype=bool)
    units, gain, elig = p.units[rows], p.gain[rows], p.eligible[rows]
    for i in np.flatnonzero(elig.any(axis=0)):
        u = units[:, i]
        src = bidx[None, :] - u[:, None]
        cand = np.take_along_axis(V, np.maximum(src, 0), axis=1) + gain[:, i, None]
        cand = np.where((src >= 0) & elig[:, i, None], cand, -np.inf)
        out = cand > V
        choice[:, i] = out
        V = np.where(out, cand, V)
    r = p.rewards(bidx[None, :], p.S0[rows, None] + V, rows)
    b = np.argmax(r, axis=1)
    best = r[np.arange(R), b]
    stay = np.zeros((R, N), dtype=bool)
    ar = np.arange(R)
    for i in range(N - 1, 0, -1):
        o = choice[ar, i, b]
        stay[:, i] = o
        b = b - np.where(o, units[:, i], 0)
    return stay, best


def _dp_lmax(p: _Problem, rows: NDArray, width: int, l_max: int) -> tuple[NDArray, NDArray]:
    """DP along the road with state (group size 1..l_max, b); greedy l_max rule of the core."""
    R, N = len(rows), p.types.shape[1]
    L = l_max
    bidx = np.arange(width)
    arg = np.zeros((R, N, width), dtype=np.int16 if L < 32_000 else np.int32)
    units, gain = p.units[rows], p.gain[rows]
    elig, is_c, k = p.eligible[rows], p.is_c[rows], p.k[rows]
    # VP holds V behind three -inf sizes, so "size s came from size s - k - 1" is one gather
    VP = np.full((R, L + 3, width), -np.inf)
    VP[:, 3, 0] = 0.0
    ar = np.arange(R)
    jj = np.arange(L)[None, :]
    for i in np.flatnonzero(is_c.any(axis=0)):
        c_row = is_c[:, i]
        V = VP[:, 3:]
        M = V.max(axis=1)
        A = V.argmax(axis=1).astype(arg.dtype)
        u = units[:, i]
        src = bidx[None, :] - u[:, None]
        srcc = np.maximum(src, 0)
        e = elig[:, i]
        out_v = np.where(
            e[:, None],
            np.where(src >= 0, np.take_along_axis(M, srcc, axis=1) + gain[:, i, None], -np.inf),
            M,
        )
        arg[:, i] = np.where(e[:, None], np.take_along_axis(A, srcc, axis=1), A)
        # joined: size j+1 from size j-k (index j-k-1 of V, j+2-k of VP); not C: unchanged
        idx = np.where(c_row[:, None], np.where(e[:, None], jj + 2 - k[:, i, None], 0), jj + 3)
        new = VP[ar[:, None], idx]
        new[:, 0] = np.where(c_row[:, None], out_v, new[:, 0])
        VP[:, 3:] = new
    V = VP[:, 3:]
    Vb = V.max(axis=1)
    r = p.rewards(bidx[None, :], p.S0[rows, None] + Vb, rows)
    b = np.argmax(r, axis=1)
    best = r[ar, b]
    c = V[ar, :, b].argmax(axis=1)  # state index = size - 1
    stay = np.zeros((R, N), dtype=bool)
    joined = np.zeros((R, N), dtype=bool)
    for i in range(N - 1, -1, -1):
        cr = is_c[:, i]
        j = cr & (c >= 1)
        joined[:, i] = j
        e = elig[:, i]
        o = cr & ~j & e
        stay[:, i] = o
        b_prev = np.where(o, b - units[:, i], b)
        c_new = np.where(j, c - k[:, i] - 1, arg[ar, i, b])  # arg is indexed by the new b
        c = np.where(cr, c_new, c).astype(np.int64)
        b = b_prev
    return stay, best


def _solve_rows(p: _Problem, rows: NDArray, width: NDArray, l_max: int | None) -> NDArray:
    """Stay-out mask for the given rows, each with at least its own budget width."""
    N = p.types.shape[1]
    L = 1 if l_max is None else min(int(l_max), N)
    stay = np.zeros((len(rows), N), dtype=bool)
    order = np.argsort(width[rows], kind="stable")
    start = 0
    while start < len(order):
        w_max = int(width[rows[order[start:]]].max())
        per_row = max(1, N * w_max * (1 if L == 1 else 2) + 48 * L * w_max)  # bytes
        n = max(1, min(len(order) - start, _CHUNK_BYTES // per_row))
        idx = order[start : start + n]
        w = int(width[rows[idx]].max())
        if l_max is None or l_max >= N:
            s, _ = _dp_free(p, rows[idx], w)
        else:
            s, _ = _dp_lmax(p, rows[idx], w, int(l_max))
        stay[idx] = s
        start += n
    return stay


def solve_oracle(
    types: ArrayLike,
    topo_cfg: TopologyConfig | None = None,
    metric_cfg: MetricConfig | None = None,
    reward_cfg: RewardConfig | None = None,
    *,
    spacing_m: ArrayLike | None = None,
) -> OracleResult:
    """Exact optimum of the episode reward for each sequence of a batch (E, N) or (N,).

    The decisions follow ``topo_cfg`` (scheme, bridging, l_max, comm range); the baseline is PS2
    (all ones) under the same settings.  The range check uses ``spacing_m`` (front-to-front
    distance to the vehicle ahead [m], as measured in SUMO; see ``build_topology``) or, if None,
    the analytic distances at ``metric_cfg.v_e``: the paper's v_e x the joined headways, or a
    calibrated profile's road before any platoon forms (``core.equilibrium.loose_spacings``,
    what SUMO measures there).  Capacity and G_h are always analytic.
    """
    topo_cfg = topo_cfg or TopologyConfig()
    metric_cfg = metric_cfg or MetricConfig()
    reward_cfg = reward_cfg or RewardConfig()
    arr = np.asarray(types)
    squeeze = arr.ndim == 1
    t = check_types(arr)
    E, N = t.shape
    sp = None
    if spacing_m is not None:
        sp = np.asarray(spacing_m, dtype=np.float64)
        sp = sp[None, :] if sp.ndim == 1 else sp
    else:
        sp = metric_cfg.loose_spacing(t)
    actions = np.zeros((E, N), dtype=np.int8)
    if N >= 2 and E > 0:
        p = _prepare(t, topo_cfg, metric_cfg, reward_cfg, sp)
        full = (p.units * p.eligible).sum(axis=1)
        thr = reward_cfg.penalty_threshold
        if reward_cfg.w_penalty == 0 or thr >= 1:
            width = full + 1
        else:
            # grid steps of D up to the 5 % capacity-loss threshold (+2 for rounding)
            D_thr = 3600.0 * p.v * p.pairs / ((1.0 - thr) * p.cap_base)
            lim = np.floor((D_thr - p.D0) / p.step).astype(np.int64) + 2
            width = np.clip(lim, 0, full) + 1
        rows = np.arange(E)
        stay = _solve_rows(p, rows, width, topo_cfg.l_max)
        res = _result(t, p.eligible & ~stay, topo_cfg, metric_cfg, reward_cfg, sp)
        # beyond the searched range the reward is at most (max of convex g) - w3
        redo = (width < full + 1) & (_box_bound(p) - reward_cfg.w_penalty > res.reward + 1e-9)
        if redo.any():
            r2 = np.flatnonzero(redo)
            stay[r2] = _solve_rows(p, r2, full + 1, topo_cfg.l_max)
        actions = (p.eligible & ~stay).astype(np.int8)
    out = _result(t, actions, topo_cfg, metric_cfg, reward_cfg, sp)
    if N >= 2 and E > 0 and p.grid_err > 0:
        # never below every eligible vehicle joined (b = 0, on any grid): a guard, the cliff
        # margin above already keeps the DP's choices on the right side of the threshold
        joined = p.eligible.astype(np.int8)
        alt = _result(t, joined, topo_cfg, metric_cfg, reward_cfg, sp)
        worse = alt.reward > out.reward + 1e-9
        if worse.any():
            actions[worse] = joined[worse]
            out = _result(t, actions, topo_cfg, metric_cfg, reward_cfg, sp)
    if squeeze:
        out = OracleResult(*(getattr(out, f)[0] for f in OracleResult.__dataclass_fields__))
    return out


def _result(
    t: NDArray[np.int8],
    actions: NDArray,
    topo_cfg: TopologyConfig,
    metric_cfg: MetricConfig,
    reward_cfg: RewardConfig,
    spacing_m: NDArray | None,
) -> OracleResult:
    """The reward of these actions computed exactly as the training environment does."""
    hw = metric_cfg.params.headways()
    kw = {"v_e": metric_cfg.v_e, "headways_s": hw, "spacing_m": spacing_m}
    topo = build_topology(t, actions.astype(np.int8), topo_cfg, **kw)
    base = build_topology(t, None, replace(topo_cfg, scheme=Scheme.PS2), **kw)
    with np.errstate(divide="ignore", invalid="ignore"):  # N = 1: no pairs, NaN metrics
        m = sequence_metrics(topo, metric_cfg)
        b = sequence_metrics(base, metric_cfg)
        rt = reward_terms(m.capacity, m.gh, b.capacity, b.gh, reward_cfg,
                          scale=metric_cfg.stability_scale(b.gh))
    return OracleResult(
        actions.astype(np.int8),
        rt.reward,
        rt.r_capacity,
        rt.r_stability,
        rt.r_penalty,
        m.capacity,
        m.gh,
    )


class OraclePolicy:
    """The oracle as a policy (name ``oracle``): the exact optimum of the current sequence.

    Analytic only: it sees the whole sequence (centralized); in SUMO it is applied to the
    current lane sequence.
    """

    name = "oracle"

    def __init__(
        self,
        topo_cfg: TopologyConfig | None = None,
        metric_cfg: MetricConfig | None = None,
        reward_cfg: RewardConfig | None = None,
    ) -> None:
        self.topo_cfg = topo_cfg or TopologyConfig()
        self.metric_cfg = metric_cfg or MetricConfig()
        self.reward_cfg = reward_cfg or RewardConfig()

    def act_batch(self, types: ArrayLike, spacing_m: ArrayLike | None = None) -> NDArray[np.int8]:
        """(E, N) or (N,) types -> actions of the same shape (1 = join).  ``spacing_m``: measured
        front-to-front distances for the range check (SUMO), None = analytic."""
        return solve_oracle(
            types, self.topo_cfg, self.metric_cfg, self.reward_cfg, spacing_m=spacing_m
        ).actions
