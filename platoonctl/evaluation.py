"""Held-out evaluation of trained policies (what ``platoonctl evaluate`` computes and writes):
the chosen policy vs PS2, PS1 and the oracle on the reporting stream, its tables, CSVs and
evaluation.json, and the record in the policy's sidecar.  ``platoonctl.commands.evaluate`` is
its command line."""

from __future__ import annotations

import csv
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, NamedTuple

import numpy as np

from platoonctl.atomic import replacing
from platoonctl.core.profile import ModelProfile, resolve_profile
from platoonctl.core.speeds import V_E_DEFAULT_MS
from platoonctl.tables import num, table

if TYPE_CHECKING:
    from platoonctl.policy.base import Policy
    from platoonctl.train.evaluation import EvalSetting

#: reported sequences come from SeedSequence([seed, EVAL_STREAM]); training draws from
#: default_rng(seed) directly, so the two never share a stream; threshold and variant choices
#: use the selection stream SeedSequence([selection_seed, SELECT_STREAM])
EVAL_STREAM = 0xE7A1
SELECT_STREAM = 0x5E1EC7

LABELS = {
    "reward": "reward [pts]",
    "r_capacity": "r_capacity [%]",
    "r_stability": "r_stability [%]",
    "r_penalty": "r_penalty",
    "capacity": "capacity [veh/h]",
    "gh": "G_h [-]",
    "mean_size": "mean platoon size",
    "max_size": "max platoon size",
    "n_platoons": "platoons (size>=2)",
}
PCT = ("capacity", "gh", "mean_size", "max_size", "n_platoons")


@dataclass(frozen=True)
class EvaluateConfig:
    """What one ``evaluate`` computes, validated once (``platoonctl evaluate``'s options; the
    command builds it with ``from_options``).  ``model`` is the profile as the user gave it,
    ``profile`` the one it resolves to (resolved once, here)."""

    policy: tuple[str, ...] = ("drl",)  # shipped names or files; several = choose one
    seeds: int = 200  # reporting sequences per v_e and mix
    seed: int = 0  # reporting stream seed
    selection_seed: int = 1
    selection_seeds: int = 64  # selection sequences per v_e and mix
    v_e: tuple[float, ...] | None = None  # None: 20, or the sweep's speeds [m/s]
    p_cav: tuple[float, ...] | None = None
    mix: tuple[str, ...] = ()
    mix_sweep: bool = False
    sweep_per_p: int = 56
    sweep_dirichlet: int = 50
    tune_threshold: bool = False
    n: int = 1000  # vehicles per sequence (per lane)
    lanes: int = 1  # lanes of a road (independent lanes; road sums, ``EvalSetting.lanes``)
    rounds: int | None = None  # None: the policy's training rounds
    oracle: bool = True
    model: str = "paper"
    sampled: bool = False
    out: str | None = None
    overwrite: bool = False
    record: bool = False
    profile: ModelProfile = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        if self.rounds is not None and self.rounds < 1:
            raise ValueError(f"rounds: need at least 1 decision round, got {self.rounds}")
        for k in ("seeds", "selection_seeds"):
            if getattr(self, k) < 1:
                raise ValueError(f"{k}: need at least 1, got {getattr(self, k)}")
        if self.n < 2:
            raise ValueError(f"n: need at least 2 vehicles, got {self.n}")
        if self.lanes < 1:
            raise ValueError(f"lanes: need at least 1, got {self.lanes}")
        if self.lanes > 1 and self.mix_sweep:
            raise ValueError("lanes: --mix-sweep evaluates one-lane sequences only (its "
                             "Dirichlet mixes are one sequence each); give --mix / --p-cav")
        if self.v_e is not None and not self.v_e:
            raise ValueError("v_e (alias v_ref): empty list of operating speeds")
        prof = resolve_profile(self.model or "paper")  # a bad --model fails here, before work
        object.__setattr__(self, "profile", prof)
        from platoonctl.core.analytic_metrics import MetricConfig

        for v in self.v_e or ():
            MetricConfig(v, profile=None if prof.analytic else prof)
        if self.mix_sweep and (self.sweep_per_p < 0 or self.sweep_dirichlet < 0
                               or self.sweep_per_p + self.sweep_dirichlet < 1):
            raise ValueError("sweep: need --sweep-per-p and --sweep-dirichlet >= 0, not both 0")
        if self.mix_sweep and (self.mix or self.p_cav):
            raise ValueError("mix_sweep: give either --mix-sweep or --mix / --p-cav, not both")
        if not self.mix_sweep:
            mixes(self)  # validates every --mix / --p-cav before any work

    @classmethod
    def from_options(cls, ns: object) -> EvaluateConfig:
        """From ``platoonctl evaluate``'s parsed options (an argparse namespace)."""
        g = vars(ns)

        def tup(x: list | None) -> tuple | None:
            return None if x is None else tuple(x)

        return cls(policy=tuple(g["policy"]), seeds=g["seeds"], seed=g["seed"],
                   selection_seed=g["selection_seed"], selection_seeds=g["selection_seeds"],
                   v_e=tup(g["v_e"]), p_cav=tup(g["p_cav"]), mix=tuple(g["mix"]),
                   mix_sweep=g["mix_sweep"], sweep_per_p=g["sweep_per_p"],
                   sweep_dirichlet=g["sweep_dirichlet"], tune_threshold=g["tune_threshold"],
                   n=g["n"], lanes=g.get("lanes", 1), rounds=g["rounds"], oracle=not g["no_oracle"],
                   model=g.get("model") or "paper", sampled=g["sampled"], out=g["out"],
                   overwrite=g["overwrite"], record=g["record"])

    @property
    def dynamics(self) -> str:
        """The dynamics the evaluated profile describes ("paper" or "sumo")."""
        from platoonctl.policy.trained_on import profile_dynamics

        return profile_dynamics(self.profile)


