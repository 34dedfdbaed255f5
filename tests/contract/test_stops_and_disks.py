"""Issue 20, items 5-7: prompt and complete stops (pool workers included), a worker that dies,
train's files on a signal, full and read-only disks, who owns a ``.partial``, concurrent
experiments into one --out, Ray's log lines on the error path.

Every case asserts the exit code, one stderr line, no traceback, and what is kept.  Timing
limits are generous (the machine may be loaded); the measured stop times are far below."""

from __future__ import annotations

import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from tests.contract._contract import (
    TINY,
    cli,
    interrupt,
    one_error_line,
    popen,
    snapshot,
    wait_for,
)

#: a stop must take at most this long [s]; the target is 2 s, this allows for a loaded machine
STOP_LIMIT_S = 8.0
LONG_GEN = ("experiment", "generalization", "--trials", "400000", "--n", "200", "--chunk", "100",
            "--policies", "ps2,ps1", "--no-progress")
TRAIN = ("--n", "20", "--episodes-per-iter", "2", "--rounds", "2", "--val-episodes", "2",
         "--threads", "1", "--no-progress")


def _children(pid: int) -> list[int]:
    """The worker processes of a command this test started (read from /proc, no signal)."""
    out = []
    for task in Path(f"/proc/{pid}/task").glob("*"):
        try:
            out += [int(x) for x in (task / "children").read_text().split()]
        except OSError:
            pass
    return out


def _running(pid: int) -> bool:
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


def _workers(pid: int) -> list[int]:
    return [c for c in _children(pid)
            if "spawn_main" in Path(f"/proc/{c}/cmdline").read_bytes().decode(errors="replace")
            and "resource_tracker" not in Path(f"/proc/{c}/cmdline").read_bytes().decode(
                errors="replace")]


# ------------------------------------------------------------------------ 5: stops

POOL_STOPS = [("SIGINT", signal.SIGINT, 130), ("SIGTERM", signal.SIGTERM, 143)]


@pytest.mark.skipif(not Path("/proc").is_dir(), reason="needs /proc")
@pytest.mark.parametrize("name, sig, code", POOL_STOPS, ids=[c[0] for c in POOL_STOPS])
def test_a_signal_stops_the_pool_workers_at_once(tmp_path, name, sig, code):
    proc = popen(*LONG_GEN, "--workers", "2", "--out", tmp_path / "e", cwd=tmp_path)
    cache = tmp_path / "e" / "cache"
    wait_for(lambda: cache.is_dir() and len(list(cache.glob("*.json"))) >= 2
             and len(_workers(proc.pid)) == 2, proc)
    workers = _workers(proc.pid)
    n_before = len(list(cache.glob("*.json")))
    t0 = time.monotonic()
    rc, _out, err = interrupt(proc, sig)
    took = time.monotonic() - t0
    assert rc == code, err
    line = one_error_line(err, f"interrupted by {name}")
    assert "finished task(s) kept in" in line and "cache" in line
    assert took < STOP_LIMIT_S, f"stopped after {took:.1f} s"
    deadline = time.monotonic() + 5
    while any(_running(w) for w in workers) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert not any(_running(w) for w in workers)  # no worker simulates on after the exit
    assert len(list(cache.glob("*.json"))) >= n_before  # finished tasks stay cached


@pytest.mark.sumo
@pytest.mark.skipif(not Path("/proc").is_dir(), reason="needs /proc")
def test_disturbance_stops_within_the_limit_and_a_rerun_continues(tmp_path):
    """The issue's case: workers blocked on a large result never exited (27-41 s, or a hang)."""
    argv = ("experiment", "disturbance", "--quick", "--penetrations", "0.1", "--replications",
            "2", "--policies", "ps2,ps1", "--workers", "2", "--no-progress", "--no-plots",
            "--out", tmp_path / "d")
    proc = popen(*argv, cwd=tmp_path)
    runs = tmp_path / "d" / "disturbance" / "runs"
    wait_for(lambda: runs.is_dir() and any(p.name.endswith(".partial") for p in runs.iterdir()),
             proc, 300)
    time.sleep(1.0)
    workers = _workers(proc.pid)
    t0 = time.monotonic()
    rc, _out, err = interrupt(proc, signal.SIGINT)
    assert rc == 130, err
    one_error_line(err, "interrupted by SIGINT")
    assert time.monotonic() - t0 < STOP_LIMIT_S
    time.sleep(0.5)
    assert not any(_running(w) for w in workers)
    assert cli(*argv) == 0  # the rerun finishes (a killed run's .partial is redone)


