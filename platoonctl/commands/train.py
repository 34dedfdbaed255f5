"""``platoonctl train``: train a platooning policy (PPO-CTDE) on the analytic model or, with
``--env sumo``, in SUMO through the run's own controller (docs/envs.md)."""

from __future__ import annotations

import argparse
import dataclasses
import shutil
from pathlib import Path

from platoonctl.core.speeds import V_E_DEFAULT_MS, VeSpec
from platoonctl.options.speed import add_v_e_training
from platoonctl.options.topology import add_topology

#: --algo name -> module with ``Args`` (frozen dataclass) and ``train(args) -> Path``
ALGOS: dict[str, str] = {"ppo": "platoonctl.train.ppo", "ippo": "platoonctl.train.ippo", "maddpg": "platoonctl.train.maddpg"}



def _record_final_out(args_json: Path, final: Path) -> None:
    """args.json names the directory the result ends up in (as given), not the .partial one
    it was written in (an interrupted training keeps the .partial path, which is then true)."""
    import json

    from platoonctl.atomic import write_json

    if args_json.is_file():
        data = json.loads(args_json.read_text())
        data["out"] = str(final)
        write_json(args_json, data)

def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "train",
        help="train a DRL join/leave policy on the analytic 1000-vehicle model",
        description="Train the shared join/leave policy of the C vehicles with PPO and a "
        "centralized critic (CTDE) on the paper's analytic model (no SUMO).  Writes "
        "args.json, progress.csv (one row per iteration), curves.png, checkpoint.pt and "
        "policy.safetensors + policy.json into --out.  Ctrl-C writes a checkpoint; --resume "
        "continues from it.",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    p.add_argument("--algo", choices=sorted(ALGOS), default="ppo", help="training algorithm")
    p.add_argument("--out", default=None,
                   help="output folder; default a new runs/<algo>_<YYYYmmdd-HHMMSS-ms>_<random>. "
                   "Written as OUT.partial/ (renamed to OUT when done); an existing OUT is "
                   "refused unless --resume or --overwrite")
    p.add_argument("--iterations", type=int, default=300, help="training iterations")
    p.add_argument("--time-budget", type=float, default=0.0,
                   help="stop after this much training wall time [s]; 0 = no limit")
    p.add_argument("--seed", type=int, default=1, help="random seed (sequences, init, sampling)")
    p.add_argument("--resume", action="store_true",
                   help="continue from the checkpoint in OUT.partial/ (an interrupted run) or "
                   "OUT/ (a finished one, replaced once the continuation is done); an error if "
                   "there is none")
    p.add_argument("--overwrite", action="store_true",
                   help="start afresh into an existing OUT; it is replaced only once the new "
                   "training has finished")
    p.add_argument("--export", default=None,
                   help="also copy the trained policy to this stem, e.g. policies/drl_v1")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    g = p.add_argument_group("environment")
    add_v_e_training(g)
    g.add_argument("--n", type=int, default=1000, help="vehicles per sequence")
    g.add_argument("--episodes-per-iter", type=int, default=None,
                   help="episodes per iteration (default 32; --env sumo: 2 x --workers, a "
                   "multiple of it)")
    g.add_argument("--rounds", type=int, default=4, help="decision rounds per episode")
    g.add_argument("--p-cav", type=float, default=0.25, help="share of CAVs [0-1]")
    g.add_argument("--p-chv", type=float, default=0.25, help="share of CHVs [0-1]")
    g.add_argument("--p-av", type=float, default=0.25, help="share of AVs [0-1]")
    g.add_argument("--p-hv", type=float, default=0.25, help="share of HVs [0-1]")
    g.add_argument("--random-penetration", action="store_true",
                   help="draw P_CAV = P_CHV ~ U[0, 0.5] per episode (P_AV = P_HV = 0.5 - P_CAV)")
    g.add_argument("--mix", choices=["general", "paper", "dirichlet", "fixed", "uniform"],
                   default="general",
                   help="per-episode traffic mix (ppo): general = the paper's family "
                   "P_CAV = P_CHV ~ U[--p-range] or (share --dirichlet-share) a Dirichlet mix; "
                   "paper / dirichlet = only one of them; fixed = the --p-* shares; uniform = "
                   "--random-penetration")
    g.add_argument("--p-range", type=float, nargs=2, default=[0.05, 0.45], metavar=("LO", "HI"),
                   help="range of P_CAV = P_CHV of the paper's family [share]")
    g.add_argument("--dirichlet-alpha", type=float, default=1.0,
                   help="concentration of the Dirichlet mixes (1 = uniform on the simplex)")
    g.add_argument("--dirichlet-share", type=float, default=0.3,
                   help="share of episodes with a Dirichlet mix (--mix general) [0-1]")
    g.add_argument("--obs-version", type=int, default=2,
                   help="observation version: 1 = the paper's 11 fields, 2 = + v_e and the "
                   "local mix within communication range (ppo)")
    add_topology(g, bridging=False)
    from platoonctl.options.model import add_model_option

    add_model_option(g)
    g = p.add_argument_group("PPO (defaults: the paper's Table 4)")
    g.add_argument("--lr", type=float, default=3e-4, help="Adam learning rate")
    g.add_argument("--gamma", type=float, default=0.99, help="discount factor")
    g.add_argument("--gae-lambda", type=float, default=0.95, help="GAE lambda")
    g.add_argument("--clip", type=float, default=0.2, help="PPO clipping epsilon")
    g.add_argument("--vf-coef", type=float, default=0.5, help="value loss weight c1")
    g.add_argument("--ent-coef", type=float, default=0.01, help="entropy weight c2")
    g.add_argument("--update-epochs", type=int, default=4, help="PPO epochs per iteration")
    g.add_argument("--minibatches", type=int, default=4, help="minibatches per epoch")
    g.add_argument("--hidden", type=int, default=32, help="actor hidden width (2 layers)")
    g.add_argument("--init-join-prob", type=float, default=0.5,
                   help="P(join) of the untrained actor (0.5 = neutral; near 1 = start near PS2)")
    g.add_argument("--threads", type=int, default=2, help="torch CPU threads")
    g.add_argument("--val-episodes", type=int, default=None,
                   help="validation sequences (best-policy selection, --tune-threshold; "
                   "default 64; --env sumo: SUMO episodes of the validation stream, default "
                   "--workers)")
    g.add_argument("--val-every", type=int, default=5,
                   help="iterations between validations of the deterministic policy")
    g = p.add_argument_group("oracle-guided initialisation (docs/training.md; off by default)")
    g.add_argument("--bc-warmstart", type=int, default=0,
                   help="DAgger rounds of behaviour cloning on the oracle's actions before PPO "
                   "(0 = off); with it --iterations 0 = BC only")
    g.add_argument("--bc-sequences", type=int, default=256,
                   help="sequences labelled by the oracle for behaviour cloning")
    g.add_argument("--bc-budgets", type=float, nargs="*", default=[],
                   help="extra capacity-loss budgets (fractions, e.g. 0.01 0.02 0.03 0.04): the "
                   "BC target is the share of budgets at which the oracle joins")
    g.add_argument("--bc-steps", type=int, default=300, help="Adam steps per DAgger round")
    g.add_argument("--bc-margin", type=float, default=0.0,
                   help="oracle labels computed with the 5 %% capacity-loss threshold lowered by "
                   "this margin (fraction, e.g. 0.005)")
    g.add_argument("--bc-canonical", action="store_true",
                   help="relabel the oracle's optimum inside each decision class by a fixed "
                   "local priority (same reward), so a deterministic local rule can reproduce it")
    g = p.add_argument_group("credit assignment and the capacity constraint (ppo)")
    g.add_argument("--credit", choices=["shared", "difference"], default="shared",
                   help="shared: GAE on the episode's shared reward (the paper); difference: each "
                   "agent's exact counterfactual advantage from the analytic model, with the "
                   "5 %% cliff as a hinge below --margin (docs/training.md)")
    g.add_argument("--margin", type=float, default=0.005,
                   help="difference credit: capacity-loss margin below the 5 %% cliff (fraction)")
    g.add_argument("--hinge-weight", type=float, default=20.0,
                   help="difference credit: points per %%-point of capacity loss beyond "
                   "5 %% - margin")
    g.add_argument("--temperature", type=float, default=1.0,
                   help="difference credit: sample actions from sigmoid((logit - z) / T), z = the "
                   "deployment threshold's logit after BC; T < 1 keeps the rollouts close to the "
                   "deployed deterministic rule")
    g.add_argument("--threshold-by-ve", action="store_true",
                   help="observation version 2: also choose one deployment threshold per v_e "
                   "bin (0.25 m/s) on the validation sequences (join_threshold_by_ve)")
    g.add_argument("--select-margin", type=float, default=0.003,
                   help="--threshold-by-ve: choose with the 5 %% cliff moved this much closer "
                   "(capacity-loss fraction), to keep distance to it on unseen sequences")
    g.add_argument("--tune-threshold", action="store_true",
                   help="deploy with the P(join) threshold that is best on the validation "
                   "sequences (stored as join_threshold in the policy JSON) instead of 0.5")
    _add_sumo_env(p)
    from platoonctl.options.faults import add_fault_options

    add_fault_options(p)
    p.set_defaults(func=run)


