"""The paper's algorithm comparison (Fig. 5): PPO-CTDE, IPPO and MADDPG at an equal budget.

Every algorithm trains ``seeds`` times on the same analytic environment for the same number of
environment steps (one step = one decision round of one sequence; iterations =
env_steps / (episodes_per_iter * rounds)).  Outputs in ``out``:

* ``runs/<algo>/seed<k>/``: each trainer's own folder (progress.csv, checkpoint, policy, ...);
  an interrupted comparison re-run with the same ``out`` resumes every unfinished run;
* ``compare.png``: six panels (reward, capacity, G_h, mean / max platoon size, number of
  platoons) against environment steps, mean +- sd over seeds (moving average per run), PS2
  dashed;
* ``final_values.csv`` / ``final_values.md``: per algorithm (mean +- sd over seeds) the
  training metrics averaged over the last 10 % of iterations, and the deterministic policy
  (join iff P(join) > 0.5) evaluated on held-out sequences beside PS2, PS1 and the oracle;
  ``final_per_seed.csv`` the same per run;
* ``config.json``: the resolved settings; ``timing.json``: wall times.
"""

from __future__ import annotations

import csv
import json
import os
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from platoonctl import atomic
from platoonctl.core.speeds import V_E_DEFAULT_MS
from platoonctl.tables import markdown as markdown_table

ALGOS = ("ppo", "ippo", "maddpg")
LABELS = {"ppo": "PPO-CTDE", "ippo": "IPPO", "maddpg": "MADDPG"}
#: (log column, PS2 column, axis label) of the six panels (Fig. 5)
PANELS = (
    ("reward", None, "reward [%-points vs PS2]"),
    ("capacity", "capacity_base", "lane capacity [veh/h]"),
    ("gh", "gh_base", "G_h [-]"),
    ("mean_size", "mean_size_base", "average platoon size [veh]"),
    ("max_size", "max_size_base", "maximum platoon size [veh]"),
    ("n_platoons", "n_platoons_base", "number of platoons"),
)
METRICS = tuple(p[0] for p in PANELS)
EVAL_METRICS = ("reward", "r_capacity", "r_stability", "capacity", "gh", "mean_size",
                "max_size", "n_platoons")


@dataclass(frozen=True)
class CompareConfig:
    out: str = "runs/compare"
    algos: tuple[str, ...] = ALGOS
    seeds: int = 3  # training seeds 1..seeds per algorithm
    env_steps: int = 19200  # per run: decision rounds of single sequences
    episodes_per_iter: int = 32
    rounds: int = 4
    n_vehicles: int = 1000
    v_e: float = V_E_DEFAULT_MS  # [m/s]
    eval_sequences: int = 64  # held-out sequences for the final evaluation
    eval_seed: int = 100_000  # seed of the held-out sequences (not a training seed)
    jobs: int = 2  # training runs in parallel (processes)
    threads: int = 1  # torch threads per run
    smooth: int = 10  # moving-average window (iterations) of the curves
    run_plots: bool = True  # each run also writes its own curves.png

    def __post_init__(self) -> None:
        bad = [a for a in self.algos if a not in ALGOS]
        if not self.algos or bad:
            raise ValueError(f"algos: choose from {','.join(ALGOS)}, got {','.join(self.algos)}")
        if len(set(self.algos)) != len(self.algos):
            raise ValueError("algos: duplicates")
        for k in ("seeds", "episodes_per_iter", "rounds", "eval_sequences", "jobs", "threads",
                  "smooth"):
            if int(getattr(self, k)) != getattr(self, k) or getattr(self, k) < 1:
                raise ValueError(f"{k}: must be an integer >= 1, got {getattr(self, k)!r}")
        if self.n_vehicles < 2:
            raise ValueError(f"n_vehicles: must be >= 2, got {self.n_vehicles!r}")
        if self.env_steps < self.steps_per_iter:
            raise ValueError(f"env_steps: must be >= episodes_per_iter * rounds "
                             f"= {self.steps_per_iter}, got {self.env_steps}")

    @property
    def steps_per_iter(self) -> int:
        return self.episodes_per_iter * self.rounds

    @property
    def iterations(self) -> int:
        return self.env_steps // self.steps_per_iter


def trainer_module(algo: str) -> Any:
    import importlib

    return importlib.import_module(f"platoonctl.train.{algo}")


def run_dir(cfg: CompareConfig, algo: str, seed: int) -> Path:
    return Path(cfg.out) / "runs" / algo / f"seed{seed}"


def make_args(cfg: CompareConfig, algo: str, seed: int) -> Any:
    mod = trainer_module(algo)
    return mod.Args(out=str(run_dir(cfg, algo, seed)), seed=seed, iterations=cfg.iterations,
                    n_vehicles=cfg.n_vehicles, episodes_per_iter=cfg.episodes_per_iter,
                    rounds=cfg.rounds, v_e=cfg.v_e, threads=cfg.threads, resume=True,
                    progress=False, plot=cfg.run_plots)


