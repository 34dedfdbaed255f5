"""Tables of the replicated disturbance grid: mean ± 95 % CI per strategy, DRL vs PS1/PS2
paired by replication (% change of the means, its CI, paired t-test p, verdict).

Files per dynamics: ``peaks_<dyn>.csv`` (every metric family x quantity x penetration),
``events_<dyn>.csv`` (recovery, collisions, emergency brakings, string amplification, the
runs with a safety flag),
``reward_<dyn>.csv`` / ``reward_runs_<dyn>.csv`` (the reward measured in SUMO beside the
profile's prediction, per penetration x strategy / per replication: ``dist_reward``),
``tables_<dyn>.md`` (all, readable), and the ``claims`` / ``findings`` / ``reward`` in
summary.json.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from platoonctl import atomic
from platoonctl.experiments import stats
from platoonctl.experiments.common import write_csv
from platoonctl.experiments.dist_design import PAPER_PS1_RECOVERY_S, PEAKS, design_text
from platoonctl.experiments.dist_metrics import QUANTITIES, by_rep, values

#: metric families: (key, label)
FAMILIES = (
    ("peak", "peak, all vehicles (paper)"),
    ("peak_x", "peak, leader + first k followers excluded"),
    ("int", "integrated over the recovery window, all vehicles"),
    ("int_x", "integrated, leader + first k followers excluded"),
)
#: string / recovery rows: (key, label)
STRING_ROWS = (
    ("amp_tail", "speed-deviation amplification, last vehicle / first follower [-]"),
    # the largest A_i over the followers, A_1 = 1 included: often set near the front of the
    # string, where the strategies' runs can agree although they differ further back
    ("amp_max", "max amplification along the string, largest follower / first follower [-]"),
    ("recovery_noise_s", "recovery to the pre-disturbance band [s]"),
)
LABEL = {"drl": "DRL", "ps2": "PS2", "ps1": "PS1", "none": "no control", "oracle": "oracle"}
#: the strategies compared with PS1 / PS2, paired by replication: the learned policy and the
#: oracle (the centralised upper reference: what any join/leave policy could gain)
CHALLENGERS = ("drl", "oracle")


def _paper() -> dict[str, tuple[float | None, float | None]]:
    return {c: (p1, p2) for c, _l, p1, p2 in PEAKS}


def compare_row(sub: dict, p: float, policies: tuple[str, ...], family: str, col: str,
                label: str) -> dict[str, Any]:
    row: dict[str, Any] = {"p_cav": p, "family": family, "quantity": label, "column": col}
    vals = {s: values(sub[(p, s)], family, col) for s in policies}
    for s in policies:
        c = stats.mean_ci(vals[s])
        row[f"{s}.mean"], row[f"{s}.ci"], row[f"{s}.n"] = c.mean, c.half, c.n
    paper = _paper().get(col, (None, None))
    for ch in (c for c in CHALLENGERS if c in policies):
        for ref, pap in zip(("ps1", "ps2"), paper, strict=True):
            if ref not in policies:
                continue
            pr = stats.paired(vals[ch], vals[ref])
            row[f"{ch}_vs_{ref}.pct"] = pr.pct
            row[f"{ch}_vs_{ref}.lo"] = pr.pct_lo
            row[f"{ch}_vs_{ref}.hi"] = pr.pct_hi
            row[f"{ch}_vs_{ref}.p"] = pr.p
            row[f"{ch}_vs_{ref}.verdict"] = pr.verdict
            if ch == "drl":  # the paper's claims are DRL's
                row[f"paper_drl_vs_{ref}_pct"] = (
                    pap if family == "peak" and np.isclose(p, 0.1) else None)
    return row


def peak_table(sub: dict, cfg: Any) -> Any:
    import pandas as pd

    rows = []
    for p in cfg.penetrations:
        for fam, _ in FAMILIES:
            for col, label, unit, iunit in QUANTITIES:
                u = unit if fam.startswith("peak") else f"{iunit}; ∫ {unit} dt"
                rows.append(compare_row(sub, p, cfg.policies, fam, col, f"{label} [{u}]"))
        for col, label in STRING_ROWS:
            rows.append(compare_row(sub, p, cfg.policies, "string", col, label))
    return pd.DataFrame(rows)


#: the run flags of platoonctl.metrics.run_flags, counted per cell
FLAGS = ("close_gap", "standstill", "law_override")


def flag_counts(rs: list[dict[str, Any]]) -> dict[str, Any]:
    """Runs of a cell with any safety flag and with each one (``flagged_runs``; None where no
    run recorded flags: runs analysed before the flags existed)."""
    known = [r["safety_flags"] for r in rs if r.get("safety_flags") is not None]
    if not known:
        return {"flagged_runs": None, **{f"{f}_runs": None for f in FLAGS}}
    return {"flagged_runs": sum(bool(f) for f in known),
            **{f"{f}_runs": sum(f in fl for fl in known) for f in FLAGS}}


def flag_cell(e: dict[str, Any]) -> str:
    """``2 (close_gap 2, standstill 1)`` for the markdown tables; ``–`` without flags."""
    n = e.get("flagged_runs")
    if n is None or (isinstance(n, float) and not np.isfinite(n)):
        return "–"
    parts = [f"{f} {int(e[f'{f}_runs'])}" for f in FLAGS if e.get(f"{f}_runs")]
    return f"{int(n)}" + (f" ({', '.join(parts)})" if parts else "")


def event_table(sub: dict, cfg: Any) -> Any:
    import pandas as pd

    rows = []
    for p in cfg.penetrations:
        for s in cfg.policies:
            rs = by_rep(sub[(p, s)])
            rec = [r["recovery_s"] for r in rs]
            recn = [r["recovery_noise_s"] for r in rs]
            c_rec = stats.mean_ci([v for v in rec if v is not None])
            c_recn = stats.mean_ci([v for v in recn if v is not None])
            rows.append({
                "p_cav": p, "strategy": s, "replications": len(rs),
                "recovered_tol": sum(v is not None for v in rec),
                "recovery_s.mean": c_rec.mean, "recovery_s.ci": c_rec.half,
                "recovered_noise_band": sum(v is not None for v in recn),
                "recovery_noise_s.mean": c_recn.mean, "recovery_noise_s.ci": c_recn.half,
                "noise_band_mps.mean": float(np.mean([r["noise_band_mps"] for r in rs])),
                "window_s": rs[0]["window_s"],
                "collisions": sum(int(r["collisions"] or 0) for r in rs),
                "emergency_brakings": sum(int(r["emergency_brakings"] or 0) for r in rs),
                "min_gap_m": min((r["min_gap_m"] for r in rs if r["min_gap_m"] is not None),
                                 default=None),
                **flag_counts(rs),
                "paper_recovery_s": PAPER_PS1_RECOVERY_S.get(round(p, 2)) if s == "ps1" else None,
                "sim_wall_s.median": float(np.nanmedian([r["sim_wall_s"] for r in rs])),
            })
    return pd.DataFrame(rows)


# --------------------------------------------------------------------------- words


def _cell(row: dict[str, Any], s: str) -> str:
    c = stats.CI(row[f"{s}.mean"], row[f"{s}.mean"] - row[f"{s}.ci"],
                 row[f"{s}.mean"] + row[f"{s}.ci"], float("nan"), int(row[f"{s}.n"]))
    return stats.fmt_ci(c)


def _cmp(row: dict[str, Any], ref: str, ch: str = "drl") -> tuple[str, str, str]:
    k = f"{ch}_vs_{ref}"
    if f"{k}.pct" not in row:
        return "–", "–", "–"
    pr = stats.Paired(stats.CI(0, 0, 0, 0, 0), row[f"{k}.pct"], row[f"{k}.lo"], row[f"{k}.hi"],
                      row[f"{k}.p"], 0, row[f"{k}.verdict"])
    return stats.fmt_pct(pr), stats.fmt_p(pr.p), pr.verdict


def claims(pk: Any, cfg: Any) -> list[dict[str, Any]]:
    """The paper's peak claims (P_CAV = 0.1) with ours: paper metric and leader-excluded."""
    if "drl" not in cfg.policies:
        return []
    out = []
    p = next((q for q in cfg.penetrations if np.isclose(q, 0.1)), None)
    if p is None:
        return []
    for col, label, p1, p2 in PEAKS:
        for ref, paper in (("ps1", p1), ("ps2", p2)):
            if paper is None or ref not in cfg.policies:
                continue
            rec: dict[str, Any] = {"quantity": label, "column": col, "ref": ref, "paper_pct": paper}
            for fam in ("peak", "peak_x", "int_x"):
                r = pk[(pk["p_cav"] == p) & (pk["family"] == fam) & (pk["column"] == col)]
                if r.empty:
                    continue
                row = r.iloc[0].to_dict()
                rec[fam] = {
                    "drl": _cell(row, "drl"), "ref": _cell(row, ref),
                    "pct": row[f"drl_vs_{ref}.pct"], "lo": row[f"drl_vs_{ref}.lo"],
                    "hi": row[f"drl_vs_{ref}.hi"], "p": row[f"drl_vs_{ref}.p"],
                    "verdict": row[f"drl_vs_{ref}.verdict"],
                }
            out.append(rec)
    return out


