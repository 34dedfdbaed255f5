"""Disturbance propagation in SUMO (SPEC §8.2-8.4, the paper's Fig. 7 and Section 5.3-5.4),
replicated: R runs per (dynamics, penetration, strategy), mean and 95 % CI, paired tests.

Design (what a replication is):
- replication r of penetration p regenerates the shipped scenario ``SCENARIOS/paper_pXX``
  from its own spec (scenario.json) with r's type-order seed and SUMO seed
  (``stats.replication_seeds``) and, with ``drivers = human`` (default), imperfect human
  drivers on the IDM vTypes (speedDev, SUMO's driver-state device with awareness < 1, and
  sigma); ``drivers = paper`` keeps the paper's deterministic drivers.  Every strategy of one
  replication sees the same scenario and SUMO seed, so strategies are compared paired.
- one executor task per (dynamics, p, replication, strategy): it writes the scenario, calls
  ``platoonctl.sumo.runner.run(RunConfig(...))`` and analyses its own run directory.

Result identity: a run directory is named by the hash of its full resolved identity (scenario
spec and driver settings, the shipped scenario's file hashes, policy name and its content
identity (``platoonctl.policy.identity.policy_identity``: weights + whole sidecar), dynamics,
SUMO seed, end, sample interval, SUMO version, the source of the code that simulates); ``identity.json`` inside must match before a run is reused.  The executor task's
key covers the identity plus the analysis options and the analysis code, so a new analysis
re-reads an identical run without simulating, and nothing else is ever reused.

A run is written to ``<dir>.partial`` and renamed when complete; a failed run's .partial is
removed.  Peaks = maxima over t >= disturbance start.  % change of A vs B = (A - B) / B x 100.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import shutil
import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from platoonctl.core.speeds import V_E_DEFAULT_MS
from platoonctl.experiments import dist_metrics as M
from platoonctl.experiments import seams
from platoonctl.experiments.common import (
    code_sha256,
    environment,
    file_sha256,
    find_policy,
    identity_key,
    jsonable,
    parse_floats,
    parse_list,
    sumo_versions,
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
from platoonctl.experiments.stats import replication_seeds
from platoonctl.policy.identity import policy_identity

TASK_FN = "platoonctl.experiments.disturbance:run_one"
STRATEGIES = ("drl", "ps2", "ps1", "none")
IDENTITY_VERSION = 3  # 3: the policy by its whole content (policy_identity), not one file
#: source that decides what a SUMO run produces (part of every run identity)
SIM_CODE = ("sumo", "core", "policy", "metrics")
#: source that decides what a task returns from a run directory
ANALYSIS_CODE = ("experiments/disturbance.py", "experiments/dist_metrics.py")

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
HEAT_BEFORE_S = 30.0  # heatmaps and curves start this long before the disturbance [s]
PAPER_PS1_RECOVERY_S = {0.1: 300.0, 0.2: 265.0, 0.3: 240.0, 0.4: 190.0}
#: --quick: two penetrations, 3 replications, a 240 s warm-up and 90 s after the braking
QUICK = {"penetrations": (0.1, 0.4), "replications": 3, "warmup_s": 240.0, "after_s": 90.0}


@dataclass(frozen=True)
class DriverConfig:
    """Human drivers (the IDM vTypes): ``human`` = imperfect, ``paper`` = deterministic."""

    mode: str = "human"
    sigma: float = 0.5  # SUMO sigma (written; SUMO 1.28's IDM ignores it, measured)
    speed_dev: float = 0.1  # SUMO speedDev: desired-speed spread (passenger default) [-]
    awareness: float = 0.9  # SUMO driver-state device awareness; errors scale with 1 - it

    def __post_init__(self) -> None:
        if self.mode not in ("human", "paper"):
            raise ValueError(f"drivers: must be human or paper, got {self.mode!r}")
        if not (self.sigma >= 0 and self.sigma <= 1):
            raise ValueError(f"human-sigma: must be in [0, 1], got {self.sigma}")
        if not (self.speed_dev >= 0 and self.speed_dev < 1):
            raise ValueError(f"human-speed-dev: must be in [0, 1), got {self.speed_dev}")
        if not (0 < self.awareness <= 1):
            raise ValueError(f"human-awareness: must be in (0, 1], got {self.awareness}")

    def scenario_kwargs(self) -> dict[str, float]:
        if self.mode == "paper":
            return {}
        return {"human_sigma": self.sigma, "human_speed_dev": self.speed_dev,
                "human_awareness": self.awareness}


@dataclass(frozen=True)
class DisturbanceConfig:
    dynamics: tuple[str, ...] = ("sumo",)
    penetrations: tuple[float, ...] = (0.1, 0.2, 0.3, 0.4)
    policies: tuple[str, ...] = ("drl", "ps2", "ps1")
    policy_file: str | None = None
    #: (dynamics, policy file) where a dynamics runs another policy than ``policy_file``
    #: (``drl``: each dynamics its own generalist, drl-sumo / drl-paper)
    policy_by_dynamics: tuple[tuple[str, str], ...] = ()
    scenarios_dir: str = "sumo_scenarios"
    replications: int = 10
    drivers: DriverConfig = field(default_factory=DriverConfig)
    end_s: float | None = None  # simulation end [s]; None = the scenario's
    warmup_s: float | None = None  # disturbance start [s]; None = the scenario's
    seed: int = 0  # master seed of the replications' type orders and SUMO seeds
    exclude_k: int = 3  # leader-excluded metrics drop the leader and its first k followers
    v_recovery: float = V_E_DEFAULT_MS  # the paper's scenarios: steady at v_e [m/s]
    recovery_tol: float = 0.1  # [m/s]
    sample_interval_s: float = 0.1  # the runs' sample interval [s]
    plot_dt_s: float = 0.1  # resolution of the plotted time series [s]
    heat_dt_s: float = 1.0  # resolution of the speed heatmaps [s]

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
        for d, _f in self.policy_by_dynamics:
            if d not in self.dynamics:
                raise ValueError(f"policy_by_dynamics: {d!r} is not one of the dynamics")
        if self.end_s is not None and not self.end_s > 0:
            raise ValueError(f"end: must be > 0 s, got {self.end_s}")
        if self.warmup_s is not None and not self.warmup_s > 0:
            raise ValueError(f"warmup: must be > 0 s, got {self.warmup_s}")
        if not 1 <= self.replications <= 1000:
            raise ValueError(f"replications: must be in [1, 1000], got {self.replications}")
        if self.seed < 0:
            raise ValueError(f"seed: must be >= 0, got {self.seed}")
        if self.exclude_k < 0:
            raise ValueError(f"exclude-k: must be >= 0, got {self.exclude_k}")
        if not (self.plot_dt_s > 0 and self.heat_dt_s > 0 and self.recovery_tol > 0
                and self.sample_interval_s > 0):
            raise ValueError("sample_interval_s/plot_dt_s/heat_dt_s/recovery_tol: must be > 0")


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


def file_hashes(d: Path) -> dict[str, str]:
    return {f.name: file_sha256(f) for f in sorted(Path(d).iterdir()) if f.is_file()}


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
    """Sample-and-hold down to one value per ``dt`` (the sample at or after each grid time)."""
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
    v = summary.get(key)
    if isinstance(v, dict):
        v = v.get("count")
    return int(v) if isinstance(v, int | float) and not isinstance(v, bool) else None


def read_timeseries(run_dir: Path) -> dict[str, NDArray]:
    import pandas as pd

    p = run_dir / "timeseries.parquet"
    df = pd.read_parquet(p) if p.exists() else pd.read_csv(run_dir / "timeseries.csv")
    return {c: df[c].to_numpy(dtype=np.float64) for c in df.columns}


def _series(t: NDArray, ts: dict[str, NDArray], t0: float, dt: float) -> dict[str, Any]:
    win = t >= t0 - HEAT_BEFORE_S
    cols = [c for c, *_ in SERIES if c in ts] + [
        c for c in ("dev_max", "speed_mean", "leader_speed", "gap_min") if c in ts]
    tr, block = resample(t[win], np.stack([ts[c][win] for c in cols], axis=1), dt)
    out: dict[str, Any] = {"t": np.round(tr, 3).tolist()}
    for k, c in enumerate(cols):
        out[c] = [None if not np.isfinite(x) else float(f"{x:.6g}") for x in block[:, k]]
    return out


def _heatmap(run_dir: Path, t0: float, dt: float) -> dict[str, Any]:
    if not (run_dir / "speeds.parquet").exists():
        return {}
    import pandas as pd

    df = pd.read_parquet(run_dir / "speeds.parquet")
    ids = [c for c in df.columns if c != "t"]
    st, sp = df["t"].to_numpy(np.float64), df[ids].to_numpy(np.float32)
    hw = st >= t0 - HEAT_BEFORE_S
    htr, hsp = resample(st[hw], sp[hw], dt)
    return {"t": np.round(htr, 3).tolist(), "n_veh": len(ids),
            "speed": np.where(np.isfinite(hsp), np.round(hsp, 3), np.nan).tolist()}


def analyse_run(run_dir: Path, cfg: dict[str, Any]) -> dict[str, Any]:
    """Everything the tables and plots need from one run directory (JSON-able)."""
    run_dir = Path(run_dir)
    ts = read_timeseries(run_dir)
    summ = json.loads((run_dir / "summary.json").read_text())
    dist = summ.get("disturbance") or {}
    t0 = float(dist.get("start_s", cfg["identity"]["disturbance_start_s"]))
    back = float(dist.get("leader_back_s", t0))
    t = ts["t"]
    pk = peaks(ts, t0)
    for k, v in (summ.get("peaks_after_disturbance") or {}).items():
        if k in pk and isinstance(v, int | float):
            pk[k] = float(v)
    rec_n, band = M.recovery_to_noise(t, ts["dev_max"], t0, back, cfg["recovery_tol"])
    return {
        "rep": cfg["rep"], "t_dist": t0, "peaks": pk,
        "metrics": M.run_metrics(run_dir, ts, t0, int(cfg["exclude_k"])),
        "recovery_s": (summ.get("recovery") or {}).get("time_s"),
        "recovery_definition": (summ.get("recovery") or {}).get("definition", ""),
        "recovery_noise_s": rec_n, "noise_band_mps": band,
        "window_s": float(t[-1] - t0) if t.size else 0.0,
        "collisions": _count(summ, "collisions"),
        "emergency_brakings": _count(summ, "emergency_brakings"),
        "min_gap_m": summ.get("min_gap_m"),
        "series": _series(t, ts, t0, float(cfg["plot_dt_s"])),
        "heatmap": _heatmap(run_dir, t0, float(cfg["heat_dt_s"])) if cfg["heatmap"] else {},
        "policy_label": summ.get("policy"),
    }


def _reusable(run_dir: Path, identity: dict[str, Any]) -> bool:
    """A complete run of exactly this identity?"""
    try:
        have = json.loads((run_dir / "identity.json").read_text())
        summ = json.loads((run_dir / "summary.json").read_text())
    except (OSError, ValueError):
        return False
    return have.get("identity") == jsonable(identity) and summ.get("complete") is True


def simulate(cfg: dict[str, Any], part: Path) -> None:
    """Write the replication's scenario into part/scenario/ and run SUMO into part/."""
    from platoonctl.sumo.runner import RunConfig
    from platoonctl.sumo.runner import run as run_sumo
    from platoonctl.sumo.scenario import ScenarioSpec, write_scenario

    ident = cfg["identity"]
    spec = ScenarioSpec(**ident["scenario_spec"])
    scen = write_scenario(part / "scenario", spec, **ident["drivers"])
    rc = RunConfig(
        scenario=scen, policy=cfg["policy_arg"], dynamics=ident["dynamics"],
        seed=ident["sumo_seed"], out=part, end_s=ident["end_s"],
        sample_interval_s=ident["sample_interval_s"], fcd_period_s=0.0,
        disturbance_start_s=ident["disturbance_start_s"], v_recovery=ident["v_recovery"],
    )
    run_sumo(rc, progress=False)


