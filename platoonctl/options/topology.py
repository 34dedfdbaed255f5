"""The topology options (``--l-max``, ``--range``, ``--bridging``) of run, train, analyze and
the experiments: one definition, with TopologyConfig's own defaults."""

from __future__ import annotations

import argparse
from collections.abc import Callable

from platoonctl.core.topology import Bridging, TopologyConfig


def add_topology(g: argparse._ActionsContainer, *, bridging: bool = True,
                 number: Callable[[str], float] = float, range_note: str = "") -> None:
    """``--l-max`` [vehicles], ``--range`` [m] (dest ``comm_range``) and, with ``bridging``,
    ``--bridging``; ``number`` parses the range (run's gives its own one-line error)."""
    d = TopologyConfig()
    g.add_argument("--l-max", type=int, default=d.l_max, metavar="VEH",
                   help="maximum platoon size [vehicles]; unbounded if unset")
    g.add_argument("--range", dest="comm_range", type=number, default=d.comm_range_m,
                   metavar="M", help=f"V2V communication range of a C vehicle{range_note} [m]")
    if bridging:
        g.add_argument("--bridging", choices=[b.value for b in Bridging],
                       default=Bridging(d.bridging).value,
                       help="PS2 two-H bridge rule: table2 = only CAV-H-H-CAV; loose = also "
                       "CAV-H-H-CHV")