@pytest.mark.skipif(not Path("/proc").is_dir(), reason="needs /proc")
def test_a_killed_worker_fails_the_run_with_one_line_naming_its_task(tmp_path):
    proc = popen(*LONG_GEN, "--workers", "2", "--out", tmp_path / "e", cwd=tmp_path)
    cache = tmp_path / "e" / "cache"
    wait_for(lambda: cache.is_dir() and len(list(cache.glob("*.json"))) >= 1
             and len(_workers(proc.pid)) == 2, proc)
    victim = _workers(proc.pid)[0]
    os.kill(victim, signal.SIGKILL)  # a worker of the command this test started
    out, err = proc.communicate(timeout=120)
    assert proc.returncode == 2, err
    line = one_error_line(err, f"its worker process {victim} was killed by SIGKILL")
    assert "task" in line and "(not retried)" in line
    assert "finished task(s) are kept in" in line
    n = len(list(cache.glob("*.json")))
    assert n >= 1
    for rec in cache.glob("*.json"):  # every kept task is complete
        assert json.loads(rec.read_text())["result"]


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_train_keeps_what_the_docs_list_on_a_signal(tmp_path, sig):
    import torch
    from safetensors.numpy import load

    part = tmp_path / "t.partial"
    proc = popen("train", "--out", tmp_path / "t", "--iterations", "100000", *TRAIN,
                 cwd=tmp_path)
    wait_for(lambda: (part / "progress.csv").is_file()
             and len((part / "progress.csv").read_text().splitlines()) > 3, proc)
    rc, _out, err = interrupt(proc, sig)
    assert rc == 128 + sig, err
    one_error_line(err, f"partial outputs kept in {part}")
    names = {p.name for p in part.iterdir()}
    assert {"checkpoint.pt", "progress.csv", "args.json", "status.json", "policy_last.json",
            "policy_last.safetensors"} <= names
    ck = torch.load(part / "checkpoint.pt", weights_only=True)
    side = json.loads((part / "policy_last.json").read_text())
    assert side["training"]["iterations"] == ck["iteration"]  # the same iteration
    w = load((part / "policy_last.safetensors").read_bytes())
    assert np.array_equal(w["layers.0.weight"], ck["actor"]["net.0.weight"].numpy())
    assert len((part / "progress.csv").read_text().splitlines()) == ck["iteration"] + 1


# ------------------------------------------------------------------------ 6: disks


@pytest.fixture
def small_fs(tmp_path):
    """A 1 MiB tmpfs (needs root; skipped elsewhere), unmounted afterwards."""
    mnt = tmp_path / "fs"
    mnt.mkdir()
    r = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=1m", "tmpfs", str(mnt)],
                       capture_output=True)
    if r.returncode != 0:
        pytest.skip("cannot mount a small file system here (needs root)")
    try:
        yield mnt
    finally:
        subprocess.run(["umount", "-l", str(mnt)], capture_output=True)


def _fill(mnt: Path, leave: int = 24 * 1024) -> None:
    free = shutil.disk_usage(mnt).free
    (mnt / "fill").write_bytes(b"\0" * max(0, free - leave))


DISK_COMMANDS = {
    "run": lambda o: ["run", TINY, "--end", "20", "--no-progress", "--out", o],
    "train": lambda o: ["train", "--out", o, "--iterations", "3", *TRAIN],
    "evaluate": lambda o: ["evaluate", "--policy", "drl", "--seeds", "3", "--n", "30",
                           "--no-oracle", "--out", o],
    "experiment": lambda o: ["experiment", "generalization", "--trials", "40", "--n", "20",
                             "--chunk", "5", "--policies", "ps2,ps1", "--workers", "1",
                             "--no-progress", "--out", o],
}


