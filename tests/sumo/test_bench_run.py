"""tools/bench_run.py (the whole-process bench): its argument checks, and one tiny round on
real SUMO, whose figures (CPU, wall, peak RSS, the run's start-up from PLATOONCTL_T0) are all
there.  No timing is asserted."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
TOOL = ROOT / "tools" / "bench_run.py"


def _tool(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, str(TOOL), *args], capture_output=True, text=True,
                          timeout=120, env={**os.environ, "PYTHONPATH": str(ROOT)})


@pytest.mark.parametrize("args", [["--cases", "AX"], ["--pairs", "0"], ["--end", "-1"],
                                  ["--in-process", "--checkout", str(ROOT)]])
def test_bad_arguments(args: list[str]) -> None:
    p = _tool(*args)
    assert p.returncode == 2, p.stderr
    assert "error:" in p.stderr


def test_checkout_without_package(tmp_path: Path) -> None:
    p = _tool("--cases", "T", "--checkout", str(tmp_path), "--no-noop")
    assert p.returncode != 0
    assert "no platoonctl/ package" in p.stderr


def test_tiny_round(tmp_path: Path) -> None:
    out = tmp_path / "bench.json"
    p = _tool("--cases", "T", "--end", "5", "--pairs", "1", "--no-noop", "--json", str(out))
    assert p.returncode == 0, p.stderr
    res = json.loads(out.read_text())
    case = res["cases"]["T"]
    (bare,) = case["bare"]["runs"]
    (lab, ours), = case["ours"].items()
    assert lab == ROOT.name
    (run,) = ours["runs"]
    for r in (bare, run):
        assert r["cpu_s"] > 0 and r["wall_s"] > 0 and r["maxrss_mb"] > 0
    assert 0 < run["startup_s"] < run["wall_s"]
    assert ours["ratio_cpu"] > 0 and ours["met_startup"] in (True, False)
    assert "bare sumo" in p.stdout and "load average" in p.stdout


def test_readme_quotes_the_tools_targets() -> None:
    """The targets have one source, CASES (--help is written from it); the README's quote of
    them must agree."""
    import re

    sys.path.insert(0, str(TOOL.parent))
    try:
        import bench_run
    finally:
        sys.path.remove(str(TOOL.parent))
    want = {c: t for c, (_s, _i, _p, t, _l) in bench_run.CASES.items() if t is not None}
    readme = " ".join((ROOT / "README.md").read_text().split())
    quoted = dict(re.findall(r"\b([A-F]) ≤ (\d+(?:\.\d+)?)×", readme))
    assert {c: float(t) for c, t in quoted.items()} == want
    helptext = _tool("--help").stdout
    for c, t in want.items():
        assert re.search(rf"^  {c}  .*(\n     .*)*target <= {t:.1f}x", helptext, flags=re.M), c
