"""Reference-speed sensitivity study (SPEC §6): PS1, PS2 and the oracle against v_e.

No options on purpose (a fixed, reproducible study).  Writes results/ve_study/:
ve_sweep.csv (one row per v_e), summary.json (the root v_e and the two headline points),
config.json (everything the numbers depend on), ve_study.png; and docs/img/oracle_ve_study.png.

    PYTHONPATH=$PWD python tools/ve_study.py
"""

from __future__ import annotations

import json
import os
import shutil
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from platoonctl.core import Penetration, RewardConfig, TopologyConfig, sample_types  # noqa: E402
from platoonctl.experiments.sensitivity import (  # noqa: E402
    PAPER_PS2_GH,
    find_ve_for_ps2_gh,
    max_gh_gain,
    ve_point,
    ve_sweep,
)

SEED = 2026
N_SEQ = 200
N_VEH = 1000
V_GRID = np.round(np.arange(15.0, 25.0001, 0.25), 4)
OUT = Path("results/ve_study")

PAPER = {  # SPEC §7, the paper's training result at 25 % of each type
    "ps2_capacity": 2217.0, "drl_capacity": 2115.0, "ps2_gh": -2.15, "drl_gh": -1.55,
    "r_capacity": -4.6, "r_stability": 27.9, "mean_size": 5.84, "max_size": 24.3,
    "n_platoons": 108.3, "reward": 23.30,
}  # fmt: skip


def _atomic_write(path: Path, text: str) -> None:
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_text(text)
    os.replace(tmp, path)


