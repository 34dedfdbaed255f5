"""Lean start (issue 19): a command imports what it needs and nothing else, read from
``sys.modules`` of a real CLI process (real SUMO for ``run``)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

HEAVY = ("pandas", "matplotlib", "torch", "scipy")

#: run the CLI in-process, then print the modules it left in sys.modules on the last line
PROBE = ("import json, sys; from platoonctl.cli import main\n"
         "try:\n    rc = main(sys.argv[1:])\nexcept SystemExit as e:\n    rc = e.code\n"
         "print('\\nMODULES ' + json.dumps([rc, sorted(sys.modules)]))")


def modules_after(*argv: str, cwd: Path) -> tuple[int, set[str]]:
    r = subprocess.run([sys.executable, "-c", PROBE, *argv], cwd=cwd, capture_output=True,
                       text=True, timeout=300)
    last = r.stdout.strip().splitlines()[-1]
    assert last.startswith("MODULES "), r.stdout + r.stderr
    rc, mods = json.loads(last.removeprefix("MODULES "))
    return rc, set(mods)


@pytest.mark.sumo
@pytest.mark.parametrize("policy", ["ps1", "ps2", "none", "drl", "oracle"])
def test_run_imports_no_pandas_matplotlib_torch(tmp_path: Path, policy: str) -> None:
    rc, mods = modules_after("run", "tiny", "--policy", policy, "--end", "2", "--no-progress",
                             "--no-plots", "--out", str(tmp_path / "r"), cwd=tmp_path)
    assert rc == 0
    assert (tmp_path / "r" / "speeds.parquet").is_file()  # the parquet outputs were written
    assert {"numpy", "pyarrow", "libsumo"} <= mods  # the probe sees what the run imported
    assert not mods & set(HEAVY), sorted(mods & set(HEAVY))
    # the oracle's solver and profiles only when the oracle runs
    assert ("platoonctl.policy.oracle" in mods) == (policy == "oracle")


@pytest.mark.sumo
def test_run_pictures_import_matplotlib_only(tmp_path: Path) -> None:
    """The pictures (drawn after the simulation, unless --no-plots) bring matplotlib, and no
    pandas: the tables are read from their buffers (platoonctl.sumo.recorder.numpy_column)."""
    rc, mods = modules_after("run", "tiny", "--end", "2", "--no-progress", "--out",
                             str(tmp_path / "r"), cwd=tmp_path)
    assert rc == 0 and (tmp_path / "r" / "time_space.png").is_file()
    assert "matplotlib" in mods
    assert not mods & (set(HEAVY) - {"matplotlib"}), sorted(mods & set(HEAVY))


def test_version_imports_no_command(tmp_path: Path) -> None:
    rc, mods = modules_after("--version", cwd=tmp_path)
    assert rc == 0
    assert "platoonctl.cli" in mods
    assert not {m for m in mods if m.startswith("platoonctl.commands.")}
    assert not mods & {"numpy", "libsumo", "pyarrow", *HEAVY}


def test_command_help_imports_only_its_command(tmp_path: Path) -> None:
    rc, mods = modules_after("run", "--help", cwd=tmp_path)
    assert rc == 0
    assert {m for m in mods if m.startswith("platoonctl.commands.")} == {
        "platoonctl.commands.run"}
    assert not mods & {"libsumo", *HEAVY}


def test_top_level_help_lists_every_command(tmp_path: Path) -> None:
    from platoonctl.cli import COMMAND_MODULES

    r = subprocess.run([sys.executable, "-m", "platoonctl", "--help"], cwd=tmp_path,
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    listed = {ln.split()[0] for ln in r.stdout.splitlines() if ln.startswith("    ")
              and ln.split()}
    assert {m.rsplit(".", 1)[1] for m in COMMAND_MODULES} <= listed
