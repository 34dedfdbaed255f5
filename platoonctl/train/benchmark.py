"""Held-out evaluation over traffic contexts: cells of (v_e, mix), two seed streams.  Pure numpy.

A *cell* is a set of sequences drawn at one v_e from one mix (or one mix bin).  The benchmark
(``sweep_cells``) is, at every v_e of a list: the paper's family P_CAV = P_CHV = p for p in
``P_GRID`` (0.05 .. 0.45), ``per_p`` sequences each, and ``n_dirichlet`` sequences each with its
own Dirichlet(1, 1, 1, 1) mix, binned by their connected share P_CAV + P_CHV (quartiles).
``fixed_cells`` are the classic per-mix sets (``--p-cav``, ``--mix``).

Streams.  Sequences come from ``SeedSequence([seed, stream, ...])``: the *reporting* stream
(``REPORT_STREAM``, the old evaluation stream, so fixed-mix figures are unchanged) and the
*selection* stream (``SELECT_STREAM``) on which ``select_threshold`` / variant choices are made.
Training uses ``default_rng(seed)`` and its own spawned streams, so none of these coincide.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import NDArray

from platoonctl.core.sampling import sample_types
from platoonctl.core.speeds import V_E_TRAIN_RANGE_MS, VeSpec
from platoonctl.train.distribution import paper_family
from platoonctl.train.evaluation import METRICS, EvalSetting, evaluate_sequences

REPORT_STREAM = 0xE7A1
SELECT_STREAM = 0x5E1EC7
P_GRID: tuple[float, ...] = (0.05, 0.10, 0.15, 0.20, 0.25, 0.30, 0.35, 0.40, 0.45)
C_SHARE_BINS: tuple[float, ...] = (0.0, 0.25, 0.5, 0.75, 1.0 + 1e-9)
#: the v_e the benchmark visits by default: the generalists' range every 0.1 m/s
SWEEP_V: tuple[float, ...] = tuple(VeSpec(*V_E_TRAIN_RANGE_MS).visited())
#: oracle gains below this [points] have no meaningful "share of the oracle's gain"
MIN_GAIN = 0.01


@dataclass(frozen=True)
class Cell:
    v_e: float
    kind: str  # "paper" (family p), "mix" (a fixed mix), "dirichlet" (a C-share bin)
    label: str
    types: NDArray[np.int8]
    shares: NDArray[np.float64]  # (n, 4)


def sweep_speeds(trained: VeSpec | None) -> list[float]:
    """The benchmark's v_e list for a policy trained on ``trained``: its range every 0.1 m/s
    (``VeSpec.visited``); for a one-speed policy (or none recorded) the generalists' range
    ``SWEEP_V`` with its own speed added."""
    if trained is not None and not trained.is_fixed:
        return trained.visited()
    extra = [] if trained is None else [float(trained.lo)]
    return sorted(set(SWEEP_V) | set(extra))


def worst_cell(rows: list[dict], method: str = "drl", min_gain: float = 0.1) -> dict | None:
    """The cell (v_e x bin, of ``summary_rows(..., "cell")``) where ``method`` does worst:
    the lowest share of the oracle's gain among cells where the oracle gains >= ``min_gain``
    points, ties broken by the penalty rate; None without such cells."""
    by_key: dict[tuple, dict[str, dict]] = {}
    for r in rows:
        by_key.setdefault((r["v_ref"], r["kind"], r["bin"]), {})[r["method"]] = r
    cand = []
    for (v, kind, label), m in by_key.items():
        d, o, b = m.get(method), m.get("oracle"), m.get("ps2")
        if d is None or o is None or b is None:
            continue
        gain = float(o["reward"]) - float(b["reward"])
        if gain < min_gain:
            continue
        share = (float(d["reward"]) - float(b["reward"])) / gain
        cand.append({"v_e": v, "kind": kind, "bin": label, "share_of_oracle_gain": share,
                     "oracle_gain": gain, "penalty_rate": float(d["penalty_rate"]),
                     "n": int(d["n"])})
    if not cand:
        return None
    return min(cand, key=lambda c: (c["share_of_oracle_gain"], -c["penalty_rate"]))


def _rng(seed: int, stream: int, *extra: int) -> np.random.Generator:
    return np.random.default_rng(np.random.SeedSequence([seed, stream, *extra]))


def fixed_cells(seed: int, stream: int, v_list: list[float], mixes: list[tuple[str, NDArray]],
                n_seq: int, n_veh: int, lanes: int = 1) -> list[Cell]:
    """One cell per (v_e, mix); the same sequences at every v_e (as the old evaluate did).
    ``lanes`` > 1: ``n_seq`` roads of ``lanes`` sequences each (consecutive rows; one lane =
    exactly the one-lane cells)."""
    cells = []
    rows = n_seq * lanes
    for v in v_list:
        for label, sh in mixes:
            t = sample_types(_rng(seed, stream), rows, n_veh, np.asarray(sh))
            kind = "paper" if label.startswith("p=") else "mix"
            cells.append(Cell(float(v), kind, label, t, np.tile(sh, (rows, 1))))
    return cells


def sweep_cells(seed: int, stream: int, v_list: list[float], per_p: int, n_dirichlet: int,
                n_veh: int, alpha: float = 1.0) -> list[Cell]:
    """The benchmark: per v_e, the family grid (per_p sequences per p) and n_dirichlet
    Dirichlet mixes binned by C share.  Distinct sequences at every v_e."""
    cells = []
    for iv, v in enumerate(v_list):
        for ip, p in enumerate(P_GRID):
            if per_p < 1:
                break
            sh = paper_family(np.array(p))
            t = sample_types(_rng(seed, stream, 1, iv, ip), per_p, n_veh, sh)
            cells.append(Cell(float(v), "paper", f"p={p:.2f}", t, np.tile(sh, (per_p, 1))))
        if n_dirichlet < 1:
            continue
        rng = _rng(seed, stream, 2, iv)
        sh = rng.dirichlet(np.full(4, alpha), size=n_dirichlet)
        t = sample_types(rng, n_dirichlet, n_veh, sh)
        c = sh[:, 0] + sh[:, 1]
        for lo, hi in zip(C_SHARE_BINS[:-1], C_SHARE_BINS[1:], strict=True):
            m = (c >= lo) & (c < hi)
            if m.any():
                cells.append(Cell(float(v), "dirichlet", f"dir C {lo:.2f}-{min(hi, 1):.2f}",
                                  t[m], sh[m]))
    return cells


def evaluate_cells(cells: list[Cell], acts: dict[str, Callable], versions: dict[str, int],
                   s: EvalSetting, with_oracle: bool) -> list[dict[str, dict[str, NDArray]]]:
    """Per cell {method: {metric: (n,)}} (PS2, PS1, the policies, the oracle)."""
    return [evaluate_sequences(c.types, acts, replace(s, v_e=c.v_e), with_oracle, versions)
            for c in cells]


def summary_rows(cells: list[Cell], res: list[dict], group: str) -> list[dict]:
    """Mean of every metric per method, grouped by ``group``: "cell", "v_ref" (per v_e; the tables' column name), "kind" (per v_e
    and family / Dirichlet) or "all"; with penalty rate and the share of the oracle's gain."""
    keys: dict[tuple, list[int]] = {}
    for i, c in enumerate(cells):
        k = {"cell": (c.v_e, c.kind, c.label), "v_ref": (c.v_e, "all", "all"),
             "kind": (c.v_e, c.kind, "all"), "all": ("all", "all", "all")}[group]
        keys.setdefault(k, []).append(i)
    rows = []
    for (v, kind, label), idx in keys.items():
        methods = list(res[idx[0]])
        cat = {m: {k: np.concatenate([res[i][m][k] for i in idx]) for k in METRICS}
               for m in methods}
        go = float(np.mean(cat["oracle"]["reward"])) if "oracle" in cat else None
        for m in methods:
            d = cat[m]
            row: dict[str, object] = {"group": group, "v_ref": v, "kind": kind, "bin": label,
                                      "method": m, "n": int(len(d["reward"]))}
            row |= {k: float(np.mean(d[k])) for k in METRICS}
            row["penalty_rate"] = float(np.mean(d["r_penalty"] < 0))
            row["reward_vs_ps2"] = float(np.mean(d["reward"] - cat["ps2"]["reward"]))
            # no share where the oracle gains < 0.01 points (PS2 is optimal there)
            row["share_of_oracle_gain"] = (float(np.mean(d["reward"])) / go
                                           if go is not None and go >= MIN_GAIN else None)
            rows.append(row)
    return rows


