"""``platoonctl evaluate``: a trained policy vs PS2, PS1 and the oracle on held-out sequences."""

from __future__ import annotations

import argparse
import csv
import json
from pathlib import Path

import numpy as np

DEFAULT_POLICY = "drl"  # a shipped policy name (platoonctl.policy.base.SHIPPED_POLICIES)
#: evaluation sequences come from SeedSequence([seed, EVAL_STREAM]); training draws from
#: default_rng(seed) directly, so the two never share a stream
EVAL_STREAM = 0xE7A1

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


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "evaluate",
        help="DRL vs PS2 vs PS1 vs oracle on held-out random sequences (analytic model)",
        description="Evaluate a trained policy file on held-out random sequences of the "
        "analytic model: the policy acts for its decision rounds starting from no platoons "
        "and the final round is reported, beside PS2, PS1 and the oracle (exact optimum of "
        "the reward, when platoonctl.core.oracle is available).  Prints a table with % changes "
        "vs PS2 and writes summary.csv, per_sequence.csv and evaluation.json to --out.",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    p.add_argument("--policy", default=DEFAULT_POLICY,
                   help="a shipped policy name (drl, drl-ve20.87, drl-v2-ve20.87; as in `run "
                   "--policy`, independent of the working directory) or a policy file "
                   "(.safetensors/.json or their stem)")
    p.add_argument("--seeds", type=int, default=200, help="number of held-out sequences")
    p.add_argument("--seed", type=int, default=0, help="seed of the held-out sequences")
    p.add_argument("--v-ref", type=float, nargs="+", default=[20.0],
                   help="reference speed(s) v_e [m/s]")
    p.add_argument("--p-cav", type=float, nargs="+", default=[0.25],
                   help="P_CAV = P_CHV of the paper's family (P_AV = P_HV = 0.5 - P_CAV)")
    p.add_argument("--n", type=int, default=1000, help="vehicles per sequence")
    p.add_argument("--rounds", type=int, default=None,
                   help="decision rounds; default: the policy's training rounds")
    p.add_argument("--no-oracle", action="store_true", help="skip the oracle")
    p.add_argument("--sampled", action="store_true",
                   help="also report the stochastic policy (each C vehicle joins with "
                   "probability P(join), seeded), as acted during training")
    p.add_argument("--out", default=None,
                   help="output folder (default: no files); written as OUT.partial/ and renamed "
                   "when done; an existing OUT is refused unless --overwrite")
    p.add_argument("--overwrite", action="store_true",
                   help="replace an existing --out once the new evaluation has finished")
    p.add_argument("--record", action="store_true",
                   help="store the summary in the policy's JSON sidecar under 'evaluation'")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Check every input (values, policy, --out, --record) before computing anything."""
    from platoonctl import outdir
    from platoonctl.policy.base import trained_policy_path
    from platoonctl.policy.drl import load_policy

    if args.rounds is not None and args.rounds < 1:
        raise ValueError(f"rounds: need at least 1 decision round, got {args.rounds}")
    args.policy = str(trained_policy_path(args.policy))  # drl, ... -> the shipped file
    load_policy(args.policy)
    if args.record:
        outdir.check_writable_dir(Path(args.policy).parent, "record")
    if not args.out:
        return _run(args, None)
    od = outdir.prepare(args.out, overwrite=args.overwrite)
    summary: list[dict[str, object]] = []
    per_seq: list[dict[str, object]] = []
    with outdir.session(od):  # SIGINT/SIGTERM: the partial folder is marked, exit 130/143
        try:
            return _run(args, od.work, summary, per_seq)
        except KeyboardInterrupt:  # flush the settings evaluated so far
            if summary:
                write_csv(od.work / "summary.csv", summary)
                write_csv(od.work / "per_sequence.csv", per_seq)
            raise


def _run(args: argparse.Namespace, work: Path | None, summary: list | None = None,
         per_seq: list | None = None) -> int:
    from platoonctl.core.sampling import Penetration, sample_types
    from platoonctl.policy.drl import load_policy, update_sidecar
    from platoonctl.train.evaluation import EvalSetting, evaluate_sequences, oracle_available

    if args.seeds < 1:
        raise ValueError(f"seeds: need at least 1, got {args.seeds}")
    if args.n < 2:
        raise ValueError(f"n: need at least 2 vehicles, got {args.n}")
    pol = load_policy(args.policy)
    rounds = args.rounds or int(pol.meta.get("training_args", {}).get("rounds", 4))
    with_oracle = not args.no_oracle and oracle_available()
    summary = [] if summary is None else summary  # the caller's lists: flushed on Ctrl-C
    per_seq = [] if per_seq is None else per_seq
    for v in args.v_ref:
        s = EvalSetting(v_ref=v, rounds=rounds)
        for pc in args.p_cav:
            pen = Penetration.paper(pc)
            rng = np.random.default_rng(np.random.SeedSequence([args.seed, EVAL_STREAM]))
            types = sample_types(rng, args.seeds, args.n, pen)
            acts = {"drl": pol.act}
            if args.sampled:
                srng = np.random.default_rng(np.random.SeedSequence([args.seed, EVAL_STREAM, 1]))
                acts["drl_sampled"] = lambda o, r=srng: (r.random(len(o)) < pol.prob(o))
            res = evaluate_sequences(types, acts, s, with_oracle)
            summary += summarise(res, v, pc)
            for method, d in res.items():
                for i in range(args.seeds):
                    per_seq.append({"v_ref": v, "p_cav": pc, "seq": i, "method": method,
                                    **{k: float(d[k][i]) for k in LABELS}})
            print_table(res, v, pc, args.seeds, rounds, with_oracle)
    doc = {
        "policy": str(args.policy),
        "obs_version": pol.meta.get("obs_version"),
        "config": {"seeds": args.seeds, "seed": args.seed, "n": args.n, "rounds": rounds,
                   "v_ref": args.v_ref, "p_cav": args.p_cav, "oracle": with_oracle},
        "summary": summary,
    }
    if work is not None:
        write_csv(work / "summary.csv", summary)
        write_csv(work / "per_sequence.csv", per_seq)
        (work / "evaluation.json").write_text(json.dumps(doc, indent=2) + "\n")
        print(f"wrote {args.out}/summary.csv, per_sequence.csv, evaluation.json")
    if args.record:
        update_sidecar(args.policy, "evaluation", doc)
        print(f"recorded the evaluation in the sidecar of {args.policy}")
    return 0


def summarise(res: dict[str, dict[str, np.ndarray]], v: float, pc: float) -> list[dict]:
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


def print_table(res: dict, v: float, pc: float, n_seq: int, rounds: int, oracle: bool) -> None:
    methods = [m for m in ("drl", "drl_sampled", "ps2", "ps1", "oracle") if m in res]
    print(f"\nv_e = {v} m/s, P_CAV = P_CHV = {pc}, {n_seq} held-out sequences, "
          f"DRL after {rounds} rounds (final round){'' if oracle else ', oracle not available'}")
    names = {"drl_sampled": "DRL(SAMPLED)"}
    print(f"{'metric':<20}" + "".join(f"{names.get(m, m.upper()):>24}" for m in methods))
    for k, label in LABELS.items():
        cells = []
        for m in methods:
            x = float(np.mean(res[m][k]))
            if k in PCT and m != "ps2":
                b = float(np.mean(res["ps2"][k]))
                cells.append(f"{x:>12.3f} ({(x - b) / abs(b) * 100:+6.1f} %)")
            else:
                cells.append(f"{x:>12.3f}" + " " * 11)
        print(f"{label:<20}" + "".join(f"{c:>24}" for c in cells))
    pen = "".join(f"{float(np.mean(res[m]['r_penalty'] < 0)) * 100:>23.1f}%" for m in methods)
    print(f"{'penalised seqs':<20}" + pen)
    if "oracle" in res:
        go, gd = float(np.mean(res["oracle"]["reward"])), float(np.mean(res["drl"]["reward"]))
        share = f"{gd / go * 100:.1f} %" if go > 0 else "n/a (oracle gain 0)"
        print(f"oracle gain over PS2 {go:.3f} pts; DRL gain {gd:.3f} pts = {share} of it")
    if "drl" in res:
        d = res["drl"]
        from platoonctl.core.metrics import RewardConfig

        nopen = float(np.mean(d["reward"] - RewardConfig().w_penalty * d["r_penalty"]))
        print(f"DRL reward without the penalty term: {nopen:.3f} pts; capacity "
              f"{float(np.mean(d['r_capacity'])):+.2f} % vs PS2")


def write_csv(path: Path, rows: list[dict]) -> None:
    keys: list[str] = []
    for r in rows:
        keys += [k for k in r if k not in keys]
    tmp = path.with_suffix(".csv.tmp")
    with tmp.open("w", newline="") as f:
        w = csv.DictWriter(f, keys)
        w.writeheader()
        w.writerows(rows)
    tmp.replace(path)
