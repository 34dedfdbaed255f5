"""OUT/report.md: every headline number of the paper (SPEC §7-8) beside ours, figures embedded.

Reads the summary.json files the experiments wrote (any subset), plus a small training-result
evaluation of the DRL policy at 25 % of each type (an executor task, cached like the rest).
Gap = ours - paper, in the unit of the row (percentage points for % rows).
"""

from __future__ import annotations

import json
import os
import time
from pathlib import Path
from typing import Any

import numpy as np

from platoonctl import atomic
from platoonctl.core import Penetration, RewardConfig, TopologyConfig, sample_types
from platoonctl.core.speeds import V_E_DEFAULT_MS, VeSpec
from platoonctl.experiments.common import (
    ANALYTIC_CODE,
    code_sha256,
    drl_policy,
    environment,
    topo_dict,
    write_json,
)
from platoonctl.experiments.executor import ExecOptions, Task, run_tasks
from platoonctl.experiments.generalization import evaluate_policies
from platoonctl.policy.base import resolve_policy
from platoonctl.policy.drl import paths, read_sidecar
from platoonctl.policy.identity import policy_identity

TASK_FN = "platoonctl.experiments.report:training_eval"

#: SPEC §7: the paper's training result at 25 % of each type: (key, label, DRL, PS2, paper %)
PAPER_TRAINING = (
    ("capacity", "capacity [veh/h]", 2115.0, 2217.0, -4.6),
    ("gh", "G_h [-]", -1.55, -2.15, 27.9),
    ("mean_size", "average platoon size [veh]", 5.84, None, -25.5),
    ("max_size", "maximum platoon size [veh]", 24.3, None, -28.3),
    ("n_platoons", "number of platoons [-]", 108.3, None, 19.3),
    ("reward", "reward [%]", 23.30, 0.0, None),
)
PAPER_GH_GAIN_PCT = 51.08


def training_eval(cfg: dict[str, Any]) -> dict[str, Any]:
    """Executor task: DRL, PS2, PS1, oracle at 25 % of each type -> mean of every metric."""
    rng = np.random.default_rng(cfg["seed"])
    types = sample_types(rng, cfg["sequences"], cfg["n_veh"], Penetration())
    res = evaluate_policies(
        types, cfg["policies"], TopologyConfig(**cfg["topology"]), cfg["v_e"], RewardConfig(),
        cfg.get("policy_file"),
    )
    return {
        pol: {k: float(np.nanmean(v)) for k, v in d.items()} for pol, d in res.items()
    }


def policy_ve_spec(pfile: str | Path | None) -> VeSpec | None:
    """The v_e the policy was trained on (one speed or a range), from its sidecar."""
    trained = resolve_policy(pfile).trained_on if pfile is not None else None
    return trained.v_e if trained is not None else None


def policy_v_e(pfile: str | Path | None) -> float | None:
    """The v_e of the policy's training table: its one training speed, or the low end of its
    training range (the paper's 20 m/s for the generalists); None if not recorded."""
    spec = policy_ve_spec(pfile)
    return None if spec is None else spec.bounds[0]


def run_training_eval(
    out_dir: Path, policy: str | None, opts: ExecOptions, sequences: int = 200, seed: int = 0,
    v_e: float | None = None, n_veh: int = 1000,
) -> dict[str, Any]:
    """The training-result table at 25 % of each type; v_e None = the policy's own v_e
    (from its sidecar), else 20 m/s."""
    # the training table is on the paper's model
    kept, notes, pfile = drl_policy(("drl", "ps2", "ps1", "oracle"), policy, "paper")
    spec = policy_ve_spec(pfile)  # loaded once: the table's default v_e and the report's text
    if v_e is None:
        v_e = spec.bounds[0] if spec is not None else V_E_DEFAULT_MS
    if not (np.isfinite(v_e) and v_e > 0):
        raise ValueError(f"v_e (alias v_ref): must be > 0 m/s, got {v_e}")
    cfg: dict[str, Any] = {
        "seed": seed, "sequences": sequences, "n_veh": n_veh, "v_e": v_e,
        "policies": list(kept), "topology": topo_dict(TopologyConfig()),
        "code_sha256": code_sha256(ANALYTIC_CODE),
    }
    if pfile is not None:
        cfg["policy_file"] = pfile
        cfg["policy_identity"] = policy_identity(pfile)
    rep = run_tasks([Task(TASK_FN, cfg)], Path(out_dir) / "cache", opts)
    side = read_sidecar(paths(pfile)[1]) if pfile is not None else {}
    out = {
        "experiment": "training_eval", "config": cfg, "notes": notes, "metrics": rep.results[0],
        "policy_file": pfile, "policy_sidecar": side,
        "policy_trained_v_e": spec.describe() if spec is not None else None,
    }
    write_json(Path(out_dir) / "training_eval" / "summary.json", out)
    return out


