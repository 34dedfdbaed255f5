"""Disturbance propagation in SUMO (SPEC §8.2-8.4, the paper's Fig. 7 and Section 5.3-5.4).

One executor task per (dynamics, penetration, strategy): a ``platoonctl run`` of the scenario
``SCENARIOS/paper_pXX/scenario.sumocfg`` into OUT/disturbance/runs/<dynamics>_pXX_<strategy>/.
The task then reads its own run directory and returns everything the plots need (time series
and the speed field resampled to ``plot_dt_s``, peaks, recovery time, collisions, emergency
brakings), so the driver never needs the run directory: on a Ray cluster it stays on the node.

The run is written to ``<dir>.partial`` and renamed when complete, so an interrupted run leaves
no directory that looks finished.

Peak values are maxima over t >= disturbance start.  % change of A vs B = (A - B) / B x 100
(negative = A lower, i.e. a reduction).  Peaks, recovery time (all vehicles back within a
tolerance of v_e for a hold time, from the disturbance start; None = not within the run),
collisions and emergency brakings are taken from the run's summary.json (``platoonctl run``);
the local ``peaks``/``recovery_time`` are fallbacks for run directories without those fields.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import shutil
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from platoonctl.experiments import seams
from platoonctl.experiments.common import (
    COLORS,
    LABELS,
    STYLES,
    environment,
    file_sha256,
    find_policy,
    parse_floats,
    parse_list,
    pyplot,
    save_fig,
    write_csv,
    write_json,
)
from platoonctl.experiments.executor import (
    ExecOptions,
    Task,
    atomic_write_text,
    cache_path,
    load_cached,
    run_tasks,
)

TASK_FN = "platoonctl.experiments.disturbance:run_one"
STRATEGIES = ("drl", "ps2", "ps1", "none")

#: time-series figures: (column in timeseries, file stem, axis label)
SERIES = (
    ("ttci_mean", "ttci_mean", "average TTCI [1/s]"),
    ("ttci_max", "ttci_max", "maximum TTCI [1/s]"),
    ("speed_sd", "speed_sd", "speed SD over vehicles [m/s]"),
    ("fuel_mL_s_mean", "fuel", "average fuel rate per vehicle [mL/s]"),
    ("co2_mg_s_mean", "co2", "average CO2 rate per vehicle [mg/s]"),
    ("nox_mg_s_mean", "nox", "average NOx rate per vehicle [mg/s]"),
)
#: peak-table rows: (column, label, paper's DRL-vs-PS1 %, paper's DRL-vs-PS2 %) (SPEC §8;
#: the paper reports them at P_CAV = 0.1)
PEAKS = (
    ("ttci_mean", "peak average TTCI [1/s]", -52.95, -23.21),
    ("ttci_max", "peak maximum TTCI [1/s]", None, None),
    ("speed_sd", "peak speed SD [m/s]", -38.60, -11.97),
    ("fuel_mL_s_mean", "peak average fuel [mL/s]", -1.90, -0.37),
    ("co2_mg_s_mean", "peak average CO2 [mg/s]", -1.2, None),
    ("nox_mg_s_mean", "peak average NOx [mg/s]", -7.1, -2.1),
)
HEAT_BEFORE_S = 30.0  # heatmaps start this long before the disturbance [s]
PAPER_PS1_RECOVERY_S = {0.1: 300.0, 0.2: 265.0, 0.3: 240.0, 0.4: 190.0}


@dataclass(frozen=True)
class DisturbanceConfig:
    dynamics: tuple[str, ...] = ("sumo",)
    penetrations: tuple[float, ...] = (0.1, 0.2, 0.3, 0.4)
    policies: tuple[str, ...] = ("drl", "ps2", "ps1")
    policy_file: str | None = None
    scenarios_dir: str = "sumo_scenarios"
    end_s: float | None = None  # simulation end [s]; None = the scenario's
    seed: int = 0
    disturbance_start_s: float = 600.0  # read from scenario.json when present
    v_ref: float = 20.0  # [m/s]
    recovery_tol: float = 0.1  # [m/s]
    plot_dt_s: float = 0.1  # resolution of the plotted time series [s]
    heat_dt_s: float = 1.0  # resolution of the speed heatmaps [s]
    # passed to platoonctl run; FCD at 1 s keeps fcd.xml small (the plots use speeds.parquet)
    extra_args: tuple[str, ...] = ("--fcd-period", "1")

    def __post_init__(self) -> None:
        for d in self.dynamics:
            if d not in ("sumo", "paper"):
                raise ValueError(f"dynamics: must be sumo or paper, got {d!r}")
        for p in self.penetrations:
            if not (0 <= p <= 0.5):
                raise ValueError(f"penetrations: P_CAV must be in [0, 0.5], got {p}")
        for s in self.policies:
            if s not in STRATEGIES:
                raise ValueError(f"policies: unknown {s!r} (choose from {', '.join(STRATEGIES)})")
        if "drl" in self.policies and not self.policy_file:
            raise ValueError("policy_file: needed for the drl strategy")
        if self.end_s is not None and not self.end_s > 0:
            raise ValueError(f"end: must be > 0 s, got {self.end_s}")
        if not (self.plot_dt_s > 0 and self.heat_dt_s > 0 and self.recovery_tol > 0):
            raise ValueError("plot_dt_s/heat_dt_s/recovery_tol: must be > 0")


def scenario_name(p_cav: float) -> str:
    return f"paper_p{round(p_cav * 100):02d}"


def scenario_file(scen_dir: str | Path, p_cav: float) -> Path:
    return Path(scen_dir) / scenario_name(p_cav) / "scenario.sumocfg"


def dir_sha256(d: Path) -> str:
    """Content hash of a scenario directory (every regular file, sorted by name)."""
    h = hashlib.sha256()
    for f in sorted(p for p in Path(d).iterdir() if p.is_file()):
        h.update(f.name.encode())
        h.update(file_sha256(f).encode())
    return h.hexdigest()


# --------------------------------------------------------------------------- pure analysis


def peaks(ts: dict[str, NDArray], t0: float) -> dict[str, float]:
    """Maxima of the peak columns over t >= t0 (the disturbance start)."""
    t = np.asarray(ts["t"])
    sel = t >= t0
    out = {}
    for col, *_ in PEAKS:
        v = np.asarray(ts.get(col, np.full_like(t, np.nan)))[sel]
        out[col] = float(np.nanmax(v)) if v.size and np.isfinite(v).any() else float("nan")
    return out


def recovery_time(t: NDArray, dev_max: NDArray, t0: float, tol: float) -> float | None:
    """Seconds from t0 until the last sample with max |v - v_e| > tol; None = not recovered.

    0 when no vehicle ever leaves the band after t0.
    """
    t = np.asarray(t, dtype=np.float64)
    d = np.asarray(dev_max, dtype=np.float64)
    sel = t >= t0
    t, d = t[sel], d[sel]
    if t.size == 0:
        return None
    out = np.flatnonzero(~(d <= tol))  # NaN counts as out of band
    if out.size == 0:
        return 0.0
    last = out[-1]
    if last == t.size - 1:
        return None  # still disturbed when the run ended
    return float(t[last + 1] - t0)


def resample(t: NDArray, values: NDArray, dt: float) -> tuple[NDArray, NDArray]:
    """Sample-and-hold down to one value per ``dt`` (the sample at or after each grid time).

    values: (n,) or (n, k).  Keeps the original samples (no averaging) so peaks stay visible
    in the plotted curves as far as the grid allows.
    """
    t = np.asarray(t, dtype=np.float64)
    if t.size == 0:
        return t, np.asarray(values)
    grid = np.arange(t[0], t[-1] + 1e-9, dt)
    idx = np.clip(np.searchsorted(t, grid - 1e-9), 0, t.size - 1)
    return t[idx], np.asarray(values)[idx]


def pct(a: float, b: float) -> float:
    """% change of a relative to b (negative = a lower)."""
    return float((a - b) / b * 100.0) if b and np.isfinite(a) and np.isfinite(b) else float("nan")


# --------------------------------------------------------------------------- task


def _count(summary: dict[str, Any], key: str) -> int | None:
    """summary[key]["count"] (SUMO branch layout) or summary[key] when it is a number."""
    v = summary.get(key)
    if isinstance(v, dict):
        v = v.get("count")
    return int(v) if isinstance(v, int | float) and not isinstance(v, bool) else None


def read_timeseries(run_dir: Path) -> dict[str, NDArray]:
    import pandas as pd

    p = run_dir / "timeseries.parquet"
    df = pd.read_parquet(p) if p.exists() else pd.read_csv(run_dir / "timeseries.csv")
    return {c: df[c].to_numpy(dtype=np.float64) for c in df.columns}


def read_speeds(run_dir: Path) -> tuple[NDArray, NDArray, list[str]]:
    """(t (n,), speeds (n, n_veh) [m/s], vehicle ids in road order at the start)."""
    import pandas as pd

    df = pd.read_parquet(run_dir / "speeds.parquet")
    ids = [c for c in df.columns if c != "t"]
    return df["t"].to_numpy(np.float64), df[ids].to_numpy(np.float32), ids


def analyse_run(run_dir: Path, cfg: dict[str, Any]) -> dict[str, Any]:
    """Everything the plots and tables need from one run directory (JSON-able, resampled)."""
    run_dir = Path(run_dir)
    ts = read_timeseries(run_dir)
    summ: dict[str, Any] = {}
    if (run_dir / "summary.json").exists():
        summ = json.loads((run_dir / "summary.json").read_text())
    t0 = float((summ.get("disturbance") or {}).get("start_s", cfg["disturbance_start_s"]))
    t = ts["t"]
    # plots show HEAT_BEFORE_S before the disturbance to the end: keep only that window
    win = t >= t0 - HEAT_BEFORE_S
    cols = [c for c, *_ in SERIES if c in ts] + [
        c for c in ("dev_max", "speed_mean", "leader_speed", "gap_min") if c in ts
    ]
    tr, block = resample(t[win], np.stack([ts[c][win] for c in cols], axis=1),
                         float(cfg["plot_dt_s"]))
    series = {"t": np.round(tr, 3).tolist()}
    for k, c in enumerate(cols):
        series[c] = [None if not np.isfinite(x) else float(f"{x:.6g}") for x in block[:, k]]
    heat: dict[str, Any] = {}
    if (run_dir / "speeds.parquet").exists():
        st, sp, ids = read_speeds(run_dir)
        hw = st >= t0 - HEAT_BEFORE_S
        htr, hsp = resample(st[hw], sp[hw], float(cfg.get("heat_dt_s", 1.0)))
        heat = {
            "t": np.round(htr, 3).tolist(), "n_veh": len(ids),
            "speed": np.where(np.isfinite(hsp), np.round(hsp, 3), np.nan).tolist(),
        }
    # the run's own summary.json is the source of truth (SUMO branch: summary_version 1);
    # the local computations are fallbacks for run directories without those fields
    rec_d = summ.get("recovery") or {}
    if "time_s" in rec_d:
        rec = rec_d["time_s"]
        rec_def = rec_d.get("definition", "")
    else:
        rec = recovery_time(t, ts["dev_max"], t0, cfg["recovery_tol"]) if "dev_max" in ts else None
        rec_def = f"max |v - v_e| <= {cfg['recovery_tol']} m/s until the end of the run"
    pk = peaks(ts, t0)
    for k, v in (summ.get("peaks_after_disturbance") or {}).items():
        if k in pk and isinstance(v, int | float):
            pk[k] = float(v)
    return {
        "t_dist": t0,
        "peaks": pk,
        "recovery_s": rec,
        "recovery_definition": rec_def,
        "window_s": float(t[-1] - t0) if t.size else 0.0,
        "collisions": _count(summ, "collisions"),
        "emergency_brakings": _count(summ, "emergency_brakings"),
        "min_gap_m": float(np.nanmin(ts["gap_min"])) if "gap_min" in ts else None,
        "series": series,
        "heatmap": heat,
        "run_summary": summ,
    }


def run_one(cfg: dict[str, Any]) -> dict[str, Any]:
    """Executor task: one SUMO run (skipped if its complete run dir exists) + its analysis."""
    final = Path(cfg["run_dir"])
    t0 = time.perf_counter()
    if not (final / "timeseries.parquet").exists() and not (final / "timeseries.csv").exists():
        part = final.with_name(final.name + ".partial")
        shutil.rmtree(part, ignore_errors=True)
        part.parent.mkdir(parents=True, exist_ok=True)
        extra = list(cfg.get("extra_args", []))
        if cfg.get("end_s") is not None:
            extra += ["--end", str(cfg["end_s"])]
        seams._run_sumo(cfg["scenario"], cfg["policy_arg"], cfg["dynamics"], cfg["seed"], part,
                        tuple(extra))
        # the SUMO wall time, kept with the run: a re-analysis (new plot settings) reuses the
        # run directory and still reports what the simulation cost
        atomic_write_text(part / "sim_wall_s.txt", f"{time.perf_counter() - t0:.3f}\n")
        shutil.rmtree(final, ignore_errors=True)
        os.replace(part, final)
    try:
        sim_s = float((final / "sim_wall_s.txt").read_text())
    except (OSError, ValueError):
        sim_s = time.perf_counter() - t0
    summ = final / "summary.json"
    if summ.exists() and json.loads(summ.read_text()).get("complete") is False:
        # an incomplete run must not be cached as a result: move it aside and fail the task
        shutil.rmtree(final.with_name(final.name + ".incomplete"), ignore_errors=True)
        os.replace(final, final.with_name(final.name + ".incomplete"))
        raise RuntimeError(f"SUMO run {final.name} did not complete (see its summary.json)")
    out = analyse_run(final, cfg)
    out["sim_wall_s"] = sim_s
    out["run_dir"] = str(final)
    return out


# --------------------------------------------------------------------------- shell


def make_tasks(cfg: DisturbanceConfig, out_dir: Path) -> list[tuple[str, float, str, Task]]:
    runs = Path(out_dir).resolve() / "disturbance" / "runs"
    items = []
    for dyn in cfg.dynamics:
        for p in cfg.penetrations:
            scen = scenario_file(cfg.scenarios_dir, p)
            if not scen.is_file():
                raise ValueError(
                    f"scenarios: {scen} not found (make it with tools/make_scenario.py)"
                )
            t_dist = cfg.disturbance_start_s
            meta = scen.parent / "scenario.json"
            if meta.is_file():
                t_dist = float(json.loads(meta.read_text()).get("disturbance_start_s", t_dist))
            for pol in cfg.policies:
                c: dict[str, Any] = {
                    "scenario": str(scen.resolve()), "scenario_sha256": dir_sha256(scen.parent),
                    "p_cav": p, "policy": pol, "dynamics": dyn, "seed": cfg.seed,
                    "end_s": cfg.end_s, "disturbance_start_s": t_dist,
                    "recovery_tol": cfg.recovery_tol, "plot_dt_s": cfg.plot_dt_s,
                    "heat_dt_s": cfg.heat_dt_s,
                    "extra_args": list(cfg.extra_args), "policy_arg": pol,
                    "run_dir": str(runs / f"{dyn}_{scenario_name(p)}_{pol}"),
                }
                if pol == "drl":
                    assert cfg.policy_file
                    c["policy_arg"] = str(Path(cfg.policy_file).resolve())
                    c["policy_sha256"] = file_sha256(cfg.policy_file)
                items.append((dyn, p, pol, Task(TASK_FN, c)))
    return items


def _drop_stale(cache_dir: Path, tasks: list[Task]) -> None:
    """Forget cached tasks whose run directory was deleted locally (so they run again)."""
    for t in tasks:
        hit = load_cached(cache_dir, t)
        if hit is None:
            continue
        rd = Path(hit[0].get("run_dir", ""))
        if rd.is_absolute() and rd.parent.exists() and not rd.exists():
            cache_path(cache_dir, t).unlink(missing_ok=True)


def run(
    cfg: DisturbanceConfig, out_dir: Path, opts: ExecOptions, notes: list[str] | None = None
) -> dict[str, Any]:
    out_dir = Path(out_dir)
    ddir = out_dir / "disturbance"
    ddir.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    items = make_tasks(cfg, out_dir)
    tasks = [t for *_, t in items]
    _drop_stale(out_dir / "cache", tasks)
    rep = run_tasks(tasks, out_dir / "cache", opts)
    wall_tasks = time.perf_counter() - t0
    res = {(d, p, s): r for (d, p, s, _), r in zip(items, rep.results, strict=True)}
    files: dict[str, Any] = {}
    tables: dict[str, Any] = {}
    for dyn in cfg.dynamics:
        sub = {(p, s): r for (d, p, s), r in res.items() if d == dyn}
        tag = dyn
        files[dyn] = plot_all(sub, cfg, ddir, tag)
        tables[dyn] = write_tables(sub, cfg, ddir, tag)
    summary = {
        "experiment": "disturbance", "config": cfg, "notes": notes or [],
        "executor": {"workers": opts.n_workers(), "ray": opts.ray_address, "tasks": len(tasks),
                     "cached": rep.n_cached, "computed": rep.n_computed},
        "wall_s": {"tasks": wall_tasks, "total": time.perf_counter() - t0,
                   "sim_per_run": {f"{d}_{scenario_name(p)}_{s}": r["sim_wall_s"]
                                   for (d, p, s), r in res.items()}},
        "headline": tables,
        "files": files,
        "environment": environment(),
    }
    write_json(ddir / "summary.json", summary)
    return summary


# --------------------------------------------------------------------------- tables


def peak_table(sub: dict[tuple[float, str], dict[str, Any]], cfg: DisturbanceConfig) -> Any:
    """One row per (penetration, quantity): peak per strategy, % DRL vs PS1 / PS2, paper's %."""
    import pandas as pd

    rows = []
    for p in cfg.penetrations:
        for col, label, paper1, paper2 in PEAKS:
            row: dict[str, Any] = {"p_cav": p, "quantity": label, "column": col}
            for s in cfg.policies:
                row[s] = sub[(p, s)]["peaks"].get(col, float("nan"))
            if "drl" in cfg.policies:
                for ref, paper in (("ps1", paper1), ("ps2", paper2)):
                    if ref in cfg.policies:
                        row[f"drl_vs_{ref}_pct"] = pct(row["drl"], row[ref])
                        row[f"paper_drl_vs_{ref}_pct"] = paper if np.isclose(p, 0.1) else None
            rows.append(row)
    return pd.DataFrame(rows)