def findings(pk: Any, cfg: Any) -> list[str]:
    """Sentences: every significant DRL difference, and how many are within noise."""
    if "drl" not in cfg.policies:
        return ["DRL is not in the grid: no DRL comparisons."]
    out = []
    fam_words = {"peak": "peak", "peak_x": "leader-excluded peak", "int": "integrated",
                 "int_x": "leader-excluded integrated", "string": ""}
    for p in cfg.penetrations:
        sig, noise, untested = [], 0, 0
        same: dict[str, list[str]] = {"ps1": [], "ps2": []}
        compared = {"ps1": 0, "ps2": 0}
        pvals = []
        for _, row in pk[pk["p_cav"] == p].iterrows():
            for ref in ("ps1", "ps2"):
                v = row.get(f"drl_vs_{ref}.verdict")
                if v is None or (isinstance(v, float) and np.isnan(v)):
                    continue
                compared[ref] += 1
                if v in ("significant", "within noise"):
                    pvals.append(float(row[f"drl_vs_{ref}.p"]))
                if v == "significant":
                    what = f"{fam_words[row['family']]} {row['quantity']}".strip()
                    sig.append(f"{what} {row[f'drl_vs_{ref}.pct']:+.1f} % vs {ref.upper()} "
                               f"(p {stats.fmt_p(row[f'drl_vs_{ref}.p'])})")
                elif v == "identical":
                    same[ref].append(f"{fam_words[row['family']]} {row['column']}".strip())
                elif v == "within noise":
                    noise += 1
                else:
                    untested += 1
        head = f"P_CAV = {p:g}: "
        if sig:
            head += "DRL differs significantly in " + "; ".join(sig) + ". "
        else:
            head += "no DRL difference is significant. "
        head += f"{noise} comparisons are within noise"
        head += _identical_words(same, compared)
        head += f", {untested} untested (one replication)" if untested else ""
        tested = len(sig) + noise
        n_holm = sum(q < stats.ALPHA for q in stats.holm(pvals))
        head += (f". Of these {tested} tests about {stats.ALPHA * tested:.1f} would come out "
                 "'significant' at p < 0.05 by chance alone; after a Holm correction over the "
                 f"{tested}, {n_holm} remain significant." if tested else ".")
        out.append(head)
    return out