# --------------------------------------------------------------------------- report


def _load(path: Path) -> dict[str, Any] | None:
    try:
        return json.loads(Path(path).read_text())
    except (OSError, json.JSONDecodeError):
        return None


def _finite(v: Any) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool) and bool(np.isfinite(v))


def _f(v: Any, fmt: str = ".4g") -> str:
    if v is None or (isinstance(v, float) and not np.isfinite(v)):
        return "–"
    return format(float(v), fmt)


def _gap(ours: Any, paper: Any, fmt: str = "+.3g") -> str:
    if ours is None or paper is None:
        return "–"
    try:
        o, p = float(ours), float(paper)
    except (TypeError, ValueError):
        return "–"
    return format(o - p, fmt) if np.isfinite(o) else "–"


def _rel(a: float | None, b: float | None, use_abs: bool = False) -> float | None:
    if a is None or b is None or not b:
        return None
    return (a - b) / (abs(b) if use_abs else b) * 100.0


def _table(header: list[str], rows: list[list[str]]) -> str:
    out = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    out += ["| " + " | ".join(r) + " |" for r in rows]
    return "\n".join(out) + "\n"


def _img(out: Path, rel: str, alt: str) -> str:
    return f"![{alt}]({rel})\n" if (out / rel).is_file() else f"*(figure {rel} missing)*\n"


def _not_run(out: Path, name: str) -> str:
    """'not run' plus the reason ``experiment all`` recorded, if any."""
    meta = _load(out / "all_summary.json") or {}
    why = (meta.get("notes") or {}).get(name) or []
    return "\n*not run*" + (f": {'; '.join(why)}" if why else "") + "\n"


def _shown(path: str | None, out: Path) -> str | None:
    """A file named in the report: relative to the report's folder (no machine path)."""
    if not path:
        return path
    return os.path.relpath(Path(path).resolve(), Path(out).resolve())


