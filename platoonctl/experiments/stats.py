"""Replications and statistics shared by every experiment (pure numpy + math, no scipy).

- Seeds: ``replication_seeds(seed, r)`` gives replication r its own type-order draw and SUMO
  seed; every strategy of one replication gets the same pair (common random numbers), so
  strategies can be compared *paired by replication*.
- ``mean_ci``: mean and a two-sided Student-t confidence interval (default 95 %):
  mean +- t_{n-1, 0.975} sd / sqrt(n).  With n = 1 the interval is undefined (NaN).
- ``paired``: differences a_r - b_r of two strategies over the same replications, their mean,
  t interval and the two-sided paired t-test p-value; also the % change of the means
  100 (mean a - mean b) / mean b with the interval of the mean difference scaled by the same
  mean b (the reference mean is treated as fixed: adequate when its CI is narrow, which the
  tables show next to it).
- The t distribution's CDF and quantile are computed here from the regularised incomplete
  beta function (continued fraction, Numerical Recipes §6.4), exact to ~1e-12.

Verdicts: ``significant`` when p < alpha (default 0.05), ``within noise`` otherwise;
``identical`` when every paired difference is exactly 0 (nothing to test).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from functools import lru_cache
from typing import Any

import numpy as np

LEVEL = 0.95
ALPHA = 0.05
CI_METHOD = "Student t, two-sided, n - 1 degrees of freedom"


# --------------------------------------------------------------------------- seeds


def replication_seeds(seed: int, rep: int) -> tuple[int, int]:
    """(type-order seed, SUMO seed) of replication ``rep`` under master ``seed``.

    Master seed 0, replication 0 is (1, 42): the shipped ``sumo_scenarios/paper_pXX`` draw
    and SUMO seed, so ``--replications 1 --drivers paper`` reproduces the shipped scenarios.
    """
    if seed < 0 or rep < 0:
        raise ValueError(f"seed/replication: must be >= 0, got {seed}/{rep}")
    return 1 + rep + 1000 * seed, 42 + rep + 1000 * seed


# --------------------------------------------------------------------------- t distribution


def _betacf(a: float, b: float, x: float) -> float:
    """Continued fraction of the incomplete beta function (modified Lentz)."""
    tiny, eps = 1e-300, 3e-16
    qab, qap, qam = a + b, a + 1.0, a - 1.0
    c, d = 1.0, 1.0 - qab * x / qap
    d = 1.0 / (d if abs(d) > tiny else tiny)
    h = d
    for m in range(1, 400):
        m2 = 2 * m
        aa = m * (b - m) * x / ((qam + m2) * (a + m2))
        d = 1.0 + aa * d
        d = 1.0 / (d if abs(d) > tiny else tiny)
        c = 1.0 + aa / c
        c = c if abs(c) > tiny else tiny
        h *= d * c
        aa = -(a + m) * (qab + m) * x / ((a + m2) * (qap + m2))
        d = 1.0 + aa * d
        d = 1.0 / (d if abs(d) > tiny else tiny)
        c = 1.0 + aa / c
        c = c if abs(c) > tiny else tiny
        de = d * c
        h *= de
        if abs(de - 1.0) < eps:
            break
    return h


def betainc(a: float, b: float, x: float) -> float:
    """Regularised incomplete beta I_x(a, b) for a, b > 0, 0 <= x <= 1."""
    if x <= 0.0:
        return 0.0
    if x >= 1.0:
        return 1.0
    lbeta = math.lgamma(a + b) - math.lgamma(a) - math.lgamma(b)
    front = math.exp(lbeta + a * math.log(x) + b * math.log1p(-x))
    if x < (a + 1.0) / (a + b + 2.0):
        return front * _betacf(a, b, x) / a
    return 1.0 - front * _betacf(b, a, 1.0 - x) / b


def t_cdf(t: float, df: float) -> float:
    """P(T <= t) for Student's t with ``df`` degrees of freedom."""
    if not df > 0:
        raise ValueError(f"df: must be > 0, got {df}")
    if math.isinf(t):
        return 1.0 if t > 0 else 0.0
    tail = 0.5 * betainc(df / 2.0, 0.5, df / (df + t * t))
    return 1.0 - tail if t > 0 else tail


@lru_cache(maxsize=4096)
def t_ppf(q: float, df: float) -> float:
    """Quantile of Student's t (bisection on t_cdf; |error| < 1e-10)."""
    if not 0.0 < q < 1.0:
        raise ValueError(f"q: must be in (0, 1), got {q}")
    if q == 0.5:
        return 0.0
    if q < 0.5:
        return -t_ppf(1.0 - q, df)
    lo, hi = 0.0, 1.0
    while t_cdf(hi, df) < q:
        hi *= 2.0
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        if t_cdf(mid, df) < q:
            lo = mid
        else:
            hi = mid
        if hi - lo < 1e-12:
            break
    return 0.5 * (lo + hi)


