"""OUT/report.md: every headline number of the paper (SPEC §7-8) beside ours, figures embedded.

Reads the summary.json files the experiments wrote (any subset), plus a small training-result
evaluation of the DRL policy at 25 % of each type (an executor task, cached like the rest).
Gap = ours - paper, in the unit of the row (percentage points for % rows).
"""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Any

import numpy as np

from platoonctl.core import Penetration, RewardConfig, TopologyConfig, sample_types
from platoonctl.experiments.common import (
    environment,
    file_sha256,
    find_policy,
    topo_dict,
    write_json,
)
from platoonctl.experiments.executor import ExecOptions, Task, atomic_write_text, run_tasks
from platoonctl.experiments.generalization import evaluate_policies, resolve_policies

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
        types, cfg["policies"], TopologyConfig(**cfg["topology"]), cfg["v_ref"], RewardConfig(),
        cfg.get("policy_file"),
    )
    return {
        pol: {k: float(np.nanmean(v)) for k, v in d.items()} for pol, d in res.items()
    }


def run_training_eval(
    out_dir: Path, policy: str | None, opts: ExecOptions, sequences: int = 200, seed: int = 0,
    v_ref: float = 20.0, n_veh: int = 1000,
) -> dict[str, Any]:
    pfile = find_policy(policy)
    kept, notes = resolve_policies(("drl", "ps2", "ps1", "oracle"), str(pfile) if pfile else None)
    cfg: dict[str, Any] = {
        "seed": seed, "sequences": sequences, "n_veh": n_veh, "v_ref": v_ref,
        "policies": list(kept), "topology": topo_dict(TopologyConfig()),
    }
    if "drl" in kept and pfile is not None:
        cfg["policy_file"] = str(pfile)
        cfg["policy_sha256"] = file_sha256(pfile)
    rep = run_tasks([Task(TASK_FN, cfg)], Path(out_dir) / "cache", opts)
    side: dict[str, Any] = {}
    if pfile is not None and pfile.with_suffix(".json").is_file():
        try:
            side = json.loads(pfile.with_suffix(".json").read_text())
        except (OSError, json.JSONDecodeError):
            side = {}
    out = {
        "experiment": "training_eval", "config": cfg, "notes": notes, "metrics": rep.results[0],
        "policy_file": str(pfile) if pfile else None, "policy_sidecar": side,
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


def section_training(out: Path) -> str:
    s = _load(out / "training_eval" / "summary.json")
    lines = ["## 1. Training result (SPEC §7, 25 % of each type)\n"]
    if s is None:
        return lines[0] + "\n*not run*\n"
    m = s["metrics"]
    cfg = s["config"]
    lines.append(
        f"{cfg['sequences']} random sequences of N = {cfg['n_veh']} at v_e = {cfg['v_ref']} m/s "
        f"(seed {cfg['seed']}); policy `{s.get('policy_file')}`. "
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
        f"v_e = {c['v_ref']} m/s, seed {c['seed']}; strategies: {', '.join(c['policies'])}. "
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
    lines.append("\n" + _img(out, "generalization/fig6_generalization.png", "Fig. 6"))
    return "\n".join(lines)


def section_disturbance(out: Path) -> str:
    s = _load(out / "disturbance" / "summary.json")
    head = "## 3. Disturbance, safety, energy and emissions (SPEC §8.2-8.4, Fig. 7)\n"
    if s is None:
        return head + _not_run(out, "disturbance")
    c = s["config"]
    ex = s["executor"]
    lines = [head, (
        f"Dynamics {', '.join(c['dynamics'])}; P_CAV {', '.join(str(p) for p in c['penetrations'])}; "
        f"strategies {', '.join(c['policies'])}; end "
        + (f"{c['end_s']:g} s" if c["end_s"] else "as in the scenario") + ". "
        f"Grid wall time {s['wall_s']['total']:.1f} s on {ex['workers']} workers "
        f"({ex['computed']} runs computed, {ex['cached']} from cache).\n"
    )]
    for n in s.get("notes", []):
        lines.append(f"> note: {n}\n")
    for dyn in c["dynamics"]:
        tab = s["headline"][dyn]
        lines.append(f"\n### {dyn} dynamics\n")
        ev = [e for e in tab["events"] if e["strategy"] == "ps1"]
        if ev:
            rows = [[f"{e['p_cav']:g}", _f(e["paper_recovery_s"]),
                     _f(e["recovery_s"]) if e["recovery_s"] is not None
                     else f"> {_f(e['window_s'])}",
                     _gap(e["recovery_s"], e["paper_recovery_s"], "+.0f")] for e in ev]
            lines.append("PS1 recovery time [s]:\n")
            lines.append(_table(["P_CAV", "paper", "ours", "gap [s]"], rows))
        pk = [r for r in tab["peaks"] if np.isclose(r["p_cav"], 0.1)]
        if pk and any("drl_vs_ps1_pct" in r or "drl_vs_ps2_pct" in r for r in pk):
            rows = []
            for r in pk:
                for ref in ("ps1", "ps2"):
                    if f"drl_vs_{ref}_pct" not in r:
                        continue
                    paper = r.get(f"paper_drl_vs_{ref}_pct")
                    if not _finite(paper):  # the paper gives no figure for this row
                        continue
                    rows.append([f"{r['quantity']}, DRL vs {ref.upper()}", _f(paper, "+.2f"),
                                 _f(r[f"drl_vs_{ref}_pct"], "+.2f"),
                                 _gap(r[f"drl_vs_{ref}_pct"], paper, "+.2f")])
            lines.append("\nPeak values at P_CAV = 0.1, % change of DRL (negative = reduction):\n")
            lines.append(_table(["quantity", "paper %", "our %", "gap [pp]"], rows))
        elif pk:
            lines.append("\n*DRL not in the grid: no % reductions.*\n")
        lines.append(f"\nFull tables: [tables_{dyn}.md](disturbance/tables_{dyn}.md).\n")
        files = s["files"][dyn]
        for key, alt in (("fig7", "Fig. 7 speed heatmaps"), ("ttci_mean", "average TTCI"),
                         ("ttci_max", "maximum TTCI"), ("speed_sd", "speed SD"),
                         ("fuel", "fuel"), ("co2", "CO2"), ("nox", "NOx"),
                         ("events", "recovery, collisions, emergency brakings")):
            if key in files:
                lines.append(_img(out, f"disturbance/{files[key]}", alt))
    return "\n".join(lines)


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
                 run_eval: bool = True) -> Path:
    """Write OUT/report.md from what OUT holds (runs the small training evaluation if needed)."""
    out = Path(out_dir)
    if not out.is_dir():
        raise ValueError(f"out: directory not found: {out}")
    if run_eval:  # the training-result rows (a cached task, cheap)
        run_training_eval(out, policy, opts or ExecOptions(workers=1, progress=False))
    env = environment()
    parts = [
        "# platoonctl: reproduction of the paper's evaluation\n",
        f"Generated {time.strftime('%Y-%m-%d %H:%M:%S %Z')} from `{out}`; git commit "
        f"`{env['git_commit'][:12] or 'unknown'}`, Python {env['python']}, numpy {env['numpy']}. "
        "Every number below is read from the experiment outputs next to this file; "
        "\"gap\" = ours - paper.\n",
    ]
    if wall:
        parts.append("Wall times [s]: " + ", ".join(f"{k} {v:.1f}" for k, v in wall.items()) + ".\n")
    parts += [section_training(out), section_generalization(out), section_disturbance(out),
              section_sensitivity(out)]
    path = out / "report.md"
    atomic_write_text(path, "\n".join(parts))
    return path