def run_one(cfg: dict[str, Any]) -> dict[str, Any]:
    """Executor task: one SUMO run (reused only if its identity matches) + its analysis."""
    final = Path(cfg["run_dir"])
    t0 = time.perf_counter()
    reused = _reusable(final, cfg["identity"])
    if not reused:
        part = final.with_name(final.name + ".partial")
        shutil.rmtree(part, ignore_errors=True)
        part.mkdir(parents=True)
        try:
            simulate(cfg, part)
            summ = json.loads((part / "summary.json").read_text())
            if summ.get("complete") is not True:
                raise RuntimeError(f"SUMO run {final.name} did not complete: {summ.get('error')}")
            write_json(part / "identity.json", {
                "identity": cfg["identity"], "key": final.name.rsplit("_", 1)[-1],
                "scenario_files": file_hashes(part / "scenario"),
            })
            atomic_write_text(part / "sim_wall_s.txt", f"{time.perf_counter() - t0:.3f}\n")
        except BaseException:
            shutil.rmtree(part, ignore_errors=True)  # never leave a half run behind
            raise
        shutil.rmtree(final, ignore_errors=True)
        os.replace(part, final)
    try:
        sim_s = float((final / "sim_wall_s.txt").read_text())
    except (OSError, ValueError):
        sim_s = float("nan")
    out = analyse_run(final, cfg)
    out["sim_wall_s"] = sim_s
    out["reused_run"] = reused
    out["run_dir"] = str(final)
    out["scenario_files"] = json.loads((final / "identity.json").read_text())["scenario_files"]
    return out


