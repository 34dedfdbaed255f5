"""Golden values (tools/golden.py, tests/golden/golden.json + .npz): SUMO runs on tiny and
paper_p10, analyze and evaluate on the sumo profile give the recorded numbers: discrete values
exactly, floats within the tool's stated tolerance (rtol 1e-9), on any CPU and kernel set
(.ci/run repeats this file under another numpy SIMD dispatch and OpenBLAS core type)."""

from __future__ import annotations

from pathlib import Path

import pytest

from tests.golden._tool import golden

RECORD = Path(__file__).parent / "golden.json"
DOC, ARRAYS = golden.load(RECORD)


def _assert_unchanged(case) -> None:
    bad, _new = golden.check([case], DOC, ARRAYS)
    assert not bad, "\n".join(bad)


@pytest.mark.sumo
@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(golden.RUNS))
def test_run_outputs_equal_the_golden(name, tmp_path):
    _assert_unchanged(golden.run_case(name, tmp_path, record=False))


def test_analyze_equals_the_golden(tmp_path, capsys):
    _assert_unchanged(golden.analyze_case(tmp_path))


@pytest.mark.slow
def test_evaluate_equals_the_golden(tmp_path, capsys):
    _assert_unchanged(golden.evaluate_case(tmp_path))


def test_the_record_covers_every_case():
    assert set(DOC["cases"]) == {*golden.RUNS, "analyze_sumo", "evaluate_drl_sumo",
                                 "train_short"}
    assert DOC["tolerance"] == golden.TOLERANCE