def finished(cfg: CompareConfig, algo: str, seed: int) -> bool:
    side = run_dir(cfg, algo, seed) / "policy.json"
    if not side.exists():
        return False
    try:
        return int(json.loads(side.read_text())["training"]["iterations"]) >= cfg.iterations
    except (OSError, KeyError, ValueError, TypeError):
        return False


def _train_one(cfg: CompareConfig, algo: str, seed: int) -> tuple[str, int, float]:
    """Worker (own process): train one run; returns its wall time [s]."""
    os.environ.setdefault("OMP_NUM_THREADS", str(cfg.threads))
    t0 = time.perf_counter()
    trainer_module(algo).train(make_args(cfg, algo, seed))
    return algo, seed, time.perf_counter() - t0


def run_wall(cfg: CompareConfig, algo: str, seed: int) -> float:
    """Training wall time of a finished run [s] (the trainer's own, summed over resumes)."""
    try:
        side = json.loads((run_dir(cfg, algo, seed) / "policy.json").read_text())
        return float(side["training"]["wall_s"])
    except (OSError, KeyError, ValueError, TypeError):
        return float("nan")


def train_all(cfg: CompareConfig, progress: bool = True) -> dict[str, float]:
    """Train every (algo, seed) not finished yet; {run: wall seconds}."""
    todo = [(a, s) for s in range(1, cfg.seeds + 1) for a in cfg.algos if not finished(cfg, a, s)]
    walls: dict[str, float] = {}
    if not todo:
        return walls
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=len(todo), desc="compare: runs", unit="run")
    if cfg.jobs == 1:
        for a, s in todo:
            walls[f"{a}/seed{s}"] = _train_one(cfg, a, s)[2]
            if bar is not None:
                bar.update(1)
    else:
        import multiprocessing as mp

        from platoonctl.experiments.executor import stop_pool_on_interrupt, worker_signals

        with ProcessPoolExecutor(cfg.jobs, mp_context=mp.get_context("spawn"),
                                 initializer=worker_signals) as pool, stop_pool_on_interrupt(pool):
            futs = [pool.submit(_train_one, cfg, a, s) for a, s in todo]
            for f in as_completed(futs):
                a, s, w = f.result()
                walls[f"{a}/seed{s}"] = w
                if bar is not None:
                    bar.update(1)
                    bar.set_postfix(last=f"{a}/seed{s} {w:.0f}s")
    if bar is not None:
        bar.close()
    return walls


# ============================================================================ analysis
def load_curves(cfg: CompareConfig, algo: str) -> dict[str, np.ndarray]:
    """{column: (seeds, iterations)} of the training logs; ``env_steps`` (iterations,)."""
    from platoonctl.train.common import read_log

    logs = [read_log(run_dir(cfg, algo, s) / "progress.csv") for s in range(1, cfg.seeds + 1)]
    n = min(len(lg["reward"]) for lg in logs)
    cols = [c for c in (*METRICS, *(p[1] for p in PANELS if p[1]), "join_rate", "penalty_rate")
            if all(c in lg for lg in logs)]
    out = {c: np.stack([lg[c][:n] for lg in logs]) for c in cols}
    out["env_steps"] = (np.arange(1, n + 1) * cfg.steps_per_iter).astype(float)
    return out


