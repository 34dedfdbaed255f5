"""Issue 27, part 3: every long-running command stops on a signal to its process group (a
Ctrl-C in a terminal reaches the command and all its workers), every worker included, with
no worker started after the signal.

The commands and the measurement are tools/stop_latency.py's (one source): each case starts a
real command, waits until it works, signals the group and asserts the exit code, the one
stderr line and that no process of the group is left.  The 2 s target is the tool's to
measure (python tools/stop_latency.py); the limit here only stops a hang."""

from __future__ import annotations

import importlib.util
import os
import signal
from pathlib import Path

import pytest

from tests.contract._contract import ROOT

spec = importlib.util.spec_from_file_location("stop_latency", ROOT / "tools" / "stop_latency.py")
stop_latency = importlib.util.module_from_spec(spec)
spec.loader.exec_module(stop_latency)  # type: ignore[union-attr]

#: a generous stop limit for a loaded machine [s] (the tool hangs up at 60 s)
LIMIT_S = 20.0
SIGNALS = {"SIGINT": (signal.SIGINT, 130), "SIGTERM": (signal.SIGTERM, 143)}
CASES = [(c, "SIGINT") for c in stop_latency.COMMANDS] + [
    ("generalization", "SIGTERM"), ("train", "SIGTERM")]


@pytest.mark.slow
@pytest.mark.skipif(not Path("/proc/self").is_dir(), reason="needs /proc")
@pytest.mark.parametrize("command, sig", CASES, ids=[f"{c}-{s}" for c, s in CASES])
def test_a_signal_to_the_group_stops_the_command_and_every_worker(tmp_path, command, sig):
    num, code = SIGNALS[sig]
    env = {**os.environ, "PYTHONPATH": str(ROOT), "PYTHONUNBUFFERED": "1"}
    r = stop_latency.one_try(command, num, (0.2, 1.0), env, tmp_path)
    assert "error" not in r, r
    assert not r["hang"], r
    assert r["rc"] == code, r
    lines = [ln for ln in r["stderr_lines"] if ln.strip()]
    assert len(lines) == 1 and f"interrupted by {sig}" in lines[0], r["stderr_lines"]
    assert r["all_s"] is not None and r["all_s"] < LIMIT_S, r
    assert r["after"] == 0, r  # no worker outlived its command
    assert r["late"] == 0, r  # and none was started after the signal


def test_a_signal_noted_after_the_loops_last_look_is_raised_at_its_end():
    """The scheduler's last result stored, a signal noted meanwhile: it ends the command at
    the block's end (it used to be dropped, and the next phase started a new pool)."""
    import time

    from platoonctl.errors import Interrupted, note_signal
    from platoonctl.experiments.executor import deferred_signals

    try:
        with pytest.raises(Interrupted) as exc:
            with deferred_signals() as noted:
                os.kill(os.getpid(), signal.SIGINT)  # this test's own process
                time.sleep(0.05)
                assert noted == [signal.SIGINT]  # noted, not raised, inside the block
        assert exc.value.signum == signal.SIGINT
    finally:
        note_signal(None)  # the pending record must not reach later tests


def test_no_pool_starts_once_a_signal_is_pending(tmp_path):
    from platoonctl.errors import Interrupted, note_signal
    from platoonctl.experiments.executor import ExecOptions, Task, run_tasks

    tasks = [Task("platoonctl.experiments.executor:canonical_json", {"i": i}) for i in range(3)]
    note_signal(signal.SIGTERM)  # as the CLI's handler leaves it when a library swallowed it
    try:
        with pytest.raises(Interrupted):
            run_tasks(tasks, tmp_path / "cache", ExecOptions(workers=2, progress=False))
    finally:
        note_signal(None)
    assert not list((tmp_path / "cache").glob("*.json"))  # no task ran