def section_training(out: Path) -> str:
    s = _load(out / "training_eval" / "summary.json")
    lines = ["## 1. Training result (SPEC §7, 25 % of each type)\n"]
    if s is None:
        return lines[0] + "\n*not run*\n"
    m = s["metrics"]
    cfg = s["config"]
    lines.append(
        f"{cfg['sequences']} random sequences of N = {cfg['n_veh']} at v_e = {cfg['v_e']} m/s "
        f"(seed {cfg['seed']}); policy `{_shown(s.get('policy_file'), out)}`"
        + (f" (trained on v_e = {s['policy_trained_v_e']})" if s.get("policy_trained_v_e")
           else "") + ". "
        "% = change of DRL vs PS2 (G_h: vs |PS2|).\n"
    )
    for n in s.get("notes", []):
        lines.append(f"> note: {n}\n")
    rows = []
    drl, ps2 = m.get("drl"), m.get("ps2", {})
    for key, label, p_drl, p_ps2, p_pct in PAPER_TRAINING:
        o_drl = drl.get(key) if drl else None
        o_ps2 = ps2.get(key)
        o_pct = _rel(o_drl, o_ps2, use_abs=key == "gh") if key != "reward" else None
        rows.append([
            label, _f(p_drl), _f(o_drl), _gap(o_drl, p_drl), _f(p_ps2), _f(o_ps2),
            _f(p_pct, "+.3g") if p_pct is not None else "–",
            _f(o_pct, "+.3g") if o_pct is not None else "–", _gap(o_pct, p_pct),
        ])
    lines.append(_table(
        ["quantity", "paper DRL", "our DRL", "gap", "paper PS2", "our PS2", "paper %",
         "our %", "gap [pp]"], rows,
    ))
    if "oracle" in m:
        o = m["oracle"]
        lines.append(
            f"\nOracle (exact optimum of the reward over all join decisions, the ceiling for any "
            f"policy): reward {_f(o.get('reward'))} %, capacity {_f(o.get('capacity'))} veh/h, "
            f"G_h {_f(o.get('gh'))} (paper's DRL reward: 23.30 %). Where the oracle is below "
            "the paper's figure, that part of the gap comes from the metric definitions, not "
            "from training.\n"
        )
    lines.append(
        "\nNote: the paper's 23.30 % reward equals r_cap + r_stab = -4.6 + 27.9, i.e. weights 1, "
        "not the stated 0.5 (found by the oracle study, docs/oracle.md); our reward uses the "
        "stated 0.5.\n"
    )
    side = s.get("policy_sidecar") or {}
    if side:
        keep = {k: v for k, v in side.items() if not isinstance(v, dict | list)}
        tr = side.get("training") if isinstance(side.get("training"), dict) else {}
        keep |= {f"training.{k}": v for k, v in tr.items() if not isinstance(v, dict | list)}
        lines.append("\nPolicy sidecar: " + ", ".join(f"{k} = {v}" for k, v in keep.items()
                                                   if k not in ("format", "weights_file")) + "\n")
    return "\n".join(lines)


def section_generalization(out: Path) -> str:
    s = _load(out / "generalization" / "summary.json")
    head = "## 2. Generalization (SPEC §8.1, Fig. 6)\n"
    if s is None:
        return head + _not_run(out, "generalization")
    c = s["config"]
    h = s["headline"]
    ex = s["executor"]
    lines = [head, (
        f"{c['trials']} trials, N = {c['n_veh']}, P_CAV = P_CHV ~ U[0, {c['p_max']}], "
        f"v_e = {c['v_e']} m/s, seed {c['seed']}; strategies: {', '.join(c['policies'])}. "
        f"Wall time {s['wall_s']['total']:.1f} s on {ex['workers']} workers"
        + (f" (Ray {ex['ray']})" if ex.get("ray") else "")
        + f" ({ex['computed']} tasks computed, {ex['cached']} from cache).\n"
    )]
    for n in s.get("notes", []):
        lines.append(f"> note: {n}\n")
    cps = s.get("cpu_s_by_policy") or {}
    if cps:
        tot = sum(cps.values())
        lines.append(
            f"CPU time summed over tasks: {tot:.1f} s (" + ", ".join(
                f"{k} {v:.1f} s" for k, v in cps.items()) + f"), i.e. {tot / 2:.1f} s of wall "
            "time on 2 unloaded cores; the 1-min load average during the run was "
            f"{_f(s.get('load_avg_1min'), '.1f')}.\n")
    rows = []
    for ref in ("ps2", "ps1"):
        k = f"gh_gain_drl_vs_{ref}_pct"
        rows.append([f"G_h gain of DRL vs {ref.upper()}, P_CAV > 0.1 (mean of per-trial %)",
                     _f(PAPER_GH_GAIN_PCT), _f(h.get(k)), _gap(h.get(k), PAPER_GH_GAIN_PCT)])
        k2 = f"gh_gain_of_means_drl_vs_{ref}_pct"
        rows.append([f"G_h gain of DRL vs {ref.upper()}, P_CAV > 0.1 (% of the means)",
                     _f(PAPER_GH_GAIN_PCT), _f(h.get(k2)), _gap(h.get(k2), PAPER_GH_GAIN_PCT)])
    if "oracle" in c["policies"]:
        k = "gh_gain_oracle_vs_ps2_pct"
        rows.append(["G_h gain of the oracle vs PS2, P_CAV > 0.1", "–", _f(h.get(k)), "–"])
    lines.append(_table(["quantity", "paper", "ours", "gap [pp]"], rows))
    mean_rows = []
    for pol in c["policies"]:
        mean_rows.append([pol.upper() if pol != "oracle" else "oracle"] + [
            _f(h.get(f"{pol}.{m}.mean_all")) for m in
            ("reward", "capacity", "gh", "mean_size", "max_size", "n_platoons")
        ])
    lines.append("\nMeans over all trials:\n")
    lines.append(_table(["strategy", "reward [%]", "capacity [veh/h]", "G_h", "mean size",
                         "max size", "platoons"], mean_rows))
    lines += generalization_words(h, c)
    lines.append("\n" + _img(out, "generalization/fig6_generalization.png", "Fig. 6"))
    return "\n".join(lines)


