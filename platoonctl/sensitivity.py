"""Reference-speed (v_e) sensitivity study (SPEC §6 "Sensitivity").

How much any policy can gain over PS2 depends strongly on the reference speed v_e at which
G_h and capacity are evaluated, and the paper does not state v_e.  This module evaluates PS1,
PS2, the oracle (exact optimum, ``platoonctl.core.oracle``) and optionally further policies on
the same sequences for a grid of v_e, and finds the v_e at which PS2's mean G_h equals a target
(the paper's -2.15 at 25 % of each type).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import replace

import numpy as np
from numpy.typing import NDArray

from platoonctl.core.metrics import MetricConfig, RewardConfig, reward_terms, sequence_metrics
from platoonctl.core.oracle import solve_oracle
from platoonctl.core.topology import Scheme, TopologyConfig, build_topology

#: a policy for the study: (types (E, N), metric config) -> actions (E, N)
PolicyFn = Callable[[NDArray[np.int8], MetricConfig], NDArray]

#: G_h of PS2 the paper reports at 25 % of each type (SPEC §7)
PAPER_PS2_GH = -2.15


def _scheme_metrics(types, topo_cfg: TopologyConfig, scheme: Scheme, mc: MetricConfig):
    topo = build_topology(types, None, replace(topo_cfg, scheme=scheme), v_ref=mc.v_ref)
    return sequence_metrics(topo, mc)


def ps2_gh(types: NDArray, v_e: float, topo_cfg: TopologyConfig | None = None) -> float:
    """Mean over the sequences of PS2's G_h at reference speed v_e [m/s]."""
    mc = MetricConfig(v_ref=float(v_e))
    return float(_scheme_metrics(types, topo_cfg or TopologyConfig(), Scheme.PS2, mc).gh.mean())


def find_ve_for_ps2_gh(
    types: NDArray,
    target: float = PAPER_PS2_GH,
    lo: float = 15.0,
    hi: float = 25.0,
    topo_cfg: TopologyConfig | None = None,
    tol: float = 1e-6,
) -> list[float]:
    """Every v_e in [lo, hi] at which PS2's mean G_h equals ``target`` (grid scan + bisection)."""
    grid = np.linspace(lo, hi, 101)
    f = np.array([ps2_gh(types, v, topo_cfg) - target for v in grid])
    roots: list[float] = []
    for a, b, fa, fb in zip(grid[:-1], grid[1:], f[:-1], f[1:], strict=True):
        if fa == 0:
            roots.append(float(a))
        if fa * fb >= 0:
            continue
        while b - a > tol:
            m = 0.5 * (a + b)
            fm = ps2_gh(types, m, topo_cfg) - target
            if (fm < 0) == (fa < 0):
                a, fa = m, fm
            else:
                b = m
        roots.append(0.5 * (a + b))
    if f[-1] == 0:
        roots.append(float(grid[-1]))
    return roots


def ve_point(
    types: NDArray,
    v_e: float,
    topo_cfg: TopologyConfig | None = None,
    reward_cfg: RewardConfig | None = None,
    policies: Mapping[str, PolicyFn] | None = None,
) -> dict[str, float]:
    """Means over the sequences at one v_e: capacity, G_h and platoon statistics of PS1, PS2,
    the oracle (and ``policies``), with each policy's reward and terms against PS2."""
    tc = topo_cfg or TopologyConfig()
    rc = reward_cfg or RewardConfig()
    mc = MetricConfig(v_ref=float(v_e))
    out: dict[str, float] = {"v_e": float(v_e)}
    base = _scheme_metrics(types, tc, Scheme.PS2, mc)
    runs: dict[str, object] = {"ps2": base, "ps1": _scheme_metrics(types, tc, Scheme.PS1, mc)}
    orc = solve_oracle(types, tc, mc, rc)
    topo = build_topology(types, orc.actions, tc, v_ref=mc.v_ref)
    runs["oracle"] = sequence_metrics(topo, mc)
    for name, fn in (policies or {}).items():
        acts = np.asarray(fn(types, mc))
        runs[name] = sequence_metrics(build_topology(types, acts, tc, v_ref=mc.v_ref), mc)
    for name, m in runs.items():
        for k in ("capacity", "gh", "mean_size", "max_size", "n_platoons"):
            out[f"{name}_{k}"] = float(np.mean(getattr(m, k)))
        rt = reward_terms(m.capacity, m.gh, base.capacity, base.gh, rc)
        out[f"{name}_reward"] = float(rt.reward.mean())
        out[f"{name}_reward_median"] = float(np.median(rt.reward))
        out[f"{name}_r_capacity"] = float(rt.r_capacity.mean())
        out[f"{name}_r_stability"] = float(rt.r_stability.mean())
        out[f"{name}_penalized_share"] = float((rt.r_penalty < 0).mean())
    return out


def ve_sweep(
    types: NDArray,
    v_grid: Sequence[float],
    topo_cfg: TopologyConfig | None = None,
    reward_cfg: RewardConfig | None = None,
    policies: Mapping[str, PolicyFn] | None = None,
    progress: bool = False,
) -> list[dict[str, float]]:
    """``ve_point`` for every v_e of the grid (one row each)."""
    it: Sequence[float] = v_grid
    if progress:
        from tqdm import tqdm

        it = tqdm(v_grid, desc="v_e sweep", unit="v_e")
    return [ve_point(types, v, topo_cfg, reward_cfg, policies) for v in it]


def max_gh_gain(
    types: NDArray,
    v_e: float,
    capacity_loss: float,
    topo_cfg: TopologyConfig | None = None,
) -> dict[str, float]:
    """The exact largest mean G_h change [% of |PS2 G_h|] any join policy can reach while losing
    at most ``capacity_loss`` (fraction) of PS2's capacity on every sequence.

    It is the oracle of the objective r_stab subject to r_cap >= -100 capacity_loss (a penalty
    large enough to be a hard constraint)."""
    rc = RewardConfig(
        w_capacity=0.0, w_stability=1.0, w_penalty=1e9, penalty_threshold=float(capacity_loss)
    )
    res = solve_oracle(types, topo_cfg or TopologyConfig(), MetricConfig(v_ref=float(v_e)), rc)
    return {
        "v_e": float(v_e),
        "capacity_loss_limit_pct": 100.0 * float(capacity_loss),
        "r_stability": float(res.r_stability.mean()),
        "r_capacity": float(res.r_capacity.mean()),
        "gh": float(res.gh.mean()),
    }