# --------------------------------------------------------------------------- shell


def base_spec(cfg: DisturbanceConfig, p: float) -> tuple[dict[str, Any], str]:
    """The shipped scenario's spec (its scenario.json) and its directory's content hash."""
    scen = scenario_file(cfg.scenarios_dir, p)
    meta = scen.parent / "scenario.json"
    if not scen.is_file():
        raise ValueError(f"scenarios: {scen} not found (make it with tools/make_scenario.py)")
    if not meta.is_file():
        raise ValueError(f"scenarios: {meta} not found (replications regenerate the scenario "
                         "from the spec in it; make it with tools/make_scenario.py)")
    try:
        spec = dict(json.loads(meta.read_text())["spec"])
    except (ValueError, KeyError, TypeError) as exc:
        raise ValueError(f"scenarios: {meta}: no readable spec ({exc})") from None
    return spec, dir_sha256(scen.parent)


def run_identity(cfg: DisturbanceConfig, dyn: str, p: float, rep: int, pol: str,
                 spec0: dict[str, Any], scen_sha: str, pol_id: str | None,
                 env: dict[str, Any]) -> dict[str, Any]:
    """Everything a SUMO run's outputs depend on (hashed into its directory name)."""
    type_seed, sumo_seed = replication_seeds(cfg.seed, rep)
    spec = dict(spec0, seed=type_seed, sumo_seed=sumo_seed)
    if cfg.warmup_s is not None:
        spec["disturbance_start_s"] = cfg.warmup_s
    if cfg.end_s is not None:
        spec["end_s"] = cfg.end_s
    return {
        "version": IDENTITY_VERSION, "scenario_spec": spec,
        "drivers": cfg.drivers.scenario_kwargs(), "base_scenario_sha256": scen_sha,
        "policy": pol, "policy_identity": pol_id, "dynamics": dyn, "sumo_seed": sumo_seed,
        "end_s": float(spec["end_s"]), "disturbance_start_s": float(spec["disturbance_start_s"]),
        "sample_interval_s": cfg.sample_interval_s, "v_recovery": cfg.v_recovery, **env,
    }


