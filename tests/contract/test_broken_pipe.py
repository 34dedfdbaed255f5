"""A reader that leaves early (`platoonctl ... | head -1`) ends the command quietly."""

from __future__ import annotations

import os
import subprocess
import sys


def test_closed_stdout_is_not_a_traceback() -> None:
    r, w = os.pipe()
    os.close(r)  # the reader is gone before the first line: every write fails with EPIPE
    try:
        proc = subprocess.run(
            [sys.executable, "-m", "platoonctl", "analyze", "--seeds", "2"],
            stdout=w, stderr=subprocess.PIPE, timeout=120)
    finally:
        os.close(w)
    err = proc.stderr.decode()
    assert "Traceback" not in err and "Broken pipe" not in err, err
    assert proc.returncode == 141, (proc.returncode, err)  # 128 + SIGPIPE, as a shell reports it