def generalization_words(h: dict[str, Any], c: dict[str, Any]) -> list[str]:
    """What the generalization numbers say, in words: penalty, capacity limit, noise."""
    out = []
    ci = h.get("gh_gain_drl_vs_ps2_pct_ci")
    if ci and ci.get("n"):
        lo, hi = ci["lo"], ci["hi"]
        sig = not (lo <= 0 <= hi)
        out.append(
            f"\n**G_h gain of DRL vs PS2** (P_CAV > 0.1, mean of per-trial %): "
            f"{_f(ci['mean'], '+.3g')} % (95 % t CI [{_f(lo, '+.3g')}, {_f(hi, '+.3g')}], "
            f"n = {ci['n']} trials): "
            + ("significantly different from 0." if sig else "within noise (the CI holds 0).")
            + f" The paper claims {PAPER_GH_GAIN_PCT:+.2f} %.\n")
    pen = h.get("drl_penalty")
    if pen and pen.get("bands"):
        thr = pen["threshold_pct"]
        rows = [[f"[{b['p_cav_lo']:.1f}, {b['p_cav_hi']:.1f})", str(b["trials"]),
                 f"{100 * b['share_penalised']:.0f} %",
                 _ci(b["reward"]), _ci(b["gh_gain_vs_ps2_pct"])] for b in pen["bands"]]
        start = pen.get("mostly_penalised_from")
        worst = [b for b in pen["bands"] if b["share_penalised"] > 0.5]
        if start is not None:
            out.append(
                f"\n**Where the DRL is penalised:** from P_CAV ≈ {start:.1f} on, DRL loses more "
                f"than the {thr:g} % capacity limit against PS2 on most trials (the reward's "
                "penalty fires: "
                + ", ".join(f"{100 * b['share_penalised']:.0f} % of trials in "
                            f"[{b['p_cav_lo']:.1f}, {b['p_cav_hi']:.1f})" for b in worst)
                + "), so its mean reward there is negative: it is worse than PS2 by the "
                "paper's own objective.\n")
        else:
            out.append(f"\n**Penalty:** in no P_CAV band does DRL lose more than {thr:g} % "
                       "capacity on most trials.\n")
        out.append(_table(["P_CAV band", "trials", f"DRL penalised (capacity loss > {thr:g} %)",
                           "DRL reward [%] (95 % CI)", "DRL G_h gain vs PS2 [%] (95 % CI)"],
                          rows))
    bo = h.get("drl_gh_beyond_oracle")
    if bo and bo.get("trials"):
        share = bo.get("share_violating") or 0.0
        thr_pct, k = bo["threshold_pct"], bo["of_which_capacity_loss_beyond_limit"]
        head = ("Gains beyond the oracle break the capacity constraint" if share >= 0.5
                else "Gains beyond the oracle's G_h")
        tail = ("i.e. that G_h gain is bought by violating the constraint, not by better "
                "platooning" if share >= 0.5 else
                "none breaks the constraint; there DRL gives up more capacity for G_h than the "
                "reward optimum does (its reward is lower than the oracle's)" if not k else
                f"those ({100 * share:.0f} %) buy G_h by violating the constraint; on the rest "
                f"DRL stays within the limit and gives up more capacity for G_h than the reward "
                f"optimum does (its reward is lower than the oracle's there)")
        out.append(
            f"\n**{head}:** on {bo['trials']} trials DRL's G_h exceeds the oracle's (the reward "
            f"optimum, which respects the {thr_pct:g} % capacity limit); on {k} of them "
            f"({100 * share:.0f} %) DRL loses more than {thr_pct:g} % capacity: {tail}.\n")
    elif bo is not None:
        out.append("\nDRL's G_h never exceeds the oracle's.\n")
    return out


