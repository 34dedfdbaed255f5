"""The only module that imports libsumo and traci (ruff TID251 and tests/sumo/test_imports.py enforce it).

- ``sumo_check(cfg, extra)`` (re-exported from ``platoonctl.sumo.check``): ``sumo -c cfg -X
  always --end 0`` as a subprocess, before libsumo sees the scenario; ScenarioError with
  SUMO's own error line.
- ``SumoAdapter``: start / step / close (idempotent) around libsumo's singleton, SUMO's stderr
  captured to a file from ``start`` to ``close`` (fd 2 redirect: libsumo's exceptions often say
  only "Process Error"; the real message is on stderr), bulk state reads as numpy arrays in
  road order, and thin setters.
- ``ListenerAdapter``: wraps any object with ``step(t) -> bool`` as a libsumo StepListener,
  so the platoon controller runs inside anyone's libsumo loop (like simpla).
"""

from __future__ import annotations

import contextlib
import functools
import io
import math
import os
import subprocess
import sys
import tempfile
import time
from collections import defaultdict
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import IO

import libsumo  # the one module allowed to import SUMO's Python APIs
import numpy as np
import traci  # sumo-gui replay socket (libsumo cannot drive sumo-gui)
import traci.connection
import traci.main
from numpy.typing import NDArray

from platoonctl.core.lane_order import lane_order
from platoonctl.errors import PlatoonctlError, ScenarioError

# SUMO's check (``sumo -X always``, a subprocess) lives in platoonctl.sumo.check, which imports
# no SUMO API: the run starts it before libsumo is imported, and the two overlap
from platoonctl.sumo.check import _first_error, sumo_binary, sumo_check  # noqa: F401

TraCIException = libsumo.TraCIException
INVALID = libsumo.INVALID_DOUBLE_VALUE


# ------------------------------------------------------------------------------ adapter


@dataclass
class VehicleState:
    """Struct of arrays, road order (index 0 = front)."""

    ids: list[str]
    pos: NDArray[np.float64]  # lane position of the front bumper [m]
    speed: NDArray[np.float64]  # [m/s]
    accel: NDArray[np.float64]  # acceleration of the last step [m/s^2]
    #: lane key of each vehicle (multi-lane corridors, ``inputs.Road.lane_keys``); None = one
    #: lane.  With lanes the rows are in lane order (``core.lane_order``): lane blocks.
    lane: NDArray[np.int64] | None = None


@dataclass(frozen=True)
class VTypeLimits:
    """A vType's geometry and dynamic limits as SUMO holds them."""

    length: float  # [m]
    min_gap: float  # [m]
    tau: float  # [s]
    accel: float  # [m/s^2]
    decel: float  # [m/s^2]
    emergency_decel: float  # [m/s^2]
    max_speed: float  # [m/s]
    vclass: str


@dataclass(frozen=True)
class GuiOptions:
    """Run the co-simulation in sumo-gui over TraCI instead of in-process libsumo."""

    binary: str  # the sumo-gui executable
    delay_s: float = 0.0  # minimum wall time per step [s]
    connect_timeout_s: float = 30.0
    env: dict[str, str] | None = None  # sumo-gui's environment (DISPLAY); None = ours
    extra_args: tuple[str, ...] = ()  # more sumo-gui options (view settings, window size)


class _Default(dict):
    """A dict with a default for missing keys (``map(d.__getitem__, ...)`` at C speed)."""

    def __init__(self, items: dict, default: object) -> None:
        super().__init__(items)
        self.default = default

    def __missing__(self, key: object) -> object:
        return self.default


def _in_lane_order(lane: NDArray[np.int64], pos: NDArray[np.float64]) -> bool:
    """Rows already in lane blocks, front to back (``core.lane_order`` keeps them as they
    are)."""
    d = lane[1:] - lane[:-1]
    return bool((d >= 0).all() and ((d > 0) | (pos[:-1] >= pos[1:])).all())


