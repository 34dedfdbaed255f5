"""Utilities shared by the trainers (PPO now; IPPO and MADDPG later).  Side effects: files.

* ``load_checkpoint``: checkpoints (written by ``platoonctl.atomic.torch_save``) loaded with
  ``weights_only=True``;
* ``CsvLog``: one row per iteration, flushed at once, truncated to the checkpoint on resume;
* ``plot_curves``: the paper's Figs. 3-4 as one 6-panel PNG (moving average over 20 rows);
* ``rng_state`` / ``set_rng_state``: np.random.Generator state through JSON (its 128-bit ints
  do not pass torch's weights-only unpickler);
* ``git_sha``, ``env_config_from``: metadata and the Args -> EnvConfig mapping.
"""

from __future__ import annotations

import csv
import json
import os
import subprocess
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from platoonctl import atomic
from platoonctl.errors import raise_pending, signals_deferred

#: columns of the per-iteration log, in order (trainers may log a superset)
LOG_FIELDS: tuple[str, ...] = (
    "iteration",
    "episodes",
    "agent_decisions",
    "wall_s",
    "reward",
    "r_capacity",
    "r_stability",
    "r_penalty",
    "penalty_rate",
    "capacity",
    "capacity_base",
    "gh",
    "gh_base",
    "mean_size",
    "mean_size_base",
    "max_size",
    "max_size_base",
    "n_platoons",
    "n_platoons_base",
    "join_rate",
    "episode_return",
    "entropy",
    "policy_loss",
    "value_loss",
    "approx_kl",
    "clip_frac",
    "val_reward",
    "val_r_capacity",
    "val_penalty_rate",
)


def load_checkpoint(path: Path) -> dict[str, Any]:
    """torch.load(weights_only=True); a missing, empty, truncated, foreign or pickled (refused)
    file raises PlatoonctlError with one line (CLI: exit 2)."""
    import pickle
    import warnings

    import torch

    from platoonctl.errors import PlatoonctlError

    try:
        with warnings.catch_warnings():  # torch warns about foreign pickle protocols
            warnings.simplefilter("ignore")
            ck = torch.load(path, map_location="cpu", weights_only=True)
    except FileNotFoundError:
        raise PlatoonctlError(f"resume: {path}: no checkpoint") from None
    except Exception as exc:  # noqa: BLE001 - torch/pickle/zip raise many types
        if Path(path).is_file() and Path(path).stat().st_size == 0:
            why = "empty file"
        elif isinstance(exc, pickle.UnpicklingError):
            why = "not a weights-only torch checkpoint: other data, or a pickle (refused)"
        elif "zip archive" in str(exc) or isinstance(exc, EOFError):
            why = "truncated or not a torch file"
        else:
            first = next((ln.strip() for ln in str(exc).splitlines() if ln.strip()), "")
            why = f"{type(exc).__name__}: {first[:120]}"
        raise PlatoonctlError(f"resume: {path}: unreadable checkpoint ({why})") from None
    if not isinstance(ck, dict) or "iteration" not in ck:
        raise PlatoonctlError(f"resume: {path}: not a platoonctl training checkpoint")
    return ck


def rng_state(rng: np.random.Generator) -> str:
    return json.dumps(rng.bit_generator.state)


def set_rng_state(rng: np.random.Generator, state: str) -> None:
    rng.bit_generator.state = json.loads(state)


class CsvLog:
    """Append-only CSV, one flushed row per call.  ``keep`` rows survive a resume."""

    def __init__(self, path: Path, fields: Sequence[str], keep: int | None = None) -> None:
        self.path = path
        self.fields = list(fields)
        rows: list[dict[str, str]] = []
        if keep is not None and path.exists():
            with path.open(newline="") as f:
                rows = [r for r in csv.DictReader(f) if int(r["iteration"]) < keep]
        with atomic.replacing(path) as tmp, tmp.open("w", newline="") as f:
            w = csv.DictWriter(f, self.fields, extrasaction="ignore")
            w.writeheader()
            w.writerows(rows)
        self._f = path.open("a", newline="")
        self._w = csv.DictWriter(self._f, self.fields, extrasaction="ignore")

    def write(self, row: dict[str, Any]) -> None:
        self._w.writerow({k: _fmt(v) for k, v in row.items()})
        self._f.flush()

    def close(self) -> None:
        self._f.close()


def _fmt(v: Any) -> Any:
    if isinstance(v, float | np.floating):
        return f"{float(v):.10g}"
    return v


