"""One replay: read the run, write the replay files, run sumo-gui (imperative shell)."""

from __future__ import annotations

import math
import os
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from platoonctl.errors import PlatoonctlError
from platoonctl.replay.colours import assign_roles, road_order
from platoonctl.replay.fcd import Fcd, FcdError, last_time, read_fcd, subset
from platoonctl.replay.files import (
    Geometry,
    ReplayFiles,
    net_boundary,
    type_changes,
    write_replay_files,
)
from platoonctl.replay.layout import SCREENSHOT_SIZE, TARGET_M_PER_PX, screenshot_layout
from platoonctl.replay.run_dir import find_fcd, find_net

#: FCD read before the screenshot time [s]: the screenshot needs only the last records
SCREENSHOT_LEAD_S = 1.0


@dataclass(frozen=True)
class ReplayOptions:
    run_dir: Path
    gui_binary: Path
    net: Path | None = None
    begin: float | None = None
    end: float | None = None
    delay_ms: float = 20.0
    screenshot: Path | None = None
    screenshot_time: float | None = None
    size: tuple[int, int] = SCREENSHOT_SIZE
    view_width_m: float | None = None
    rows: int | None = None
    out_dir: Path | None = None
    #: extra sumo-gui arguments (tests: --fcd-output to read back what the GUI showed)
    extra_args: tuple[str, ...] = ()
    #: keep sumo-gui open after the last step until the user closes it (interactive replay)
    wait_for_exit: bool = True


@dataclass(frozen=True)
class ReplayResult:
    files: ReplayFiles
    screenshot: Path | None
    screenshot_time: float | None


def _progress_reader(path: Path) -> tuple[Callable[[int], None], Callable[[], None]]:
    from tqdm import tqdm

    bar = tqdm(
        total=path.stat().st_size,
        unit="B",
        unit_scale=True,
        desc="reading FCD",
        leave=False,
        disable=None,
    )

    def update(pos: int) -> None:
        bar.update(max(0, pos - bar.n))

    return update, bar.close


def run_geometry(run_dir: Path, fcd: Fcd
                 ) -> tuple[np.ndarray, tuple[Geometry, ...]] | None:
    """The vehicles' geometry groups from the run's scenario vTypes (length, width, vClass,
    guiShape); None (every vehicle a 5 m car) when the scenario cannot be found or read."""
    from platoonctl.replay.files import vehicle_geometry
    from platoonctl.replay.run_dir import find_sumocfg
    from platoonctl.sumo.inputs import read_scenario

    cfg = find_sumocfg(run_dir)
    if cfg is None:
        return None
    try:
        sc = read_scenario(cfg)
    except PlatoonctlError:
        return None
    return vehicle_geometry(fcd, {k: v.attrs for k, v in sc.vtypes.items()})