def _ci(d: dict[str, Any]) -> str:
    if not d or not _finite(d.get("mean")):
        return "–"
    h = d.get("half")
    return f"{d['mean']:+.3g}" + (f" ± {h:.2g}" if _finite(h) else "")


def section_disturbance(out: Path) -> str:
    s = _load(out / "disturbance" / "summary.json")
    head = "## 3. Disturbance, safety, energy and emissions (SPEC §8.2-8.4, Fig. 7)\n"
    if s is None:
        return head + _not_run(out, "disturbance")
    c = s["config"]
    ex = s["executor"]
    if "design" not in s:
        return head + "\n*outputs of an older platoonctl (one run per point, no CIs): rerun " \
            "`platoonctl experiment disturbance`*\n"
    by_dyn = s.get("policy_by_dynamics") or {}
    if len({v["identity"] for v in by_dyn.values()}) > 1:  # each dynamics its own generalist
        pol = "DRL policy per dynamics: " + ", ".join(
            f"{d} `{v['file']}` (profile {v['model_profile']}, identity {v['identity'][:12]})"
            for d, v in by_dyn.items()) + "; "
    else:
        pol = (f"policy file `{Path(s['policy_file']).name}` (identity "
               f"{str(s.get('policy_identity'))[:12]}); " if s.get("policy_file") else "")
    lines = [head, (
        f"Dynamics {', '.join(c['dynamics'])}; P_CAV {', '.join(str(p) for p in c['penetrations'])}; "
        f"strategies {', '.join(c['policies'])}; {pol}end "
        + (f"{c['end_s']:g} s" if c["end_s"] else "as in the scenario") + ". "
        + s["design"] + f" Grid wall time {s['wall_s']['total']:.1f} s on {ex['workers']} "
        f"workers ({ex['computed']} tasks computed, {ex['cached']} from cache).\n"
    )]
    for n in s.get("notes", []):
        lines.append(f"> note: {n}\n")
    for dyn in c["dynamics"]:
        tab = s["headline"][dyn]
        lines.append(f"\n### {dyn} dynamics\n")
        lines += _claims_table(tab.get("claims") or [])
        lines += _claims_words(tab.get("claims") or [])
        if tab.get("findings"):
            lines.append("\n**All penetrations** (every metric family; significant = paired "
                         "t-test p < 0.05 over replications):\n")
            lines += [f"- {f}" for f in tab["findings"]]
            lines.append("")
            lines += _capacity_link(out, c["penetrations"])
        lines += _flag_lines(tab["events"])
        ev = [e for e in tab["events"] if e["strategy"] == "ps1"]
        if ev:
            rows = [[f"{e['p_cav']:g}", _f(e["paper_recovery_s"]),
                     f"{_f(e['recovery_noise_s.mean'])} ± {_f(e['recovery_noise_s.ci'], '.2g')}"
                     f" ({e['recovered_noise_band']}/{e['replications']})",
                     f"{e['recovered_tol']}/{e['replications']}"] for e in ev]
            lines.append("PS1 recovery time [s] (ours: back within the pre-disturbance band "
                         "for 10 s, mean ± 95 % CI over the recovered replications; the "
                         "0.1 m/s rule cannot hold with noisy drivers):\n")
            lines.append(_table(["P_CAV", "paper", "ours (band)", "recovered (0.1 m/s rule)"],
                                rows))
        if tab.get("predicted"):
            from platoonctl.experiments import dist_predict

            lines.append(dist_predict.markdown(tab["predicted"], dyn))
        if tab.get("reward") or tab.get("reward_note"):
            from platoonctl.experiments.dist_tables import reward_markdown

            lines.append(reward_markdown(tab.get("reward") or [], dyn, tab.get("reward_note")))
        lines.append(f"\nFull tables (every penetration, peak and integrated, all vehicles and "
                     f"leader-excluded, string amplification): "
                     f"[tables_{dyn}.md](disturbance/tables_{dyn}.md).\n")
        files = s["files"][dyn]
        for key, alt in (("fig7", "Fig. 7 speed heatmaps"), ("ttci_mean", "average TTCI"),
                         ("ttci_max", "maximum TTCI"), ("speed_sd", "speed SD"),
                         ("fuel", "fuel"), ("co2", "CO2"), ("nox", "NOx"),
                         ("amplification", "string amplification"),
                         ("events", "recovery, collisions, emergency brakings")):
            if key in files:
                lines.append(_img(out, f"disturbance/{files[key]}", alt))
    return "\n".join(lines)