class SumoAdapter:
    """libsumo session; one per process (libsumo is a singleton).

    ``gui``: the same interface over a TraCI connection to a sumo-gui this adapter starts
    (``platoonctl run --gui``); libsumo stays the default and the only headless path."""

    def __init__(self, gui: GuiOptions | None = None) -> None:
        self.gui = gui
        self._api = libsumo  # the module, or the sumo-gui TraCI connection once started
        self._proc: subprocess.Popen | None = None
        self._running = False
        self._saved_fd: int | None = None
        self._console: IO[str] | None = None
        self.stderr_path: Path | None = None
        # hot path: the SWIG functions themselves, skipping libsumo's Python staticmethod
        # wrappers (about half the cost of a getter call from Python)
        raw = getattr(libsumo, "_libsumo", None)
        v = libsumo.vehicle
        self._getpos = getattr(raw, "vehicle_getLanePosition", v.getLanePosition)
        self._getroad = getattr(raw, "vehicle_getRoadID", v.getRoadID)
        #: edge -> offset along the road [m] (multi-edge roads); None = positions are lane
        #: positions of the one edge
        self._offsets: dict[str, float] | None = None
        #: lane id -> lane key on a multi-lane corridor; None = one lane
        self._lane_keys: dict[str, int] | None = None
        self._getlane = getattr(raw, "vehicle_getLaneIndex", v.getLaneIndex)
        self._getlaneid = getattr(raw, "vehicle_getLaneID", v.getLaneID)
        self._getspeed = getattr(raw, "vehicle_getSpeed", v.getSpeed)
        self._getacc = getattr(raw, "vehicle_getAcceleration", v.getAcceleration)
        self._setspeed = getattr(raw, "vehicle_setSpeed", v.setSpeed)
        sim = libsumo.simulation
        self._departed = getattr(raw, "simulation_getDepartedNumber", sim.getDepartedNumber)
        self._arrived = getattr(raw, "simulation_getArrivedNumber", sim.getArrivedNumber)
        self._teleported = getattr(raw, "simulation_getStartingTeleportNumber",
                                   sim.getStartingTeleportNumber)
        self._step = libsumo.simulationStep  # keeps libsumo's step listeners working
        #: one step without libsumo's Python step-listener dispatch (the run loop calls its
        #: own listeners); falls back to simulationStep
        self.raw_step = (functools.partial(raw.simulation_step, 0.0)
                         if hasattr(raw, "simulation_step") else libsumo.simulationStep)

    # -- lifecycle
    @property
    def running(self) -> bool:
        return self._running

    def console(self) -> IO[str]:
        """A text stream on the terminal's stderr that survives the fd 2 redirect."""
        if self._console is None:
            return sys.stderr
        return self._console

    def start(self, args: Sequence[str], stderr_path: Path | None = None) -> None:
        """Start SUMO with ``args`` (without the binary).  SUMO's stderr goes to stderr_path
        (a temp file if None) until close(); a start failure raises ScenarioError with all
        of SUMO's error lines."""
        if self._running:
            raise RuntimeError("SumoAdapter.start: already running; close() first")
        if self.gui is not None:
            self._start_gui(args, stderr_path)
            return
        if stderr_path is None:
            fd, name = tempfile.mkstemp(prefix="platoonctl-sumo-", suffix=".log")
            os.close(fd)
            stderr_path = Path(name)
        self.stderr_path = Path(stderr_path)
        sys.stderr.flush()
        self._saved_fd = os.dup(2)
        self._console = os.fdopen(os.dup(self._saved_fd), "w", buffering=1)
        errf = os.open(self.stderr_path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
        os.dup2(errf, 2)
        os.close(errf)
        try:
            libsumo.start(["sumo", *args])
        except (libsumo.TraCIException, libsumo.FatalTraCIError) as exc:
            self._restore_stderr()
            msg = _first_error(self.stderr_path.read_text(errors="replace")) or str(exc)
            try:
                libsumo.close()
            except Exception:  # noqa: BLE001 - nothing to close after a failed start
                pass
            raise ScenarioError(f"SUMO failed to start: {msg}") from None
        self._running = True

    def _start_gui(self, args: Sequence[str], log: Path | None) -> None:
        """sumo-gui with ``args`` on a TraCI socket; every per-call getter/setter and the step
        then go to that connection."""
        assert self.gui is not None
        port = _gui_free_port()
        self.stderr_path = Path(log) if log is not None else Path(
            tempfile.mkstemp(prefix="platoonctl-sumo-gui-", suffix=".log")[1])
        with open(self.stderr_path, "wb") as fh:
            proc = subprocess.Popen([self.gui.binary, *args, *self.gui.extra_args, "--start", "true",
                                     "--quit-on-end", "true", "--remote-port", str(port)],
                                    stdout=fh, stderr=subprocess.STDOUT, env=self.gui.env)
        self._proc = proc
        try:
            with contextlib.redirect_stdout(io.StringIO()):  # traci prints every retry
                conn = traci.connect(port=port, numRetries=int(self.gui.connect_timeout_s * 4),
                                     proc=proc, waitBetweenRetries=0.25)
        except (*_GuiFatalError, *_GuiTraCIError, OSError) as exc:
            _gui_stop(proc)
            self._proc = None
            raise ScenarioError(f"sumo-gui did not start: "
                                f"{_gui_log_tail(self.stderr_path) or exc}") from None
        self._api = conn
        v, sim = conn.vehicle, conn.simulation
        self._getpos, self._getroad = v.getLanePosition, v.getRoadID
        self._getspeed, self._getacc, self._setspeed = v.getSpeed, v.getAcceleration, v.setSpeed
        self._departed, self._arrived = sim.getDepartedNumber, sim.getArrivedNumber
        self._teleported = sim.getStartingTeleportNumber
        delay = self.gui.delay_s
        pace = [time.monotonic()]

        def step() -> None:
            if delay > 0:  # sumo-gui ignores its own --delay under TraCI
                pace[0] += delay
                time.sleep(max(0.0, pace[0] - time.monotonic()))
            try:
                conn.simulationStep()
            except (*_GuiFatalError, OSError):  # the socket closed: the window was closed
                self._running = False
                raise PlatoonctlError("sumo-gui was closed: the run stopped there") from None

        self._step = self.raw_step = step
        self._running = True

    def set_color(self, vid: str, rgb: tuple[int, int, int]) -> None:
        self._api.vehicle.setColor(vid, (*rgb, 255))

    def gui_frame(self, ids: Sequence[str], margin_m: float = 30.0) -> None:
        """Fit the view to the vehicles ``ids`` (``--gui`` only)."""
        xy = [self._api.vehicle.getPosition(v) for v in ids]
        if not xy:
            return
        xs, ys = [p[0] for p in xy], [p[1] for p in xy]
        half = max(max(xs) - min(xs), max(ys) - min(ys)) / 2 + margin_m
        cx, cy = (max(xs) + min(xs)) / 2, (max(ys) + min(ys)) / 2
        self._api.gui.setBoundary(VIEW_ID, cx - half, cy - half / 4, cx + half, cy + half / 4)

    def gui_positions(self, ids: Sequence[str]) -> tuple[list[float], list[float]]:
        """x and y [m] of the vehicles ``ids`` (``--gui`` only)."""
        xy = [self._api.vehicle.getPosition(v) for v in ids]
        return [p[0] for p in xy], [p[1] for p in xy]

    def gui_boundary(self) -> tuple[float, float, float, float]:
        """The boundary sumo-gui shows (xmin, ymin, xmax, ymax) [m] (``--gui`` only)."""
        (x0, y0), (x1, y1) = self._api.gui.getBoundary(VIEW_ID)
        return float(x0), float(y0), float(x1), float(y1)

    def gui_set_boundary(self, box: tuple[float, float, float, float]
                         ) -> tuple[float, float, float, float]:
        """Show ``box`` (xmin, ymin, xmax, ymax) [m]; returns the boundary sumo-gui then shows
        (the canvas' aspect: one side larger) (``--gui`` only)."""
        self._api.gui.setBoundary(VIEW_ID, *box)
        return self.gui_boundary()

    def gui_screenshot(self, path: Path) -> None:
        """sumo-gui writes it during the next step (``--gui`` only)."""
        self._api.gui.screenshot(VIEW_ID, str(path))

    def _restore_stderr(self) -> None:
        if self._saved_fd is not None:
            sys.stderr.flush()
            os.dup2(self._saved_fd, 2)
            os.close(self._saved_fd)
            self._saved_fd = None
        if self._console is not None:
            self._console.close()
            self._console = None

    def close(self) -> None:
        """Close SUMO (flushes its outputs) and restore stderr; safe to call twice."""
        try:
            if self.gui is not None:
                self._close_gui()
            elif self._running:
                self._running = False
                libsumo.close()
        finally:
            self._restore_stderr()

    def _close_gui(self) -> None:
        conn, proc = self._api, self._proc
        self._running = False
        self._api, self._proc = libsumo, None
        if conn is not libsumo:
            try:
                conn.close(wait=False)
            except (*_GuiFatalError, OSError):
                pass
        if proc is not None:
            try:
                proc.wait(timeout=30)
            except subprocess.TimeoutExpired:
                _gui_stop(proc)

    def __enter__(self) -> SumoAdapter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- stepping
    def step(self) -> None:
        self._step()

    def step_length(self) -> float:
        return self._api.simulation.getDeltaT()

    # -- state
    def hot_path(self) -> tuple[Callable[[], int], Callable[[], int], Callable[[], int],
                                Callable[[str], float]]:
        """(departed, arrived, starting-teleport counters, speed getter) as the raw SWIG
        callables, for a run loop that calls them per step without a method layer each;
        the fleet changed in a step when ``departed() or arrived() or teleported()``."""
        return self._departed, self._arrived, self._teleported, self._getspeed

    def vehicle_ids(self) -> tuple[str, ...]:
        return self._api.vehicle.getIDList()

    def departed_ids(self) -> tuple[str, ...]:
        """Vehicles inserted in the last step (bulk list, in insertion order)."""
        return self._api.simulation.getDepartedIDList()

    def arrived_ids(self) -> tuple[str, ...]:
        """Vehicles that left the network in the last step (bulk list)."""
        return self._api.simulation.getArrivedIDList()

    def teleporting_ids(self) -> tuple[str, ...]:
        return self._api.simulation.getStartingTeleportIDList()

    def pending(self) -> int:
        """Vehicles still expected: on the road, waiting for insertion or yet to depart."""
        return self._api.simulation.getMinExpectedNumber()

    def use_road(self, offsets: dict[str, float] | None) -> None:
        """Positions along a multi-edge road: offset of the vehicle's edge + lane position."""
        self._offsets = offsets if offsets and len(offsets) > 1 else None

    def use_lanes(self, lane_keys: dict[str, int] | None) -> None:
        """Multi-lane corridor: read each vehicle's lane key (``inputs.Road.lane_keys``) and
        order the state per lane (one getLaneID per vehicle gives its key and its edge's
        offset)."""
        self._lane_keys = lane_keys
        if lane_keys is None:
            return
        offsets = self._offsets or {}
        self._key_of = _Default(lane_keys, 10**6)
        self._off_of = _Default({ln: offsets.get(ln.rsplit("_", 1)[0], 0.0)
                                 for ln in lane_keys}, 0.0)
        self._last_lanes: list[str] | None = None  # _lane_state's last lane ids
        self._last_off = np.zeros(0)
        self._last_key = np.zeros(0, dtype=np.int64)

    def _lane_state(self, ids: Sequence[str]) -> tuple[NDArray[np.float64],
                                                        NDArray[np.int64]]:
        """Positions along the road and lane keys of ``ids`` (multi-lane corridor).  The
        offsets and keys are looked up again only when some vehicle's lane id is not the
        last read's (most steps nobody changes lane or edge; one list comparison, in C)."""
        n = len(ids)
        lanes = list(map(self._getlaneid, ids))
        if lanes != self._last_lanes:
            self._last_lanes = lanes
            self._last_off = np.fromiter(map(self._off_of.__getitem__, lanes),
                                         dtype=np.float64, count=n)
            self._last_key = np.fromiter(map(self._key_of.__getitem__, lanes),
                                         dtype=np.int64, count=n)
            self._last_key.flags.writeable = False  # shared by the reads until a change
        pos = np.fromiter(map(self._getpos, ids), dtype=np.float64, count=n)
        pos += self._last_off
        return pos, self._last_key

    def lane_keys(self, ids: Sequence[str]) -> NDArray[np.int64]:
        """Lane key of each vehicle (``inputs.Road.lane_keys``; a lane off the corridor: a
        key of its own, far from the others)."""
        if self._lane_keys is None:
            return np.zeros(len(ids), dtype=np.int64)
        return np.fromiter(map(self._key_of.__getitem__, map(self._getlaneid, ids)),
                           dtype=np.int64, count=len(ids))

    def set_lane_change_mode(self, vid: str, mode: int) -> None:
        self._api.vehicle.setLaneChangeMode(vid, mode)

    def lane_change_wish(self, vid: str) -> int:
        """The lane-change model's wish without TraCI's influence: -1 right, +1 left, 0 none
        (``getLaneChangeState`` of both directions, the state before the mode's veto)."""
        v = self._api.vehicle
        for d in (1, -1):
            st = v.getLaneChangeState(vid, d)[0]  # (without TraCI, with TraCI)
            # LCA_WANTS_LANECHANGE = LCA_LEFT | LCA_RIGHT with a reason; blocked still wants
            if st & (2 | 4) and st & (8 | 16 | 32 | 64):
                return d
        return 0

    def change_lane(self, vid: str, lane_index: int, duration_s: float) -> None:
        self._api.vehicle.changeLane(vid, lane_index, duration_s)

    def lane_index(self, vid: str) -> int:
        return int(self._getlane(vid))

    def positions(self, ids: Sequence[str]) -> NDArray[np.float64]:
        """Distance along the road of each vehicle's front bumper [m]."""
        n = len(ids)
        pos = np.fromiter(map(self._getpos, ids), dtype=np.float64, count=n)
        if self._offsets is not None:
            off = self._offsets.get
            pos += np.fromiter((off(e, 0.0) for e in map(self._getroad, ids)),
                               dtype=np.float64, count=n)
        return pos

    def read_state(self, ids: Sequence[str], with_accel: bool = True) -> VehicleState:
        """Positions along the road, speeds (and accelerations) of ``ids``, sorted front to
        back.  Per-vehicle getters: in libsumo they are cheaper than subscriptions."""
        n = len(ids)
        if self._lane_keys is not None:
            pos, lane = self._lane_state(ids)
        else:
            pos, lane = self.positions(ids), None
        spd = np.fromiter(map(self._getspeed, ids), dtype=np.float64, count=n)
        if with_accel:
            acc = np.fromiter(map(self._getacc, ids), dtype=np.float64, count=n)
        else:
            acc = np.zeros(n)
        if lane is not None:
            if n < 2 or _in_lane_order(lane, pos):  # the usual read: nobody overtook
                return VehicleState(ids if isinstance(ids, list) else list(ids), pos, spd, acc,
                                    lane)
            lo = lane_order(lane, pos)
            order = lo.order
            if n < 2 or (order == np.arange(n)).all():
                return VehicleState(ids if isinstance(ids, list) else list(ids), pos, spd, acc,
                                    lo.lane)
            return VehicleState([ids[k] for k in order], pos[order], spd[order], acc[order],
                                lo.lane)
        if n < 2 or (pos[:-1] >= pos[1:]).all():  # already front to back (the usual case)
            return VehicleState(ids if isinstance(ids, list) else list(ids), pos, spd, acc)
        order = lane_order(None, pos).order  # core.lane_order: one order per lane
        return VehicleState([ids[k] for k in order], pos[order], spd[order], acc[order])

    def read_speeds(self, ids: Sequence[str]) -> NDArray[np.float64]:
        return np.fromiter(map(self._getspeed, ids), dtype=np.float64, count=len(ids))

    def read_positions(self, ids: Sequence[str]) -> NDArray[np.float64]:
        return self.positions(ids)

    def vehicle_param(self, vid: str, key: str) -> str:
        return self._api.vehicle.getParameter(vid, key)

    def type_id(self, vid: str) -> str:
        return self._api.vehicle.getTypeID(vid)

    def colliding_ids(self) -> tuple[str, ...]:
        return self._api.simulation.getCollidingVehiclesIDList()

    def vtype_limits(self, vtype: str) -> VTypeLimits:
        """The vType's geometry and dynamic limits as SUMO holds them (vClass defaults
        included; also for vTypes created while the simulation runs)."""
        t = self._api.vehicletype
        return VTypeLimits(t.getLength(vtype), t.getMinGap(vtype), t.getTau(vtype),
                           t.getAccel(vtype), t.getDecel(vtype), t.getEmergencyDecel(vtype),
                           t.getMaxSpeed(vtype), t.getVehicleClass(vtype))

    def vtype_param(self, vtype: str, key: str) -> str:
        return self._api.vehicletype.getParameter(vtype, key)

    def allowed_speeds(self, ids: Sequence[str]) -> NDArray[np.float64]:
        """Each vehicle's speed limit on its lane x its speedFactor, capped at its maxSpeed."""
        get = self._api.vehicle.getAllowedSpeed
        return np.fromiter(map(get, ids), dtype=np.float64, count=len(ids))

    def derive_vtype(self, template: str, new_id: str, like: str, tau: float) -> None:
        """Create vType ``new_id`` while the simulation runs: a copy of ``template`` (which
        carries the car-following model, that TraCI cannot set) given every generic attribute
        of vType ``like`` (geometry, limits, vClass, emission class, speed factor, ...) and the
        headway ``tau``."""
        t = self._api.vehicletype
        t.copy(template, new_id)
        t.setLength(new_id, t.getLength(like))
        t.setMinGap(new_id, t.getMinGap(like))
        t.setWidth(new_id, t.getWidth(like))
        t.setHeight(new_id, t.getHeight(like))
        t.setVehicleClass(new_id, t.getVehicleClass(like))
        t.setShapeClass(new_id, t.getShapeClass(like))
        t.setEmissionClass(new_id, t.getEmissionClass(like))
        t.setAccel(new_id, t.getAccel(like))
        t.setDecel(new_id, t.getDecel(like))
        t.setEmergencyDecel(new_id, t.getEmergencyDecel(like))
        t.setApparentDecel(new_id, t.getApparentDecel(like))
        t.setMaxSpeed(new_id, t.getMaxSpeed(like))
        t.setSpeedFactor(new_id, t.getSpeedFactor(like))
        t.setSpeedDeviation(new_id, t.getSpeedDeviation(like))
        t.setImperfection(new_id, t.getImperfection(like))
        t.setActionStepLength(new_id, t.getActionStepLength(like))
        t.setColor(new_id, t.getColor(like))
        t.setTau(new_id, float(tau))

    # -- commands
    def set_type(self, vid: str, vtype: str) -> None:
        self._api.vehicle.setType(vid, vtype)

    def set_tau(self, vid: str, tau: float) -> None:
        if not (math.isfinite(tau) and tau > 0):  # libsumo accepts nonsense silently
            raise ValueError(f"tau: must be positive and finite, got {tau!r}")
        self._api.vehicle.setTau(vid, float(tau))

    def set_parameter(self, vid: str, key: str, value: str) -> None:
        self._api.vehicle.setParameter(vid, key, value)

    def set_cacc_override(self, vid: str, mode: int) -> None:
        """caccCommunicationsOverrideMode: 0 auto, 1 no leader, 2 ACC law, 3 CACC law."""
        self._api.vehicle.setParameter(
            vid, "carFollowModel.caccCommunicationsOverrideMode", str(int(mode)))

    def set_speed_mode(self, vid: str, mode: int) -> None:
        self._api.vehicle.setSpeedMode(vid, int(mode))

    def set_speed(self, vid: str, speed: float) -> None:
        """Commanded speed for the next step; -1 hands the vehicle back to its model."""
        self._setspeed(vid, float(speed))

    def set_speeds(self, ids: Sequence[str], speeds: NDArray[np.float64]) -> None:
        ss = self._setspeed
        for vid, s in zip(ids, speeds.tolist(), strict=True):
            ss(vid, s)

    # -- probing car-following laws (platoonctl calibrate, experiment validate)
    def add_probe(self, vid: str, route_id: str, edges: Sequence[str], vtype: str,
                  speed: float, pos: float) -> None:
        """Insert one vehicle now at ``pos`` of the route's first edge (a probe: no demand)."""
        try:
            if route_id not in libsumo.route.getIDList():
                libsumo.route.add(route_id, list(edges))
            libsumo.vehicle.add(vid, route_id, typeID=vtype, depart="now",
                                departPos=f"{pos:.6f}", departSpeed=f"{speed:g}",
                                departLane="0")
        except libsumo.TraCIException as exc:
            raise ScenarioError(f"vType {vtype!r}: cannot insert a probe vehicle ({exc})"
                                ) from None

    def remove_vehicle(self, vid: str) -> None:
        libsumo.vehicle.remove(vid)

    def follow_speed(self, vid: str, speed: float, gap: float, leader_speed: float,
                     leader_max_decel: float, leader_id: str = "") -> float:
        """The vehicle's car-following law: its next speed [m/s] for a gap (net of minGap) [m],
        own and leader speed [m/s] (SUMO's getFollowSpeed; no state is changed)."""
        try:
            return libsumo.vehicle.getFollowSpeed(vid, float(speed), float(gap),
                                                  float(leader_speed), float(leader_max_decel),
                                                  leader_id)
        except libsumo.TraCIException as exc:
            raise ScenarioError(f"vehicle {vid!r}: SUMO's follow speed failed ({exc})") from None

    def try_cacc_override(self, vid: str, mode: int) -> bool:
        """``set_cacc_override`` where the vehicle's model has it; False where not."""
        try:
            self.set_cacc_override(vid, mode)
        except libsumo.TraCIException:
            return False
        return True

    def set_previous_speed(self, vid: str, speed: float, accel: float) -> None:
        """Set the speed and acceleration of the last step (laws that read their own state)."""
        libsumo.vehicle.setPreviousSpeed(vid, float(speed), float(accel))

    def set_speed_factor(self, vid: str, factor: float) -> None:
        libsumo.vehicle.setSpeedFactor(vid, float(factor))

    def vtype_values(self, vtype: str) -> dict[str, float | str]:
        """The vType's values SUMO uses (after its defaults): geometry, limits, model."""
        vt = libsumo.vehicletype
        return {"length": vt.getLength(vtype), "minGap": vt.getMinGap(vtype),
                "tau": vt.getTau(vtype), "accel": vt.getAccel(vtype),
                "decel": vt.getDecel(vtype), "maxSpeed": vt.getMaxSpeed(vtype),
                "speedFactor": vt.getSpeedFactor(vtype)}

    def route_end(self, vid: str, offsets: dict[str, float]) -> float:
        """Distance along the road [m] where the vehicle's route ends (its last edge's end)."""
        last = self._api.vehicle.getRoute(vid)[-1]
        return offsets.get(last, 0.0) + self._api.lane.getLength(f"{last}_0")

    def top_speed(self, vid: str, limit: float) -> float:
        """The fastest the vehicle drives under a speed limit [m/s] (its maxSpeed, the limit
        times its speed factor)."""
        v = self._api.vehicle
        return min(v.getMaxSpeed(vid), limit * v.getSpeedFactor(vid))

    def lane_speed(self, edge: str) -> float:
        return libsumo.lane.getMaxSpeed(f"{edge}_0")

    def lane_length(self, edge: str) -> float:
        return libsumo.lane.getLength(f"{edge}_0")

    def version(self) -> str:
        return str(libsumo.getVersion()[1])


class ListenerAdapter(libsumo.StepListener):
    """Run ``target.step(t)`` after every libsumo simulationStep (see
    docs/examples/own_loop.py for a whole loop)::

        ctrl = plan.controller(policy)      # platoonctl.sumo.plugin.prepare(...)
        libsumo.addStepListener(ListenerAdapter(ctrl))
        while ...: libsumo.simulationStep()
    """

    def __init__(self, target: object) -> None:
        super().__init__()
        self._target = target

    def step(self, t: float) -> bool:  # noqa: D401 - libsumo signature
        self._target.step(libsumo.simulation.getTime())
        return True


# ------------------------------------------------------------------------------ sumo-gui replay
# libsumo cannot drive sumo-gui, so ``platoonctl replay`` starts the sumo-gui binary and talks
# to it over a TraCI socket; that code lives here too, so this stays the one module that imports
# SUMO's Python APIs.  Positions come from SUMO's fcd-replay device (no per-vehicle calls); this
# part only (1) applies the colour-class changes of the vehicles (``vehicle.setType``, a handful
# per control interval), (2) frames the view and takes the screenshot, (3) steps the simulation.


# Importing libsumo first leaves traci's modules bound to two copies of its exception classes
# (traci.main raises a different TraCIException than traci.exceptions exports), so catch all.
_GuiFatalError = tuple(
    {m.FatalTraCIError for m in (traci, traci.exceptions, traci.main, traci.connection)}
)
_GuiTraCIError = tuple({m.TraCIException for m in (traci, traci.exceptions, traci.main)})

VIEW_ID = "View #0"
#: the errors a SUMO call raises, with libsumo or a sumo-gui TraCI connection
SUMO_ERRORS = (libsumo.TraCIException, *_GuiTraCIError)


@dataclass(frozen=True)
class Screenshot:
    """Take ``file`` (PNG of the whole view canvas) when the replay reaches ``time`` [s], after
    fitting ``boundary`` = (xmin, ymin, xmax, ymax) [m] into the view; the replay then ends.

    sumo-gui renders a screenshot of a given pixel size at the canvas' scale (it crops rather
    than fits), so the canvas is captured whole and the caller crops ``boundary`` out of it
    using the visible boundary that :func:`run_gui` returns."""

    file: Path
    time: float
    boundary: tuple[float, float, float, float]


def _gui_free_port() -> int:
    from sumolib.miscutils import getFreeSocketPort

    return int(getFreeSocketPort())


def _gui_log_tail(log: Path) -> str:
    try:
        lines = [ln.strip() for ln in log.read_text(errors="replace").splitlines() if ln.strip()]
    except OSError:
        return ""
    errors = [ln for ln in lines if ln.startswith("Error")]
    return (errors or lines or [""])[-1]


def run_gui(
    cmd: Sequence[str],
    *,
    begin: float,
    end: float,
    step: float,
    changes: Sequence[tuple[float, str, str]] = (),
    screenshot: Screenshot | None = None,
    env: dict[str, str] | None = None,
    log: Path,
    on_step: Callable[[int, int], None] | None = None,
    connect_timeout_s: float = 30.0,
    boundary: tuple[float, float, float, float] | None = None,
    track: str | None = None,
    wait_for_exit: bool = False,
    delay_s: float = 0.0,
) -> tuple[float, float, float, float] | None:
    """Run ``cmd`` (a sumo-gui command line without --remote-port) from ``begin`` to ``end``.

    ``changes``: (time, vehicle id, vType id), applied just before the step that reaches time.
    ``boundary`` frames the view at the start; ``track`` makes the view follow that vehicle.
    ``wait_for_exit``: after the last step keep sumo-gui open until the user closes it.
    ``delay_s``: minimum wall time per step (sumo-gui ignores its own delay under TraCI).
    Closing the GUI window ends the replay quietly.  Raises PlatoonctlError when sumo-gui does
    not start or fails (its last error line from ``log``).  Returns the boundary the view showed
    at the screenshot (xmin, ymin, xmax, ymax) [m], or None without a screenshot.
    """
    n_steps = max(0, round((end - begin) / step))
    by_step: dict[int, list[tuple[str, str]]] = defaultdict(list)
    for t, vid, tid in changes:
        by_step[round((t - begin) / step)].append((vid, tid))
    shot_step = None if screenshot is None else max(0, round((screenshot.time - begin) / step))

    port = _gui_free_port()
    with open(log, "wb") as log_fh:
        proc = subprocess.Popen(
            [*cmd, "--remote-port", str(port)],
            stdout=log_fh,
            stderr=subprocess.STDOUT,
            env=env if env is not None else dict(os.environ),
        )
    conn = None
    ok = False
    visible: tuple[float, float, float, float] | None = None
    try:
        try:
            # traci prints every retry on stdout; keep the command's output clean
            with contextlib.redirect_stdout(io.StringIO()):
                conn = traci.connect(
                    port=port,
                    numRetries=int(connect_timeout_s * 4),
                    proc=proc,
                    waitBetweenRetries=0.25,
                )
        except (*_GuiFatalError, *_GuiTraCIError, OSError) as exc:
            proc.poll()
            raise PlatoonctlError(
                f"sumo-gui did not start: {_gui_log_tail(log) or exc} (log: {log})"
            ) from None
        if boundary is not None:
            conn.gui.setBoundary(VIEW_ID, *boundary)
        if screenshot is not None:
            conn.gui.setBoundary(VIEW_ID, *screenshot.boundary)
        tracking = track is None
        next_wall = time.monotonic()
        for k in range(1, n_steps + 1):
            if delay_s > 0:
                next_wall += delay_s
                time.sleep(max(0.0, next_wall - time.monotonic()))
            for vid, tid in by_step.get(k, ()):
                try:
                    conn.vehicle.setType(vid, tid)
                except _GuiTraCIError:
                    pass  # the vehicle left the network (arrived) before its recorded change
            conn.simulationStep()
            if not tracking:
                try:  # the vehicle exists once the device inserted it (first step)
                    conn.gui.trackVehicle(VIEW_ID, track)
                    tracking = True
                except _GuiTraCIError:
                    pass
            if on_step is not None:
                on_step(k, n_steps)
            if shot_step is not None and k >= shot_step:
                assert screenshot is not None
                conn.gui.setBoundary(VIEW_ID, *screenshot.boundary)
                (x0, y0), (x1, y1) = conn.gui.getBoundary(VIEW_ID)
                visible = (float(x0), float(y0), float(x1), float(y1))
                conn.gui.screenshot(VIEW_ID, str(screenshot.file))
                conn.simulationStep()  # the screenshot is written during the next step
                break
        ok = True
    except (*_GuiFatalError, OSError):  # the socket closed: sumo-gui ended
        if screenshot is not None or proc.poll() not in (0, None):
            raise PlatoonctlError(f"sumo-gui stopped: {_gui_log_tail(log)} (log: {log})") from None
        ok = True  # the user closed the window: a normal end of an interactive replay
    except _GuiTraCIError as exc:
        raise PlatoonctlError(f"sumo-gui refused a command: {exc} (log: {log})") from None
    finally:
        if conn is not None:
            try:
                conn.close(wait=False)
            except (*_GuiFatalError, OSError):
                pass
        if not ok:
            _gui_stop(proc)  # an error or Ctrl-C: do not leave our sumo-gui behind
    try:
        proc.wait(timeout=None if wait_for_exit else 30)
    except subprocess.TimeoutExpired:
        _gui_stop(proc)
    except BaseException:
        _gui_stop(proc)
        raise
    return visible


def _gui_stop(proc: subprocess.Popen) -> None:
    """Terminate the sumo-gui we started ourselves (by its pid), then kill if needed."""
    if proc.poll() is not None:
        return
    proc.terminate()
    try:
        proc.wait(timeout=10)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()
