"""tools/golden.py's comparison: last-bit noise passes, any real change is named (a float moved
by 1e-8, a count by one, a string, an event time, a row the long-table record does not store),
and a record round-trips through its JSON + npz files.  Synthetic run folders, no SUMO."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from tests.golden._tool import golden


def _write_run(out, ts: pd.DataFrame, summary: dict) -> None:
    out.mkdir(parents=True, exist_ok=True)
    pq.write_table(pa.Table.from_pandas(ts, preserve_index=False), out / "timeseries.parquet")
    ts.to_csv(out / "timeseries.csv", index=False)
    speeds = pd.DataFrame({"t": ts["t"], "v0": ts["speed_mean"].astype(np.float32)})
    pq.write_table(pa.Table.from_pandas(speeds, preserve_index=False), out / "speeds.parquet")
    (out / "summary.json").write_text(json.dumps(summary))


def _frame(n: int) -> pd.DataFrame:
    rng = np.random.default_rng(1)
    t = np.round(np.arange(1, n + 1) * 0.1, 1)
    return pd.DataFrame({"t": t, "n_veh": np.full(n, 10.0),
                         "speed_mean": 20 + rng.standard_normal(n),
                         "ttci_mean": np.abs(rng.standard_normal(n)) * 1e-3,
                         "n_platoons": rng.integers(1, 4, n).astype(float)})


SUMMARY = {"policy": "ps2", "complete": True, "min_gap_m": 13.0908096754,
           "recovery": {"time_s": 22.3}, "platoons": {"max_size": 9}, "wall_s": 1.0}


def _record(tmp_path, ts: pd.DataFrame, summary: dict = SUMMARY):
    case = golden.Case("synthetic", tmp_path / "rec")
    _write_run(case.out, ts, summary)
    case.record = golden.run_outputs(case.out, case.name, case.arrays)
    golden.write([case], tmp_path / "g.json")
    return golden.load(tmp_path / "g.json")


def _check(tmp_path, doc, arrays, ts: pd.DataFrame, summary: dict = SUMMARY):
    case = golden.Case("synthetic", tmp_path / "got")
    _write_run(case.out, ts, summary)
    case.record = golden.run_outputs(case.out, case.name, {})
    return golden.check([case], doc, arrays)


def _nudge(ts: pd.DataFrame, col: str, row: int, rel: float) -> pd.DataFrame:
    ts = ts.copy()
    ts.loc[row, col] = ts.loc[row, col] * (1 + rel)
    return ts


@pytest.mark.parametrize("n", [50, golden.MAX_ROWS * 3 + 7])  # stored whole / every k-th row
@pytest.mark.parametrize(("change", "caught"), [
    (lambda ts: ts, False),
    (lambda ts: _nudge(ts, "speed_mean", 4, 1e-13), False),   # last-bit noise
    (lambda ts: _nudge(ts, "ttci_mean", 4, 1e-13), False),
    (lambda ts: _nudge(ts, "speed_mean", 4, 1e-8), True),     # a real change
    (lambda ts: _nudge(ts, "speed_mean", 5, 1e-6), True),     # a row a long record skips
    (lambda ts: _nudge(ts, "ttci_mean", 5, 1e-6), True),
    (lambda ts: _nudge(ts, "n_platoons", 5, 1.0), True),      # a count
    (lambda ts: _nudge(ts, "t", 5, 1e-15), True),             # a time is exact
    (lambda ts: ts.drop(columns="ttci_mean"), True),
    (lambda ts: ts.iloc[:-1], True),
])
def test_a_table_change_is_caught_and_last_bit_noise_is_not(tmp_path, n, change, caught):
    ts = _frame(n)
    doc, arrays = _record(tmp_path, ts)
    bad, _new = _check(tmp_path, doc, arrays, change(ts))
    assert bool(bad) == caught, bad


def test_a_long_table_is_stored_at_every_kth_row_with_whole_column_statistics(tmp_path):
    n = golden.MAX_ROWS * 3 + 7
    doc, arrays = _record(tmp_path, _frame(n))
    rec = doc["cases"]["synthetic"]["timeseries.parquet"]
    assert rec["stride"] == 4 and rec["rows"] == n
    assert len(arrays["synthetic/timeseries.parquet/speed_mean"]) == len(range(0, n, 4)) + 1
    assert len(arrays["synthetic/timeseries.parquet/speed_mean#blocksum"]) == -(-n // 4)
    assert set(rec["stats"]) == {"speed_mean", "ttci_mean"}    # the floats
    assert len(arrays["synthetic/timeseries.parquet/n_platoons"]) == n  # discrete: whole


@pytest.mark.parametrize(("summary", "caught"), [
    ({**SUMMARY, "min_gap_m": SUMMARY["min_gap_m"] * (1 + 1e-13)}, False),
    ({**SUMMARY, "wall_s": 99.0}, False),                        # circumstances, not numbers
    ({**SUMMARY, "safety": {"flagged": False}}, False),          # a new key is not a change
    ({**SUMMARY, "min_gap_m": SUMMARY["min_gap_m"] * (1 + 1e-8)}, True),
    ({**SUMMARY, "policy": "ps1"}, True),
    ({**SUMMARY, "complete": False}, True),
    ({**SUMMARY, "platoons": {"max_size": 8}}, True),
    ({**SUMMARY, "recovery": {"time_s": 22.3 + 1e-12}}, True),   # event times exact
    ({k: v for k, v in SUMMARY.items() if k != "recovery"}, True),
])
def test_a_summary_change_is_caught(tmp_path, summary, caught):
    ts = _frame(30)
    doc, arrays = _record(tmp_path, ts)
    bad, new = _check(tmp_path, doc, arrays, ts, summary)
    assert bool(bad) == caught, bad
    assert ("safety" in summary) == any("safety" in k for k in new)


def test_close_holds_nan_and_inf_to_their_places():
    got = np.array([np.nan, np.inf, 1.0, 0.0, 1e-13])
    want = np.array([np.nan, np.inf, 1.0 + 1e-12, 1e-13, 0.0])
    assert golden.close(got, want, scale=1.0).all()
    assert not golden.close(np.array([np.nan]), np.array([1.0]), 1.0)[0]
    assert not golden.close(np.array([np.inf]), np.array([-np.inf]), 1.0)[0]


def test_compare_frames_names_the_column_and_row():
    want = pd.DataFrame({"seq": [0, 1], "method": ["ps2", "drl"], "gh": [-0.3, -0.25]})
    assert golden.compare_frames(want.copy(), want, "per_sequence", "x") == []
    moved = want.assign(gh=[-0.3, -0.25 * (1 + 1e-7)])
    assert golden.compare_frames(moved, want, "per_sequence", "x")[0].startswith(
        "x: gh differs in 1 stored rows (tolerance); first at stored row 1")
    renamed = want.assign(method=["ps2", "oracle"])
    assert "method" in golden.compare_frames(renamed, want, "per_sequence", "x")[0]