def event_table(sub: dict[tuple[float, str], dict[str, Any]], cfg: DisturbanceConfig) -> Any:
    import pandas as pd

    rows = []
    for p in cfg.penetrations:
        for s in cfg.policies:
            r = sub[(p, s)]
            rows.append({
                "p_cav": p, "strategy": s, "recovery_s": r["recovery_s"],
                "window_s": r["window_s"], "collisions": r["collisions"],
                "emergency_brakings": r["emergency_brakings"], "min_gap_m": r["min_gap_m"],
                "paper_recovery_s": PAPER_PS1_RECOVERY_S.get(round(p, 2)) if s == "ps1" else None,
                "sim_wall_s": r["sim_wall_s"],
            })
    return pd.DataFrame(rows)


def _md(df: Any, floatfmt: str = ".4g") -> str:
    cols = list(df.columns)
    lines = ["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
    for _, r in df.iterrows():
        cells = []
        for c in cols:
            v = r[c]
            if v is None or (isinstance(v, float) and np.isnan(v)):
                cells.append("–")
            elif isinstance(v, float):
                cells.append(format(v, floatfmt))
            else:
                cells.append(str(v))
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def write_tables(sub: dict, cfg: DisturbanceConfig, ddir: Path, tag: str) -> dict[str, Any]:
    pk = peak_table(sub, cfg)
    ev = event_table(sub, cfg)
    write_csv(pk, ddir / f"peaks_{tag}.csv")
    write_csv(ev, ddir / f"events_{tag}.csv")
    md = (
        f"### Peak values after the disturbance ({tag} dynamics)\n\n"
        "% = (DRL - reference) / reference x 100; negative = DRL lower. "
        "Paper's values are for P_CAV = 0.1.\n\n" + _md(pk.drop(columns=["column"]))
        + f"\n### Recovery, collisions, emergency brakings ({tag} dynamics)\n\n"
        + _md(ev.drop(columns=["sim_wall_s"]))
    )
    atomic_write_text(ddir / f"tables_{tag}.md", md)
    return {
        "peaks": pk.to_dict(orient="records"), "events": ev.to_dict(orient="records"),
        "markdown": f"tables_{tag}.md",
    }


# --------------------------------------------------------------------------- figures


def plot_all(sub: dict, cfg: DisturbanceConfig, ddir: Path, tag: str) -> dict[str, str]:
    files = {"fig7": plot_heatmaps(sub, cfg, ddir / f"fig7_speed_heatmaps_{tag}.png", tag).name}
    for col, stem, label in SERIES:
        files[stem] = plot_series(sub, cfg, col, label, ddir / f"{stem}_{tag}.png", tag).name
    files["events"] = plot_events(sub, cfg, ddir / f"recovery_safety_{tag}.png", tag).name
    return files


def plot_heatmaps(sub: dict, cfg: DisturbanceConfig, path: Path, tag: str) -> Path:
    plt = pyplot()
    pens, pols = cfg.penetrations, cfg.policies
    fig, axes = plt.subplots(len(pens), len(pols), figsize=(4.2 * len(pols), 2.9 * len(pens)),
                             squeeze=False, sharex=True, sharey=True, layout="constrained")
    def window(r: dict[str, Any]) -> tuple[NDArray, NDArray]:
        """The heatmap from HEAT_BEFORE_S before the disturbance on: (t, speed (veh, t))."""
        h = r["heatmap"]
        if not h.get("speed"):
            return np.empty(0), np.empty((0, 0))
        t = np.asarray(h["t"], dtype=np.float64)
        sp = np.asarray(h["speed"], dtype=np.float64).T
        keep = t >= (r.get("t_dist") or t[0]) - HEAT_BEFORE_S
        return t[keep], sp[:, keep]

    vmin, vmax = np.inf, -np.inf
    for r in sub.values():
        _, s = window(r)
        if s.size and np.isfinite(s).any():
            vmin, vmax = min(vmin, np.nanmin(s)), max(vmax, np.nanmax(s))
    if not np.isfinite(vmin):
        vmin, vmax = 0.0, cfg.v_ref
    im = None
    for i, p in enumerate(pens):
        for j, s in enumerate(pols):
            ax = axes[i, j]
            t, sp = window(sub[(p, s)])  # sp: (vehicle, time)
            if t.size:
                im = ax.imshow(sp, aspect="auto", origin="upper", cmap="jet_r", vmin=vmin,
                               vmax=vmax, extent=(t[0], t[-1], sp.shape[0] - 0.5, -0.5),
                               interpolation="nearest")
            else:
                ax.text(0.5, 0.5, "no speeds.parquet", ha="center", transform=ax.transAxes)
            if i == 0:
                ax.set_title(LABELS[s])
            if j == 0:
                ax.set_ylabel(f"P_CAV = {p:g}\nvehicle (0 = leader)")
            if i == len(pens) - 1:
                ax.set_xlabel("time [s]")
    if im is not None:
        cb = fig.colorbar(im, ax=axes, shrink=0.6, pad=0.02)
        cb.set_label("speed [m/s]")
    fig.suptitle(f"Velocity response to the leader's braking ({tag} dynamics)")
    return save_fig(fig, path)


def plot_series(sub: dict, cfg: DisturbanceConfig, col: str, label: str, path: Path,
                tag: str) -> Path:
    plt = pyplot()
    n = len(cfg.penetrations)
    nc = 2 if n > 1 else 1
    nr = int(np.ceil(n / nc))
    fig, axes = plt.subplots(nr, nc, figsize=(7 * nc, 3.6 * nr), squeeze=False)
    for k, p in enumerate(cfg.penetrations):
        ax = axes.ravel()[k]
        t_dist = None
        for s in cfg.policies:
            r = sub[(p, s)]
            ser = r["series"]
            if col not in ser:
                continue
            t = np.asarray(ser["t"], dtype=np.float64)
            y = np.asarray([np.nan if v is None else v for v in ser[col]], dtype=np.float64)
            td = _t_dist(r)
            t_dist = t_dist if t_dist is not None else td
            # plot only the window shown, so the start-up transient does not set the y range
            keep = t >= (td - HEAT_BEFORE_S) if td is not None else np.ones(t.size, bool)
            ax.plot(t[keep], y[keep], STYLES[s], color=COLORS[s], label=LABELS[s], lw=1.3)
        if t_dist is not None:
            ax.axvline(t_dist, color="gray", lw=0.8, ls=":")
        ax.set_title(f"P_CAV = {p:g}")
        ax.set_xlabel("time [s]")
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    for ax in axes.ravel()[n:]:
        ax.set_visible(False)
    fig.suptitle(f"{label} against time ({tag} dynamics; dotted line: disturbance start)")
    fig.tight_layout()
    return save_fig(fig, path)


def _t_dist(r: dict[str, Any]) -> float | None:
    v = r.get("t_dist")
    return float(v) if isinstance(v, int | float) else None


def plot_events(sub: dict, cfg: DisturbanceConfig, path: Path, tag: str) -> Path:
    plt = pyplot()
    pens, pols = cfg.penetrations, cfg.policies
    fig, axes = plt.subplots(1, 3, figsize=(16, 4.2))
    x = np.arange(len(pens))
    w = 0.8 / max(1, len(pols))
    panels = (
        ("recovery_s", "recovery time [s]"),
        ("collisions", "collisions [-]"),
        ("emergency_brakings", "emergency brakings [-]"),
    )
    for ax, (key, label) in zip(axes, panels, strict=True):
        for j, s in enumerate(pols):
            vals = [sub[(p, s)][key] for p in pens]
            win = [sub[(p, s)]["window_s"] for p in pens]
            y = np.array([np.nan if v is None else v for v in vals], dtype=np.float64)
            xs = x + (j - (len(pols) - 1) / 2) * w
            bars = ax.bar(xs, np.nan_to_num(y), w, color=COLORS[s], label=LABELS[s])
            if key != "recovery_s":
                ax.bar_label(bars, labels=[_f0(v) for v in y], fontsize=7)
            for xi, yi, wi in zip(xs, y, win, strict=True):
                if np.isnan(yi):  # not recovered / not reported: hatch up to the window
                    h = wi if key == "recovery_s" else 0.0
                    ax.bar(xi, h, w, color="none", edgecolor=COLORS[s], hatch="//")
                    ax.text(xi, h, ">" if key == "recovery_s" else "n/a", ha="center",
                            va="bottom", fontsize=7)
        if key == "recovery_s":
            pr = [PAPER_PS1_RECOVERY_S.get(round(p, 2), np.nan) for p in pens]
            ax.plot(x, pr, "k*", ms=10, label="paper PS1")
        if key != "recovery_s":
            top = max([1.0] + [float(sub[(p, s)][key] or 0) for p in pens for s in pols])
            ax.set_ylim(0, top * 1.25)
        ax.set_xticks(x, [f"{p:g}" for p in pens])
        ax.set_xlabel("P_CAV = P_CHV [-]")
        ax.set_ylabel(label)
        ax.grid(alpha=0.3, axis="y")
        ax.legend(fontsize=8)
    defn = next(iter(sub.values())).get("recovery_definition", "")
    fig.suptitle(
        f"Recovery time ({defn}; hatched: not recovered within the run),\n"
        f"collisions and emergency brakings ({tag} dynamics)"
    )
    fig.tight_layout()
    return save_fig(fig, path)


def _f0(v: float) -> str:
    return "n/a" if not np.isfinite(v) else f"{v:.0f}"


# --------------------------------------------------------------------------- CLI glue


def default_scenarios_dir() -> Path:
    for base in (Path.cwd(), Path(__file__).resolve().parents[2]):
        if (base / "sumo_scenarios").is_dir():
            return base / "sumo_scenarios"
    return Path("sumo_scenarios")


def config_from_args(args: argparse.Namespace) -> tuple[DisturbanceConfig, list[str]]:
    notes: list[str] = []
    dyn = tuple(parse_list(args.dynamics.replace("both", "sumo,paper"), ("sumo", "paper"),
                           "dynamics"))
    pols = parse_list(args.policies, STRATEGIES, "policies")
    pens = tuple(parse_floats(args.penetrations, "penetrations"))
    for p in pens:
        if not (0 <= p <= 0.5):
            raise ValueError(f"penetrations: P_CAV must be in [0, 0.5], got {p}")
    if args.end is not None and not args.end > 0:
        raise ValueError(f"end: must be > 0 s, got {args.end}")
    ok, why = seams.available("sumo")
    if not ok:
        raise ValueError(f"disturbance: the SUMO co-simulation is not available: {why}")
    pfile = find_policy(args.policy)
    if "drl" in pols and pfile is None:
        pols.remove("drl")
        notes.append("skipped drl: no policy file (give --policy FILE)")
    if not pols:
        raise ValueError("policies: none of the requested strategies is available")
    cfg = DisturbanceConfig(
        dynamics=dyn, penetrations=pens,
        policies=tuple(pols), policy_file=str(pfile) if "drl" in pols else None,
        scenarios_dir=str(args.scenarios or default_scenarios_dir()), end_s=args.end,
        seed=args.seed,
    )
    return cfg, notes