def _flag_lines(events: list[dict]) -> list[str]:
    """The cells with safety-flagged runs (close gap, standstill, law override), or that none
    is; nothing for a grid analysed before the flags existed."""
    from platoonctl.experiments.dist_tables import LABEL, flag_cell

    known = [e for e in events if _finite(e.get("flagged_runs"))]
    if not known:
        return []
    bad = [e for e in known if e["flagged_runs"]]
    if not bad:
        return ["No run of the grid has a safety flag (docs/metrics.md, Safety flags).\n"]
    cells = "; ".join(f"P_CAV {e['p_cav']:g} {LABEL[e['strategy']]} {flag_cell(e)} of "
                      f"{e['replications']}" for e in bad)
    return [f"**Safety-flagged runs** (docs/metrics.md, Safety flags; their cells' means "
            f"include them): {cells}.\n"]


def _capacity_link(out: Path, pens: list[float]) -> list[str]:
    """Tie the SUMO gains to the capacity limit the generalization found DRL breaking."""
    g = _load(out / "generalization" / "summary.json") or {}
    pen = (g.get("headline") or {}).get("drl_penalty") or {}
    start = pen.get("mostly_penalised_from")
    if start is None:
        return []
    hi = [p for p in pens if p >= start - 1e-9]
    if not hi:
        return []
    return [
        f"At P_CAV ≥ {start:.1f} ({', '.join(f'{p:g}' for p in hi)} here) the analytic "
        f"evaluation (§2) finds the DRL losing more than the {pen['threshold_pct']:g} % "
        "capacity limit against PS2 on most trials: any safety or emission gain there is "
        "bought with capacity the paper's reward forbids, not a free improvement.\n"]


def _pct_cell(d: dict[str, Any] | None) -> list[str]:
    if not d:
        return ["–"] * 5
    ci = (f"{d['pct']:+.2f} % [{d['lo']:+.2f}, {d['hi']:+.2f}]" if _finite(d.get("lo"))
          else _f(d.get("pct"), "+.2f"))
    p = d.get("p")
    ps = "–" if not _finite(p) else ("< 1e-4" if p < 1e-4 else f"{p:.3g}")
    return [d["drl"], d["ref"], ci, ps, d["verdict"]]


def _claims_table(claims: list[dict[str, Any]]) -> list[str]:
    if not claims:
        return ["\n*DRL or P_CAV = 0.1 not in the grid: no paper claims to compare.*\n"]
    rows = []
    for r in claims:
        ref = r["ref"].upper()
        rows.append([f"{r['quantity']}, DRL vs {ref}", f"{r['paper_pct']:+.2f}",
                     *_pct_cell(r.get("peak")), *_pct_cell(r.get("peak_x"))])
    return [
        "\nThe paper's peak claims at P_CAV = 0.1. Values: mean ± 95 % CI over replications; "
        "% of the means with the 95 % CI of the paired difference; p: paired t-test.\n",
        _table(["claim", "paper %", "DRL", "ref", "our %", "p", "verdict",
                "DRL (excl.)", "ref (excl.)", "our % (excl.)", "p (excl.)", "verdict (excl.)"],
               rows),
    ]


