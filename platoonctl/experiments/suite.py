"""``platoonctl experiment all``: every experiment, then OUT/report.md.  ``--quick``: small sizes."""

from __future__ import annotations

import argparse
import sys
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

from platoonctl.experiments import bridge
from platoonctl.experiments import disturbance as D
from platoonctl.experiments import generalization as G
from platoonctl.experiments import report as R
from platoonctl.experiments import sensitivity as S
from platoonctl.experiments.common import drl_policy, parse_list, write_json
from platoonctl.experiments.dist_design import default_scenarios_dir, scenario_file
from platoonctl.experiments.executor import ExecOptions

EXPERIMENTS = ("generalization", "sensitivity", "disturbance")
#: --quick sizes: seconds, not minutes (used by the tests)
QUICK = {
    "trials": 100, "chunk": 50, "n_veh": 300,
    "v_values": (18.0, 20.0, 21.0, 22.0), "l_values": (2, 10, None), "sequences": 5,
    "train_sequences": 20,
}


def _say(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


def run_all(args: argparse.Namespace, opts: ExecOptions) -> Path:
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    skip = set(parse_list(args.skip, EXPERIMENTS, "skip")) if args.skip else set()
    q = bool(args.quick)
    # the analytic parts run the paper's model
    kept, analytic_notes, pfile = drl_policy(("drl", "ps2", "ps1", "oracle"), args.policy, "paper")
    wall: dict[str, float] = {}
    t_all = time.perf_counter()
    notes: dict[str, list[str]] = {}

    if "generalization" not in skip:
        n = list(analytic_notes)
        cfg = G.GeneralizationConfig(
            trials=QUICK["trials"] if q else 10_000, chunk=QUICK["chunk"] if q else 250,
            n_veh=QUICK["n_veh"] if q else 1000,
            seed=args.seed, policies=kept, policy_file=pfile,
        )
        t0 = time.perf_counter()
        G.run(cfg, out, replace(opts, desc="generalization"), n)
        wall["generalization"] = time.perf_counter() - t0
        notes["generalization"] = n

    if "sensitivity" not in skip:
        n = list(analytic_notes)
        scfg = S.SensitivityConfig(seed=args.seed, policies=kept, policy_file=pfile)
        if q:
            scfg = replace(scfg, v_values=QUICK["v_values"], l_values=QUICK["l_values"],
                           sequences=QUICK["sequences"], n_veh=QUICK["n_veh"])
        t0 = time.perf_counter()
        S.run(scfg, out, replace(opts, desc="sensitivity"), n)
        wall["sensitivity"] = time.perf_counter() - t0
        notes["sensitivity"] = n

    if "disturbance" not in skip:
        ok, why = bridge.available("sumo")
        scen = default_scenarios_dir()
        if not ok:
            msg = f"skipped disturbance: the SUMO co-simulation is not available: {why}"
            _say(f"note: {msg}")
            notes["disturbance"] = [msg]
        elif not scenario_file(scen, 0.1).is_file():
            msg = f"skipped disturbance: no scenarios under {scen}"
            _say(f"note: {msg}")
            notes["disturbance"] = [msg]
        else:
            pols = ["drl", "ps2", "ps1"] if pfile is not None else ["ps2", "ps1"]
            n = [] if pfile is not None else ["skipped drl: no policy file"]
            dyn = tuple(parse_list(args.dynamics.replace("both", "sumo,paper"),
                                   ("sumo", "paper"), "dynamics"))
            dfile, by_dyn = (D.drl_policies(args.policy, dyn, n) if pfile is not None
                             else (None, ()))
            dcfg = D.DisturbanceConfig(dynamics=dyn, policies=tuple(pols),
                                       policy_file=dfile, policy_by_dynamics=by_dyn,
                                       scenarios_dir=str(scen), seed=args.seed)
            if q:
                dcfg = D.quick(dcfg)
            t0 = time.perf_counter()
            D.run(dcfg, out, replace(opts, desc="disturbance"), n)
            wall["disturbance"] = time.perf_counter() - t0
            notes["disturbance"] = n

    write_json(out / "all_summary.json", {"quick": q, "wall_s": wall, "notes": notes})
    t0 = time.perf_counter()
    R.run_training_eval(out, args.policy, replace(opts, desc="training eval"),
                        sequences=QUICK["train_sequences"] if q else 200, seed=args.seed,
                        n_veh=QUICK["n_veh"] if q else 1000)
    path = R.write_report(out, policy=args.policy, run_eval=False,
                          wall={**wall, "report": time.perf_counter() - t0,
                                "all": time.perf_counter() - t_all})
    meta: dict[str, Any] = {"quick": q, "wall_s": wall, "notes": notes,
                            "total_s": time.perf_counter() - t_all}
    write_json(out / "all_summary.json", meta)
    return path
