"""The options layer's faults: the fault model's command-line options (``platoonctl run``,
``platoonctl train``), ``add_fault_options(parser)`` and ``faults_from(args)`` -> FaultConfig.
"""

from __future__ import annotations

import argparse

from platoonctl.core.faults import FaultConfig
from platoonctl.options.number import number


def parse_burst(text: str) -> tuple[float, float, float]:
    """'P_GB,P_BG[,LOSS_BAD]' -> (p_good_to_bad, p_bad_to_good, loss_bad)."""
    parts = [p.strip() for p in str(text).split(",")]
    if len(parts) not in (2, 3):
        raise argparse.ArgumentTypeError(
            f"expected P_GB,P_BG[,LOSS_BAD] (2 or 3 numbers), got {text!r}")
    vals = [number(p) for p in parts]
    return (vals[0], vals[1], vals[2] if len(vals) == 3 else 1.0)


def add_fault_options(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group(
        "faults (per control interval; default: none, the paper's ideal case)",
        "A member whose view of a platoon mate is lost (V2V message lost, or a bridged H "
        "vehicle's state not relayed by its adjacent CAV) splits the platoon there for that "
        "interval (PS2's integrity rule); it re-forms by the normal join rules.")
    g.add_argument("--v2v-loss", type=number, default=0.0, metavar="P",
                   help="probability that the message on a V2V link (C vehicle -> the C "
                   "vehicle behind it) is lost in an interval (the good state's loss with "
                   "--v2v-burst) [0-1]")
    g.add_argument("--v2v-burst", type=parse_burst, default=None, metavar="P_GB,P_BG[,LOSS_BAD]",
                   help="bursty loss, Gilbert-Elliott per link: good->bad and bad->good "
                   "transition probabilities per interval, and the loss in the bad state "
                   "(default 1) [0-1 each]")
    g.add_argument("--v2v-latency", type=int, default=0, metavar="K",
                   help="age of V2V information [control intervals]: observations of the "
                   "neighbours (and, with --dynamics paper, the CACC leader speed) are K "
                   "intervals old")
    g.add_argument("--sensor-dropout", type=number, default=0.0, metavar="P",
                   help="probability that a CAV's sensing of its adjacent H vehicles fails in "
                   "an interval, so it cannot relay their state [0-1]")
    g.add_argument("--obs-noise", type=number, default=0.0, metavar="SIGMA_M",
                   help="SD of the Gaussian error on measured distances [m] (range check; gap "
                   "of the ACC/CACC laws with --dynamics paper)")
    g.add_argument("--obs-noise-speed", type=number, default=0.0, metavar="SIGMA_MPS",
                   help="SD of the Gaussian error on the measured leader speed [m/s] (with "
                   "--dynamics paper)")
    g.add_argument("--fault-seed", type=int, default=0, metavar="N",
                   help="seed of the fault draws (same seed, same faults)")


def faults_from(args: argparse.Namespace) -> FaultConfig:
    """FaultConfig from the parsed options (ValueError naming the field on bad values)."""
    gb, bg, lb = args.v2v_burst if args.v2v_burst is not None else (0.0, 1.0, 1.0)
    return FaultConfig(
        v2v_loss=args.v2v_loss, p_good_to_bad=gb, p_bad_to_good=bg, loss_bad=lb,
        v2v_latency=args.v2v_latency, sensor_dropout=args.sensor_dropout,
        obs_noise_m=args.obs_noise, obs_noise_mps=args.obs_noise_speed, seed=args.fault_seed,
    )