def _claims_words(claims: list[dict[str, Any]]) -> list[str]:
    """One sentence per claim: the paper's, then ours with its verdict, in words."""
    out = []
    for r in claims:
        name = r["quantity"].split(" [")[0]
        ref = r["ref"].upper()
        words = f"- Paper: DRL lowers the {name} by {abs(r['paper_pct']):.2f} % vs {ref}. Ours: "
        parts = []
        for fam, what in (("peak", "paper's metric"), ("peak_x", "leader-excluded"),
                          ("int_x", "leader-excluded, integrated")):
            d = r.get(fam)
            if not d or not _finite(d.get("pct")):
                continue
            v = d["verdict"]
            if v == "significant":
                how = ("significantly lower" if d["pct"] < 0 else
                       "significantly higher (DRL is worse)")
                parts.append(f"{what} {d['pct']:+.2f} %, {how}")
            elif v == "identical":
                parts.append(f"{what}: identical runs (DRL forms the same platoons as {ref})")
            elif not _finite(d.get("p")):
                parts.append(f"{what} {d['pct']:+.2f} % (one replication: no test)")
            else:
                parts.append(f"{what} {d['pct']:+.2f} %, within noise (p {d['p']:.2g})")
        out.append(words + ("; ".join(parts) or "not measured") + ".")
    return (["\n**In words:**\n", *out, ""] if out else [])


def section_sensitivity(out: Path) -> str:
    s = _load(out / "sensitivity" / "summary.json")
    head = "## 4. Sensitivity to v_e and l_max (SPEC §6)\n"
    if s is None:
        return head + _not_run(out, "sensitivity")
    c = s["config"]
    h = s["headline"]
    lines = [head, (
        f"{c['sequences']} sequences of N = {c['n_veh']} at 25 % of each type (the same at "
        f"every point). SPEC §6's reference calculation: best reward over PS2 close to 0 at "
        "v_e = 20 m/s and a few % at 21-21.5 m/s.\n"
    )]
    rows = []
    for pol in c["policies"]:
        if f"{pol}_best_reward_pct" in h:
            rows.append([pol, _f(h.get(f"{pol}_reward_at_v_e_20_pct")),
                         _f(h.get(f"{pol}_best_reward_pct")),
                         _f(h.get(f"{pol}_best_reward_at_v_e"))])
    if rows:
        lines.append(_table(["strategy", "reward at v_e = 20 [%]", "best reward [%]",
                             "at v_e [m/s]"], rows))
    roots = h.get("v_e_where_ps2_gh_equals_paper")
    if roots is not None:
        lines.append(
            "\nv_e at which our PS2 G_h equals the paper's -2.15: "
            + (", ".join(f"{r:.3f} m/s" for r in roots) if roots else "none in [15, 25] m/s")
            + " (the paper does not state v_e; see docs/oracle.md for the full v_e study).\n"
        )
    lines.append("\n" + _img(out, "sensitivity/fig_sensitivity.png", "sensitivity"))
    return "\n".join(lines)


def write_report(out_dir: str | Path, policy: str | None = None,
                 opts: ExecOptions | None = None, wall: dict[str, float] | None = None,
                 run_eval: bool = True, v_e: float | None = None) -> Path:
    """Write OUT/report.md from what OUT holds (runs the small training evaluation if needed).

    ``v_e`` of the training-result table: None = the policy's own v_e from its sidecar."""
    out = Path(out_dir)
    if not out.is_dir():
        raise ValueError(f"out: directory not found: {out}")
    if run_eval:  # the training-result rows (a cached task, cheap)
        run_training_eval(out, policy, opts or ExecOptions(workers=1, progress=False),
                          v_e=v_e)
    env = environment()
    parts = [
        "# platoonctl: reproduction of the paper's evaluation\n",
        f"Generated {time.strftime('%Y-%m-%d %H:%M:%S %Z')} from the outputs in this folder; git commit "
        f"`{env['git_commit'][:12] or 'unknown'}`, Python {env['python']}, numpy {env['numpy']}. "
        "Every number below is read from the experiment outputs next to this file; "
        "\"gap\" = ours - paper.\n",
    ]
    if wall:
        parts.append("Wall times [s]: " + ", ".join(f"{k} {v:.1f}" for k, v in wall.items()) + ".\n")
    parts += [section_training(out), section_generalization(out), section_disturbance(out),
              section_sensitivity(out)]
    path = out / "report.md"
    atomic.write_text(path, "\n".join(parts))
    return path
