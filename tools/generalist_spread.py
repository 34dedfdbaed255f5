"""Generalists as a distribution: every training seed on >= 3 reporting seeds, per-bin shares of
the oracle's gain, a pooled figure no few mixes dominate, the seed the selection stream picks.

    python tools/generalist_spread.py --model paper --out results/generalists/paper \
        --policies runs/paper_s1/policy.safetensors runs/paper_s2/... runs/paper_s3/... \
        [--report-seeds 271828,314159,161803] [--selection-seed 1] [--reference FILE ...]

For each reporting seed S the benchmark of ``evaluate --mix-sweep --seed S`` (per v_e of 20-21.5
every 0.1 m/s: the paper family P_CAV = P_CHV = 0.05 .. 0.45, 56 sequences each, and 50 Dirichlet
mixes in 4 C-share bins; N = 1000, 4 rounds) and 2000 sequences at 25 % each, v_e 20.87, are
drawn once; the oracle is solved once per sequence (cached in OUT/cache by seed, model profile
and oracle code) and every policy is scored on the same sequences.  Figures per policy and seed:

* ``pooled``: the DRL's mean gain over PS2 / the oracle's, all benchmark sequences pooled (the
  figure of earlier notes; a few Dirichlet mixes with oracle gains of 100+ points dominate it);
* ``capped``: the mean over sequences where the oracle gains >= 0.1 points of the DRL's share of
  that sequence's gain, clipped to [-1, 1] -- every sequence one bounded vote, so no mix
  dominates (the primary pooled figure);
* per bin (v_e x mix bin where the oracle gains >= 0.1 points on average): ratio of means, the
  worst bin, how many bins reach 70 %, bins where the DRL is > 0.1 points below PS2;
* ``quarter``: share at 25 % each, v_e 20.87 (2000 sequences); penalised share of sequences.

Aggregates: each training seed's figure averaged over the reporting seeds, then mean and 95 %
Student-t CI over training seeds (and the CI over reporting seeds of the seed-averaged policy).
Selection: the candidates' ``capped`` on the selection stream (``evaluate``'s, seed
``--selection-seed``, the same sizes), never on a reporting seed.  Writes per_seed.csv,
bins.csv, summary.json, report.md and fig_bins.png to --out.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from platoonctl.core.profile import resolve_profile  # noqa: E402
from platoonctl.experiments.stats import mean_ci  # noqa: E402
from platoonctl.policy.drl import load_policy  # noqa: E402
from platoonctl.policy.identity import policy_identity  # noqa: E402
from platoonctl.train import benchmark as bm  # noqa: E402
from platoonctl.train.evaluation import METRICS, EvalSetting, evaluate_sequences  # noqa: E402

MIN_GAIN_PTS = 0.1  # oracle gains below this [points] carry no share (issue 22's bins)
BIN_TARGET = 0.70
QUARTER = ("25 % each", np.full(4, 0.25))
QUARTER_V = 20.87


def _ci(x: list[float]) -> tuple[float, float]:
    """(mean, half-width of the 95 % Student-t CI): experiments.stats.mean_ci."""
    ci = mean_ci(x)
    return ci.mean, (ci.hi - ci.lo) / 2.0


def _code_sha() -> str:
    h = hashlib.sha256()
    for f in ("core/oracle.py", "core/analytic_metrics.py", "core/topology.py", "core/profile.py",
              "train/benchmark.py", "train/evaluation.py"):
        h.update((ROOT / "platoonctl" / f).read_bytes())
    return h.hexdigest()[:16]


def cells_of(seed: int, stream: int, quarter_n: int, per_p: int = 56,
             n_dirichlet: int = 50) -> list[bm.Cell]:
    cells = bm.sweep_cells(seed, stream, list(bm.SWEEP_V), per_p, n_dirichlet, 1000)
    q = bm.fixed_cells(seed, stream, [QUARTER_V], [QUARTER], quarter_n, 1000)
    return cells + [bm.Cell(c.v_e, "quarter", c.label, c.types, c.shares) for c in q]


def oracle_rewards(cells: list[bm.Cell], s: EvalSetting, cache: Path, key: str) -> list[dict]:
    """Per cell {ps2, oracle: reward, r_penalty} (E,), cached: the expensive part, shared."""
    f = cache / f"oracle_{key}.npz"
    if f.is_file():
        z = np.load(f)
        return [{m: {"reward": z[f"{i}_{m}_reward"], "r_penalty": z[f"{i}_{m}_r_penalty"]}
                 for m in ("ps2", "oracle")} for i in range(len(cells))]
    from dataclasses import replace

    out, flat = [], {}
    for i, c in enumerate(cells):
        r = evaluate_sequences(c.types, {}, replace(s, v_e=c.v_e), True)
        out.append({m: {"reward": r[m]["reward"], "r_penalty": r[m]["r_penalty"]}
                    for m in ("ps2", "oracle")})
        for m in ("ps2", "oracle"):
            for k in ("reward", "r_penalty"):
                flat[f"{i}_{m}_{k}"] = r[m][k]
    cache.mkdir(parents=True, exist_ok=True)
    tmp = f.with_name(f.stem + ".tmp.npz")
    np.savez_compressed(tmp, **flat)
    tmp.replace(f)
    return out


def policy_rewards(cells: list[bm.Cell], pol, s: EvalSetting) -> list[dict]:
    from dataclasses import replace

    from platoonctl.train.evaluation import metrics_of, rollout_policy, scheme_metrics

    out = []
    for c in cells:
        sc = replace(s, v_e=c.v_e)
        base = scheme_metrics(c.types, "ps2", sc)
        m = metrics_of(rollout_policy(pol.act, c.types, sc, pol.obs_version)[0], base, sc)
        out.append({k: m[k] for k in METRICS})
    return out


def figures(cells: list[bm.Cell], orc: list[dict], drl: list[dict]) -> tuple[dict, list[dict]]:
    """The figures of one policy on one stream (see the module docstring), and its bin rows."""
    bench = [i for i, c in enumerate(cells) if c.kind != "quarter"]
    g_d = np.concatenate([drl[i]["reward"] - orc[i]["ps2"]["reward"] for i in bench])
    g_o = np.concatenate([orc[i]["oracle"]["reward"] - orc[i]["ps2"]["reward"] for i in bench])
    pen = np.concatenate([drl[i]["r_penalty"] < 0 for i in bench])
    ok = g_o >= MIN_GAIN_PTS
    capped = float(np.mean(np.clip(g_d[ok] / g_o[ok], -1.0, 1.0))) if ok.any() else float("nan")
    bins = []
    for i in bench:
        c = cells[i]
        gd = drl[i]["reward"] - orc[i]["ps2"]["reward"]
        go = orc[i]["oracle"]["reward"] - orc[i]["ps2"]["reward"]
        bins.append({"v_e": c.v_e, "bin": c.label, "n": len(gd), "drl_gain": float(gd.mean()),
                     "oracle_gain": float(go.mean()),
                     "share": float(gd.mean() / go.mean()) if go.mean() >= MIN_GAIN_PTS else None,
                     "penalised": float(np.mean(drl[i]["r_penalty"] < 0)),
                     "oracle_penalised": float(np.mean(orc[i]["oracle"]["r_penalty"] < 0))})
    shares = [b["share"] for b in bins if b["share"] is not None]
    q = [i for i, c in enumerate(cells) if c.kind == "quarter"][0]
    qd = drl[q]["reward"] - orc[q]["ps2"]["reward"]
    qo = orc[q]["oracle"]["reward"] - orc[q]["ps2"]["reward"]
    fig = {
        "pooled": float(g_d.mean() / g_o.mean()),
        "capped": capped,
        "worst_bin": float(min(shares)) if shares else float("nan"),
        "bins_at_target": f"{sum(x >= BIN_TARGET for x in shares)}/{len(shares)}",
        "bins_at_target_frac": float(np.mean([x >= BIN_TARGET for x in shares])),
        "bins_below_ps2": int(sum(b["drl_gain"] < -0.1 for b in bins)),
        "penalised": float(pen.mean()),
        "worst_cell_penalised": float(max(b["penalised"] for b in bins)),
        "oracle_penalised": float(np.mean(np.concatenate(
            [orc[i]["oracle"]["r_penalty"] < 0 for i in bench]))),
        "quarter": float(qd.mean() / qo.mean()),
        "quarter_penalised": float(np.mean(drl[q]["r_penalty"] < 0)),
        "mean_gain": float(g_d.mean()), "oracle_mean_gain": float(g_o.mean()),
    }
    return fig, bins


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--model", default="paper", help="model profile: paper, sumo or FILE")
    ap.add_argument("--policies", nargs="+", required=True, help="the training seeds' policies")
    ap.add_argument("--reference", nargs="*", default=[], help="other policies to score too")
    ap.add_argument("--report-seeds", default="271828,314159,161803")
    ap.add_argument("--selection-seed", type=int, default=1)
    ap.add_argument("--quarter-n", type=int, default=2000)
    ap.add_argument("--per-p", type=int, default=56, help="benchmark sequences per family p and v_e")
    ap.add_argument("--dirichlet", type=int, default=50, help="benchmark Dirichlet mixes per v_e")
    ap.add_argument("--out", required=True)
    a = ap.parse_args(argv)
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    prof = resolve_profile(a.model)
    s = EvalSetting(rounds=4, profile=None if prof.analytic else prof)
    code = _code_sha()
    pols = {Path(p).parent.name if Path(p).stem == "policy" else Path(p).stem: p
            for p in a.policies}
    refs = {Path(p).stem: p for p in a.reference}
    loaded = {k: load_policy(p) for k, p in {**pols, **refs}.items()}
    # identities of what was loaded, now: a file replaced during the run must not be recorded
    ids = {k: policy_identity(p) for k, p in {**pols, **refs}.items()}
    seeds = [int(x) for x in a.report_seeds.split(",")]
    t0 = time.perf_counter()
    # ---------------------------------------------------------------- selection stream
    sel_cells = cells_of(a.selection_seed, bm.SELECT_STREAM, a.quarter_n, a.per_p, a.dirichlet)
    sel_orc = oracle_rewards(sel_cells, s, out / "cache",
                             f"sel{a.selection_seed}_{prof.hash[:12]}_{code}_{a.per_p}x{a.dirichlet}")
    selection = {k: figures(sel_cells, sel_orc, policy_rewards(sel_cells, loaded[k], s))[0]
                 for k in pols}
    chosen = max(selection, key=lambda k: selection[k]["capped"])
    print(f"selection stream (seed {a.selection_seed}): " + ", ".join(
        f"{k} {v['capped'] * 100:.1f} %" for k, v in selection.items()) + f" -> {chosen}",
        flush=True)
    # ---------------------------------------------------------------- reporting streams
    per_seed, bin_rows = [], []
    for seed in seeds:
        cells = cells_of(seed, bm.REPORT_STREAM, a.quarter_n, a.per_p, a.dirichlet)
        orc = oracle_rewards(cells, s, out / "cache", f"rep{seed}_{prof.hash[:12]}_{code}_{a.per_p}x{a.dirichlet}")
        for k, pol in loaded.items():
            fig, bins = figures(cells, orc, policy_rewards(cells, pol, s))
            per_seed.append({"policy": k, "role": "seed" if k in pols else "reference",
                             "report_seed": seed, **fig})
            bin_rows += [{"policy": k, "report_seed": seed, **b} for b in bins]
            print(f"seed {seed} {k}: capped {fig['capped'] * 100:.1f} %, pooled "
                  f"{fig['pooled'] * 100:.1f} %, worst bin {fig['worst_bin'] * 100:.1f} %, "
                  f"quarter {fig['quarter'] * 100:.1f} %, penalised {fig['penalised'] * 100:.2f} %",
                  flush=True)
    agg = aggregate(per_seed, list(pols), seeds)
    summary = {
        "model": a.model, "model_profile": prof.record(a.model), "code_sha": code,
        "policies": {k: {"file": str(p), "identity": ids[k]}
                     for k, p in {**pols, **refs}.items()},
        "report_seeds": seeds, "selection_seed": a.selection_seed,
        "selection": selection, "chosen": chosen, "aggregate": agg,
        "wall_s": time.perf_counter() - t0,
        "definitions": {"capped": "mean over sequences with oracle gain >= 0.1 points of "
                                  "clip(DRL gain / oracle gain, -1, 1)",
                        "pooled": "mean DRL gain / mean oracle gain, all benchmark sequences",
                        "bin share": "ratio of means in a v_e x mix bin with mean oracle gain "
                                     ">= 0.1 points"},
    }
    _write(out, per_seed, bin_rows, summary)
    return 0


def aggregate(per_seed: list[dict], seeds_of_training: list[str], rep: list[int]) -> dict:
    keys = ("capped", "pooled", "worst_bin", "bins_at_target_frac", "bins_below_ps2",
            "penalised", "quarter", "quarter_penalised", "oracle_penalised")
    by_pol = {k: {m: float(np.mean([r[m] for r in per_seed if r["policy"] == k]))
                  for m in keys} for k in {r["policy"] for r in per_seed}}
    over_training = {m: _ci([by_pol[k][m] for k in seeds_of_training]) for m in keys}
    # reporting-seed spread of the training-seed mean
    over_report = {m: _ci([float(np.mean([r[m] for r in per_seed
                                          if r["report_seed"] == s and r["policy"] in
                                          seeds_of_training])) for s in rep]) for m in keys}
    return {"per_policy": by_pol, "over_training_seeds": over_training,
            "over_reporting_seeds": over_report}


def _write(out: Path, per_seed: list[dict], bins: list[dict], summary: dict) -> None:
    import csv

    for name, rows in (("per_seed.csv", per_seed), ("bins.csv", bins)):
        tmp = out / (name + ".tmp")
        with tmp.open("w", newline="") as f:
            w = csv.DictWriter(f, list(rows[0]))
            w.writeheader()
            w.writerows(rows)
        tmp.replace(out / name)
    tmp = out / "summary.json.tmp"
    tmp.write_text(json.dumps(summary, indent=2) + "\n")
    tmp.replace(out / "summary.json")
    (out / "report.md").write_text(report(summary, bins))
    _plot(out, bins, summary)


def _pct(x: float) -> str:
    return f"{x * 100:.1f} %"


def report(s: dict, bins: list[dict]) -> str:
    agg = s["aggregate"]
    ot, orp = agg["over_training_seeds"], agg["over_reporting_seeds"]
    lines = [f"# Generalists on model profile `{s['model_profile']['name']}` "
             f"(hash {str(s['model_profile'].get('hash'))[:12]})\n",
             f"Reporting seeds {', '.join(map(str, s['report_seeds']))}; selection seed "
             f"{s['selection_seed']} (evaluate's selection stream). Oracle and figures: code "
             f"{s['code_sha']}. Wall time {s['wall_s']:.0f} s.\n",
             "| figure | mean over training seeds ± 95 % CI | CI over reporting seeds | "
             "target |", "|---|---|---|---|"]
    tg = {"capped": "≥ 80 % (pooled)", "pooled": "(fragile, for continuity)",
          "worst_bin": "≥ 70 %", "bins_at_target_frac": "all bins", "bins_below_ps2": "0",
          "penalised": "≤ 0.1 %", "quarter": "≥ 85 %", "quarter_penalised": "",
          "oracle_penalised": "(the optimum's own)"}
    for m, t in tg.items():
        mu, hw = ot[m]
        mu2, hw2 = orp[m]
        if m == "bins_below_ps2":
            lines.append(f"| {m} | {mu:.2f} ± {hw:.2f} | ± {hw2:.2f} | {t} |")
        elif "penalised" in m:
            lines.append(f"| {m} | {mu * 100:.2f} % ± {hw * 100:.2f} | ± {hw2 * 100:.2f} | {t} |")
        else:
            lines.append(f"| {m} | {_pct(mu)} ± {hw * 100:.1f} | ± {hw2 * 100:.1f} | {t} |")
    lines += ["", "Per policy (mean over reporting seeds):", "",
              "| policy | selection capped | capped | pooled | worst bin | bins ≥ 70 % | "
              "below PS2 | penalised | 25 % each |", "|---|---|---|---|---|---|---|---|---|"]
    for k, v in agg["per_policy"].items():
        sel = s["selection"].get(k)
        mark = " **(chosen)**" if k == s["chosen"] else ""
        lines.append(f"| {k}{mark} | {_pct(sel['capped']) if sel else '–'} | {_pct(v['capped'])}"
                     f" | {_pct(v['pooled'])} | {_pct(v['worst_bin'])} | "
                     f"{_pct(v['bins_at_target_frac'])} | {v['bins_below_ps2']:.1f} | "
                     f"{v['penalised'] * 100:.2f} % | {_pct(v['quarter'])} |")
    ch = s["chosen"]
    vals = sorted((v["capped"] for k, v in agg["per_policy"].items() if k in s["selection"]),
                  reverse=True)
    rank = vals.index(agg["per_policy"][ch]["capped"]) + 1
    lo, hi = vals[-1], vals[0]
    lines += ["", f"The selection stream picks `{ch}`: on the reporting streams it is number "
              f"{rank} of {len(vals)} by the capped figure ({_pct(agg['per_policy'][ch]['capped'])}"
              f"; the training seeds span {_pct(lo)} to {_pct(hi)}).", "",
              "![bins](fig_bins.png)", ""]
    return "\n".join(lines)


def _plot(out: Path, bins: list[dict], s: dict) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    labels = sorted({(b["v_e"], b["bin"]) for b in bins})
    fig, ax = plt.subplots(figsize=(13, 4.5))
    pols = sorted({b["policy"] for b in bins})
    for j, p in enumerate(pols):
        ys, es = [], []
        for lab in labels:
            v = [b["share"] for b in bins if b["policy"] == p and (b["v_e"], b["bin"]) == lab
                 and b["share"] is not None]
            ys.append(np.mean(v) * 100 if v else np.nan)
            es.append((np.max(v) - np.min(v)) * 50 if len(v) > 1 else 0)
        x = np.arange(len(labels)) + (j - len(pols) / 2) * 0.8 / len(pols)
        ax.errorbar(x, ys, yerr=es, fmt="o", ms=3, label=p)
    ax.axhline(70, color="k", lw=0.8, ls="--")
    ax.set_xticks(np.arange(len(labels)))
    ax.set_xticklabels([f"{v:g} {b}" for v, b in labels], rotation=90, fontsize=6)
    ax.set_ylabel("share of the oracle's gain over PS2 [%]")
    ax.set_ylim(-50, 110)
    ax.set_title(f"per bin (mean over reporting seeds, bars: their range); profile "
                 f"{s['model_profile']['name']}")
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(out / "fig_bins.png", dpi=110)
    plt.close(fig)


if __name__ == "__main__":
    raise SystemExit(main())
