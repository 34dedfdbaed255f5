"""``python -m platoonctl run`` ends without the interpreter's teardown (cli.script's quick
exit): the atexit handlers still run, stdout is complete, the exit code is main()'s."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

#: script() as __main__ runs it, with an atexit handler of the caller's
PROBE = ("import atexit, sys\n"
         "atexit.register(lambda: print('ATEXIT RAN', flush=True))\n"
         "from platoonctl.cli import script\n"
         "sys.argv = ['platoonctl', *sys.argv[1:]]\n"
         "script()\n")


@pytest.mark.sumo
def test_run_exits_quickly_with_its_outputs_and_atexit(tmp_path: Path) -> None:
    out = tmp_path / "r"
    r = subprocess.run([sys.executable, "-c", PROBE, "run", "tiny", "--end", "2",
                        "--no-progress", "--out", str(out)], cwd=tmp_path,
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    assert "wall time" in r.stdout  # print_summary's last line reached the pipe
    assert r.stdout.rstrip().endswith("ATEXIT RAN")
    assert json.loads((out / "summary.json").read_text())["complete"] is True
    assert (out / "fcd.xml").read_text().rstrip().endswith("</fcd-export>")
    assert "Simulation ended at time" in (out / "sumo.log").read_text()


def test_a_bad_run_keeps_its_one_line_error_and_exit_code(tmp_path: Path) -> None:
    r = subprocess.run([sys.executable, "-m", "platoonctl", "run", "tiny", "--end", "2",
                        "--control-interval", "0.013", "--no-progress", "--out",
                        str(tmp_path / "r")], cwd=tmp_path, capture_output=True, text=True,
                       timeout=300)
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("platoonctl run: error:"), r.stderr


@pytest.mark.sumo
def test_a_profiled_run_exits_normally_so_the_profile_is_written(tmp_path: Path) -> None:
    """cProfile (like a debugger or coverage) writes its results after the entry point
    returns: under a profiler the quick exit steps aside."""
    prof = tmp_path / "run.prof"
    r = subprocess.run([sys.executable, "-m", "cProfile", "-o", str(prof), "-m", "platoonctl",
                        "run", "tiny", "--end", "2", "--no-progress", "--out",
                        str(tmp_path / "r")], cwd=tmp_path, capture_output=True, text=True,
                       timeout=300)
    assert r.returncode == 0, r.stderr
    import pstats

    assert pstats.Stats(str(prof)).total_calls > 0
