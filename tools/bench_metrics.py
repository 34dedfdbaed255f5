"""Benchmark the VT-Micro rates and the per-sample metrics (SPEC: they run every 0.01 s step).

Side by side in one run, median of --repeats timings, for N vehicles per sample:
  naive   plain-Python double sum per vehicle and pollutant (``vtmicro_rates_naive``)
  npsum   numpy, the 16-term double sum with explicit powers, both regimes, np.where
  horner  numpy Horner form (in a, then s) over all pollutants and regimes at once
  rates   ``vtmicro_rates`` (the shipped form: one (2P, 16) @ (16, N) monomial product)
  sample  ``sample_metrics`` (TTCI, speed SD, VT-Micro, aggregates) per sample

    PYTHONPATH=$PWD python tools/bench_metrics.py [--n 100 1000 200000] [--repeats 5]
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np

from platoonctl.metrics import default_model, sample_metrics, vtmicro_rates
from platoonctl.metrics.vtmicro import (
    KMH_PER_MPS,
    _horner_exponents,
    clamp_to_envelope,
    vtmicro_rates_naive,
)


def npsum(v: np.ndarray, a: np.ndarray) -> dict[str, np.ndarray]:
    m = default_model()
    v, a, _ = clamp_to_envelope(v, a, m.envelope)
    s, ak = v * KMH_PER_MPS, a * KMH_PER_MPS
    out = {}
    for p, key in enumerate(m.keys):
        e = {}
        for r in (0, 1):
            k = m.coef[2 * p + r]
            e[r] = sum(k[i, j] * s**i * ak**j for i in range(4) for j in range(4))
        out[key] = np.exp(np.where(ak >= 0, e[0], e[1])) * m.scale[p]
    return out


def horner(v: np.ndarray, a: np.ndarray) -> dict[str, np.ndarray]:
    m = default_model()
    v, a, _ = clamp_to_envelope(v, a, m.envelope)
    ak = a * KMH_PER_MPS
    e = _horner_exponents(v * KMH_PER_MPS, ak, m.coef)
    r = np.exp(np.where(ak >= 0, e[0::2], e[1::2])) * m.scale[:, None]
    return {key: r[p] for p, key in enumerate(m.keys)}


def naive(v: np.ndarray, a: np.ndarray) -> list[dict[str, float]]:
    return [vtmicro_rates_naive(x, y) for x, y in zip(v.tolist(), a.tolist(), strict=True)]


def _calibrate(fn, args, target_s: float = 0.05) -> int:
    """Calls per timing so that one timing lasts about ``target_s``."""
    fn(*args)
    t0 = time.perf_counter()
    fn(*args)
    return max(3, int(target_s / max(time.perf_counter() - t0, 1e-7)))


def timeit(variants: dict, calls: dict, repeats: int) -> dict[str, float]:
    """Median over ``repeats`` of the mean time of one call [s] per variant.  The variants are
    interleaved within each repeat so a busy machine slows them alike (fair ratios)."""
    times: dict[str, list[float]] = {k: [] for k in variants}
    for _ in range(repeats):
        for name, (fn, args) in variants.items():
            t0 = time.perf_counter()
            for _ in range(calls[name]):
                fn(*args)
            times[name].append((time.perf_counter() - t0) / calls[name])
    return {k: statistics.median(v) for k, v in times.items()}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument(
        "--n",
        type=int,
        nargs="+",
        default=[100, 1000, 200_000],
        help="vehicles per call (200 000 = a chunk of 2000 samples x 100 vehicles; the naive "
        "loop is skipped above 10 000)",
    )
    ap.add_argument("--repeats", type=int, default=5, help="timings per variant (median taken)")
    args = ap.parse_args()
    rng = np.random.default_rng(0)
    default_model()  # parse the JSON outside the timings
    cols = ("naive", "npsum", "horner", "rates", "sample")
    head = " ".join(f"{c + ' [us]':>12}" for c in cols)
    print(f"{'N':>7} {head} {'naive/rates':>12} {'npsum/rates':>12} {'horner/rates':>13}")
    for n in args.n:
        v = rng.uniform(0, 33, n)
        a = rng.uniform(-3, 3, n)
        pos = 1e4 - np.cumsum(rng.uniform(20, 60, n))
        ref = vtmicro_rates(v, a)
        for fn in (npsum, horner):
            np.testing.assert_allclose(fn(v, a)["fuel_mL_s"], ref["fuel_mL_s"], rtol=1e-10)
        variants = {
            "naive": (naive, (v, a)),
            "npsum": (npsum, (v, a)),
            "horner": (horner, (v, a)),
            "rates": (vtmicro_rates, (v, a)),
            "sample": (sample_metrics, (pos, v, a)),
        }
        if n > 10_000:  # the Python loop would take minutes
            del variants["naive"]
        n_calls = {k: _calibrate(fn, fargs) for k, (fn, fargs) in variants.items()}
        t = timeit(variants, n_calls, args.repeats)
        t.setdefault("naive", float("nan"))
        row = " ".join(f"{t[c] * 1e6:>12.1f}" for c in cols)
        ratios = (
            f"{t['naive'] / t['rates']:>12.1f} {t['npsum'] / t['rates']:>12.1f} "
            f"{t['horner'] / t['rates']:>13.1f}"
        )
        print(f"{n:>7} {row} {ratios}")


if __name__ == "__main__":
    main()