def final_training(curves: dict[str, np.ndarray], smooth: int = 10) -> dict[str, np.ndarray]:
    """Per seed, each metric averaged over the last 10 % of iterations (at least 1), and
    ``steps_to_90_<m>`` for reward and capacity: the first env step at which the metric's moving
    average has covered 90 % of its way from the first iteration to that final value (a
    convergence-speed measure)."""
    from platoonctl.train.common import moving_average

    n = curves["reward"].shape[1]
    tail = max(1, n // 10)
    out = {m: curves[m][:, -tail:].mean(axis=1) for m in (*METRICS, "join_rate", "penalty_rate")
           if m in curves}
    for m in ("reward", "capacity"):
        steps = []
        for row, fin in zip(curves[m], out[m], strict=True):
            ma = moving_average(row, smooth)
            goal = ma[0] + 0.9 * (fin - ma[0])
            hit = np.nonzero(ma >= goal)[0] if fin >= ma[0] else np.nonzero(ma <= goal)[0]
            steps.append(curves["env_steps"][hit[0]] if len(hit) else np.nan)
        out[f"steps_to_90_{m}"] = np.array(steps, dtype=float)
    return out


def evaluate_policies(cfg: CompareConfig) -> dict[str, Any]:
    """Deterministic policies of every run on held-out sequences, beside PS2, PS1, oracle."""
    from platoonctl.core.topology import TopologyConfig
    from platoonctl.policy.drl import load_policy
    from platoonctl.train.env import EnvConfig, draw_types
    from platoonctl.train.evaluation import EvalSetting, evaluate_sequences

    rng = np.random.default_rng(cfg.eval_seed)
    types = draw_types(rng, EnvConfig(n_episodes=cfg.eval_sequences, n_vehicles=cfg.n_vehicles,
                                      rounds=cfg.rounds, v_e=cfg.v_e))
    setting = EvalSetting(v_e=cfg.v_e, rounds=cfg.rounds, topology=TopologyConfig())
    policies = {f"{a}/seed{s}": load_policy(run_dir(cfg, a, s) / "policy").act
                for a in cfg.algos for s in range(1, cfg.seeds + 1)}
    res = evaluate_sequences(types, policies, setting, with_oracle=True)
    return {k: {m: float(np.mean(v[m])) for m in EVAL_METRICS} for k, v in res.items()}


def _ms(x: np.ndarray) -> tuple[float, float]:
    x = np.asarray(x, dtype=float)
    return float(x.mean()), float(x.std(ddof=1)) if len(x) > 1 else 0.0


def tables(cfg: CompareConfig, finals: dict[str, dict[str, np.ndarray]],
           ev: dict[str, Any], walls: dict[str, float]) -> tuple[list[dict], list[dict]]:
    """(per-seed rows, per-algorithm summary rows incl. PS2 / PS1 / oracle references)."""
    per_seed, summary = [], []
    for a in cfg.algos:
        for i, s in enumerate(range(1, cfg.seeds + 1)):
            row: dict[str, Any] = {"algo": a, "seed": s}
            row |= {f"train_{m}": float(v[i]) for m, v in finals[a].items()}
            row |= {f"eval_{m}": ev[f"{a}/seed{s}"][m] for m in EVAL_METRICS}
            row["eval_gap_to_oracle"] = ev["oracle"]["reward"] - row["eval_reward"] if \
                "oracle" in ev else float("nan")
            row["wall_s"] = run_wall(cfg, a, s)
            per_seed.append(row)
        rows = [r for r in per_seed if r["algo"] == a]
        summ: dict[str, Any] = {"method": LABELS[a]}
        for k in rows[0]:
            if k in ("algo", "seed"):
                continue
            m, sd = _ms(np.array([r[k] for r in rows]))
            summ[k], summ[f"{k}_sd"] = m, sd
        summary.append(summ)
    for ref in ("ps2", "ps1", "oracle"):
        if ref in ev:
            summary.append({"method": ref.upper() if ref != "oracle" else "oracle",
                            **{f"eval_{m}": ev[ref][m] for m in EVAL_METRICS}})
    return per_seed, summary


def write_csv(path: Path, rows: list[dict]) -> None:
    keys: list[str] = []
    for r in rows:
        keys += [k for k in r if k not in keys]
    with atomic.replacing(path) as tmp, tmp.open("w", newline="") as f:
        w = csv.DictWriter(f, keys, restval="")
        w.writeheader()
        for r in rows:
            w.writerow({k: (f"{v:.6g}" if isinstance(v, float) else v) for k, v in r.items()})


def markdown(cfg: CompareConfig, summary: list[dict], total_wall: float | None) -> str:
    def cell(r: dict, k: str, digits: int) -> str:
        if k not in r or r[k] == "" or (isinstance(r[k], float) and np.isnan(r[k])):
            return "–"
        sd = r.get(f"{k}_sd")
        return f"{r[k]:.{digits}f}" + (f" ± {sd:.{digits}f}" if sd is not None else "")

    cols = [("reward", 2), ("capacity", 0), ("gh", 3), ("mean_size", 2), ("max_size", 1),
            ("n_platoons", 1)]
    head = ["method", *(c for c, _ in cols)]
    lines = [
        f"Equal budget: {cfg.env_steps} environment steps per run "
        f"({cfg.iterations} iterations x {cfg.episodes_per_iter} sequences x {cfg.rounds} "
        f"rounds), N = {cfg.n_vehicles}, v_e = {cfg.v_e} m/s, {cfg.seeds} seeds; mean ± sd "
        "over seeds.",
        "",
        "**Training** (behaviour policy, mean of the last 10 % of iterations, final round; "
        "env steps to 90 %: first step at which the metric's moving average covered 90 % of its "
        "way from the first iteration to its final value):",
        "",
    ]
    rows = [[r["method"], *(cell(r, f"train_{c}", d) for c, d in cols),
             cell(r, "train_join_rate", 3), cell(r, "train_steps_to_90_reward", 0),
             cell(r, "train_steps_to_90_capacity", 0)] for r in summary if "train_reward" in r]
    lines.append(markdown_table([*head, "join rate", "env steps to 90 %: reward", "capacity"],
                                 rows, align="<" + ">" * (len(head) + 2)).rstrip("\n"))
    lines += [
        "",
        f"**Held-out evaluation** ({cfg.eval_sequences} sequences of seed {cfg.eval_seed}, "
        "deterministic policy join iff P(join) > 0.5; reward vs PS2 on the same sequence):",
        "",
    ]
    rows = [[r["method"], *(cell(r, f"eval_{c}", d + (1 if c == "reward" else 0))
                            for c, d in cols), cell(r, "eval_gap_to_oracle", 3)]
            for r in summary]
    lines.append(markdown_table([*head, "gap to oracle"], rows,
                                 align="<" + ">" * len(head)).rstrip("\n"))
    if total_wall is not None:
        lines += ["", f"Wall time of the training runs: {total_wall / 60:.1f} min "
                  f"({cfg.jobs} parallel jobs, {cfg.threads} torch thread(s) each)."]
    return "\n".join(lines) + "\n"


def plot(cfg: CompareConfig, curves: dict[str, dict[str, np.ndarray]], png: Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from platoonctl.train.common import moving_average

    fig, axes = plt.subplots(2, 3, figsize=(14, 7.5))
    for ax, (key, base, label) in zip(axes.flat, PANELS, strict=True):
        ref = None
        for j, a in enumerate(cfg.algos):
            c = curves[a]
            x = c["env_steps"]
            sm = np.stack([moving_average(row, cfg.smooth) for row in c[key]])
            m, sd = sm.mean(axis=0), sm.std(axis=0, ddof=1) if len(sm) > 1 else 0 * sm[0]
            ax.plot(x, m, color=f"C{j}", lw=1.6, label=f"{LABELS[a]} (mean ± sd, {cfg.seeds} seeds)")
            ax.fill_between(x, m - sd, m + sd, color=f"C{j}", alpha=0.2, lw=0)
            if base is not None and base in c:
                ref = (x, c[base].mean(axis=0))
        if ref is not None:
            ax.plot(ref[0], moving_average(ref[1], cfg.smooth), color="k", ls="--", lw=1.1,
                    label="PS2")
        elif key == "reward":
            ax.axhline(0.0, color="k", ls="--", lw=1.1, label="PS2")
        ax.set_xlabel("environment steps (sequence-rounds)")
        ax.set_ylabel(label)
        if key == "reward":  # -100 (penalty) and the few %-points above PS2 on one axis
            ax.set_yscale("symlog", linthresh=1.0)
            ax.set_ylabel(label + " (symlog)")
        ax.grid(alpha=0.3)
        ax.ticklabel_format(axis="x", style="sci", scilimits=(0, 3))
    axes.flat[0].legend(loc="lower right", fontsize=8)
    fig.suptitle(f"PPO-CTDE vs IPPO vs MADDPG: N = {cfg.n_vehicles}, v_e = {cfg.v_e} m/s, "
                 f"{cfg.env_steps} env steps per run, MA {cfg.smooth} iterations")
    fig.tight_layout()
    atomic.save_figure(fig, png, dpi=110)
    plt.close(fig)
    return png


def compare(cfg: CompareConfig, progress: bool = True) -> Path:
    """Train (or resume) everything, then figure, tables and held-out evaluation."""
    out = Path(cfg.out)
    out.mkdir(parents=True, exist_ok=True)
    atomic.write_text(out / "config.json", json.dumps(
        {**asdict(cfg), "iterations": cfg.iterations}, indent=2))
    timing_path = out / "timing.json"
    timing = json.loads(timing_path.read_text()) if timing_path.exists() else {"runs": {}}
    t0 = time.perf_counter()
    walls = train_all(cfg, progress)
    if walls:
        timing["runs"] |= walls
        timing["train_wall_s"] = timing.get("train_wall_s", 0.0) + time.perf_counter() - t0
    curves = {a: load_curves(cfg, a) for a in cfg.algos}
    finals = {a: final_training(curves[a], cfg.smooth) for a in cfg.algos}
    t1 = time.perf_counter()
    ev = evaluate_policies(cfg)
    timing["eval_wall_s"] = time.perf_counter() - t1
    per_seed, summary = tables(cfg, finals, ev, timing["runs"])
    write_csv(out / "final_per_seed.csv", per_seed)
    write_csv(out / "final_values.csv", summary)
    atomic.write_text(out / "final_values.md", markdown(cfg, summary, timing.get("train_wall_s")))
    plot(cfg, curves, out / "compare.png")
    atomic.write_text(timing_path, json.dumps(timing, indent=2))
    return out
