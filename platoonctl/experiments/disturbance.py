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

import json
import shutil
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from platoonctl import atomic
from platoonctl.experiments import dist_metrics as M
from platoonctl.experiments.common import (
    code_sha256,
    environment,
    file_sha256,
    find_policy,
    identity_key,
    jsonable,
    sumo_versions,
    write_json,
)
from platoonctl.experiments.dist_design import (
    HEAT_BEFORE_S,
    PEAKS,
    SERIES,
    DisturbanceConfig,
    base_spec,
    design_text,
    oracle_model,
    policy_for,
    run_identity,
    scenario_name,
)
from platoonctl.experiments.executor import (
    ExecOptions,
    Task,
    cache_path,
    load_cached,
    run_tasks,
)
from platoonctl.policy.base import resolve_policy
from platoonctl.policy.identity import policy_identity

TASK_FN = "platoonctl.experiments.disturbance:run_one"
#: source that decides what a SUMO run produces (part of every run identity)
SIM_CODE = ("sumo", "core", "policy", "metrics")
#: source that decides what a task returns from a run directory
ANALYSIS_CODE = ("experiments/disturbance.py", "experiments/dist_metrics.py",
                 "experiments/dist_design.py")

#: --quick: two penetrations, 3 replications, a 240 s warm-up and 90 s after the braking
QUICK = {"penetrations": (0.1, 0.4), "replications": 3, "warmup_s": 240.0, "after_s": 90.0}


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
        # the run's safety flags (summary.json safety; None: a summary from before them)
        "safety_flags": (summ.get("safety") or {}).get("flags"),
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
    if "traffic" in ident:  # a user's traffic (experiment validate --scenario)
        from platoonctl.sumo.traffic import write_traffic_scenario

        scen = write_traffic_scenario(part / "scenario", spec, ident["traffic"])
    else:
        scen = write_scenario(part / "scenario", spec, **ident["drivers"])
    rc = RunConfig(
        scenario=scen, policy=cfg["policy_arg"], dynamics=ident["dynamics"],
        model=cfg.get("model"),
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
            atomic.write_text(part / "sim_wall_s.txt", f"{time.perf_counter() - t0:.3f}\n")
        except BaseException:
            shutil.rmtree(part, ignore_errors=True)  # never leave a half run behind
            raise
        atomic.publish_dir(part, final, overwrite=True)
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


def make_tasks(cfg: DisturbanceConfig, out_dir: Path) -> list[tuple[str, float, str, int, Task]]:
    runs = Path(out_dir).resolve() / "disturbance" / "runs"
    env = {"sumo": sumo_versions(), "sim_code_sha256": code_sha256(SIM_CODE)}
    analysis_sha = code_sha256(ANALYSIS_CODE)
    ids = {d: policy_identity(policy_for(cfg, d)) if "drl" in cfg.policies else None
           for d in cfg.dynamics}
    # the oracle is identified by the content of the model profile its objective uses (its
    # code is part of sim_code_sha256); the profile file's path is a task input only
    oracle = {d: _oracle_profile(cfg, d) for d in cfg.dynamics} if "oracle" in cfg.policies \
        else {}
    items = []
    for dyn in cfg.dynamics:
        pol_id, pfile = ids[dyn], policy_for(cfg, dyn)
        for p in cfg.penetrations:
            if cfg.traffic is not None:
                from platoonctl.sumo.traffic import traffic_spec

                spec0, scen_sha = traffic_spec(cfg.traffic, cfg.v_recovery)
            else:
                spec0, scen_sha = base_spec(cfg, p)
            for rep in range(cfg.replications):
                for pol in cfg.policies:
                    ident = run_identity(cfg, dyn, p, rep, pol, spec0, scen_sha,
                                         pol_id if pol == "drl" else
                                         oracle[dyn][1] if pol == "oracle" else None, env)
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
                    if pol == "oracle":
                        c["model"] = oracle[dyn][0]
                    items.append((dyn, p, pol, rep, Task(TASK_FN, c)))
    return items


def _oracle_profile(cfg: DisturbanceConfig, dyn: str) -> tuple[str, str]:
    """(the oracle runs' ``run --model`` of one dynamics, a file as an absolute path; the
    profile's identity) -- a profile that cannot be used fails here, before any worker."""
    from platoonctl.core.profile import resolve_profile

    model = oracle_model(cfg, dyn)
    prof = resolve_profile(model)
    arg = model if model in ("paper", "sumo") else str(Path(model).resolve())
    return arg, f"model_profile:{prof.name}:{prof.hash}"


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
        "policy_by_dynamics": {d: {"file": Path(f).name, "identity": p.identity,
                                   "model_profile": p.trained_on.model_profile}
                               for d in cfg.dynamics if "drl" in cfg.policies
                               and (f := policy_for(cfg, d))
                               and (p := resolve_policy(f)).trained_on is not None},
        "oracle_profile_by_dynamics": {d: _oracle_record(cfg, d) for d in cfg.dynamics}
        if "oracle" in cfg.policies else None,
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


def _oracle_record(cfg: DisturbanceConfig, dyn: str) -> dict[str, Any]:
    """The model profile the oracle's runs of one dynamics optimised (name, hash, as given)."""
    from platoonctl.core.profile import resolve_profile

    model = oracle_model(cfg, dyn)
    return resolve_profile(model).record(model if model in ("paper", "sumo")
                                         else Path(model).name)


# --------------------------------------------------------------------------- CLI glue


def drl_policies(policy: str | None, dynamics: tuple[str, ...],
                 notes: list[str]) -> tuple[str | None, tuple[tuple[str, str], ...]]:
    """(policy_file, policy_by_dynamics) for ``--policy``: ``drl`` (the default) is each
    dynamics' own generalist; a file or another name is used under every dynamics, with a note
    where its model profile does not describe the dynamics.  Each file is loaded here
    (``find_policy``): a broken one fails before any worker."""
    from platoonctl.policy.base import dynamics_warning

    files = {d: find_policy(policy, d) for d in dynamics}
    if any(f is None for f in files.values()):
        return None, ()
    for d, f in files.items():
        w = dynamics_warning(resolve_policy(f).trained_on, d, Path(f).name)
        if w:
            notes.append(w)
    first = str(files[dynamics[0]])
    return first, tuple((d, str(f)) for d, f in files.items() if str(f) != first)


def quick(cfg: DisturbanceConfig, explicit_pens: bool = False,
          explicit_reps: bool = False) -> DisturbanceConfig:
    """The --quick grid: QUICK sizes unless given explicitly."""
    warm = cfg.warmup_s if cfg.warmup_s is not None else QUICK["warmup_s"]
    return replace(
        cfg, penetrations=cfg.penetrations if explicit_pens else QUICK["penetrations"],
        replications=cfg.replications if explicit_reps else QUICK["replications"],
        warmup_s=warm, end_s=cfg.end_s if cfg.end_s is not None else warm + QUICK["after_s"],
    )