def _identical_words(same: dict[str, list[str]], compared: dict[str, int]) -> str:
    """The comparisons whose values are equal in every replication, named; "the same runs"
    only where every quantity against that reference is equal (equal values of one quantity,
    e.g. a maximum set where both strings agree, do not make the runs the same)."""
    parts = []
    for ref, names in same.items():
        if not names:
            continue
        if len(names) == compared[ref]:
            parts.append(f"every quantity vs {ref.upper()} (the same runs)")
        else:
            parts.append(f"{', '.join(names)} vs {ref.upper()} (equal values; the runs "
                         "differ in other quantities)")
    n = sum(len(v) for v in same.values())
    return f", {n} identical in every replication: {'; '.join(parts)}" if n else ""


def markdown(pk: Any, ev: Any, cfg: Any, tag: str) -> str:
    pols = cfg.policies
    lines = [f"### Replicated disturbance grid ({tag} dynamics)\n", design_text(cfg) + "\n",
             "% = (DRL or oracle - reference) / reference x 100 of the means, [95 % CI of the "
             "paired difference], p = paired t-test.\n"]
    if "oracle" in pols:
        lines.append("The oracle is the centralised upper reference (each control round the "
                     "exact optimum of the objective on the measured lane sequence, under "
                     "this dynamics' model profile): what any join/leave policy could gain "
                     "by the objective; not a deployable policy.\n")
    pairs = [(c, r) for c in CHALLENGERS if c in pols for r in ("ps1", "ps2") if r in pols]
    for p in cfg.penetrations:
        lines.append(f"\n#### P_CAV = {p:g}\n")
        hdr = ["metric", "quantity"] + [LABEL[s] for s in pols]
        for c, r in pairs:
            hdr += [f"{LABEL[c]} vs {r.upper()}", "p", "verdict"]
        lines.append("| " + " | ".join(hdr) + " |")
        lines.append("|" + "---|" * len(hdr))
        for _, row in pk[pk["p_cav"] == p].iterrows():
            d = row.to_dict()
            cells = [d["family"], d["quantity"]] + [_cell(d, s) for s in pols]
            for c, r in pairs:
                cells += list(_cmp(d, r, c))
            lines.append("| " + " | ".join(cells) + " |")
    lines.append(f"\n### Recovery, collisions, emergency brakings ({tag} dynamics)\n")
    lines.append("recovery (tol): all vehicles within 0.1 m/s of v_e for 10 s (the runner's rule; "
                 "rarely met with noisy drivers); recovery (band): back within the "
                 "pre-disturbance band of max |v - v_e| for 10 s. Counts summed over "
                 "replications. flagged runs: replications with a safety flag (close gap, "
                 "standstill behind a moving front, the paper law overridden for safety; "
                 "docs/metrics.md, Safety flags), each flag's count in brackets.\n")
    hdr = ["P_CAV", "strategy", "R", "recovered (tol)", "recovery (tol) [s]",
           "recovered (band)", "recovery (band) [s]", "collisions", "emergency brakings",
           "min gap [m]", "flagged runs", "paper PS1 [s]"]
    lines.append("| " + " | ".join(hdr) + " |")
    lines.append("|" + "---|" * len(hdr))
    for _, e in ev.iterrows():
        def ci(k: str, e=e) -> str:
            m, h = e[f"{k}.mean"], e[f"{k}.ci"]
            if not np.isfinite(m):
                return "–"
            return f"{m:.4g}" + (f" ± {h:.2g}" if np.isfinite(h) else "")
        lines.append("| " + " | ".join([
            f"{e['p_cav']:g}", LABEL[e["strategy"]], str(e["replications"]),
            str(e["recovered_tol"]), ci("recovery_s"), str(e["recovered_noise_band"]),
            ci("recovery_noise_s"), str(e["collisions"]), str(e["emergency_brakings"]),
            "–" if e["min_gap_m"] is None or not np.isfinite(e["min_gap_m"])
            else f"{e['min_gap_m']:.3g}",
            flag_cell(e.to_dict()),
            "–" if e["paper_recovery_s"] is None or not np.isfinite(e["paper_recovery_s"])
            else f"{e['paper_recovery_s']:g}",
        ]) + " |")
    return "\n".join(lines) + "\n"


