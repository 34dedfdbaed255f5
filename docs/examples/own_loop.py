"""platoonctl's platoon controller inside *your* libsumo loop (the plugin face).

    python docs/examples/own_loop.py SCENARIO.sumocfg [TYPE_MAP] [WORKDIR]

e.g. ``python docs/examples/own_loop.py sumo_scenarios/flows_mixed/scenario.sumocfg
@sumo_scenarios/flows_mixed/types.toml /tmp/work``.  Only the lines marked "platoonctl" are
ours; the loop, the SUMO options and what you read each step are yours.  tests/sumo/
test_open_world.py runs this file.
"""

from __future__ import annotations

import sys
import tempfile

import libsumo

from platoonctl.sumo.adapter import ListenerAdapter  # platoonctl
from platoonctl.sumo.plugin import prepare  # platoonctl


def main(cfg: str, type_map: str = "", workdir: str | None = None, end_s: float = 120.0) -> int:
    work = workdir or tempfile.mkdtemp(prefix="platoonctl-plugin-")
    plugin = prepare(cfg, work, type_map=type_map)  # platoonctl: types + derived vTypes
    libsumo.start(["sumo", "-c", cfg, *plugin.sumo_args, "--no-step-log", "true"])
    try:
        ctrl = plugin.controller("ps2")  # platoonctl: PS2 (or "drl", a Policy object, ...)
        listener = libsumo.addStepListener(ListenerAdapter(ctrl))  # platoonctl
        max_platoon = 0
        while libsumo.simulation.getTime() < end_s and \
                libsumo.simulation.getMinExpectedNumber() > 0:
            libsumo.simulationStep()  # your step; the controller runs right after it
            if ctrl.topology is not None and len(ctrl.topology.size):
                max_platoon = max(max_platoon, int(ctrl.topology.size.max()))
        libsumo.removeStepListener(listener)
        print(f"t={libsumo.simulation.getTime():g} s  control rounds={ctrl.n_rounds}  "
              f"largest platoon={max_platoon}")
    finally:
        libsumo.close()
    return 0


if __name__ == "__main__":
    sys.exit(main(*sys.argv[1:4]))