def read_log(path: Path) -> dict[str, np.ndarray]:
    with path.open(newline="") as f:
        rows = list(csv.DictReader(f))
    if not rows:
        return {}
    return {k: np.array([float(r[k]) if r[k] != "" else np.nan for r in rows]) for k in rows[0]}


def moving_average(x: np.ndarray, window: int = 20) -> np.ndarray:
    out = np.empty_like(x, dtype=np.float64)
    c = np.cumsum(np.insert(x.astype(np.float64), 0, 0.0))
    for i in range(len(x)):
        lo = max(0, i + 1 - window)
        out[i] = (c[i + 1] - c[lo]) / (i + 1 - lo)
    return out


PANELS = (
    ("reward", None, "reward [%-points vs PS2]"),
    ("capacity", "capacity_base", "lane capacity [veh/h]"),
    ("gh", "gh_base", "G_h [-]"),
    ("mean_size", "mean_size_base", "average platoon size"),
    ("max_size", "max_size_base", "maximum platoon size"),
    ("n_platoons", "n_platoons_base", "number of platoons"),
)


def plot_curves(csv_path: Path, png_path: Path, title: str = "",
                panels: tuple[tuple[str, str | None, str], ...] = PANELS) -> Path:
    """6-panel training curves (Figs. 3-4): raw (light), moving average, PS2 reference."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    log = read_log(csv_path)
    fig, axes = plt.subplots(2, 3, figsize=(13, 6.5))
    if log:
        x = log["episodes"]
        for ax, (key, base, label) in zip(axes.flat, panels, strict=True):
            ax.plot(x, log[key], color="C0", alpha=0.3, lw=0.8)
            ax.plot(x, moving_average(log[key]), color="C0", lw=1.6, label="DRL (MA 20)")
            ref = np.zeros_like(x) if base is None else log[base]
            ax.plot(x, moving_average(ref), color="C3", ls="--", lw=1.2, label="PS2")
            ax.set_xlabel("episodes")
            ax.set_ylabel(label)
            ax.grid(alpha=0.3)
        axes.flat[0].legend(loc="lower right")
    fig.suptitle(title)
    fig.tight_layout()
    atomic.save_figure(fig, png_path, dpi=110)
    plt.close(fig)
    return png_path


def git_sha(cwd: Path | None = None) -> str:
    try:
        out = subprocess.run(
            ["git", "rev-parse", "HEAD"], cwd=cwd or Path(__file__).parent,
            capture_output=True, text=True, timeout=5, check=False,
        )
        sha = out.stdout.strip()
        dirty = subprocess.run(
            ["git", "status", "--porcelain", "--untracked-files=no"],
            cwd=cwd or Path(__file__).parent, capture_output=True, text=True, timeout=5,
            check=False,
        ).stdout.strip()
        return (sha + ("-dirty" if dirty else "")) or "unknown"
    except (OSError, subprocess.SubprocessError):
        return "unknown"


def make_deterministic(threads: int) -> None:
    """What torch lets us fix for a byte-identical rerun on the same machine: its thread count
    and deterministic kernels.  Not fixable from here: the CPU's vector kernels (AVX2/AVX-512
    change float sums) and the torch build -- ``reproducibility_record`` writes both down."""
    import torch

    torch.set_num_threads(threads)
    torch.use_deterministic_algorithms(True)


def reproducibility_record(threads: int) -> dict[str, Any]:
    """The facts a retrain needs to land on the same weights, taken when training starts: the
    code (git sha and whether the tree was clean), torch's build, kernel set and threads, and
    the machine's (``machine.machine_record``: CPU type, numpy's SIMD dispatch, the BLAS core
    type).  Same bytes need all of them equal; ``machine.dispatch_key`` is the part to compare."""
    import platform

    import torch

    from platoonctl.train import machine

    sha = git_sha()
    mach = machine.machine_record()
    record: dict[str, Any] = {
        "record_version": 2,
        "git_sha": sha.removesuffix("-dirty"),
        "git_clean": None if sha == "unknown" else not sha.endswith("-dirty"),
        "torch": torch.__version__,
        "numpy": np.__version__,
        "python": platform.python_version(),
        "cpu_capability": torch.backends.cpu.get_cpu_capability(),
        "aten_cpu_capability_env": os.environ.get("ATEN_CPU_CAPABILITY"),
        "torch_threads": int(threads),
        "deterministic_algorithms": bool(torch.are_deterministic_algorithms_enabled()),
        "machine": platform.machine(),
        "cpu": _cpu_model(),
        "cpu_type": mach["cpu"],
        "numpy_simd": mach["numpy_simd"],
        "blas": mach["blas"],
        "openblas_coretype": mach["openblas_coretype"],
        "dispatch_env": mach["env"],
        "taken": "at training start",
    }
    record["dispatch_key"] = machine.dispatch_key({**mach, "torch_cpu_capability":
                                                   record["cpu_capability"]})
    return record


def _cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    import platform

    return platform.processor() or "unknown"


def start_record(out: Path, threads: int) -> dict[str, Any]:
    """The reproducibility record of the run in ``out``: written once at its start and kept as
    it was through resumes (a resumed run keeps the commit it started from)."""
    rec = run_record(out)
    if rec is None:
        rec = reproducibility_record(threads)
        atomic.write_text(out / "reproducibility.json", json.dumps(rec, indent=2) + "\n")
    return rec


def run_record(out: Path) -> dict[str, Any] | None:
    """The reproducibility record of the run in ``out`` (taken at its start), if it has one."""
    try:
        rec = json.loads((out / "reproducibility.json").read_text())
    except (OSError, ValueError):
        return None
    return rec if isinstance(rec, dict) else None


def start_sha(out: Path) -> str:
    """The commit training started from ("-dirty" if the tree was not clean), else today's."""
    rec = run_record(out)
    if rec and rec.get("git_sha"):
        return str(rec["git_sha"]) + ("" if rec.get("git_clean", True) else "-dirty")
    return git_sha()