def reward_markdown(rows: list[dict[str, Any]], tag: str, note: str | None) -> str:
    """The measured reward's section of ``tables_<dyn>.md`` (and of the report)."""
    from platoonctl.experiments import dist_reward

    ctx = (dist_reward.context(rows[0]["profile"], rows[0]["v_e"]) if rows
           else "the dynamics' profile at the runs' v_e")
    return dist_reward.markdown(rows, ("p_cav",), f"The reward measured in SUMO beside the "
                                f"profile's prediction ({tag} dynamics)", ctx, note)


def write_tables(sub: dict, cfg: Any, ddir: Path, tag: str) -> dict[str, Any]:
    pk = peak_table(sub, cfg)
    ev = event_table(sub, cfg)
    write_csv(pk, ddir / f"peaks_{tag}.csv")
    write_csv(ev, ddir / f"events_{tag}.csv")
    from platoonctl.experiments import dist_predict

    pred = dist_predict.prediction_rows(sub, cfg, tag)
    import pandas as pd

    from platoonctl.experiments import dist_reward

    write_csv(pd.DataFrame(pred), ddir / f"predicted_{tag}.csv")
    rew_runs, rew, rew_note = dist_reward.disturbance_rows(sub, cfg, tag)
    files: dict[str, Any] = {}
    if rew_note is None:
        write_csv(pd.DataFrame(rew), ddir / f"reward_{tag}.csv")
        write_csv(pd.DataFrame(rew_runs), ddir / f"reward_runs_{tag}.csv")
        files = {"reward_csv": f"reward_{tag}.csv", "reward_runs_csv": f"reward_runs_{tag}.csv"}
    atomic.write_text(ddir / f"tables_{tag}.md",
                      markdown(pk, ev, cfg, tag) + dist_predict.markdown(pred, tag)
                      + reward_markdown(rew, tag, rew_note))
    return files | {
        "reward": rew, "reward_note": rew_note,
        "predicted": pred, "predicted_csv": f"predicted_{tag}.csv",
        "claims": claims(pk, cfg), "findings": findings(pk, cfg),
        "events": ev.to_dict(orient="records"), "markdown": f"tables_{tag}.md",
        "peaks_csv": f"peaks_{tag}.csv",
    }
