"""Real FCD fixtures: a tiny SUMO run (libsumo) with vTypes named per the FCD contract.

Road order, front to back, and the roles the replay must derive (from the patterns in the vType
ids, or from the platoon / z params when ``params=True``):

    v0 leader (scenario leader) | v1 cav_A lead | v2 cav_PA | v3 chv_PH | v4 hv_H (bridged)
    | v5 cav_PA | v6 av_A free | v7 chv_H free | v8 cav_CA lead | v9 cav_PA | v10 hv_H free
    | v11 chv_CH free

From about t = SPLIT_TIME v2 is cav_CA: it leads a new platoon (v2..v5) and v1 becomes free.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

VEHICLES = [
    ("v0", "leader"), ("v1", "cav_A"), ("v2", "cav_PA"), ("v3", "chv_PH"), ("v4", "hv_H"),
    ("v5", "cav_PA"), ("v6", "av_A"), ("v7", "chv_H"), ("v8", "cav_CA"), ("v9", "cav_PA"),
    ("v10", "hv_H"), ("v11", "chv_CH"),
]  # fmt: skip
VTYPES = sorted({t for _, t in VEHICLES} | {"cav_CA"})
SPACING_M = 30.0
SPEED_MPS = 15.0
SPLIT_TIME = 2.0
END_TIME = 4.0
#: platoon params before / after the split: (index of the platoon's leader, z = position);
#: written like platoonctl run does: platoon = the leader's id for members only, z = 0 for others
PARAMS_BEFORE = {"v1": (1, 1), "v2": (1, 2), "v3": (1, 3), "v4": (1, 4), "v5": (1, 5),
                 "v8": (8, 1), "v9": (8, 2)}  # fmt: skip
PARAMS_AFTER = {"v2": (2, 1), "v3": (2, 2), "v4": (2, 3), "v5": (2, 4), "v8": (8, 1), "v9": (8, 2)}

# run in a child process: libsumo allows one simulation per process
_SIM = r"""
import json, sys
import libsumo as ls
cfg, params = sys.argv[1], sys.argv[2] == "1"
before, after = (json.loads(a) for a in sys.argv[3:5])
split, end = float(sys.argv[5]), float(sys.argv[6])
ls.start(["sumo", "-c", cfg])
while ls.simulation.getMinExpectedNumber() > 0 and ls.simulation.getTime() < end - 1e-9:
    t = ls.simulation.getTime()
    if abs(t - (split - 0.1)) < 1e-6:
        ls.vehicle.setType("v2", "cav_CA")
    if params:
        table = before if t < split - 0.1 - 1e-6 else after
        for vid in ls.vehicle.getIDList():  # as platoonctl run writes them
            p, z = table.get(vid, (-1, 0))
            if p >= 0:
                ls.vehicle.setParameter(vid, "platoon", f"v{p}")
            ls.vehicle.setParameter(vid, "z", str(z))
    ls.simulationStep()
ls.close()
"""


def make_run(run_dir: Path, params: bool) -> Path:
    """Write a scenario and run it with libsumo (in a child process: one libsumo per process)."""
    run_dir.mkdir(parents=True, exist_ok=True)
    scen = run_dir / "scenario"
    scen.mkdir(exist_ok=True)
    (scen / "road.nod.xml").write_text(
        '<nodes><node id="a" x="0" y="0"/><node id="b" x="2000" y="0"/></nodes>\n'
    )
    (scen / "road.edg.xml").write_text(
        '<edges><edge id="road" from="a" to="b" numLanes="1" speed="33.3"/></edges>\n'
    )
    bindir = Path(sys.executable).parent
    subprocess.run(
        [str(bindir / "netconvert"), "-n", "road.nod.xml", "-e", "road.edg.xml", "-o", "net.net.xml",
         "--no-warnings"],
        cwd=scen, check=True, capture_output=True,
    )  # fmt: skip
    types = "\n".join(
        f'  <vType id="{t}" carFollowModel="IDM" tau="1.0" minGap="2" length="5" sigma="0"/>'
        for t in VTYPES
    )
    n = len(VEHICLES)
    vehs = "\n".join(
        f'  <vehicle id="{vid}" type="{t}" route="r" depart="0" '
        f'departPos="{100 + SPACING_M * (n - 1 - i):.1f}" departSpeed="{SPEED_MPS}" '
        f'insertionChecks="none"/>'
        for i, (vid, t) in enumerate(VEHICLES)
    )
    (scen / "routes.rou.xml").write_text(
        f'<routes>\n{types}\n  <route id="r" edges="road"/>\n{vehs}\n</routes>\n'
    )
    fcd = (run_dir / "fcd.xml").resolve()
    extra = '<fcd-output.params value="platoon,z"/>' if params else ""
    (scen / "scenario.sumocfg").write_text(
        f"""<configuration>
  <input><net-file value="net.net.xml"/><route-files value="routes.rou.xml"/></input>
  <time><begin value="0"/><end value="{END_TIME}"/><step-length value="0.1"/></time>
  <output><fcd-output value="{fcd}"/>{extra}</output>
  <report><no-step-log value="true"/><no-warnings value="true"/></report>
</configuration>
"""
    )
    subprocess.run(
        [sys.executable, "-c", _SIM, str(scen / "scenario.sumocfg"), "1" if params else "0",
         json.dumps(PARAMS_BEFORE), json.dumps(PARAMS_AFTER), str(SPLIT_TIME), str(END_TIME)],
        check=True, capture_output=True, timeout=120,
    )  # fmt: skip
    (run_dir / "config.json").write_text(
        json.dumps({"scenario": str(scen / "scenario.sumocfg"), "seed": 0}, indent=2)
    )
    return run_dir


@pytest.fixture(scope="session")
def run_params(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return make_run(tmp_path_factory.mktemp("run_params"), params=True)


@pytest.fixture(scope="session")
def run_patterns(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return make_run(tmp_path_factory.mktemp("run_patterns"), params=False)