def policy_for(cfg: DisturbanceConfig, dyn: str) -> str | None:
    """The DRL policy file the runs of one dynamics use."""
    return dict(cfg.policy_by_dynamics).get(dyn, cfg.policy_file)


def policy_files(cfg: DisturbanceConfig) -> dict[str, str | None]:
    """Dynamics -> its DRL policy file (None without the drl strategy)."""
    return {d: policy_for(cfg, d) if "drl" in cfg.policies else None for d in cfg.dynamics}


def make_tasks(cfg: DisturbanceConfig, out_dir: Path) -> list[tuple[str, float, str, int, Task]]:
    runs = Path(out_dir).resolve() / "disturbance" / "runs"
    env = {"sumo": sumo_versions(), "sim_code_sha256": code_sha256(SIM_CODE)}
    analysis_sha = code_sha256(ANALYSIS_CODE)
    ids = {d: policy_identity(f) if f else None for d, f in policy_files(cfg).items()}
    items = []
    for dyn in cfg.dynamics:
        pol_id, pfile = ids[dyn], policy_for(cfg, dyn)
        for p in cfg.penetrations:
            spec0, scen_sha = base_spec(cfg, p)
            for rep in range(cfg.replications):
                for pol in cfg.policies:
                    ident = run_identity(cfg, dyn, p, rep, pol, spec0, scen_sha,
                                         pol_id if pol == "drl" else None, env)
                    key = identity_key(ident)
                    c: dict[str, Any] = {
                        "identity": ident, "p_cav": p, "rep": rep,
                        "policy_arg": str(Path(pfile).resolve()) if pol == "drl" and pfile
                        else pol,
                        "run_dir": str(runs / f"{dyn}_{scenario_name(p)}_{pol}_r{rep:02d}_{key}"),
                        "exclude_k": cfg.exclude_k, "recovery_tol": cfg.recovery_tol,
                        "plot_dt_s": cfg.plot_dt_s, "heat_dt_s": cfg.heat_dt_s,
                        "heatmap": rep == 0, "analysis_sha256": analysis_sha,
                    }
                    items.append((dyn, p, pol, rep, Task(TASK_FN, c)))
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
    cfg: DisturbanceConfig, out_dir: Path, opts: ExecOptions, notes: list[str] | None = None,
    plots: bool = True,
) -> dict[str, Any]:
    """Run (or resume) the grid, write tables, figures (unless ``plots`` is False), summary."""
    from platoonctl.experiments import dist_plots, dist_tables

    out_dir = Path(out_dir)
    ddir = out_dir / "disturbance"
    ddir.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    items = make_tasks(cfg, out_dir)
    tasks = [t for *_, t in items]
    _drop_stale(out_dir / "cache", tasks)
    rep = run_tasks(tasks, out_dir / "cache", opts)
    wall_tasks = time.perf_counter() - t0
    res: dict[tuple[str, float, str], list[dict[str, Any]]] = {}
    for (d, p, s, _r, _), r in zip(items, rep.results, strict=True):
        res.setdefault((d, p, s), []).append(r)
    files: dict[str, Any] = {}
    tables: dict[str, Any] = {}
    for dyn in cfg.dynamics:
        sub = {(p, s): r for (d, p, s), r in res.items() if d == dyn}
        files[dyn] = dist_plots.plot_all(sub, cfg, ddir, dyn) if plots else {}
        tables[dyn] = dist_tables.write_tables(sub, cfg, ddir, dyn)
    sims = [r["sim_wall_s"] for rs in res.values() for r in rs if not r.get("reused_run")]
    summary = {
        "experiment": "disturbance", "config": cfg, "notes": notes or [],
        "design": design_text(cfg),
        "policy_file": cfg.policy_file,
        "policy_identity": policy_identity(cfg.policy_file) if cfg.policy_file else None,
        "policy_by_dynamics": {d: {"file": Path(f).name, "identity": policy_identity(f),
                                   "model_profile": _trained_profile(f)}
                               for d, f in policy_files(cfg).items() if f},
        "executor": {"workers": opts.n_workers(), "ray": opts.ray_address, "tasks": len(tasks),
                     "cached": rep.n_cached, "computed": rep.n_computed},
        "wall_s": {"tasks": wall_tasks, "total": time.perf_counter() - t0,
                   "sim_per_run_median": float(np.median(sims)) if sims else None,
                   "sim_runs_timed": len(sims)},
        "headline": tables,
        "files": files,
        "environment": environment() | {"sumo": sumo_versions()},
    }
    write_json(ddir / "summary.json", summary)
    return summary


