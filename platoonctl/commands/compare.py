"""``platoonctl compare``: PPO-CTDE vs IPPO vs MADDPG at an equal environment-step budget (Fig. 5)."""

from __future__ import annotations

import argparse
from pathlib import Path

from platoonctl.errors import PlatoonctlError
from platoonctl.options.speed import add_v_e


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "compare",
        help="train PPO-CTDE, IPPO and MADDPG at an equal budget, several seeds; Fig. 5 + table",
        description=(
            "Train each algorithm --seeds times for the same number of environment steps (one "
            "step = one decision round of one N-vehicle sequence) on the analytic env, then "
            "write compare.png (six panels of Fig. 5, mean +- sd over seeds), final_values.csv/"
            ".md (last-10% training values and the deterministic policies on held-out "
            "sequences beside PS2, PS1 and the oracle) and config.json.  Written as OUT.partial/ "
            "and renamed to OUT when done; --resume continues an interrupted comparison "
            "(finished runs are skipped, unfinished ones resume from their checkpoints)."
        ),
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    p.add_argument("--algos", default="ppo,ippo,maddpg",
                   help="comma-separated algorithms out of ppo, ippo, maddpg")
    p.add_argument("--seeds", type=int, default=3, help="training seeds per algorithm (1..S)")
    p.add_argument("--env-steps", type=int, default=19200,
                   help="budget per run in environment steps (sequence-rounds); iterations = "
                        "env-steps / (episodes-per-iter * rounds)")
    p.add_argument("--episodes-per-iter", type=int, default=32,
                   help="sequences rolled out per iteration (all algorithms)")
    p.add_argument("--rounds", type=int, default=4, help="decision rounds K per episode")
    p.add_argument("--n", dest="n_vehicles", type=int, default=1000, help="vehicles per sequence")
    add_v_e(p, "of capacity, G_h and the range check")
    p.add_argument("--eval-sequences", type=int, default=64,
                   help="held-out sequences for the final evaluation (with the oracle)")
    p.add_argument("--eval-seed", type=int, default=100_000,
                   help="seed of the held-out sequences (distinct from the training seeds)")
    p.add_argument("--jobs", type=int, default=2, help="training runs in parallel (processes)")
    p.add_argument("--threads", type=int, default=1,
                   help="torch threads per run (1 is fastest on a loaded 2-core machine)")
    p.add_argument("--smooth", type=int, default=10,
                   help="moving-average window of the curves [iterations]")
    p.add_argument("--out", default=None,
                   help="output folder; default a new runs/compare_<YYYYmmdd-HHMMSS-ms>_<random>; "
                   "an existing OUT is refused unless --resume or --overwrite")
    p.add_argument("--resume", action="store_true",
                   help="continue the comparison in OUT.partial/ (interrupted) or OUT/ (replaced "
                   "once the continuation is done); an error if there is nothing to resume")
    p.add_argument("--overwrite", action="store_true",
                   help="start afresh into an existing OUT; replaced only once the new "
                   "comparison has finished")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=main)


def _resumable(d: Path) -> None:
    if not (d / "config.json").is_file():
        raise PlatoonctlError(f"resume: {d} holds no comparison (no config.json)")


def main(args: argparse.Namespace) -> int:
    from dataclasses import replace

    from platoonctl import outdir
    from platoonctl.extras import require

    require("torch")
    from platoonctl.train.compare import CompareConfig, compare

    algos = tuple(a.strip() for a in args.algos.split(",") if a.strip())
    cfg = CompareConfig(
        out="", algos=algos, seeds=args.seeds, env_steps=args.env_steps,
        episodes_per_iter=args.episodes_per_iter, rounds=args.rounds,
        n_vehicles=args.n_vehicles, v_e=args.v_e, eval_sequences=args.eval_sequences,
        eval_seed=args.eval_seed, jobs=args.jobs, threads=args.threads, smooth=args.smooth,
    )
    od = outdir.prepare(args.out, default_stem="compare", overwrite=args.overwrite,
                        resume=args.resume, resumable=True, check_resume=_resumable)
    with outdir.session(od):
        compare(replace(cfg, out=str(od.work)), progress=not args.no_progress)
    out = od.final
    print((Path(out) / "final_values.md").read_text(), end="")
    print(f"wrote {out}/compare.png, final_values.csv, final_values.md, final_per_seed.csv")
    return 0
