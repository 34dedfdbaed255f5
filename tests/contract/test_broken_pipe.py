"""A reader that leaves early (`platoonctl ... | head -1`) ends the command quietly."""

from __future__ import annotations

import subprocess
import sys


def test_closed_stdout_is_not_a_traceback() -> None:
    proc = subprocess.Popen(
        [sys.executable, "-m", "platoonctl", "analyze", "--seeds", "2"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    assert proc.stdout is not None and proc.stderr is not None
    proc.stdout.readline()  # like `head -1`: read one line, then leave
    proc.stdout.close()
    err = proc.stderr.read().decode()
    rc = proc.wait(timeout=120)
    assert "Traceback" not in err and "Broken pipe" not in err, err
    assert rc == 141, (rc, err)  # 141 = 128 + SIGPIPE, as a shell reports a killed writer