def design_text(cfg: DisturbanceConfig) -> str:
    d = cfg.drivers
    drv = ("deterministic drivers (the paper's setting: sigma 0, speedDev 0)" if d.mode == "paper"
           else f"imperfect human drivers on the IDM vTypes (speedDev {d.speed_dev:g}, SUMO "
           f"driver-state awareness {d.awareness:g}, sigma {d.sigma:g})")
    return (
        f"R = {cfg.replications} replications per point, each with its own type-order draw "
        f"and SUMO seed (master seed {cfg.seed}), shared by the strategies (paired); {drv}. "
        "Mean ± half-width of the 95 % Student-t CI over replications; DRL vs reference: "
        "paired differences by replication, t CI, two-sided paired t-test (p < 0.05 = "
        f"significant). 'excl.' = leader and its first {cfg.exclude_k} followers excluded; "
        "'int' = integrated over [disturbance start, end of run]."
    )


# --------------------------------------------------------------------------- CLI glue


def default_scenarios_dir() -> Path:
    """The bundled scenarios (platoonctl.resources: any working directory)."""
    from platoonctl.resources import scenarios_dir

    return scenarios_dir()


def validate_policy(pfile: Path) -> None:
    """Load the policy file once in this process: a broken file fails before any worker."""
    from platoonctl.policy.base import load_policy_file

    load_policy_file(pfile)


