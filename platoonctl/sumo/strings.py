"""Homogeneous vehicle strings in SUMO: what ``experiment validate`` measures against a profile.

A straight single-lane road (netconvert, 40 km), a front vehicle driven by ``setSpeed`` with a
prescribed speed profile, and n followers of one vType (a pattern's vType: the derived pattern
vType of a CAV/CHV vType, or an AV/HV vType as written), all inserted at v_e.

- ``sumo`` dynamics: the followers run SUMO's own law (CACC patterns with
  caccCommunicationsOverrideMode 3, as the controller sets them);
- ``paper`` dynamics: ACC/CACC followers get the Appendix-B law every step (``pattern_accel``,
  setSpeed under speed mode 0, as ``run --dynamics paper``); IDM followers run SUMO's IDM,
  which is the paper's.

``settle_spacing`` measures a pattern's equilibrium spacing with one follower started off its
equilibrium; ``run_string`` records every vehicle's speed for frequency analysis.
"""

from __future__ import annotations

import subprocess
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from platoonctl.core.models import ModelParams, pattern_accel
from platoonctl.core.types import PATTERN_MODEL, Model
from platoonctl.errors import ScenarioError, raise_pending
from platoonctl.sumo.scenario import netconvert_binary

ROAD_M = 40_000.0
PAPER_SPEED_MODE = 0  # all SUMO checks off: the motion is exactly the law


@dataclass(frozen=True)
class StringSetup:
    vtype_file: Path  # additional file defining ``vtype``
    vtype: str
    pattern: int
    dynamics: str  # "sumo" | "paper"
    step_length_s: float
    params: ModelParams = ModelParams()
    #: the road's speed limit [m/s]: the probe lane's of the profile (IDM's desired speed is
    #: limit x speedFactor, so the string must drive where the law was calibrated)
    road_speed: float = 40.0
    #: caccCommunicationsOverrideMode of CACC followers: 3 (a CACC pattern, as the
    #: controller), 2 (an AV/HV vType on SUMO's CACC as written: its ACC fallback, as
    #: calibrated); None: 3 for CACC patterns, nothing else
    cacc_mode: int | None = None
    #: the followers' vTypes (a pattern of several vTypes, mixed in their shares); () = all
    #: ``vtype``
    followers: tuple[str, ...] = ()
    #: each follower's own front-to-front spacing behind a leader of its own length [m] (with
    #: ``followers``)
    own_spacing: tuple[float, ...] = ()


def write_road(folder: Path, speed: float = 40.0) -> Path:
    nod, edg, net = folder / "r.nod.xml", folder / "r.edg.xml", folder / "r.net.xml"
    nod.write_text(f'<nodes><node id="a" x="0" y="0"/><node id="b" x="{ROAD_M:g}" y="0"/>'
                   "</nodes>\n")
    edg.write_text(f'<edges><edge id="road" from="a" to="b" numLanes="1" speed="{speed:g}"/></edges>\n')
    r = subprocess.run([netconvert_binary(), "-n", str(nod), "-e", str(edg), "-o", str(net),
                        "--no-warnings", "true"], capture_output=True, text=True)
    if r.returncode != 0:
        raise ScenarioError(f"netconvert failed: {r.stderr.strip().splitlines()[-1:]}")
    return net


