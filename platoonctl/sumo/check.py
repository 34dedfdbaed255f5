"""SUMO's check of a scenario before libsumo sees it: ``sumo -c cfg -X always --end 0`` as a
subprocess (``platoonctl.sumo.inputs`` reads the files first; libsumo's own start does not
validate schemas), ScenarioError with SUMO's own error line.  Passed checks are remembered by
the bytes of their inputs.  No SUMO Python API here (``platoonctl.sumo.adapter`` is the one
module that imports libsumo/traci): ``start_check`` runs while the run imports libsumo.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from collections.abc import Sequence
from pathlib import Path

from platoonctl import atomic
from platoonctl.errors import ScenarioError


def sumo_binary() -> str:
    exe = shutil.which("sumo", path=os.pathsep.join([os.path.dirname(sys.executable),
                                                      os.environ.get("PATH", "")]))
    if exe is None:
        raise ScenarioError("sumo binary not found (pip install eclipse-sumo)")
    return exe


def _direct(exe: str) -> tuple[str, dict[str, str] | None]:
    """``exe`` and its environment (None: ours), the eclipse-sumo wheel's console script
    replaced by the binary it runs, with the environment it gives it (SUMO_HOME, PROJ_LIB):
    the script is a Python start (~0.2 s) before SUMO's own."""
    try:
        with open(exe, "rb") as f:
            head = f.read(512)
    except OSError:
        return exe, None
    if (not head.startswith(b"#!") or b"from sumo import sumo" not in head
            or Path(exe).parent != Path(sys.executable).parent):  # another environment's
        return exe, None
    import importlib.util

    spec = importlib.util.find_spec("sumo")
    home = Path(spec.origin).parent if spec is not None and spec.origin else None
    if home is None or not (home / "bin" / "sumo").is_file():
        return exe, None
    env = dict(os.environ)
    env.setdefault("SUMO_HOME", str(home))
    if not env.get("PROJ_LIB") and not env.get("PROJ_DATA"):
        env["PROJ_LIB"] = env["PROJ_DATA"] = str(home / "data" / "proj")
    return str(home / "bin" / "sumo"), env


def _check_key(cmd: Sequence[str], files: Sequence[Path]) -> str | None:
    """Hash of the check: the sumo binary (path, size, mtime), the command without the file
    paths of the run directory, and every file's bytes (in order)."""
    import hashlib

    h = hashlib.sha256()
    try:
        st = os.stat(cmd[0])
        h.update(f"{cmd[0]}\0{st.st_size}\0{st.st_mtime_ns}\0".encode())
        h.update("\0".join(cmd[1:]).encode())
        for f in files:
            data = Path(f).read_bytes()
            h.update(f"{len(data)}\0".encode() + data)
    except OSError:
        return None
    return h.hexdigest()


def _check_cache_dir() -> Path | None:
    if os.environ.get("PLATOONCTL_NO_CHECK_CACHE"):
        return None
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "platoonctl" / "sumo-check"


def sumo_check(cfg: Path, extra_args: Sequence[str] = (), files: Sequence[Path] = ()) -> None:
    """SUMO's own validation, offline: schema checks on every file (the scenario's and the
    ``extra_args``' additional files), load, zero steps.  ScenarioError with SUMO's line.

    ``files``: every input of the check; when given, a check that passed for exactly these
    bytes (same sumo binary, same command) is remembered under ~/.cache/platoonctl/sumo-check
    and not repeated (it costs a SUMO start, ~0.12 s CPU; PLATOONCTL_NO_CHECK_CACHE=1 turns
    the memory off).  Failures are never remembered."""
    start_check(cfg, extra_args, files).wait()


class PendingCheck:
    """A started ``sumo_check``: ``wait()`` for its verdict (ScenarioError with SUMO's line),
    ``cancel()`` to stop it (idempotent; after ``wait`` a no-op)."""

    def __init__(self, cfg: Path, proc: subprocess.Popen | None, key: str | None,
                 cache: Path | None) -> None:
        self.cfg, self._proc, self._key, self._cache = cfg, proc, key, cache

    def wait(self) -> None:
        proc, self._proc = self._proc, None
        if proc is None:  # remembered as passed (or already waited for)
            return
        try:
            _, err = proc.communicate(timeout=120)
        except subprocess.TimeoutExpired:
            _stop(proc)
            raise ScenarioError(f"{self.cfg}: SUMO check timed out") from None
        except BaseException:  # e.g. Ctrl-C while waiting: do not leave the check behind
            _stop(proc)
            raise
        if proc.returncode != 0:
            raise ScenarioError(f"{self.cfg}: SUMO rejects the scenario: {_first_error(err)}")
        if self._key is not None and self._cache is not None:
            try:
                atomic.write_text(self._cache / self._key, str(self.cfg) + "\n")
            except OSError:
                pass  # a read-only home: check every time

    def cancel(self) -> None:
        proc, self._proc = self._proc, None
        if proc is not None:
            _stop(proc)


def _stop(proc: subprocess.Popen) -> None:
    """Kill the check we started (by its pid) and reap it."""
    if proc.poll() is None:
        proc.kill()
    proc.communicate()


def start_check(cfg: Path, extra_args: Sequence[str] = (),
                files: Sequence[Path] = ()) -> PendingCheck:
    """``sumo_check`` started in the background (a subprocess; nothing of it is waited for
    until ``wait()``): the run imports libsumo meanwhile."""
    exe, env = _direct(sumo_binary())
    cmd = [exe, "-c", str(cfg), *extra_args, "-X", "always",
           "--xml-validation.net", "always", "--end", "0", "--no-step-log",
           "--duration-log.disable"]
    cache = _check_cache_dir() if files else None
    stable_cmd = [cmd[0], "-c", str(cfg), *cmd[3 + len(extra_args):]]
    key = _check_key(stable_cmd, files) if cache is not None else None
    if key is not None and (cache / key).is_file():
        return PendingCheck(cfg, None, None, None)
    proc = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE, text=True, env=env)
    return PendingCheck(cfg, proc, key, cache)


def _first_error(text: str) -> str:
    """SUMO's whole error, on one line: every line from the first 'Error:' on (SUMO continues
    a message on indented lines, e.g. "While processing option 'seed':" + the reason), without
    the 'Error:' prefixes and 'Quitting (on error).'; else the first line of ``text``."""
    lines = [ln.strip() for ln in text.splitlines() if ln.strip()]
    first = next((i for i, ln in enumerate(lines)
                  if ln.startswith("Error:") and "Quitting" not in ln), None)
    if first is None:
        return lines[0] if lines else "unknown error"
    parts = [ln.removeprefix("Error:").strip() for ln in lines[first:]
             if not ln.startswith("Warning:")]
    return " ".join(p for p in parts if p and not p.startswith("Quitting"))