def mixes(cfg: EvaluateConfig) -> list[tuple[str, np.ndarray]]:
    from platoonctl.core.sampling import Penetration
    from platoonctl.train.distribution import parse_mix

    pcs = cfg.p_cav if cfg.p_cav is not None else ([] if cfg.mix else [0.25])
    out = [(f"p={pc:g}", Penetration.paper(pc).as_array()) for pc in pcs]
    for m in cfg.mix:
        sh = parse_mix(m)
        out.append(("mix=" + ",".join(f"{x:g}" for x in sh), np.array(sh)))
    return out


def _cells(cfg: EvaluateConfig, selection: bool, v_list: list[float]) -> list:
    from platoonctl.train import benchmark as bm

    seed, stream = (cfg.selection_seed, SELECT_STREAM) if selection else (cfg.seed, EVAL_STREAM)
    if cfg.mix_sweep:
        per_p, n_dir = cfg.sweep_per_p, cfg.sweep_dirichlet
        if selection:
            per_p, n_dir = max(2, per_p // 4), max(4, n_dir // 4)
        return bm.sweep_cells(seed, stream, v_list, per_p, n_dir, cfg.n)
    n = cfg.selection_seeds if selection else cfg.seeds
    return bm.fixed_cells(seed, stream, v_list, mixes(cfg), n, cfg.n, cfg.lanes)


def choose(cfg, pols: dict, s, v_list: list[float]) -> tuple[str, object, dict]:
    """(spec, policy, selection record): threshold (if --tune-threshold) and variant (if several
    policies) chosen on the selection stream."""
    from platoonctl.train import benchmark as bm

    info: dict[str, object] = {"used": False}
    if not cfg.tune_threshold and len(pols) == 1:
        spec, pol = next(iter(pols.items()))
        return spec, pol, info
    cells = _cells(cfg, True, v_list)
    scores: dict[str, float] = {}
    tuned = {}
    for spec, pol in pols.items():
        if cfg.tune_threshold:
            thr, table = bm.select_threshold(pol, cells, s)
            pol = bm.with_threshold(pol, thr)
            info[f"threshold_table:{spec}"] = {f"{k:.6g}": v for k, v in sorted(table.items())}
            scores[spec] = table[thr]
        else:
            res = bm.evaluate_cells(cells, {"drl": pol.act}, {"drl": pol.obs_version}, s, False)
            scores[spec] = float(np.mean(np.concatenate([r["drl"]["reward"] for r in res])))
        tuned[spec] = pol
    best = max(scores, key=lambda k: scores[k])
    info |= {"used": True, "sequences": int(sum(len(c.types) for c in cells)),
             "mean_reward": scores, "chosen": best,
             "join_threshold": float(tuned[best].threshold)}
    return best, tuned[best], info


def evaluate(cfg: EvaluateConfig, pols: dict, work: Path | None,
         summary: list | None = None, per_seq: list | None = None) -> int:
    """Evaluate the policy chosen among ``pols`` on the reporting stream: the tables on
    stdout, the CSVs and evaluation.json in ``work`` (None: none), the sidecar with --record.
    ``summary`` / ``per_seq``: the caller's lists, filled cell by cell."""
    from platoonctl.train import benchmark as bm

    run = _run_setting(cfg, next(iter(pols.values())))
    warnings = _warnings(cfg, pols, run)
    spec, pol, sel = choose(cfg, pols, run.setting, run.v_list)
    streams = _streams(cfg, pols, spec, sel)
    cells = _cells(cfg, False, run.v_list)
    acts, versions = _methods(cfg, pol)
    summary = [] if summary is None else summary  # the caller's lists: flushed on Ctrl-C
    per_seq = [] if per_seq is None else per_seq
    res = _evaluate_each(cfg, cells, acts, versions, run, summary, per_seq)
    groups = {g: bm.summary_rows(cells, res, g) for g in ("cell", "kind", "v_ref", "all")}
    _warn_no_platoon(spec, run.rounds, summary, warnings)
    worst = bm.worst_cell(groups["cell"]) if with_cells(groups) else None
    if cfg.mix_sweep or len(cells) > 1:
        print_groups(groups, cfg.mix_sweep)
        print_worst(worst)
    doc = _document(cfg, pols, spec, pol, run, streams=streams, summary=summary,
                    groups=groups, warnings=warnings)
    doc["worst_cell"] = worst
    if work is not None:
        _write_outputs(cfg, work, doc, per_seq)
    if cfg.record:
        record(cfg, doc, spec)
    return 0


class _Run(NamedTuple):
    """The setting of one ``evaluate``, resolved once from the cfg and the policy."""

    rounds: int  # decision rounds of the DRL policy
    profile: ModelProfile  # the model profile evaluated on (--model)
    setting: EvalSetting
    v_list: list[float]  # the evaluated v_e [m/s]
    with_oracle: bool


def _run_setting(cfg: EvaluateConfig, first: Policy) -> _Run:
    """Rounds (--rounds, else the first policy's training), model profile, v_e list and
    whether the oracle runs."""
    from platoonctl.train import benchmark as bm
    from platoonctl.train.evaluation import EvalSetting

    rounds = cfg.rounds or int(first.meta.get("training_args", {}).get("rounds", 4))
    prof = cfg.profile
    s = EvalSetting(rounds=rounds, profile=None if prof.analytic else prof, lanes=cfg.lanes)
    trained = first.trained_on.v_e if first.trained_on is not None else None
    v_list = list(cfg.v_e) if cfg.v_e else (
        bm.sweep_speeds(trained) if cfg.mix_sweep else [V_E_DEFAULT_MS])
    with_oracle = cfg.oracle
    return _Run(rounds, prof, s, v_list, with_oracle)


def _warnings(cfg: EvaluateConfig, pols: dict, run: _Run) -> list[str]:
    """v_e outside a policy's training range, a model profile other than its training one:
    printed before the work."""
    from platoonctl.schema import training_range_warnings

    first = next(iter(pols.values()))
    prof = run.profile
    warnings = [w for sp, p in pols.items()
                for w in training_range_warnings(p.meta, run.v_list, str(sp))]
    trained_on = first.meta.get("model_profile") or {"name": "paper"}
    if trained_on.get("hash", prof.hash if trained_on.get("name") == "paper" and prof.analytic
                      else None) != prof.hash:
        warnings.append(f"the policy was trained on model profile {trained_on.get('name')!r}, "
                        f"evaluated on {prof.name!r} (--model {cfg.model})")
    for w in warnings:  # legal but suspicious: said before the work, kept in evaluation.json
        print(f"warning: {w}")  # stdout, with the tables: stderr stays for the one error line
    return warnings


def _streams(cfg: EvaluateConfig, pols: dict, spec: str, sel: dict) -> dict:
    """The reporting and selection streams (the record, and the line that names them)."""
    streams = {
        "reporting": {"seed": cfg.seed, "stream": f"SeedSequence([{cfg.seed}, {EVAL_STREAM:#x}])"},
        "selection": {"seed": cfg.selection_seed,
                      "stream": f"SeedSequence([{cfg.selection_seed}, {SELECT_STREAM:#x}])",
                      **sel},
    }
    print(f"policy {spec}: reporting stream seed {cfg.seed} "
          f"(SeedSequence([{cfg.seed}, {EVAL_STREAM:#x}])); selection stream seed "
          f"{cfg.selection_seed} (SeedSequence([{cfg.selection_seed}, {SELECT_STREAM:#x}]))"
          + (f", used for: {'threshold ' if cfg.tune_threshold else ''}"
             f"{'variant ' if len(pols) > 1 else ''}choice on {sel['sequences']} sequences, "
             f"join_threshold {sel['join_threshold']:.6g}" if sel["used"] else ", not used"))
    return streams


def _methods(cfg: EvaluateConfig, pol: Policy) -> tuple[dict, dict]:
    """(act of each evaluated DRL method, its observation version): the policy, and with
    --sampled its sampled actions (their own stream)."""
    acts = {"drl": pol.act}
    if cfg.sampled:
        srng = np.random.default_rng(np.random.SeedSequence([cfg.seed, EVAL_STREAM, 1]))
        acts["drl_sampled"] = lambda o, r=srng: (r.random(len(o)) < pol.prob(o))
    versions = dict.fromkeys(acts, pol.obs_version)
    return acts, versions


def _evaluate_each(cfg: EvaluateConfig, cells: list, acts: dict, versions: dict, run: _Run,
                   summary: list, per_seq: list) -> list:
    """The results of every cell, each added to ``summary`` / ``per_seq`` (and its table
    printed) as soon as it is done."""
    from platoonctl.errors import raise_pending
    from platoonctl.train import benchmark as bm

    res = []
    for c in cells:  # cell by cell, so an interruption keeps the cells done
        r = bm.evaluate_cells([c], acts, versions, run.setting, run.with_oracle)[0]
        raise_pending()  # a signal whose exception a library swallowed during the cell
        res.append(r)
        pc = float(c.shares[0, 0]) if c.kind == "paper" else None
        summary += [row | {"bin": c.label} for row in summarise(r, c.v_e, pc)]
        for method, d in r.items():
            for i in range(len(d["reward"])):  # sequences (roads of cfg.lanes sequences)
                per_seq.append({"v_ref": c.v_e, "p_cav": pc, "bin": c.label, "seq": i,
                                "method": method,
                                "shares": ",".join(f"{x:.4f}" for x in c.shares[i * cfg.lanes]),
                                **{k: float(d[k][i]) for k in LABELS}})
        if not cfg.mix_sweep:
            print_table(r, c.v_e, c.label, len(c.types) // cfg.lanes, run.rounds,
                        run.with_oracle, cfg.lanes)
    return res


def _warn_no_platoon(spec: str, rounds: int, summary: list, warnings: list[str]) -> None:
    """A policy that never formed a platoon: said, and added to ``warnings``."""
    drl_rows = [r for r in summary if r["method"] == "drl"]
    if drl_rows and all(r["n_platoons"] == 0 and r["mean_size"] <= 1 for r in drl_rows):
        w = (f"policy {spec} formed no platoon in any evaluated sequence (it never joins in "
             f"its {rounds} rounds): check its thresholds and weights")
        print(f"warning: {w}")
        warnings.append(w)


def _document(cfg: EvaluateConfig, pols: dict, spec: str, pol: Policy, run: _Run, *,
              streams: dict, summary: list, groups: dict, warnings: list[str]) -> dict:
    """evaluation.json: what was evaluated, how, and the results."""
    from platoonctl.policy.base import trained_policy_path
    from platoonctl.policy.identity import policy_identity

    return {
        "policy": str(trained_policy_path(spec)),  # the file, whatever name it was given by
        "policy_spec": str(spec),
        # the evaluated content (weights + sidecar; platoonctl.policy.identity); with
        # --tune-threshold the threshold below was chosen here and is not the file's
        "policy_identity": policy_identity(trained_policy_path(spec)),
        "policies_considered": list(pols),
        "obs_version": pol.obs_version,
        "join_threshold": pol.threshold,
        "streams": streams,
        "model_profile": run.profile.record(cfg.model),
        "config": {"seeds": cfg.seeds, "seed": cfg.seed, "selection_seed": cfg.selection_seed,
                   "n": cfg.n, "lanes": cfg.lanes, "rounds": run.rounds, "v_ref": run.v_list, "p_cav": cfg.p_cav,
                   "mix": cfg.mix, "mix_sweep": cfg.mix_sweep,
                   "sweep_per_p": cfg.sweep_per_p if cfg.mix_sweep else None,
                   "sweep_dirichlet": cfg.sweep_dirichlet if cfg.mix_sweep else None,
                   "tune_threshold": cfg.tune_threshold, "oracle": run.with_oracle},
        "summary": summary,
        "groups": groups,
        "warnings": warnings,
    }


def _write_outputs(cfg: EvaluateConfig, work: Path, doc: dict, per_seq: list) -> None:
    """summary.csv, per_sequence.csv, groups.csv and evaluation.json in ``work``."""
    groups = doc["groups"]
    write_csv(work / "summary.csv", doc["summary"])
    write_csv(work / "per_sequence.csv", per_seq)
    write_csv(work / "groups.csv", [r for g in groups.values() for r in g])
    from platoonctl.atomic import write_json

    write_json(work / "evaluation.json", doc)  # atomic; a full disk names the file
    print(f"wrote {cfg.out}/summary.csv, per_sequence.csv, groups.csv, evaluation.json")


def record(cfg: EvaluateConfig, doc: dict, spec: str) -> None:
    """Store the evaluation (compact) in the sidecar of the evaluated policy's file."""
    from platoonctl.policy.base import trained_policy_path
    from platoonctl.policy.drl import update_sidecar

    target = str(trained_policy_path(spec))  # a shipped name's file, or the file
    # the benchmark and the classic per-mix evaluation have their own keys
    # compact: per v_e, family / Dirichlet and overall (per-cell rows stay in --out)
    rec = {k: doc[k] for k in ("policy_identity", "obs_version", "join_threshold", "streams",
                               "config", "model_profile")}
    rec["policy"] = Path(str(doc["policy"])).name  # no absolute path in a shipped sidecar
    rec["groups"] = {g: [r for r in doc["groups"][g] if r["method"] in ("drl", "ps2", "oracle")]
                     for g in ("kind", "v_ref", "all")}
    if not cfg.mix_sweep:
        rec["summary"] = doc["summary"]
    update_sidecar(target, "evaluation_sweep" if cfg.mix_sweep else "evaluation", rec)
    print(f"recorded the evaluation in the sidecar of {target}")


def print_groups(groups: dict[str, list[dict]], sweep: bool) -> None:
    """Compact per-bin / per-v_e / overall table: DRL vs PS2 and the oracle."""
    rows = []
    for g in ("cell", "kind", "v_ref", "all") if sweep else ("v_ref", "all"):
        by = {(r["v_ref"], r["kind"], r["bin"]): {} for r in groups[g]}
        for r in groups[g]:
            by[(r["v_ref"], r["kind"], r["bin"])][r["method"]] = r
        for (v, kind, label), m in by.items():
            d = m.get("drl")
            if d is None:
                continue
            o = m.get("oracle")
            share = d.get("share_of_oracle_gain")
            name = label if g == "cell" else (f"{kind} (all)" if g == "kind" else "all")
            rows.append([v if isinstance(v, str) else f"{v:.2f}", name, str(d["n"]),
                         f"{d['reward']:.3f}", num(o["reward"] if o else None),
                         num(None if share is None else share * 100, ".1f"),
                         f"{d['penalty_rate'] * 100:.2f}", f"{d['r_capacity']:.2f}",
                         f"{d['r_stability']:.2f}"])
    print()
    print("\n".join(table(["v_e", "bin", "n", "DRL", "oracle", "% oracle", "DRL pen. %",
                           "DRL cap %", "DRL G_h %"], rows, align="<<>>>>>>>")))
    print("% oracle: the DRL's share of the oracle's gain over PS2 (-: no oracle, or it gains "
          "nothing); pen.: sequences penalised; cap, G_h: vs PS2")


def with_cells(groups: dict[str, list[dict]]) -> bool:
    """Whether the groups have the DRL and the oracle (a worst cell can be named)."""
    methods = {r["method"] for r in groups.get("cell", [])}
    return {"drl", "oracle", "ps2"} <= methods


def print_worst(worst: dict | None) -> None:
    """The v_e x mix cell where the DRL gets the smallest share of the oracle's gain."""
    if worst is None:
        print("worst cell: none (the oracle gains < 0.1 points over PS2 in every cell)")
        return
    print(f"worst cell: v_e {worst['v_e']:.2f} m/s, {worst['bin']} ({worst['n']} sequences): "
          f"{worst['share_of_oracle_gain'] * 100:.1f} % of the oracle's gain of "
          f"{worst['oracle_gain']:.3f} pts, {worst['penalty_rate'] * 100:.2f} % penalised")


def summarise(res: dict[str, dict[str, np.ndarray]], v: float, pc: float | None) -> list[dict]:
    rows = []
    ps2 = res["ps2"]
    for method, d in res.items():
        row: dict[str, object] = {"v_ref": v, "p_cav": pc, "method": method}
        for k in LABELS:
            row[k] = float(np.mean(d[k]))
            row[f"{k}_sd"] = float(np.std(d[k]))
        for k in PCT:
            b = float(np.mean(ps2[k]))
            row[f"{k}_pct_vs_ps2"] = (float(np.mean(d[k])) - b) / abs(b) * 100 if b else 0.0
        row["penalty_rate"] = float(np.mean(d["r_penalty"] < 0))
        rows.append(row)
    if "oracle" in res:
        gain_o = float(np.mean(res["oracle"]["reward"]))
        for row in rows:
            row["share_of_oracle_gain"] = (float(row["reward"]) / gain_o) if gain_o > 0 else None
    return rows


def print_table(res: dict, v: float, pc: object, n_seq: int, rounds: int, oracle: bool,
                lanes: int = 1) -> None:
    methods = [m for m in ("drl", "drl_sampled", "ps2", "ps1", "oracle") if m in res]
    what = f"P_CAV = P_CHV = {str(pc)[2:]}" if str(pc).startswith("p=") else str(pc)
    seqs = (f"{n_seq} held-out sequences" if lanes == 1 else
            f"{n_seq} held-out roads of {lanes} independent lanes (capacity and G_h summed)")
    print(f"\nv_e = {v} m/s, {what}, {seqs}, "
          f"DRL after {rounds} rounds (final round){'' if oracle else ', oracle not available'}")
    names = {"drl_sampled": "DRL(SAMPLED)"}
    # per method its value and (but PS2's) the change vs PS2, in a column of its own
    header = ["metric"]
    for m in methods:
        header += [names.get(m, m.upper())] + ([] if m == "ps2" else ["vs PS2"])
    rows = []
    for k, label in LABELS.items():
        row = [label]
        for m in methods:
            x = float(np.mean(res[m][k]))
            row.append(f"{x:.3f}")
            if m == "ps2":
                continue
            b = float(np.mean(res["ps2"][k]))
            row.append("" if k not in PCT else f"{(x - b) / abs(b) * 100:+.1f} %" if b else "n/a")
        rows.append(row)
    pen = ["penalised seqs"]
    for m in methods:
        pen += [f"{float(np.mean(res[m]['r_penalty'] < 0)) * 100:.1f} %"] + (
            [] if m == "ps2" else [""])
    rows.append(pen)
    print("\n".join(table(header, rows, align="<" + ">" * (len(header) - 1))))
    if any("n/a" in c for r in rows for c in r):
        print("vs PS2: n/a where PS2's own value is 0 (no relative change)")
    if "oracle" in res:
        go, gd = float(np.mean(res["oracle"]["reward"])), float(np.mean(res["drl"]["reward"]))
        share = f"{gd / go * 100:.1f} %" if go > 0 else "n/a (oracle gain 0)"
        print(f"oracle gain over PS2 {go:.3f} pts; DRL gain {gd:.3f} pts = {share} of it")
    if "drl" in res:
        d = res["drl"]
        from platoonctl.core.analytic_metrics import RewardConfig

        nopen = float(np.mean(d["reward"] - RewardConfig().w_penalty * d["r_penalty"]))
        print(f"DRL reward without the penalty term: {nopen:.3f} pts; capacity "
              f"{float(np.mean(d['r_capacity'])):+.2f} % vs PS2")


def write_csv(path: Path, rows: list[dict]) -> None:
    keys: list[str] = []
    for r in rows:
        keys += [k for k in r if k not in keys]
    # atomic: a full or read-only disk leaves no temp file and names the file
    with replacing(path) as tmp, tmp.open("w", newline="") as f:
        w = csv.DictWriter(f, keys)
        w.writeheader()
        w.writerows(rows)