def _no_temp_files(root: Path) -> None:
    assert not [p for p in root.rglob("*") if p.name.endswith(".tmp")]


@pytest.mark.parametrize("command", DISK_COMMANDS)
def test_a_full_disk_names_the_path_and_what_is_kept(small_fs, capsys, command):
    _fill(small_fs)
    out = small_fs / "o"
    rc = cli(*DISK_COMMANDS[command](out))
    err = capsys.readouterr().err
    assert rc == 2, err
    line = one_error_line(err, "No space left on device")
    assert str(out) in line  # the file or folder that could not be written
    part = out.with_name("o.partial")
    if part.exists():  # kept work is named, and the folder says who wrote it
        assert f"partial outputs kept in {part}/" in line
        assert json.loads((part / ".owner.json").read_text())["pid"] > 0
    if command == "experiment" and any((out / "cache").glob("*.json")):
        assert f"finished task(s) kept in {out / 'cache'}/" in line
    _no_temp_files(small_fs)


@pytest.mark.parametrize("command", DISK_COMMANDS)
def test_a_read_only_disk_is_one_line_and_changes_nothing(small_fs, capsys, command):
    out = small_fs / "o"
    assert cli(*DISK_COMMANDS[command](out)) == 0  # a previous result
    capsys.readouterr()
    before = snapshot(small_fs)
    subprocess.run(["mount", "-o", "remount,ro", str(small_fs)], check=True)
    try:
        argv = DISK_COMMANDS[command](small_fs / "new")
        rc = cli(*argv)
        err = capsys.readouterr().err
        assert rc == 2, err
        line = one_error_line(err)
        assert "read-only file system" in line.lower() and str(small_fs / "new") in line
        assert snapshot(small_fs) == before
    finally:
        subprocess.run(["mount", "-o", "remount,rw", str(small_fs)], check=True)


def test_overwrite_onto_a_full_disk_keeps_the_old_result(small_fs, capsys):
    out = small_fs / "o"
    assert cli("run", TINY, "--end", "10", "--no-progress", "--fcd-period", "0",
               "--out", out) == 0
    before = snapshot(out)
    _fill(small_fs)
    rc = cli("run", TINY, "--end", "20", "--no-progress", "--out", out, "--overwrite")
    err = capsys.readouterr().err
    assert rc == 2
    one_error_line(err, "No space left on device")
    assert snapshot(out) == before


# ------------------------------------------------------------------------ 6: ownership


def _owner(part: Path, pid: int, start: str | None, host: str | None = None) -> None:
    part.mkdir()
    (part / "summary.json").write_text("{}")
    (part / ".owner.json").write_text(json.dumps({
        "pid": pid, "host": host or socket.gethostname(), "start": start,
        "started": "2026-01-01 00:00:00"}))


def _dead_pid() -> int:
    p = subprocess.Popen([sys.executable, "-c", "pass"])
    p.wait()
    return p.pid


OWNERS = [  # (id, owner, flags, exit code, stderr match)
    ("dead-owner", "dead", (), 2, "was left by a command that is no longer running (pid"),
    ("dead-owner-names-the-flag", "dead", (), 2, "pass --overwrite"),
    ("dead-owner-overwrite-recovers", "dead", ("--overwrite",), 0, None),
    ("live-owner", "live", (), 2, "is being written by a running command (pid"),
    ("live-owner-overwrite-refused", "live", ("--overwrite",), 2,
     "is being written by a running command"),
    ("other-host", "elsewhere", (), 2, "belongs to a command on another host"),
]


@pytest.mark.sumo
@pytest.mark.skipif(not Path("/proc").is_dir(), reason="needs /proc")
@pytest.mark.parametrize("owner, flags, code, match", [c[1:] for c in OWNERS],
                         ids=[c[0] for c in OWNERS])
