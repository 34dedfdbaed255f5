"""Helpers of the error-contract tests (docs/errors.md): real CLI, real files."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
TINY = ROOT / "sumo_scenarios" / "tiny"


def cli(*argv: str) -> int:
    from platoonctl.cli import main

    try:
        return main([str(a) for a in argv])
    except SystemExit as exc:  # argparse's own usage errors
        return int(exc.code or 0)


def snapshot(root: Path) -> dict[str, bytes]:
    """Every file under ``root`` (relative path -> bytes): a result compared byte for byte."""
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*"))
            if p.is_file()}


def one_error_line(err: str, match: str = "") -> str:
    """stderr holds exactly one non-empty line, no traceback, containing ``match``."""
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert "Traceback" not in err, err
    assert len(lines) == 1, err
    assert match in lines[0], lines[0]
    return lines[0]


def popen(*argv: str, cwd: Path) -> subprocess.Popen:
    env = {**os.environ, "PYTHONPATH": str(ROOT), "PYTHONUNBUFFERED": "1"}
    return subprocess.Popen([sys.executable, "-m", "platoonctl", *map(str, argv)], cwd=cwd,
                            env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def wait_for(cond, proc: subprocess.Popen, limit_s: float = 120.0) -> None:
    """Poll ``cond()`` until true (not a timed assertion: the limit only stops a hang)."""
    t0 = time.monotonic()
    while not cond():
        assert proc.poll() is None, proc.communicate()
        assert time.monotonic() - t0 < limit_s, "the command never reached the expected state"
        time.sleep(0.05)


def interrupt(proc: subprocess.Popen, sig: int = signal.SIGTERM) -> tuple[int, str, str]:
    proc.send_signal(sig)
    out, err = proc.communicate(timeout=120)
    return proc.returncode, out, err