def _add_sumo_env(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("training in SUMO (--env sumo; docs/envs.md)")
    g.add_argument("--env", choices=["analytic", "sumo"], default="analytic",
                   help="analytic: the paper's model (numpy); sumo: SUMO runs through the "
                   "controller of platoonctl run, the measured reward per decision round")
    g.add_argument("--scenario", action="append", default=None, metavar="SCENARIO",
                   help="a scenario to train in (.sumocfg, its folder or a bundled name; "
                   "repeat for a set, each episode draws one); default paper_p20, paper_p30, "
                   "paper_p40")
    g.add_argument("--type-map", default="", metavar="MAP",
                   help="vType -> platoonctl type, as platoonctl run --type-map")
    g.add_argument("--unmapped", choices=["error", "HV", "AV"], default="error",
                   help="type of vehicles nothing maps, as platoonctl run")
    g.add_argument("--dynamics", choices=["sumo", "paper"], default="sumo",
                   help="car-following laws of the runs, as platoonctl run")
    g.add_argument("--round", type=float, default=150.0, metavar="S",
                   help="length of one decision round, the reward's window [s]; the K "
                   "(--rounds) rounds end at the run's end")
    g.add_argument("--end", type=float, default=None, metavar="S",
                   help="simulated end of each run [s] (default: the scenario's)")
    g.add_argument("--workers", type=int, default=2,
                   help="SUMO worker processes stepping episodes side by side")
    g.add_argument("--ray", default=None, metavar="ADDRESS",
                   help="run the workers as Ray actors of the cluster at ADDRESS")
    g.add_argument("--init", default=None, metavar="POLICY",
                   help="fine-tune: start from this policy (file or shipped name); its "
                   "--hidden, --obs-version and v_e grid are taken over, its deployment "
                   "threshold at --init-v-e is folded into the output bias")
    g.add_argument("--init-v-e", type=float, default=20.0, metavar="M/S",
                   help="v_e of the --init policy's deployment threshold that is kept [m/s]")
    g.add_argument("--fallback", default="ps2", metavar="POLICY",
                   help="policy of C vehicles before their first decision (warm-up, "
                   "vehicles that entered since the last round)")
    g.add_argument("--orders", type=int, default=8,
                   help="type orders (and SUMO seeds) of the training stream per paper "
                   "scenario: replications 0..N-1 of --orders-seed")
    g.add_argument("--orders-seed", type=int, default=303,
                   help="master seed of the training stream's type orders and SUMO seeds "
                   "(experiment disturbance --seed; keep it off the reporting stream's)")
    g.add_argument("--sd-from-first-decision", action="store_true",
                   help="integrate the reward's speed SD from the first decision round on "
                   "(default: from the disturbance's start, as the SUMO-measured reward of "
                   "issue 26)")
    g.add_argument("--decel-range", type=float, nargs=2, default=None, metavar=("LO", "HI"),
                   help="draw the disturbance's deceleration per episode [m/s^2] (default: "
                   "the run's 1.0)")


def _sumo_given(args: argparse.Namespace, given: dict) -> dict:
    """The Args fields of --env sumo: the env config, the init policy's shape, the model
    profile of the dynamics (the sidecar says which laws it was trained under)."""
    from platoonctl.envs.sumo_config import SumoEnvConfig

    out = {"env": "sumo", "workers": args.workers, "ray": args.ray, "init": args.init,
           "init_v_e": args.init_v_e, "model": args.dynamics, "mix": "fixed",
           "v_e_range": None}
    if args.init is not None:
        from platoonctl.train.sumo_train import init_layers

        w, _b, meta = init_layers(args.init)
        ta = meta.get("training_args") or {}
        out |= {"hidden": int(w[0].shape[0]), "obs_version": int(meta.get("obs_version", 1)),
                "critic_hidden": int(ta.get("critic_hidden", 64))}
        if ta.get("v_e_range") is not None:  # the grid the controller tells v_e on
            out |= {"v_e_range": tuple(ta["v_e_range"]),
                    "v_e_step": float(ta.get("v_e_step", given["v_e_step"])),
                    "mix": ta.get("mix", "fixed")}
    obs_version = out.get("obs_version", given["obs_version"])
    out["sumo"] = SumoEnvConfig(
        scenarios=tuple(args.scenario or ("paper_p20", "paper_p30", "paper_p40")),
        dynamics=args.dynamics, type_map=args.type_map, unmapped=args.unmapped,
        rounds=given["rounds"], round_s=args.round, end_s=args.end,
        fallback=args.fallback, obs_version=obs_version, n_orders=args.orders,
        master_seed=args.orders_seed, sd_from_disturbance=not args.sd_from_first_decision,
        decel_range=tuple(args.decel_range) if args.decel_range else None)
    from platoonctl.envs.sumo_episode import check_scenarios

    check_scenarios(out["sumo"])  # the run's one-line errors, before anything is written
    out["obs_version"] = obs_version
    out["episodes_per_iter"] = args.episodes_per_iter or 2 * args.workers
    out["val_episodes"] = args.val_episodes or args.workers
    return out


def run(args: argparse.Namespace) -> int:
    import importlib

    from platoonctl.extras import require

    require("torch")
    mod = importlib.import_module(ALGOS[args.algo])
    fields = {f.name for f in dataclasses.fields(mod.Args)}
    # one v_e (--v-e) or a range on a grid (--v-e-range, --v-e-step): checked as a VeSpec
    ve = VeSpec(args.v_e) if args.v_e is not None else VeSpec(*args.v_e_range, args.v_e_step)
    mix = "uniform" if args.random_penetration and args.mix == "general" else args.mix
    if "mix" not in fields and not ve.is_fixed:
        ve = VeSpec(V_E_DEFAULT_MS)  # trainers without the distribution: one v_e
    given = {
        "out": args.out, "iterations": args.iterations, "time_budget_s": args.time_budget,
        "seed": args.seed, "resume": args.resume, "progress": not args.no_progress,
        # the one-speed field keeps the paper's v_e beside a range (older sidecars did too)
        "v_e": ve.lo if ve.is_fixed else V_E_DEFAULT_MS,
        "v_e_range": None if ve.is_fixed else ve.bounds,
        "v_e_step": args.v_e_step, "mix": mix, "p_range": tuple(args.p_range),
        "dirichlet_alpha": args.dirichlet_alpha, "dirichlet_share": args.dirichlet_share,
        "obs_version": args.obs_version, "credit": args.credit, "margin": args.margin,
        "hinge_weight": args.hinge_weight, "bc_margin": args.bc_margin,
        "temperature": args.temperature, "bc_canonical": args.bc_canonical,
        "threshold_by_ve": args.threshold_by_ve, "select_margin": args.select_margin,
        "n_vehicles": args.n, "episodes_per_iter": args.episodes_per_iter or 32,
        "rounds": args.rounds, "p_cav": args.p_cav, "p_chv": args.p_chv, "p_av": args.p_av,
        "p_hv": args.p_hv, "random_penetration": args.random_penetration, "l_max": args.l_max,
        "comm_range_m": args.comm_range, "lr": args.lr, "gamma": args.gamma,
        "gae_lambda": args.gae_lambda, "clip_coef": args.clip, "vf_coef": args.vf_coef,
        "ent_coef": args.ent_coef, "update_epochs": args.update_epochs,
        "minibatches": args.minibatches, "hidden": args.hidden, "threads": args.threads,
        "init_join_prob": args.init_join_prob,
        "val_episodes": args.val_episodes or 64, "val_every": args.val_every,
        "bc_warmstart": args.bc_warmstart, "bc_sequences": args.bc_sequences,
        "bc_steps": args.bc_steps, "bc_budgets": tuple(args.bc_budgets), "tune_threshold": args.tune_threshold,
        "model": args.model,
    }
    from platoonctl.core.profile import resolve_profile

    resolve_profile(args.model)  # a bad --model: one line before anything is created
    if args.algo != "ppo" and args.model != "paper":
        raise ValueError(f"model: --algo {args.algo} trains on the paper's model only; "
                         "--model needs --algo ppo")
    if args.algo != "ppo":  # IPPO / MADDPG: the paper's fixed context (observation version 1)
        given |= {"mix": "fixed", "v_e_range": None, "obs_version": 1}
    from platoonctl.options.faults import faults_from

    fc = faults_from(args)
    given["faults"] = fc if fc.enabled else None
    if args.env == "sumo":
        if args.algo != "ppo":
            raise ValueError(f"env: --env sumo trains with --algo ppo, not {args.algo}")
        if args.ray is not None:
            from platoonctl.envs.workers import connect_ray

            connect_ray(args.ray)  # one line before anything is created when it cannot
        given |= _sumo_given(args, given)
    from platoonctl import outdir
    from platoonctl.train.resume import prepare_training

    targs = mod.Args(**{k: v for k, v in given.items() if k in fields})  # validates the values
    od = prepare_training(targs, args.algo, args.out, overwrite=args.overwrite,
                          export=args.export)
    with outdir.session(od):
        mod.train(dataclasses.replace(targs, out=str(od.work)))
        _record_final_out(od.work / "args.json", od.final)
    out = od.final
    print(f"trained: {out}/policy.safetensors (+ policy.json), log {out}/progress.csv, "
          f"curves {out}/curves.png")
    if args.export:
        from platoonctl.policy.drl import paths

        dst_w, dst_j = paths(args.export)
        dst_w.parent.mkdir(parents=True, exist_ok=True)
        src_w, src_j = paths(Path(out) / "policy")
        shutil.copyfile(src_w, dst_w)
        shutil.copyfile(src_j, dst_j)
        print(f"exported: {dst_w} + {dst_j.name}")
    return 0