def test_a_partial_folder_says_who_owns_it(tmp_path, capsys, owner, flags, code, match):
    from platoonctl.outdir import _start_ticks

    part = tmp_path / "r.partial"
    live = None
    if owner == "live":  # a process of this test stands for the running command
        live = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(120)"])
        wait_for(lambda: _start_ticks(live.pid) is not None, live)
        _owner(part, live.pid, _start_ticks(live.pid))
    elif owner == "dead":
        _owner(part, _dead_pid(), "1")
    else:
        _owner(part, 1, "1", host="some-other-host")
    before = snapshot(part)
    try:
        rc = cli("run", TINY, "--end", "5", "--no-progress", "--fcd-period", "0",
                 "--out", tmp_path / "r", *flags)
    finally:
        if live is not None:
            live.kill()
            live.wait()
    err = capsys.readouterr().err
    assert rc == code, err
    if code == 2:
        one_error_line(err, match)
        assert snapshot(part) == before
    else:
        assert (tmp_path / "r" / "summary.json").is_file() and not part.exists()
        assert not (tmp_path / "r" / ".owner.json").exists()  # a complete result: no owner


@pytest.mark.sumo
def test_a_rerun_after_sigkill_is_told_the_run_is_dead(tmp_path, capsys):
    part = tmp_path / "r.partial"
    proc = popen("run", TINY, "--no-progress", "--fcd-period", "0", "--end", "1000000",
                 "--out", tmp_path / "r", cwd=tmp_path)
    wait_for(lambda: (part / "config.json").exists(), proc)
    proc.kill()  # the command this test started
    proc.wait()
    assert cli("run", TINY, "--end", "5", "--no-progress", "--out", tmp_path / "r") == 2
    one_error_line(capsys.readouterr().err, f"(pid {proc.pid} on {socket.gethostname()}")
    assert cli("run", TINY, "--end", "5", "--no-progress", "--out", tmp_path / "r",
               "--overwrite") == 0
    capsys.readouterr()


def test_a_second_experiment_into_one_out_is_refused(tmp_path, capsys):
    proc = popen(*LONG_GEN, "--workers", "1", "--out", tmp_path / "e", cwd=tmp_path)
    cache = tmp_path / "e" / "cache"
    try:
        wait_for(lambda: cache.is_dir() and any(cache.glob("*.json")), proc)
        def finished() -> dict[str, bytes]:  # the running experiment's temp files come and go
            return {k: v for k, v in snapshot(tmp_path / "e").items() if not k.endswith(".tmp")}

        before = finished()
        rc = cli("experiment", "generalization", "--trials", "4", "--n", "20", "--policies",
                 "ps2", "--workers", "1", "--no-progress", "--out", tmp_path / "e")
        err = capsys.readouterr().err
        assert rc == 2, err
        one_error_line(err, f"is in use by another running experiment (pid {proc.pid}")
        after = finished()
        assert set(before) <= set(after)  # only the running experiment adds to it
        assert all(after[k] == v for k, v in before.items() if k.startswith("cache/"))
    finally:
        proc.terminate()
        proc.communicate(timeout=120)
    # the holder is gone (however it ended): the folder is free again
    proc2 = popen("experiment", "generalization", "--trials", "4", "--n", "20", "--policies",
                  "ps2", "--workers", "1", "--no-progress", "--out", tmp_path / "e",
                  cwd=tmp_path)
    _out, err = proc2.communicate(timeout=120)
    assert proc2.returncode == 0, err


# ------------------------------------------------------------------------ 7: one line


def test_a_bad_ray_address_is_one_line(tmp_path, capsys):
    pytest.importorskip("ray")
    proc = popen("experiment", "generalization", "--trials", "4", "--n", "20", "--policies",
                 "ps2", "--no-progress", "--ray", "bogus:address", "--out", tmp_path / "e",
                 cwd=tmp_path)
    _out, err = proc.communicate(timeout=120)
    assert proc.returncode == 2
    one_error_line(err, "ray: cannot connect to bogus:address")  # no Ray INFO line before it