def replay(opts: ReplayOptions, log: Callable[[str], None] = lambda _m: None) -> ReplayResult:
    from platoonctl.replay.display import display_for
    from platoonctl.replay.image import finish_screenshot, screenshot_title
    from platoonctl.sumo.adapter import Screenshot, run_gui

    run_dir = opts.run_dir
    fcd_path = find_fcd(run_dir)
    net = opts.net if opts.net is not None else find_net(run_dir)
    if not net.is_file():
        raise PlatoonctlError(f"--net: {net} not found")
    net_boundary(net)  # validates the net before the long FCD read
    out_dir = opts.out_dir if opts.out_dir is not None else run_dir / "replay"
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise PlatoonctlError(f"{out_dir}: cannot create the replay directory: {exc}") from None

    gui = str(opts.gui_binary)
    w, h = opts.size
    begin, end = opts.begin, opts.end
    if opts.screenshot is not None:
        # read only a short window before the screenshot time: a 900 s FCD is ~10^6 records
        t_req = opts.screenshot_time
        if t_req is None:
            t_last = last_time(fcd_path, with_vehicles=True)  # not after the road emptied
            t_req = t_last if end is None or t_last is None else min(end, t_last)
        if t_req is not None:
            if begin is not None and t_req < begin:
                raise PlatoonctlError(
                    f"--screenshot-time {t_req:g} s is before --begin {begin:g} s"
                )
            if end is not None and t_req > end:
                raise PlatoonctlError(f"--screenshot-time {t_req:g} s is after --end {end:g} s")
            begin, end = max(begin or -math.inf, t_req - SCREENSHOT_LEAD_S), t_req

    update, close = _progress_reader(fcd_path)
    try:
        fcd = read_fcd(fcd_path, begin, end, progress=update)
    except FcdError as exc:
        if opts.screenshot is not None and "no vehicle records" in str(exc):
            t_last = last_time(fcd_path)
            span = "" if t_last is None else f" (its last timestep is at {t_last:g} s)"
            raise PlatoonctlError(
                f"--screenshot-time {t_req:g} s is outside the FCD: no records in the "
                f"{SCREENSHOT_LEAD_S:g} s before it{span}"
            ) from None
        raise
    finally:
        close()
    step = fcd.period()  # validated again by write_replay_files

    if opts.screenshot is not None:
        if t_req is None:  # the last time with vehicles
            t_req = float(fcd.times[int(fcd.t_idx.max())])
        if not (fcd.times[0] - 1e-9 <= t_req <= fcd.times[-1] + step + 1e-9):
            raise PlatoonctlError(
                f"--screenshot-time {t_req:g} s is outside the FCD window "
                f"{fcd.times[0]:g}..{fcd.times[-1]:g} s"
            )
        k = int(np.searchsorted(fcd.times, t_req + 1e-9)) - 1
        t_shot = float(fcd.times[k])
        # two periods of lead-in are enough: the device places vehicles exactly on their records
        window = subset(fcd, float(fcd.times[max(0, k - 2)]), t_shot)
        roles = assign_roles(window)
        layout = screenshot_layout(
            window, window.times.shape[0] - 1, opts.size, opts.view_width_m, opts.rows
        )
        view = layout.strip
        geo = run_geometry(run_dir, window)
        files = write_replay_files(
            window, roles.cls, net, out_dir, view=view, delay_ms=0.0, end=t_shot + 3 * step,
            geometry=geo,
        )
        changes = [(c.time, c.veh_id, c.type_id) for c in
                   type_changes(window, roles.cls, None if geo is None else geo[0])]
        png = opts.screenshot.resolve()
        tmp = png.with_name(png.stem + ".partial.png")
        tmp.unlink(missing_ok=True)
        wanted = (view.xmin, view.ymin, view.xmax, view.ymax)
        cw, ch = layout.canvas
        # window = canvas + sumo-gui's frame, menus and tool bars (10 x 186 px measured): the
        # canvas gets exactly the strip's width and some spare height, so the strip fits by width
        # and is captured at 1:1 scale
        with display_for(True, cw + 300, ch + 600) as disp:
            visible = run_gui(
                [
                    gui,
                    "-c",
                    str(files.sumocfg),
                    "--start",
                    "--quit-on-end",
                    "--delay",
                    "0",
                    "--window-size",
                    f"{cw + 10},{ch + 240}",
                    *opts.extra_args,
                ],
                begin=files.begin,
                end=files.end,
                step=files.step,
                changes=changes,
                screenshot=Screenshot(tmp, t_shot, wanted),
                env=dict(os.environ, DISPLAY=disp),
                log=out_dir / "sumo-gui.log",
            )
        if visible is None or not tmp.is_file() or tmp.stat().st_size == 0:
            raise PlatoonctlError(f"sumo-gui wrote no screenshot (log: {out_dir / 'sumo-gui.log'})")
        title = screenshot_title("platoonctl replay", t_shot, layout, view.exaggeration)
        finish_screenshot(tmp, png, visible, layout, title)
        tmp.unlink(missing_ok=True)
        return ReplayResult(files, png, t_shot)

    roles = assign_roles(fcd)
    # start on the front of the traffic at a readable scale (the user can zoom out), following
    # the vehicle in the middle of that stretch so the view moves with the traffic
    view_w = opts.view_width_m if opts.view_width_m is not None else w * TARGET_M_PER_PX
    t0 = int(fcd.t_idx[0])  # the first timestep with vehicles
    view = screenshot_layout(fcd, t0, opts.size, view_w, rows=1).strip
    geo = run_geometry(run_dir, fcd)
    files = write_replay_files(fcd, roles.cls, net, out_dir, view=view, delay_ms=opts.delay_ms,
                               geometry=geo)
    changes = [(c.time, c.veh_id, c.type_id) for c in
               type_changes(fcd, roles.cls, None if geo is None else geo[0])]
    first = road_order(fcd, np.flatnonzero(fcd.t_idx == t0))
    centre_x = (view.xmin + view.xmax) / 2
    track = fcd.veh_ids[fcd.veh[first[int(np.argmin(np.abs(fcd.x[first] - centre_x)))]]]
    with display_for(False, w, h) as disp:
        log(
            f"replaying {fcd.times[0]:g}..{fcd.times[-1]:g} s ({len(fcd.veh_ids)} vehicles, "
            f"{len(changes)} colour changes) in sumo-gui; close its window to stop"
        )
        run_gui(
            [
                gui,
                "-c",
                str(files.sumocfg),
                "--start",
                "--delay",
                "0",  # sumo-gui ignores it under TraCI; run_gui paces the steps (delay_s)
                "--window-size",
                f"{w},{max(h, 600)}",
                *opts.extra_args,
            ],
            begin=files.begin,
            end=files.end,
            step=files.step,
            changes=changes,
            env=dict(os.environ, DISPLAY=disp),
            log=out_dir / "sumo-gui.log",
            track=track,
            boundary=(view.xmin, view.ymin, view.xmax, view.ymax),
            wait_for_exit=opts.wait_for_exit,
            delay_s=opts.delay_ms / 1000.0,
        )
    return ReplayResult(files, None, None)