class StringSim:
    """One string run through the adapter (libsumo)."""

    def __init__(self, setup: StringSetup, spacings: NDArray[np.float64], v0: float,
                 adapter=None) -> None:
        from platoonctl.sumo.adapter import SumoAdapter

        self.s = setup
        self.ad = adapter or SumoAdapter()
        self._tmp = tempfile.TemporaryDirectory(prefix="platoonctl-string-")
        folder = Path(self._tmp.name)
        net = write_road(folder, setup.road_speed)
        n = len(spacings) + 1
        self.ids = [f"s{i:03d}" for i in range(n)]
        types = [setup.vtype, *(setup.followers or [setup.vtype] * (n - 1))]
        # front first: vehicle i sits spacings[i - 1] behind vehicle i - 1
        pos = -np.concatenate([[0.0], np.cumsum(spacings)])
        pos = pos - pos.min() + 50.0
        routes = folder / "string.rou.xml"
        veh = "".join(f'  <vehicle id="{vid}" type="{types[i]}" route="r" depart="0" '
                      f'departPos="{pos[i]:.6f}" departSpeed="{v0:.6f}" '
                      'insertionChecks="none"/>\n' for i, vid in enumerate(self.ids))
        routes.write_text(f'<routes>\n  <route id="r" edges="road"/>\n{veh}</routes>\n')
        self.ad.start(["-n", str(net), "-a", str(setup.vtype_file), "-r", str(routes),
                       "--step-length", f"{setup.step_length_s:g}", "--no-step-log", "true",
                       "--collision.action", "warn", "--collision.mingap-factor", "0"],
                      folder / "sumo.log")
        vals = self.ad.vtype_values(setup.vtype)
        self.length, self.min_gap = float(vals["length"]), float(vals["minGap"])
        self.ad.step()
        missing = [v for v in self.ids if v not in self.ad.vehicle_ids()]
        if missing:
            raise ScenarioError(f"vType {setup.vtype!r}: {len(missing)} string vehicles could "
                                "not be inserted")
        self.ad.set_speed_mode(self.ids[0], PAPER_SPEED_MODE)
        mode = setup.cacc_mode if setup.cacc_mode is not None else (
            3 if PATTERN_MODEL[setup.pattern] == Model.CACC else None)
        self.paper = setup.dynamics == "paper" and PATTERN_MODEL[setup.pattern] != Model.IDM
        factors = {vt: float(self.ad.vtype_values(vt)["speedFactor"]) for vt in set(types)}
        for vid, vt in zip(self.ids[1:], types[1:], strict=True):
            # the vType's mean speed factor (as calibrated): no speedDev draw per vehicle
            self.ad.set_speed_factor(vid, factors[vt])
            if mode is not None:
                self.ad.try_cacc_override(vid, mode)
            if self.paper:
                self.ad.set_speed_mode(vid, PAPER_SPEED_MODE)
        self._state = (self.ad.read_positions(self.ids), self.ad.read_speeds(self.ids))
        self.T = setup.params.headways_s[setup.pattern]
        self.model = np.full(n - 1, PATTERN_MODEL[setup.pattern], dtype=np.int8)

    def close(self) -> None:
        self.ad.close()
        self._tmp.cleanup()

    def step(self, lead_speed: float) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Command the front vehicle (and paper-law followers), advance one step; returns
        (positions, speeds) after the step, front first."""
        raise_pending()  # a signal whose exception a library swallowed: stop at this step
        dt = self.s.step_length_s
        if self.paper:
            pos, v = self._state
            gap = pos[:-1] - pos[1:] - self.length
            a = pattern_accel(self.model, gap + self.s.params.s0 - self.min_gap, v[1:],
                              v[:-1] - v[1:], self.T, self.s.params)
            self.ad.set_speeds(self.ids[1:], np.maximum(v[1:] + a * dt, 0.0))
        self.ad.set_speed(self.ids[0], float(lead_speed))
        self.ad.step()
        self._state = (self.ad.read_positions(self.ids), self.ad.read_speeds(self.ids))
        return self._state

    def collided(self) -> bool:
        return bool(self.ad.colliding_ids())


def settle_spacing(setup: StringSetup, v_e: float, start_spacing: float,
                   seconds: float = 400.0) -> tuple[float, float]:
    """(measured equilibrium front-to-front spacing [m], its drift over the last 10 % [m]) of
    one follower started at ``start_spacing`` behind a front vehicle at constant v_e."""
    sim = StringSim(setup, np.array([start_spacing]), v_e)
    try:
        n = int(round(seconds / setup.step_length_s))
        sp = np.empty(n)
        for k in range(n):
            pos, _ = sim.step(v_e)
            sp[k] = pos[0] - pos[1]
    finally:
        sim.close()
    tail = sp[int(0.9 * n):]
    return float(sp[-1]), float(np.max(tail) - np.min(tail))


def _lengths(setup: StringSetup) -> dict[str, float]:
    """The string's vTypes' lengths [m], read from the additional file."""
    import xml.etree.ElementTree as ET

    root = ET.parse(setup.vtype_file).getroot()
    return {el.get("id", ""): float(el.get("length", "5")) for el in root.iter("vType")}


def run_string(setup: StringSetup, spacing: float, n_followers: int, v_e: float,
               lead: NDArray[np.float64]) -> tuple[NDArray[np.float64], bool]:
    """Speeds (steps x vehicles, front first) of a string driven by the front speeds ``lead``
    (one per step), inserted at ``spacing`` [m]; and whether any vehicle collided."""
    if setup.followers:  # each follower its own spacing, behind its leader's length
        lengths = {vt: float(v) for vt, v in _lengths(setup).items()}
        kinds = [setup.vtype, *setup.followers]
        sp = np.array([s - lengths[kinds[i + 1]] + lengths[kinds[i]]
                       for i, s in enumerate(setup.own_spacing)])
    else:
        sp = np.full(n_followers, spacing)
    sim = StringSim(setup, sp, v_e)
    out = np.empty((len(lead), n_followers + 1))
    hit = False
    try:
        for k, u in enumerate(lead):
            _, out[k] = sim.step(float(u))
            hit = hit or sim.collided()
    finally:
        sim.close()
    return out, hit
