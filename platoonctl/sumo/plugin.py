"""The plugin face: platoonctl's platoon controller inside your own libsumo loop.

``prepare`` reads your scenario (the same type resolution as ``platoonctl run``: vehicle and
vType ``platoonctl.type`` params, ``type_map``, ``unmapped``), writes the derived pattern vTypes
into ``workdir`` (your files are not touched) and gives the extra SUMO arguments that load
them.  Start SUMO yourself with those arguments, then attach the controller as a step
listener (docs/examples/own_loop.py)::

    plugin = prepare("my.sumocfg", "work/", type_map="car*=HV,cav=CAV")
    libsumo.start(["sumo", "-c", "my.sumocfg", *plugin.sumo_args])
    ctrl = plugin.controller("ps2")
    libsumo.addStepListener(ListenerAdapter(ctrl))
    while libsumo.simulation.getMinExpectedNumber() > 0:
        libsumo.simulationStep()
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from platoonctl import atomic
from platoonctl.policy.base import Policy, resolve_policy
from platoonctl.sumo.controller import ControllerConfig, PlatoonController
from platoonctl.sumo.inputs import Scenario, read_scenario
from platoonctl.sumo.vtypes import Catalog, TypeMap, derived_vtypes_xml, resolve_types

VTYPES_FILE = "platoonctl.vtypes.add.xml"


@dataclass(frozen=True)
class Plugin:
    scenario: Scenario
    catalog: Catalog
    vtypes_file: Path
    sumo_args: tuple[str, ...]  # add to your sumo command line (after -c)

    def controller(self, policy: str | Policy = "ps2", cfg: ControllerConfig | None = None,
                   adapter=None) -> PlatoonController:
        """A PlatoonController for the running SUMO (started by you with ``sumo_args``); a
        policy name resolves by the controller's dynamics (``drl``'s generalist, the oracle's
        model profile)."""
        from platoonctl.sumo.adapter import SumoAdapter

        ad = adapter or SumoAdapter()
        ad.use_road(self.scenario.road.offsets)
        ad.use_lanes(self.scenario.road.lane_keys)
        cfg = cfg or ControllerConfig()
        pol = resolve_policy(policy, cfg.dynamics.value) if isinstance(policy, str) else policy
        return PlatoonController(ad, pol, cfg, catalog=self.catalog)


def prepare(scenario: Path | str, workdir: Path | str, type_map: str = "",
            unmapped: str = "error") -> Plugin:
    sc = read_scenario(scenario)
    tmap = TypeMap.parse(type_map)
    res = resolve_types(sc, tmap, unmapped)
    work = Path(workdir)
    work.mkdir(parents=True, exist_ok=True)
    f = work / VTYPES_FILE
    atomic.write_text(f, derived_vtypes_xml(sc, res))
    adds = [str(p.resolve()) for p in sc.additional] + [str(f.resolve())]
    return Plugin(sc, Catalog(res, sc.vtypes, tmap), f, ("--additional-files", ",".join(adds)))
