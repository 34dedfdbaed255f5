import math

import numpy as np
import pytest

from platoonctl.experiments import stats


@pytest.mark.parametrize("df, q975", [(1, 12.706204736), (2, 4.30265273), (9, 2.262157163),
                                      (29, 2.045229642), (1000, 1.962339081)])
def test_t_quantiles_match_the_tables(df, q975):
    assert stats.t_ppf(0.975, df) == pytest.approx(q975, abs=1e-8)
    assert stats.t_cdf(q975, df) == pytest.approx(0.975, abs=1e-10)
    assert stats.t_cdf(-q975, df) == pytest.approx(0.025, abs=1e-10)


def test_t_cdf_df1_is_cauchy():
    for t in (-3.0, -0.5, 0.0, 0.7, 10.0):
        assert stats.t_cdf(t, 1) == pytest.approx(0.5 + math.atan(t) / math.pi, abs=1e-12)


def test_mean_ci_and_paired_test():
    x = [1.0, 2.0, 3.0, 4.0]
    c = stats.mean_ci(x)
    h = stats.t_ppf(0.975, 3) * np.std(x, ddof=1) / 2
    assert (c.mean, c.n) == (2.5, 4) and c.half == pytest.approx(h)
    assert math.isnan(stats.mean_ci([5.0]).half)
    a = np.array([10.0, 11.0, 12.5, 9.0, 10.5])
    b = a + np.array([1.0, 1.2, 0.9, 1.1, 1.05])  # b consistently higher
    pr = stats.paired(a, b)
    d = a - b
    t = d.mean() / (d.std(ddof=1) / math.sqrt(5))
    assert pr.p == pytest.approx(2 * stats.t_cdf(-abs(t), 4))
    assert pr.verdict == "significant" and pr.pct < 0 and pr.pct_lo < pr.pct < pr.pct_hi
    assert pr.pct == pytest.approx(100 * d.mean() / b.mean())
    same = stats.paired(a, a)
    assert same.verdict == "identical" and same.p == 1.0
    noisy = stats.paired([1.0, 2.0, 1.0, 2.0], [2.0, 1.0, 2.0, 1.0])
    assert noisy.verdict == "within noise"


def test_replication_seeds():
    assert stats.replication_seeds(0, 0) == (1, 42)  # the shipped paper_pXX scenarios
    seeds = {stats.replication_seeds(s, r) for s in range(3) for r in range(10)}
    assert len(seeds) == 30


def test_holm_adjustment():
    adj = stats.holm([0.01, 0.04, 0.03, 0.5])
    # sorted 0.01, 0.03, 0.04, 0.5 -> 4*0.01, max(., 3*0.03), max(., 2*0.04), max(., 0.5)
    assert adj == pytest.approx([0.04, 0.09, 0.09, 0.5])
    assert stats.holm([]) == []