def run_iterations(
    *,
    desc: str,
    args: Any,
    start: int,
    wall: float,
    step: Callable[[], dict[str, Any]],
    validate: Callable[[], dict[str, float]],
    actor: Any,
    best: dict[str, Any],
    snapshot: Callable[[int, float], dict[str, Any]],
    export_last: Callable[[int, float], Any],
    log: CsvLog,
    ckpt_path: Path,
    steps_per_iter: int | None = None,
) -> tuple[int, float]:
    """The iteration loop every trainer shares (PPO-CTDE, IPPO, MADDPG): time budget, per-iteration
    log row, validation every ``val_every`` with the best actor kept in ``best`` (updated in place,
    so the caller's ``snapshot`` sees it), atomic checkpoints, a checkpoint on Ctrl-C, progress bar.
    Returns the iteration count and the training wall time [s]."""
    import copy
    import time

    bar = None
    if args.progress:
        from tqdm import tqdm

        bar = tqdm(total=args.iterations, initial=start, desc=desc, unit="it")
    last = snapshot(start, wall)
    it = start
    try:
        while it < args.iterations:
            if args.time_budget_s and wall >= args.time_budget_s:
                break
            t0 = time.perf_counter()
            row = step()
            wall += time.perf_counter() - t0
            raise_pending()  # a signal whose exception a library swallowed during the step
            it += 1
            row |= {"iteration": it - 1, "episodes": it * args.episodes_per_iter}
            if steps_per_iter is not None:
                row["env_steps"] = it * steps_per_iter
            row["wall_s"] = wall
            if it % args.val_every == 0:  # not tied to the end: resumed runs stay identical
                v = validate()
                row |= v
                if v["val_reward"] > best["reward"]:
                    best.update(reward=v["val_reward"], iteration=it,
                                actor=copy.deepcopy(actor.state_dict()), wall_s=wall)
            with signals_deferred():  # the row and the checkpoint's snapshot of one iteration
                log.write(row)
                last = snapshot(it, wall)
            raise_pending()
            if it % args.checkpoint_every == 0 or it == args.iterations:
                atomic.torch_save(last, ckpt_path)
                export_last(it, wall)
            if bar is not None:
                bar.update(1)
                bar.set_postfix(reward=f"{row['reward']:.2f}", cap=f"{row['r_capacity']:.2f}%",
                                gh=f"{row.get('gh', float('nan')):.3f}")
    except KeyboardInterrupt:
        atomic.torch_save(last, ckpt_path)  # the last completed iteration
        # policy_last.* of that iteration too (docs/errors.md): the actor may be half-way
        # through the interrupted update, so it is exported from the checkpoint's copy
        state = last.get("actor") if "actor" in last else (last.get("trainer") or {}).get("actor")
        if state:
            actor.load_state_dict(state)
            export_last(int(last["iteration"]), float(last["wall_s"]))
        raise
    finally:
        if bar is not None:
            bar.close()
        log.close()
    atomic.torch_save(last, ckpt_path)
    return it, wall