def _trained_profile(pfile: str | Path) -> str:
    """The name of the model profile a policy file was trained on ("paper" before profiles)."""
    from platoonctl.policy.drl import paths, read_sidecar

    side = read_sidecar(paths(pfile)[1])
    prof = side.get("model_profile") if isinstance(side, dict) else None
    return str((prof or {}).get("name", "paper"))


def drl_policies(policy: str | None, dynamics: tuple[str, ...],
                 notes: list[str]) -> tuple[str | None, tuple[tuple[str, str], ...]]:
    """(policy_file, policy_by_dynamics) for ``--policy``: ``drl`` (the default) is each
    dynamics' own generalist; a file or another name is used under every dynamics, with a note
    where its model profile does not describe the dynamics."""
    from platoonctl.policy.base import dynamics_warning
    from platoonctl.policy.drl import paths, read_sidecar

    files = {d: find_policy(policy, d) for d in dynamics}
    if any(f is None for f in files.values()):
        return None, ()
    for d, f in files.items():
        side = read_sidecar(paths(f)[1])
        w = dynamics_warning(side if isinstance(side, dict) else {}, d, Path(f).name)
        if w:
            notes.append(w)
    first = str(files[dynamics[0]])
    return first, tuple((d, str(f)) for d, f in files.items() if str(f) != first)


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
    drivers = DriverConfig(args.drivers, args.human_sigma, args.human_speed_dev,
                           args.human_awareness)
    ok, why = seams.available("sumo")
    if not ok:
        raise ValueError(f"disturbance: the SUMO co-simulation is not available: {why}")
    pfile, by_dyn = drl_policies(args.policy, dyn, notes) if "drl" in pols else (None, ())
    if "drl" in pols and pfile is None:
        pols.remove("drl")
        notes.append("skipped drl: no policy file (give --policy FILE)")
    if "drl" in pols and pfile is not None:
        for f in {pfile, *(f for _d, f in by_dyn)}:
            validate_policy(f)
    if not pols:
        raise ValueError("policies: none of the requested strategies is available")
    cfg = DisturbanceConfig(
        dynamics=dyn, penetrations=pens, policies=tuple(pols),
        policy_file=str(pfile) if "drl" in pols else None,
        policy_by_dynamics=by_dyn if "drl" in pols else (),
        scenarios_dir=str(args.scenarios or default_scenarios_dir()), end_s=args.end,
        seed=args.seed, replications=args.replications, drivers=drivers,
        exclude_k=args.exclude_k, warmup_s=args.warmup,
    )
    if args.quick:
        cfg = quick(cfg, explicit_pens=args.penetrations != "0.1,0.2,0.3,0.4",
                    explicit_reps=args.replications != 10)
    for p in cfg.penetrations:  # fail now, not in a worker
        base_spec(cfg, p)
    return cfg, notes


def quick(cfg: DisturbanceConfig, explicit_pens: bool = False,
          explicit_reps: bool = False) -> DisturbanceConfig:
    """The --quick grid: QUICK sizes unless given explicitly."""
    warm = cfg.warmup_s if cfg.warmup_s is not None else QUICK["warmup_s"]
    return replace(
        cfg, penetrations=cfg.penetrations if explicit_pens else QUICK["penetrations"],
        replications=cfg.replications if explicit_reps else QUICK["replications"],
        warmup_s=warm, end_s=cfg.end_s if cfg.end_s is not None else warm + QUICK["after_s"],
    )

