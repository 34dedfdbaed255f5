"""The pictures of one run (``platoonctl plot RUN_DIR``; ``platoonctl run`` writes them unless
``--no-plots``), from the run's own tables (positions/speeds/roles/vehicles.parquet, see
platoonctl/sumo/recorder.py, and summary.json):

- ``time_space.png``: every vehicle's position over time, coloured by its type (hue) and its
  platoon role at that time (shade: dark = platoon leader, full = member, light = free), the
  disturbance vehicle red: the palette of the replay (platoonctl/replay/colours.py);
- ``speeds.png``: every vehicle's speed over time in its type's colour, the disturbance vehicle
  red, the mean over the vehicles on the road black.

Decimation (a 900 s run at 0.01 s has 90 000 samples per vehicle; the axes are ~1400 px wide):
the samples are thinned to about one per horizontal pixel (every k-th sample, k from the axes'
width), and each vehicle's trajectory is cut only where its colour changes, one polyline per
constant-colour stretch, all stretches of a colour in one LineCollection.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from platoonctl import atomic
from platoonctl.errors import PlatoonctlError
from platoonctl.replay.colours import FAMILIES, PALETTE, ROLES
from platoonctl.replay.image import FAMILY_LABELS
from platoonctl.sumo.recorder import numpy_column

#: files written, in the run directory (or --out)
PICTURES: tuple[str, ...] = ("time_space.png", "speeds.png")
DPI = 100
TIME_SPACE_IN = (16.0, 9.0)  # 1600 x 900 px
SPEEDS_IN = (16.0, 6.0)  # 1600 x 600 px
AXES_FRACTION = (0.06, 0.78)  # left edge and width of the axes (the legend on the right)
MARGINS_IN = (0.6, 0.4)  # below the axes (ticks, label) and above them (title) [in]
SAMPLES_PER_PX = 1
#: zlib level 1: a third of the default's encoding time, files ~20 % larger (line art)
PNG_OPTIONS = {"compress_level": 1}
ROLE_LABELS = {"lead": "platoon leader", "member": "platoon member", "free": "no platoon"}
#: roles.parquet codes -> index into ROLES (platoonctl.sumo.recorder.ROLE_CODES)
_ROLE_OF_CODE = {0: ROLES.index("free"), 1: ROLES.index("lead"), 2: ROLES.index("member")}


@dataclass(frozen=True)
class RunTables:
    """The decimated tables of a run: times (m,), positions/speeds (m, n) [m, m/s] (NaN =
    absent), colour class per sample (m, n) (family x 3 + role, -1 absent), family per vehicle."""

    t: NDArray[np.float64]
    pos: NDArray[np.float32]
    speed: NDArray[np.float32]
    cls: NDArray[np.int16]
    family: NDArray[np.int8]
    ids: list[str]
    mean_speed: tuple[NDArray[np.float64], NDArray[np.float64]]
    summary: dict[str, Any]
    has_roles: bool


def _wide(path: Path, step: int = 1) -> tuple[list[str], NDArray, NDArray]:
    """(vehicle ids, t, (m, n) values) of a wide table, every ``step``-th row."""
    import pyarrow.parquet as pq

    table = pq.ParquetFile(path).read()  # (pq.read_table imports pandas: +0.4 s)
    names = table.column_names[1:]
    t = numpy_column(table.column(0))[::step]
    cols = [numpy_column(table.column(j + 1))[::step] for j in range(len(names))]
    vals = np.column_stack(cols) if cols else np.empty((len(t), 0), dtype=np.float32)
    return names, t, vals


def stride(n_samples: int, axes_px: float) -> int:
    """Every how many samples to keep: SAMPLES_PER_PX per horizontal pixel (a line drawn
    through more points per pixel looks the same and costs more)."""
    return max(1, math.ceil(n_samples / (SAMPLES_PER_PX * max(axes_px, 1.0))))


def _n_rows(path: Path) -> int:
    import pyarrow.parquet as pq

    return pq.ParquetFile(path).metadata.num_rows


def check_run_dir(run_dir: Path) -> None:
    """Bad input before any work: the folder and the tables the pictures need."""
    if not run_dir.exists():
        raise PlatoonctlError(f"{run_dir}: run directory not found")
    if not run_dir.is_dir():
        raise PlatoonctlError(f"{run_dir}: not a directory (expected a run directory)")
    for name in ("positions.parquet", "speeds.parquet", "summary.json"):
        if not (run_dir / name).is_file():
            raise PlatoonctlError(f"{run_dir}: no {name} (is it a platoonctl run directory?)")


def read_tables(run_dir: Path) -> RunTables:
    import pyarrow.parquet as pq

    try:
        summary = json.loads((run_dir / "summary.json").read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise PlatoonctlError(f"{run_dir / 'summary.json'}: malformed JSON: {exc}") from None
    k = stride(_n_rows(run_dir / "positions.parquet"), TIME_SPACE_IN[0] * DPI * AXES_FRACTION[1])
    ids, t, pos = _wide(run_dir / "positions.parquet", k)
    _, _, speed = _wide(run_dir / "speeds.parquet", k)
    fam_index = {name.upper(): FAMILIES.index(f) for f, name in FAMILY_LABELS.items()}
    family = np.full(len(ids), FAMILIES.index("other"), dtype=np.int8)
    vpath = run_dir / "vehicles.parquet"
    if vpath.is_file():
        vt = pq.ParquetFile(vpath).read(columns=["vehicle", "type"])
        types = dict(zip(vt.column(0).to_pylist(), vt.column(1).to_pylist(), strict=True))
        family = np.array([fam_index.get(str(types.get(v, "")).upper(), family[0])
                           for v in ids], dtype=np.int8)
    dist = summary.get("disturbance") or {}
    if dist.get("ran") and dist.get("vehicle") in ids:
        family[ids.index(dist["vehicle"])] = FAMILIES.index("leader")
    rpath = run_dir / "roles.parquet"
    has_roles = rpath.is_file()
    role = np.full(pos.shape, ROLES.index("free"), dtype=np.int16)
    if has_roles:
        _, _, codes = _wide(rpath, k)
        lut = np.full(256, ROLES.index("free"), dtype=np.int16)
        for code, r in _ROLE_OF_CODE.items():
            lut[code] = r
        role = lut[codes.astype(np.uint8)]
    cls = (family.astype(np.int16)[None, :] * len(ROLES) + role).astype(np.int16)
    cls[np.isnan(pos)] = -1
    ts = pq.ParquetFile(run_dir / "timeseries.parquet").read(columns=["t", "speed_mean"]) if (
        run_dir / "timeseries.parquet").is_file() else None
    mean = ((numpy_column(ts.column(0))[::k], numpy_column(ts.column(1))[::k]) if ts is not None
            else (np.empty(0), np.empty(0)))
    return RunTables(t=t, pos=pos, speed=speed, cls=cls, family=family, ids=ids,
                     mean_speed=mean, summary=summary, has_roles=has_roles)


def _rgb(c: tuple[int, int, int]) -> tuple[float, float, float]:
    return c[0] / 255, c[1] / 255, c[2] / 255


def colour_runs(t: NDArray, y: NDArray, cls: NDArray) -> dict[int, list[NDArray]]:
    """One vehicle: class -> polylines ((k, 2) arrays of (t, y)), cut where the class changes
    (each stretch ends at the next stretch's first point: no gaps) or the vehicle is absent."""
    out: dict[int, list[NDArray]] = {}
    present = cls >= 0
    if not present.any():
        return out
    cut = np.flatnonzero(np.diff(cls)) + 1
    starts = np.concatenate(([0], cut))
    stops = np.concatenate((cut, [len(cls)]))
    for a, b in zip(starts.tolist(), stops.tolist(), strict=True):
        c = int(cls[a])
        if c < 0:
            continue
        end = b + 1 if b < len(cls) and cls[b] >= 0 else b  # join the next stretch
        if end - a < 2:
            continue
        out.setdefault(c, []).append(np.column_stack((t[a:end], y[a:end])))
    return out


def _figure(size_in: tuple[float, float]) -> tuple[Any, Any]:
    """A bare Agg figure (no pyplot: no GUI backend, a cheaper import) and its axes."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=size_in, dpi=DPI)
    FigureCanvasAgg(fig)
    left, width = AXES_FRACTION
    bottom, top = MARGINS_IN[0] / size_in[1], MARGINS_IN[1] / size_in[1]
    ax = fig.add_axes((left, bottom, width, 1 - bottom - top))
    return fig, ax


def _title(tab: RunTables, what: str) -> str:
    s = tab.summary
    scen = Path(str(s.get("scenario", ""))).parent.name or str(s.get("scenario", ""))
    dist = s.get("disturbance") or {}
    where = (f"disturbance of {dist.get('vehicle')} at {dist.get('start_s', 0):g} s"
             if dist.get("ran") else "no disturbance")
    return f"{what}: {scen}, policy {s.get('policy')}, dynamics {s.get('dynamics')} ({where})"


def _finish_axes(ax: Any, tab: RunTables, ylabel: str, kind: str) -> None:
    """What both pictures share after their lines: limits, the disturbance mark, labels, grid."""
    ax.autoscale_view()
    _mark_disturbance(ax, tab)
    ax.set_xlabel("time [s]")
    ax.set_ylabel(ylabel)
    ax.set_title(_title(tab, kind), fontsize=11)
    ax.grid(True, lw=0.3, color="0.85")


def _mark_disturbance(ax: Any, tab: RunTables) -> None:
    dist = tab.summary.get("disturbance") or {}
    if dist.get("ran"):
        ax.axvline(float(dist["start_s"]), color="0.3", lw=0.8, ls="--")


def _class_handles(classes: set[int], roles: bool = True) -> list[Any]:
    from matplotlib.patches import Patch

    handles = []
    for fam in FAMILIES:
        for role in ROLES:
            c = FAMILIES.index(fam) * len(ROLES) + ROLES.index(role)
            if c not in classes:
                continue
            name = FAMILY_LABELS.get(fam, "type not recorded")
            if fam == "leader":
                label = "disturbance vehicle"
            else:
                label = f"{name}, {ROLE_LABELS[role]}" if roles else name
            handles.append(Patch(color=_rgb(PALETTE[fam][role]), label=label))
            if fam == "leader":
                break
    return handles


def _legend(fig: Any, handles: list[Any], title: str) -> None:
    left, width = AXES_FRACTION
    top = 1 - MARGINS_IN[1] / fig.get_size_inches()[1]
    fig.legend(handles=handles, loc="upper left", bbox_to_anchor=(left + width + 0.01, top),
               fontsize=9, title=title, title_fontsize=9, frameon=False)


def plot_time_space(tab: RunTables, path: Path) -> Path:
    from matplotlib.collections import LineCollection

    fig, ax = _figure(TIME_SPACE_IN)
    by_cls: dict[int, list[NDArray]] = {}
    for j in range(len(tab.ids)):
        for c, lines in colour_runs(tab.t, tab.pos[:, j], tab.cls[:, j]).items():
            by_cls.setdefault(c, []).extend(lines)
    for c in sorted(by_cls):
        fam, role = FAMILIES[c // len(ROLES)], ROLES[c % len(ROLES)]
        lw = 1.4 if fam == "leader" else 0.9
        ax.add_collection(LineCollection(by_cls[c], colors=[_rgb(PALETTE[fam][role])],
                                         linewidths=lw, zorder=3 if fam == "leader" else 2))
    _finish_axes(ax, tab, "position along the road [m]", "time-space")
    note = "colour = type x platoon role" if tab.has_roles else (
        "colour = type\n(a run without roles.parquet)")
    _legend(fig, _class_handles(set(by_cls), tab.has_roles), note)
    atomic.save_figure(fig, path, dpi=DPI, pil_kwargs=PNG_OPTIONS)
    return path


def plot_speeds(tab: RunTables, path: Path) -> Path:
    from matplotlib.collections import LineCollection
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    fig, ax = _figure(SPEEDS_IN)
    handles: list[Any] = []
    for f, fam in enumerate(FAMILIES):
        cols = np.flatnonzero(tab.family == f)
        if not cols.size:
            continue
        lines = []
        for j in cols.tolist():
            ok = ~np.isnan(tab.speed[:, j])
            if np.count_nonzero(ok) >= 2:
                lines.append(np.column_stack((tab.t[ok], tab.speed[ok, j])))
        leader = fam == "leader"
        colour = _rgb(PALETTE[fam]["member"])
        ax.add_collection(LineCollection(lines, colors=[colour], linewidths=1.4 if leader
                                         else 0.6, alpha=1.0 if leader else 0.55,
                                         zorder=3 if leader else 2))
        handles.append(Patch(color=colour, label="disturbance vehicle" if leader
                             else FAMILY_LABELS.get(fam, "type not recorded")))
    mt, mv = tab.mean_speed
    if mt.size:
        ax.plot(mt, mv, color="black", lw=1.2, zorder=4)
        handles.append(Line2D([], [], color="black", lw=1.2, label="mean over the road"))
    _finish_axes(ax, tab, "speed [m/s]", "speeds")
    _legend(fig, handles, "colour = type")
    atomic.save_figure(fig, path, dpi=DPI, pil_kwargs=PNG_OPTIONS)
    return path


def _import_matplotlib() -> None:
    import matplotlib.backends.backend_agg  # noqa: F401
    import matplotlib.collections  # noqa: F401
    import matplotlib.figure  # noqa: F401
    import matplotlib.legend  # noqa: F401


def write_pictures(run_dir: Path, out: Path | None = None) -> list[Path]:
    """Both pictures of ``run_dir`` into ``out`` (default the run directory).  matplotlib's
    import (~0.5 s) runs in a thread while the tables are read (pyarrow's reads release the
    GIL), so the two overlap."""
    import threading

    run_dir = Path(run_dir)
    check_run_dir(run_dir)
    out = run_dir if out is None else Path(out)
    loader = threading.Thread(target=_import_matplotlib, daemon=True)
    loader.start()
    try:
        tab = read_tables(run_dir)
    finally:
        loader.join()
    return [plot_time_space(tab, out / PICTURES[0]), plot_speeds(tab, out / PICTURES[1])]
