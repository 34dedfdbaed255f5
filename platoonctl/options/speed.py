"""The speed options (core/speeds.py's vocabulary): ``--v-e`` for the analytic operating speed,
``--v-recovery`` for a SUMO run's recovery reference.  ``--v-ref``, the name both used to
share, stays accepted as an alias of each."""

from __future__ import annotations

import argparse

from platoonctl.core.speeds import V_E_DEFAULT_MS, V_E_TRAIN_RANGE_MS, V_E_TRAIN_STEP_MS


def add_v_e(g: argparse._ActionsContainer, what: str, *, default: float | None = V_E_DEFAULT_MS,
            many: bool = False, default_text: str | None = None) -> None:
    """``--v-e`` (alias ``--v-ref``): the analytic model's operating speed; ``many``: one or
    more speeds.  ``what`` says what it is the operating speed of, ``default_text`` overrides
    the help's default."""
    shown = default_text if default_text is not None else f"default {default:g}"
    g.add_argument("--v-e", "--v-ref", dest="v_e", type=float, default=default,
                   nargs="+" if many else None, metavar="M/S",
                   help=f"operating speed v_e {what} [m/s] ({shown})")


def add_v_e_training(g: argparse._ActionsContainer) -> None:
    """Training's v_e: one speed, or a range drawn per episode on a grid."""
    lo, hi = V_E_TRAIN_RANGE_MS
    g.add_argument("--v-e", "--v-ref", dest="v_e", type=float, default=None, metavar="M/S",
                   help="train at this one operating speed v_e [m/s] (instead of --v-e-range)")
    g.add_argument("--v-e-range", "--v-ref-range", dest="v_e_range", type=float, nargs=2,
                   default=[lo, hi], metavar=("LO", "HI"),
                   help="draw v_e ~ U[LO, HI] per episode on a grid of --v-e-step [m/s] "
                   "(ppo; ignored when --v-e is given)")
    g.add_argument("--v-e-step", "--v-ref-step", dest="v_e_step", type=float,
                   default=V_E_TRAIN_STEP_MS, metavar="M/S",
                   help="grid of the drawn v_e [m/s]; 0 = continuous")


def add_v_recovery(g: argparse._ActionsContainer, type_=float) -> None:
    """``--v-recovery`` (alias ``--v-ref``): a SUMO run's recovery reference speed."""
    g.add_argument("--v-recovery", "--v-ref", dest="v_recovery", type=type_, default=None,
                   metavar="M/S",
                   help="recovery reference speed (and dev_max) [m/s]; default: the "
                   "disturbance vehicle's measured speed just before the dip (20 without a "
                   "disturbance)")