def threshold_candidates(center: float, lo: float = -8.0, hi: float = 4.0,
                         step: float = 0.5) -> list[float]:
    """P(join) thresholds on a logit grid lo..hi (plus the policy's own)."""
    z = np.arange(lo, hi + 1e-9, step)
    out = sorted({float(1.0 / (1.0 + np.exp(-x))) for x in z} | {float(center)})
    return out


def select_threshold(policy, cells: list[Cell], s: EvalSetting, refine: float = 0.1
                     ) -> tuple[float, dict[float, float]]:
    """The deployment threshold with the best mean reward on the (selection) cells: a logit grid
    in 0.5 steps, then ``refine`` steps within 0.5 of the best.  Returns (threshold, table)."""
    def score(thr: float) -> float:
        p = with_threshold(policy, thr)
        res = evaluate_cells(cells, {"drl": p.act}, {"drl": p.obs_version}, s, False)
        return float(np.mean(np.concatenate([r["drl"]["reward"] for r in res])))

    table = {thr: score(thr) for thr in threshold_candidates(policy.threshold)}
    best = max(table, key=lambda k: (round(table[k], 9), -abs(k - 0.5)))
    if refine > 0:
        z = float(np.log(best / (1.0 - best)))
        for x in np.arange(z - 0.5 + refine, z + 0.5 - 1e-9, refine):
            thr = float(1.0 / (1.0 + np.exp(-x)))
            if thr not in table:
                table[thr] = score(thr)
        best = max(table, key=lambda k: (round(table[k], 9), -abs(k - 0.5)))
    return best, table


def with_threshold(policy, thr: float):
    """A copy of a DRL policy deploying with another join threshold."""
    return replace(policy, meta={**policy.meta, "join_threshold": float(thr)})
