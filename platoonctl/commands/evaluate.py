"""``platoonctl evaluate``: a trained policy vs PS2, PS1 and the oracle on held-out sequences."""

from __future__ import annotations

import argparse

from platoonctl.core.speeds import V_E_DEFAULT_MS
from platoonctl.evaluation import EvaluateConfig, evaluate, write_csv
from platoonctl.options.speed import add_v_e

#: the shipped generalist (a name of platoonctl.policy.base.SHIPPED_POLICIES, or a file)
DEFAULT_POLICY = "drl"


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
    p.add_argument("--policy", nargs="+", default=[DEFAULT_POLICY],
                   help="policy name (drl = the shipped generalist of --model: drl-paper for the paper's "
                   "model, drl-sumo for a calibrated profile; drl-general, drl-v1, "
                   "drl-sumo-analytic, drl-ve20.87, drl-v2-ve20.87; as in `run --policy`, independent of the working "
                   "directory) or file (.safetensors/.json or their stem); several = choose "
                   "the best on the selection stream, report it on the reporting stream")
    p.add_argument("--seeds", type=int, default=200,
                   help="held-out (reporting) sequences per v_e and mix")
    p.add_argument("--seed", type=int, default=0, help="seed of the reporting stream")
    p.add_argument("--selection-seed", type=int, default=1,
                   help="seed of the selection stream (threshold / variant choices)")
    p.add_argument("--selection-seeds", type=int, default=64,
                   help="selection sequences per v_e and mix (--mix-sweep: a quarter of the "
                   "sweep's per-bin counts)")
    add_v_e(p, "(one or more)", default=None, many=True,
            default_text="default 20; with --mix-sweep the policy's trained range every 0.1 m/s (20-21.5 for a one-speed policy)")
    p.add_argument("--p-cav", type=float, nargs="+", default=None,
                   help="P_CAV = P_CHV of the paper's family (P_AV = P_HV = 0.5 - P_CAV) "
                   "[share] (default 0.25 unless --mix or --mix-sweep)")
    p.add_argument("--mix", action="append", default=[], metavar="CAV,CHV,AV,HV",
                   help="a traffic mix as four shares summing to 1, e.g. 0.4,0.2,0.2,0.2 "
                   "(repeat for several)")
    add_mix_from(p)
    p.add_argument("--mix-sweep", action="store_true",
                   help="the generalist benchmark: at every v_e, the paper's family P_CAV = "
                   "P_CHV = 0.05, 0.10 .. 0.45 (--sweep-per-p sequences each) and "
                   "--sweep-dirichlet Dirichlet(1,1,1,1) mixes binned by connected share; "
                   "reported per bin, per v_e and overall")
    p.add_argument("--sweep-per-p", type=int, default=56,
                   help="--mix-sweep: sequences per family p and v_e")
    p.add_argument("--sweep-dirichlet", type=int, default=50,
                   help="--mix-sweep: Dirichlet mixes (one sequence each) per v_e")
    p.add_argument("--tune-threshold", action="store_true",
                   help="choose the deployment threshold on P(join) on the selection stream "
                   "(best mean reward) and report with it")
    p.add_argument("--n", type=int, default=1000, help="vehicles per sequence (per lane)")
    p.add_argument("--lanes", type=int, default=1, metavar="N",
                   help="lanes of a road: each held-out road is N independent sequences of "
                   "--n vehicles, every method acts on each lane, and capacity, G_h and the "
                   "reward are the road's (capacity and G_h summed over the lanes: an "
                   "approximation, no lane changes; as analyze --lanes; docs/core.md). "
                   "The oracle is each lane's optimum. Not with --mix-sweep")
    p.add_argument("--rounds", type=int, default=None,
                   help="decision rounds; default: the policy's training rounds")
    p.add_argument("--no-oracle", action="store_true", help="skip the oracle")
    from platoonctl.options.model import add_model_option

    add_model_option(p)
    p.add_argument("--sampled", action="store_true",
                   help="also report the stochastic policy (each C vehicle joins with "
                   "probability P(join), seeded), as acted during training")
    p.add_argument("--out", default=None,
                   help="output folder (default: no files); written as OUT.partial/ and renamed "
                   "when done; an existing OUT is refused unless --overwrite")
    p.add_argument("--overwrite", action="store_true",
                   help="replace an existing --out once the new evaluation has finished")
    p.add_argument("--record", action="store_true",
                   help="store the summary in the policy's JSON sidecar under 'evaluation' "
                   "('evaluation_sweep' with --mix-sweep)")
    p.set_defaults(func=run)