def _plot(rows: list[dict], roots: list[float], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    v = np.array([r["v_e"] for r in rows])
    fig, ax = plt.subplots(1, 3, figsize=(15, 4.2))
    for name, style in (("ps1", "--"), ("ps2", "-"), ("oracle", "-.")):
        ax[0].plot(v, [r[f"{name}_gh"] for r in rows], style, label=name.upper())
        ax[1].plot(v, [r[f"{name}_capacity"] for r in rows], style, label=name.upper())
    ax[0].axhline(PAPER_PS2_GH, color="grey", lw=0.8, ls=":", label="paper PS2 G_h -2.15")
    for x in roots:
        ax[0].axvline(x, color="grey", lw=0.8, ls=":")
    ax[0].set(xlabel="v_e [m/s]", ylabel="G_h [-]", title="stability discriminant G_h")
    ax[1].set(xlabel="v_e [m/s]", ylabel="capacity [veh/h]", title="lane capacity")
    ax[2].plot(v, [r["oracle_reward"] for r in rows], label="oracle mean")
    ax[2].plot(v, [r["oracle_reward_median"] for r in rows], label="oracle median")
    ax[2].plot(v, [r["ps1_reward"] for r in rows], "--", label="PS1 mean")
    ax[2].axhline(0.0, color="k", lw=0.8, label="PS2 (= 0)")
    ax[2].set_yscale("symlog", linthresh=1.0)
    ax[2].set(xlabel="v_e [m/s]", ylabel="reward vs PS2", title="best reward (oracle)")
    for a in ax:
        a.grid(alpha=0.3)
        a.legend(fontsize=8)
    fig.suptitle(f"{N_SEQ} sequences x {N_VEH} vehicles, 25 % of each type, seed {SEED}")
    fig.tight_layout()
    tmp = path.with_name(path.stem + ".tmp.png")
    fig.savefig(tmp, dpi=110)
    plt.close(fig)
    os.replace(tmp, path)


def main() -> None:
    OUT.mkdir(parents=True, exist_ok=True)
    tc, rc = TopologyConfig(), RewardConfig()
    config = {
        "seed": SEED, "n_sequences": N_SEQ, "n_vehicles": N_VEH,
        "penetration": Penetration().__dict__, "v_grid": V_GRID.tolist(),
        "topology": {k: str(getattr(tc, k)) for k in ("scheme", "l_max", "comm_range_m", "bridging")},
        "reward": rc.__dict__, "target_ps2_gh": PAPER_PS2_GH,
    }  # fmt: skip
    _atomic_write(OUT / "config.json", json.dumps(config, indent=2))
    types = sample_types(np.random.default_rng(SEED), N_SEQ, N_VEH, Penetration())

    t0 = time.perf_counter()
    rows = ve_sweep(types, V_GRID, tc, rc, progress=True)
    import pandas as pd

    tmp = OUT / "ve_sweep.csv.tmp"
    pd.DataFrame(rows).to_csv(tmp, index=False)
    os.replace(tmp, OUT / "ve_sweep.csv")

    roots = find_ve_for_ps2_gh(types, PAPER_PS2_GH, 15.0, 25.0, tc)
    points = {"20.0": ve_point(types, 20.0, tc, rc)}
    for r in roots:
        points[f"{r:.4f}"] = ve_point(types, r, tc, rc)
    # the exact best G_h change at the paper's capacity loss (4.6 %), and where it reaches +27.9 %
    loss = -PAPER["r_capacity"] / 100.0
    frontier = [max_gh_gain(types, v, loss, tc) for v in [20.0, *roots]]
    grid = [max_gh_gain(types, v, loss, tc) for v in np.arange(20.0, 22.26, 0.25)]
    ve_paper_gain = None
    for a, b in zip(grid[:-1], grid[1:], strict=True):
        if a["r_stability"] < PAPER["r_stability"] <= b["r_stability"]:
            lo, hi = a["v_e"], b["v_e"]
            while hi - lo > 1e-3:
                mid = 0.5 * (lo + hi)
                if max_gh_gain(types, mid, loss, tc)["r_stability"] < PAPER["r_stability"]:
                    lo = mid
                else:
                    hi = mid
            ve_paper_gain = 0.5 * (lo + hi)
            break
    # the looser two-H bridging (CAV-H-H-CHV too), which builds larger PS2 platoons
    tl = TopologyConfig(bridging="loose")
    roots_l = find_ve_for_ps2_gh(types, PAPER_PS2_GH, 15.0, 25.0, tl)
    points_l = {f"{v:.4f}": ve_point(types, v, tl, rc) for v in [20.0, *roots_l]}
    summary = {
        "ve_where_ps2_gh_equals_paper": roots,
        "points": points,
        "max_gh_gain_at_paper_capacity_loss": frontier,
        "max_gh_gain_grid": grid,
        "ve_where_max_gh_gain_reaches_paper": ve_paper_gain,
        "loose_bridging": {"ve_where_ps2_gh_equals_paper": roots_l, "points": points_l},
        "paper_training_result": PAPER,
        "seconds": time.perf_counter() - t0,
    }
    _atomic_write(OUT / "summary.json", json.dumps(summary, indent=2))
    _plot(rows, roots, OUT / "ve_study.png")
    Path("docs/img").mkdir(parents=True, exist_ok=True)
    shutil.copyfile(OUT / "ve_study.png", "docs/img/oracle_ve_study.png")

    keys = ("capacity", "gh", "mean_size", "max_size", "n_platoons", "reward", "r_capacity",
            "r_stability", "penalized_share")  # fmt: skip
    print(f"v_e where PS2 G_h = {PAPER_PS2_GH}: {[round(r, 4) for r in roots]}")
    for label, pt in points.items():
        print(f"--- v_e = {label} m/s")
        for name in ("ps1", "ps2", "oracle"):
            print(f"  {name:7s}" + "  ".join(f"{k}={pt[f'{name}_{k}']:.4g}" for k in keys))
    for f in frontier:
        print(
            f"max G_h gain at <= {f['capacity_loss_limit_pct']:.1f} % capacity loss, "
            f"v_e={f['v_e']:.4f}: {f['r_stability']:.2f} %"
        )
    print(f"v_e where that max reaches +{PAPER['r_stability']} %: {ve_paper_gain}")
    print(f"loose bridging: v_e roots {roots_l}")
    for label, pt in points_l.items():
        print(f"--- loose, v_e = {label} m/s")
        for name in ("ps1", "ps2", "oracle"):
            print(f"  {name:7s}" + "  ".join(f"{k}={pt[f'{name}_{k}']:.4g}" for k in keys))
    print(f"total {summary['seconds']:.1f} s")


if __name__ == "__main__":
    main()
