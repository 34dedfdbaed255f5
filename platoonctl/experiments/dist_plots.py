"""Figures of the replicated disturbance grid (from the task results only, no run dirs)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from platoonctl.experiments import stats
from platoonctl.experiments.common import COLORS, LABELS, STYLES, pyplot, save_fig
from platoonctl.experiments.dist_design import HEAT_BEFORE_S, PAPER_PS1_RECOVERY_S, SERIES


def plot_all(sub: dict, cfg: Any, ddir: Path, tag: str) -> dict[str, str]:
    files = {"fig7": plot_heatmaps(sub, cfg, ddir / f"fig7_speed_heatmaps_{tag}.png", tag).name}
    for col, stem, label in SERIES:
        files[stem] = plot_series(sub, cfg, col, label, ddir / f"{stem}_{tag}.png", tag).name
    files["events"] = plot_events(sub, cfg, ddir / f"recovery_safety_{tag}.png", tag).name
    files["amplification"] = plot_amplification(
        sub, cfg, ddir / f"string_amplification_{tag}.png", tag).name
    return files


def _rep0(rs: list[dict[str, Any]]) -> dict[str, Any]:
    return min(rs, key=lambda r: r["rep"])


def _window(r: dict[str, Any]) -> tuple[NDArray, NDArray]:
    h = r.get("heatmap") or {}
    if not h.get("speed"):
        return np.empty(0), np.empty((0, 0))
    t = np.asarray(h["t"], dtype=np.float64)
    sp = np.asarray(h["speed"], dtype=np.float64).T
    keep = t >= (r.get("t_dist") or t[0]) - HEAT_BEFORE_S
    return t[keep], sp[:, keep]


def plot_heatmaps(sub: dict, cfg: Any, path: Path, tag: str) -> Path:
    """Vehicle-time speed of replication 0: a diverging map centred on v_recovery whose range is
    the wave's (the largest |v - v_recovery| in any panel), so a 0.5 m/s wave fills the scale."""
    plt = pyplot()
    from matplotlib.colors import TwoSlopeNorm

    pens, pols = cfg.penetrations, cfg.policies
    fig, axes = plt.subplots(len(pens), len(pols), figsize=(4.2 * len(pols), 2.9 * len(pens)),
                             squeeze=False, sharex=True, sharey=True, layout="constrained")
    dev = 0.0
    for rs in sub.values():
        _, s = _window(_rep0(rs))
        if s.size and np.isfinite(s).any():
            dev = max(dev, float(np.nanmax(np.abs(s - cfg.v_recovery))))
    dev = dev or 1.0
    norm = TwoSlopeNorm(vcenter=cfg.v_recovery, vmin=cfg.v_recovery - dev, vmax=cfg.v_recovery + dev)
    im = None
    for i, p in enumerate(pens):
        for j, s in enumerate(pols):
            ax = axes[i, j]
            t, sp = _window(_rep0(sub[(p, s)]))
            if t.size:
                im = ax.imshow(sp, aspect="auto", origin="upper", cmap="RdBu", norm=norm,
                               extent=(t[0], t[-1], sp.shape[0] - 0.5, -0.5),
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
        cb.set_label(f"speed [m/s] (centred on v_recovery = {cfg.v_recovery:g})")
    fig.suptitle(f"Velocity response to the leader's braking, replication 0 ({tag} dynamics)")
    return save_fig(fig, path)


def _stack(rs: list[dict[str, Any]], col: str) -> tuple[NDArray, NDArray] | None:
    """(t, (R, m) values) of one series over the replications (common length)."""
    arrs, t = [], None
    for r in sorted(rs, key=lambda x: x["rep"]):
        ser = r["series"]
        if col not in ser:
            return None
        tt = np.asarray(ser["t"], dtype=np.float64)
        t = tt if t is None or tt.size < t.size else t
        arrs.append(np.asarray([np.nan if v is None else v for v in ser[col]], np.float64))
    n = min(a.size for a in arrs)
    return t[:n], np.stack([a[:n] for a in arrs])


def _band(Y: NDArray) -> tuple[NDArray, NDArray]:
    """Mean over replications and the t half-width of its 95 % CI at each time."""
    n = Y.shape[0]
    mu = np.nanmean(Y, axis=0)
    if n < 2:
        return mu, np.zeros_like(mu)
    h = stats.t_ppf(0.975, n - 1) * np.nanstd(Y, axis=0, ddof=1) / np.sqrt(n)
    return mu, h



def _penetration_grid(n: int, row_height_in: float) -> tuple[Any, Any]:
    """One panel per penetration, two columns (one if there is one penetration)."""
    plt = pyplot()
    nc = 2 if n > 1 else 1
    nr = int(np.ceil(n / nc))
    return plt.subplots(nr, nc, figsize=(7 * nc, row_height_in * nr), squeeze=False)

def plot_series(sub: dict, cfg: Any, col: str, label: str, path: Path, tag: str) -> Path:
    fig, axes = _penetration_grid(len(cfg.penetrations), 3.6)
    for k, p in enumerate(cfg.penetrations):
        ax = axes.ravel()[k]
        t_dist = None
        for s in cfg.policies:
            st = _stack(sub[(p, s)], col)
            if st is None:
                continue
            t, Y = st
            t_dist = _rep0(sub[(p, s)]).get("t_dist")
            mu, h = _band(Y)
            ax.plot(t, mu, STYLES[s], color=COLORS[s], label=LABELS[s], lw=1.3)
            ax.fill_between(t, mu - h, mu + h, color=COLORS[s], alpha=0.2, lw=0)
        if t_dist is not None:
            ax.axvline(t_dist, color="gray", lw=0.8, ls=":")
        ax.set_title(f"P_CAV = {p:g}")
        ax.set_xlabel("time [s]")
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    for ax in axes.ravel()[len(cfg.penetrations):]:
        ax.set_visible(False)
    R = cfg.replications
    fig.suptitle(f"{label}: mean of {R} replications, band = 95 % t CI ({tag} dynamics; "
                 "dotted: disturbance start)")
    fig.tight_layout()
    return save_fig(fig, path)


def plot_events(sub: dict, cfg: Any, path: Path, tag: str) -> Path:
    plt = pyplot()
    pens, pols = cfg.penetrations, cfg.policies
    fig, axes = plt.subplots(1, 3, figsize=(16, 4.2))
    x = np.arange(len(pens))
    w = 0.8 / max(1, len(pols))
    for j, s in enumerate(pols):
        xs = x + (j - (len(pols) - 1) / 2) * w
        rec = [stats.mean_ci([r["recovery_noise_s"] for r in sub[(p, s)]
                              if r["recovery_noise_s"] is not None]) for p in pens]
        axes[0].bar(xs, [np.nan_to_num(c.mean) for c in rec], w, color=COLORS[s],
                    label=LABELS[s], yerr=[np.nan_to_num(c.half) for c in rec], capsize=3)
        for key, ax in (("collisions", axes[1]), ("emergency_brakings", axes[2])):
            tot = [sum(int(r[key] or 0) for r in sub[(p, s)]) for p in pens]
            bars = ax.bar(xs, tot, w, color=COLORS[s], label=LABELS[s])
            ax.bar_label(bars, fontsize=7)
    pr = [PAPER_PS1_RECOVERY_S.get(round(p, 2), np.nan) for p in pens]
    axes[0].plot(x, pr, "k*", ms=10, label="paper PS1 (its own definition)")
    for ax, lab in zip(axes, ("recovery to the pre-disturbance band [s]",
                              "collisions (sum over replications)",
                              "emergency brakings (sum)"), strict=True):
        ax.set_xticks(x, [f"{p:g}" for p in pens])
        ax.set_xlabel("P_CAV = P_CHV [-]")
        ax.set_ylabel(lab)
        ax.grid(alpha=0.3, axis="y")
        ax.legend(fontsize=8)
    fig.suptitle(f"Recovery (mean ± 95 % CI over recovered replications), collisions and "
                 f"emergency brakings ({tag} dynamics)")
    fig.tight_layout()
    return save_fig(fig, path)


def plot_amplification(sub: dict, cfg: Any, path: Path, tag: str) -> Path:
    """A_i = max |dv_i| / max |dv_1| against the vehicle index (mean ± CI)."""
    fig, axes = _penetration_grid(len(cfg.penetrations), 3.4)
    for k, p in enumerate(cfg.penetrations):
        ax = axes.ravel()[k]
        for s in cfg.policies:
            amps = [r["metrics"].get("amplification") or [] for r in sub[(p, s)]]
            m = min((len(a) for a in amps), default=0)
            if m == 0:
                continue
            Y = np.asarray([[np.nan if v is None else v for v in a[:m]] for a in amps])
            mu, h = _band(Y)
            i = np.arange(1, m + 1)
            ax.plot(i, mu, STYLES[s], color=COLORS[s], label=LABELS[s], lw=1.3)
            ax.fill_between(i, mu - h, mu + h, color=COLORS[s], alpha=0.2, lw=0)
        ax.axhline(1.0, color="gray", lw=0.8, ls=":")
        ax.set_title(f"P_CAV = {p:g}")
        ax.set_xlabel("follower i (1 = behind the leader)")
        ax.set_ylabel("max |Δv_i| / max |Δv_1| [-]")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    for ax in axes.ravel()[len(cfg.penetrations):]:
        ax.set_visible(False)
    fig.suptitle(f"String amplification of the speed dip ({tag} dynamics; > 1: grows "
                 "upstream; mean ± 95 % CI)")
    fig.tight_layout()
    return save_fig(fig, path)
