"""platoonctl.metrics.run_flags: the safety flags' array logic (episodes, thresholds, shares),
table-driven; the SUMO side is tests/sumo/test_safety_flags.py."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from platoonctl.experiments.dist_tables import flag_cell, flag_counts
from platoonctl.metrics import run_flags as F

DT = 0.1
T = np.round(np.arange(1, 101) * DT, 6)  # 10 s at 0.1 s


@pytest.mark.parametrize(("cond", "starts", "durations"), [
    ([], [], []),
    ([0, 0, 0], [], []),
    ([1, 1, 1], [0.1], [0.3]),
    ([1, 0, 1, 1], [0.1, 0.3], [0.1, 0.2]),
    ([0, 1, 1, 0, 0, 1], [0.2, 0.6], [0.2, 0.1]),
])
def test_episodes(cond: list[int], starts: list[float], durations: list[float]) -> None:
    t = np.round(np.arange(1, len(cond) + 1) * DT, 6)
    s, d = F.episodes(t, np.array(cond, dtype=bool), DT)
    np.testing.assert_allclose(s, starts)
    np.testing.assert_allclose(d, durations)


@given(st.lists(st.booleans(), max_size=60))
def test_episodes_cover_exactly_the_true_samples(cond: list[bool]) -> None:
    c = np.array(cond, dtype=bool)
    t = np.round(np.arange(1, len(c) + 1) * DT, 6)
    s, d = F.episodes(t, c, DT)
    assert np.isclose(d.sum(), c.sum() * DT)
    assert len(s) == int(np.count_nonzero(np.diff(np.concatenate(([0], c.astype(int)))) == 1))


@pytest.mark.parametrize(("min_gap", "threshold"), [
    (2.0, 1.0), (2.5, 1.25), (0.0, 0.1), (0.1, 0.1), (None, 0.1), (float("nan"), 0.1),
])
def test_close_gap_threshold(min_gap: float | None, threshold: float) -> None:
    assert F.FlagThresholds().close_gap_m(min_gap) == pytest.approx(threshold)


def test_close_gap_counts_samples_below_and_ignores_nan() -> None:
    g = np.full(T.size, 12.0)
    g[10:13] = 0.5  # 0.3 s below 1 m from t = 1.1 s
    g[50] = 3.5e-9
    g[70:80] = np.nan  # one vehicle only: no gap
    r = F.close_gap(T, g, 1.0, DT)
    assert r == {"threshold_m": 1.0, "min_gap_m": 3.5e-9, "samples": 4, "episodes": 2,
                 "seconds": pytest.approx(0.4), "first_s": pytest.approx(1.1), "flagged": True}
    clean = F.close_gap(T, np.full(T.size, 12.0), 1.0, DT)
    assert not clean["flagged"] and clean["samples"] == 0 and clean["first_s"] is None
    assert F.close_gap(T, np.full(T.size, np.nan), 1.0, DT)["min_gap_m"] is None


@pytest.mark.parametrize(("stop", "front", "flagged", "seconds"), [
    ((20, 80), 20.0, True, 6.0),  # 6 s halted behind a front at 20 m/s
    ((20, 60), 20.0, False, 0.0),  # 4 s: shorter than the hold
    ((20, 80), 3.0, False, 0.0),  # the front itself slow: a jam the scenario makes
    ((20, 70), 5.0, True, 5.0),  # exactly the hold, at exactly the moving speed
])
def test_standstill(stop: tuple[int, int], front: float, flagged: bool, seconds: float) -> None:
    vmin = np.full(T.size, 18.0)
    vmin[stop[0]:stop[1]] = 1.0  # halting (<= 1.39 m/s)
    r = F.standstill(T, vmin, np.full(T.size, front), DT)
    assert r["flagged"] is flagged and r["seconds"] == pytest.approx(seconds)
    assert r["episodes"] == int(flagged)
    if flagged:
        assert r["first_s"] == pytest.approx(T[stop[0]]) and r["longest_s"] == seconds


def test_standstill_nan_samples_break_an_episode() -> None:
    vmin, front = np.zeros(T.size), np.full(T.size, 20.0)
    vmin[40] = np.nan  # no vehicle in that sample
    r = F.standstill(T, vmin, front, DT)
    # 4.0 s before the gap (shorter than the hold) and 5.9 s after it, not one of 10 s
    assert r["episodes"] == 1 and r["longest_s"] == pytest.approx(5.9)
    assert r["first_s"] == pytest.approx(T[41])


@pytest.mark.parametrize(("steps", "brake", "safe", "clip", "share", "flagged"), [
    (0, 0, 0, 0, None, None),  # no law step (sumo dynamics)
    (1_350_000, 0, 0, 1002, 0.0, False),  # the golden p10 drl paper run
    (6_120_000, 0, 74_920, 1_020_303, 74_920 / 6_120_000, True),  # seed 77 r0 ps1
    (10_000, 5, 5, 0, 1e-3, False),  # at the threshold: not above it
    (10_000, 6, 5, 0, 1.1e-3, True),
])
def test_law_override(steps: int, brake: int, safe: int, clip: int, share: float | None,
                      flagged: bool | None) -> None:
    r = F.law_override(steps, brake, safe, clip)
    if share is None:
        assert r is None
        return
    assert r["override_share"] == pytest.approx(share) and r["flagged"] is flagged
    assert r["accel_clipped_share"] == pytest.approx(clip / steps)


def test_thresholds_validated() -> None:
    with pytest.raises(ValueError, match="standstill_hold_s"):
        F.FlagThresholds(standstill_hold_s=-1.0)
    with pytest.raises(ValueError, match="override_share"):
        F.FlagThresholds(override_share=float("nan"))


def test_flag_names_in_order() -> None:
    parts = {"close_gap": {"flagged": True}, "standstill": {"flagged": False},
             "law_override": None}
    assert F.flag_names(parts) == ["close_gap"]


@pytest.mark.parametrize(("flags", "cell"), [
    ([[], [], []], "0"),
    ([["close_gap", "standstill"], [], ["standstill"]], "2 (close_gap 1, standstill 2)"),
    ([None, None], "–"),  # runs analysed before the flags existed
    ([["law_override"], None], "1 (law_override 1)"),  # only the known ones count
])
def test_grid_cell_counts(flags: list, cell: str) -> None:
    rs = [{"safety_flags": f} for f in flags]
    assert flag_cell(flag_counts(rs)) == cell


def test_report_lists_the_flagged_cells() -> None:
    from platoonctl.experiments.report import _flag_lines

    ev = [{"p_cav": 0.2, "strategy": "ps1", "replications": 3, "flagged_runs": 2,
           "close_gap_runs": 0, "standstill_runs": 2, "law_override_runs": 2},
          {"p_cav": 0.2, "strategy": "drl", "replications": 3, "flagged_runs": 0,
           "close_gap_runs": 0, "standstill_runs": 0, "law_override_runs": 0}]
    (line,) = _flag_lines(ev)
    assert "P_CAV 0.2 PS1 2 (standstill 2, law_override 2) of 3" in line and "DRL" not in line
    assert _flag_lines(ev[1:]) == [
        "No run of the grid has a safety flag (docs/metrics.md, Safety flags).\n"]
    assert _flag_lines([{**ev[0], "flagged_runs": None}]) == []  # analysed before the flags


def test_disturbance_command_warns_per_flagged_cell(capsys) -> None:
    from platoonctl.commands.experiment import _print_flagged

    ev = [{"p_cav": 0.2, "strategy": "ps1", "replications": 3, "flagged_runs": 2,
           "close_gap_runs": 0, "standstill_runs": 2, "law_override_runs": 2},
          {"p_cav": 0.2, "strategy": "ps2", "replications": 3, "flagged_runs": 0,
           "close_gap_runs": 0, "standstill_runs": 0, "law_override_runs": 0}]
    _print_flagged(ev, "paper")
    out = capsys.readouterr()
    assert out.out.splitlines() == [
        "  note: safety: paper P_CAV 0.2 PS1: 2 (standstill 2, law_override 2) of 3 runs "
        "flagged (events_paper.csv; docs/metrics.md, Safety flags)"] and out.err == ""