# --------------------------------------------------------------------------- summaries


@dataclass(frozen=True)
class CI:
    """Mean and confidence interval of n replications."""

    mean: float
    lo: float
    hi: float
    sd: float
    n: int

    @property
    def half(self) -> float:
        return 0.5 * (self.hi - self.lo)

    def to_dict(self) -> dict[str, Any]:
        return asdict(self) | {"half": self.half}


def _clean(x: Sequence[float] | np.ndarray) -> np.ndarray:
    a = np.asarray([np.nan if v is None else v for v in np.ravel(x)], dtype=np.float64)
    return a[np.isfinite(a)]


def mean_ci(x: Sequence[float] | np.ndarray, level: float = LEVEL) -> CI:
    """Mean and t confidence interval of the finite values of ``x``."""
    a = _clean(x)
    n = a.size
    if n == 0:
        return CI(math.nan, math.nan, math.nan, math.nan, 0)
    m = float(a.mean())
    if n == 1:
        return CI(m, math.nan, math.nan, math.nan, 1)
    sd = float(a.std(ddof=1))
    h = t_ppf(0.5 + level / 2.0, n - 1) * sd / math.sqrt(n)
    return CI(m, m - h, m + h, sd, n)


@dataclass(frozen=True)
class Paired:
    """a vs b paired by replication: differences a_r - b_r and % change of the means."""

    diff: CI
    pct: float  # 100 (mean a - mean b) / mean b
    pct_lo: float
    pct_hi: float
    p: float  # two-sided paired t-test; 1.0 when every difference is 0
    n: int
    verdict: str

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["diff"] = self.diff.to_dict()
        return d


def paired(a: Sequence[float] | np.ndarray, b: Sequence[float] | np.ndarray,
           level: float = LEVEL, alpha: float = ALPHA) -> Paired:
    """Paired comparison of ``a`` and ``b`` (same length, index = replication)."""
    a = np.asarray([np.nan if v is None else v for v in a], dtype=np.float64)
    b = np.asarray([np.nan if v is None else v for v in b], dtype=np.float64)
    if a.shape != b.shape:
        raise ValueError(f"paired: lengths differ ({a.size} vs {b.size})")
    ok = np.isfinite(a) & np.isfinite(b)
    a, b = a[ok], b[ok]
    d = a - b
    ci = mean_ci(d, level)
    n = int(d.size)
    mb = float(b.mean()) if n else math.nan
    scale = 100.0 / mb if n and mb != 0 else math.nan
    pct = ci.mean * scale
    lo, hi = sorted((ci.lo * scale, ci.hi * scale)) if math.isfinite(scale) else (math.nan,) * 2
    p = paired_p(d)
    return Paired(ci, pct, lo, hi, p, n, verdict(p, d, alpha))


def paired_p(d: np.ndarray) -> float:
    """Two-sided p-value of the paired t-test on differences ``d`` (H0: mean 0)."""
    n = d.size
    if n < 2:
        return math.nan
    if np.all(d == 0):
        return 1.0
    sd = float(d.std(ddof=1))
    if sd == 0.0:
        return 0.0
    t = float(d.mean()) / (sd / math.sqrt(n))
    return 2.0 * (1.0 - t_cdf(abs(t), n - 1))


def holm(pvals: Sequence[float]) -> list[float]:
    """Holm-Bonferroni adjusted p-values (step-down; controls the family-wise error rate)."""
    p = np.asarray(pvals, dtype=np.float64)
    m = p.size
    order = np.argsort(p, kind="stable")
    adj = np.empty(m)
    run = 0.0
    for rank, i in enumerate(order):
        run = max(run, min(1.0, (m - rank) * p[i]))
        adj[i] = run
    return adj.tolist()


def verdict(p: float, d: np.ndarray | None = None, alpha: float = ALPHA) -> str:
    if d is not None and d.size and np.all(d == 0):
        return "identical"
    if not math.isfinite(p):
        return "n/a (one replication)"
    return "significant" if p < alpha else "within noise"


def fmt_ci(c: CI, fmt: str = ".4g") -> str:
    """'mean ± half' (or just the mean when n < 2)."""
    if not math.isfinite(c.mean):
        return "–"
    if not math.isfinite(c.half):
        return format(c.mean, fmt)
    return f"{format(c.mean, fmt)} ± {format(c.half, '.2g')}"


def fmt_pct(pr: Paired) -> str:
    """'-12.3 % [-15.0, -9.6]' for a paired % change with its CI."""
    if not math.isfinite(pr.pct):
        return "–"
    if not math.isfinite(pr.pct_lo):
        return f"{pr.pct:+.2f} %"
    return f"{pr.pct:+.2f} % [{pr.pct_lo:+.2f}, {pr.pct_hi:+.2f}]"


def fmt_p(p: float) -> str:
    if not math.isfinite(p):
        return "–"
    return "< 1e-4" if p < 1e-4 else f"{p:.3g}"
