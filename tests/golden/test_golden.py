"""Golden digests (tools/golden.py): SUMO runs on tiny and paper_p10, analyze and evaluate on
the sumo profile give the numbers recorded before the issue-16 tidy, bit for bit."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
DIGESTS = json.loads((Path(__file__).parent / "digests.json").read_text())


def _golden():
    spec = importlib.util.spec_from_file_location("golden_tool", ROOT / "tools" / "golden.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


golden = _golden()


@pytest.mark.sumo
@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(golden.RUNS))
def test_run_outputs_equal_the_golden(name, tmp_path):
    assert golden.run_case(name, tmp_path) == DIGESTS[name]


def test_analyze_equals_the_golden(tmp_path, capsys):
    assert golden.analyze_case(tmp_path) == DIGESTS["analyze_sumo"]


@pytest.mark.slow
def test_evaluate_equals_the_golden(tmp_path, capsys):
    assert golden.evaluate_case(tmp_path) == DIGESTS["evaluate_drl_sumo"]
