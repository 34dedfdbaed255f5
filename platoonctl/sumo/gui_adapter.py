"""The one TraCI socket to sumo-gui, for ``platoonctl replay`` (the only module besides
platoonctl/sumo/adapter.py allowed to import traci; see pyproject's TID251 per-file ignores).

libsumo cannot drive sumo-gui, so the replay starts the sumo-gui binary itself and talks to it
over TraCI.  Positions come from SUMO's fcd-replay device (no per-vehicle calls); this module only
(1) applies the colour-class changes of the vehicles (``vehicle.setType``, a handful per control
interval), (2) frames the view and takes the screenshot, (3) steps the simulation.
"""

from __future__ import annotations

import contextlib
import io
import os
import subprocess
import time
from collections import defaultdict
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import traci
from traci.exceptions import FatalTraCIError, TraCIException

from platoonctl.errors import PlatoonctlError

VIEW_ID = "View #0"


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


def _free_port() -> int:
    from sumolib.miscutils import getFreeSocketPort

    return int(getFreeSocketPort())


def _log_tail(log: Path) -> str:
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

    port = _free_port()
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
        except (FatalTraCIError, TraCIException, OSError) as exc:
            proc.poll()
            raise PlatoonctlError(
                f"sumo-gui did not start: {_log_tail(log) or exc} (log: {log})"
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
                except TraCIException:
                    pass  # the vehicle left the network (arrived) before its recorded change
            conn.simulationStep()
            if not tracking:
                try:  # the vehicle exists once the device inserted it (first step)
                    conn.gui.trackVehicle(VIEW_ID, track)
                    tracking = True
                except TraCIException:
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
    except (FatalTraCIError, OSError):  # the socket closed: sumo-gui ended
        if screenshot is not None or proc.poll() not in (0, None):
            raise PlatoonctlError(f"sumo-gui stopped: {_log_tail(log)} (log: {log})") from None
        ok = True  # the user closed the window: a normal end of an interactive replay
    except TraCIException as exc:
        raise PlatoonctlError(f"sumo-gui refused a command: {exc} (log: {log})") from None
    finally:
        if conn is not None:
            try:
                conn.close(wait=False)
            except (FatalTraCIError, OSError):
                pass
        if not ok:
            _stop(proc)  # an error or Ctrl-C: do not leave our sumo-gui behind
    try:
        proc.wait(timeout=None if wait_for_exit else 30)
    except subprocess.TimeoutExpired:
        _stop(proc)
    except BaseException:
        _stop(proc)
        raise
    return visible


def _stop(proc: subprocess.Popen) -> None:
    """Terminate the sumo-gui we started ourselves (by its pid), then kill if needed."""
    if proc.poll() is not None:
        return
    proc.terminate()
    try:
        proc.wait(timeout=10)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()