def add_mix_from(p: argparse.ArgumentParser) -> None:
    from platoonctl.sumo.vtypes import UNMAPPED_CHOICES

    p.add_argument("--mix-from", default=None, metavar="SCENARIO",
                   help="evaluate at a scenario's own conditions: the CAV/CHV/AV/HV shares of "
                   "its demand (as run types it) and the v_e its road and vTypes imply (the "
                   "slowest vType's speed per edge, averaged by length); stated in the output; "
                   "--v-e given wins")
    p.add_argument("--type-map", default=None,
                   help="--mix-from: VTYPE=TYPE entries or @file, as for run (docs/sumo.md)")
    p.add_argument("--unmapped", choices=UNMAPPED_CHOICES, default="error",
                   help="--mix-from: type of vTypes without a platoonctl type")


def apply_mix_from(args: argparse.Namespace, many: bool = True
                   ) -> tuple[float, float, float, float] | None:
    """``--mix-from``: its shares as ``--mix`` (returned) and its v_e as ``--v-e`` (unless
    given)."""
    if not getattr(args, "mix_from", None):
        return None
    from platoonctl.sumo.mix import scenario_mix

    if getattr(args, "mix", None) or getattr(args, "p_cav", None) or getattr(
            args, "mix_sweep", False):
        raise ValueError("--mix-from: give it or --mix / --p-cav / --mix-sweep, not both")
    sm = scenario_mix(args.mix_from, args.type_map, args.unmapped)
    if hasattr(args, "mix"):
        args.mix = [sm.mix_option]
    if args.v_e is None or args.v_e == V_E_DEFAULT_MS:
        args.v_e = [sm.v_e] if many else sm.v_e
    print(sm.text, flush=True)
    return tuple(float(x) for x in sm.mix_option.split(","))  # type: ignore[return-value]


def _load(spec: str):
    """A trained policy by shipped name (drl, ...: independent of the working directory) or file;
    a built-in rule (ps1, ps2, none) is refused with one line."""
    from platoonctl.policy.base import resolve_policy, trained_policy_path

    trained_policy_path(spec)  # refuses a built-in rule with one line
    return resolve_policy(spec)


def run(args: argparse.Namespace) -> int:
    """Check every input (values, policies, --out, --record) before computing anything."""
    from dataclasses import replace

    from platoonctl import outdir
    from platoonctl.policy.base import SHIPPED_NAMES, shipped_name, trained_policy_path

    apply_mix_from(args)
    cfg = EvaluateConfig.from_options(args)  # every value and --model checked, once
    # ``drl`` is the generalist of the model evaluated on (drl-paper / drl-sumo)
    cfg = replace(cfg, policy=tuple(shipped_name(sp, cfg.dynamics) if sp in SHIPPED_NAMES
                                    else sp for sp in cfg.policy))
    pols = {spec: _load(spec) for spec in cfg.policy}
    if cfg.record:
        for spec in pols:
            outdir.check_writable_dir(trained_policy_path(spec).parent, "record")
    if not cfg.out:
        return evaluate(cfg, pols, None)
    od = outdir.prepare(cfg.out, overwrite=cfg.overwrite)
    summary: list[dict[str, object]] = []
    per_seq: list[dict[str, object]] = []
    with outdir.session(od):  # SIGINT/SIGTERM: the partial folder is marked, exit 130/143
        try:
            return evaluate(cfg, pols, od.work, summary, per_seq)
        except KeyboardInterrupt:  # flush the cells evaluated so far
            if summary:
                write_csv(od.work / "summary.csv", summary)
                write_csv(od.work / "per_sequence.csv", per_seq)
            raise
