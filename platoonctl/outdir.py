"""Output directories of every command: unique, never reused, complete or visibly partial.

The contract (docs/errors.md):

* a command writes into ``DIR.partial/`` and renames it to ``DIR`` only when it has succeeded,
  so a directory without the suffix always holds one complete result;
* on an error or an interruption the work stays in ``DIR.partial/`` with ``status.json``
  (``complete: false`` and the reason); a run's own summary.json says the same;
* the default directory is new for every invocation: ``<stem>_<YYYYmmdd-HHMMSS>-<ms>_<6 hex>``,
  reserved by an atomic ``mkdir`` of its ``.partial`` (never reused, safe under concurrency);
* an existing ``--out`` (or its ``.partial``) is refused with one line, unless ``overwrite``
  (the old result is replaced only after the new run succeeded) or ``resume`` (continue from
  ``DIR.partial`` in place, or from a copy of ``DIR`` that replaces it on success);
* an existing *empty* directory counts as free (nothing to lose).

``prepare`` does all checks before any expensive work; ``session`` finishes or marks it.
"""

from __future__ import annotations

import json
import os
import secrets
import shutil
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

from platoonctl.atomic import publish_dir, write_json
from platoonctl.errors import Interrupted, PlatoonctlError

PARTIAL = ".partial"
STATUS = "status.json"
#: who writes a ``.partial`` folder: pid, host, process start time (removed when complete)
OWNER = ".owner.json"


# --------------------------------------------------------------------------- ownership


def _start_ticks(pid: int) -> str | None:
    """The process's start time (Linux /proc, clock ticks since boot): tells a reused pid."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return None
    fields = stat.rsplit(")", 1)[-1].split()
    return fields[19] if len(fields) > 19 else None


def owner_record() -> dict:
    import socket

    return {"pid": os.getpid(), "host": socket.gethostname(), "start": _start_ticks(os.getpid()),
            "started": time.strftime("%Y-%m-%d %H:%M:%S")}


def claim(work: Path) -> None:
    """Mark ``work`` as written by this process (pid, host, start time).  Written in place
    (a reader of a half-written record sees "unknown"), so no temp file is ever left."""
    (work / OWNER).write_text(json.dumps(owner_record()) + "\n")


def owner_state(work: Path) -> tuple[str, dict]:
    """("live" | "dead" | "elsewhere" | "unknown", owner record) of a ``.partial`` folder.

    "live": its owner process runs on this host; "dead": it does not (killed or crashed);
    "elsewhere": another host's (cannot tell); "unknown": no readable owner record (an older
    platoonctl's folder).  Read only: no process is signalled."""
    import socket

    try:
        rec = json.loads((Path(work) / OWNER).read_text())
        pid = int(rec["pid"])
    except (OSError, ValueError, KeyError, TypeError):
        return "unknown", {}
    if rec.get("host") != socket.gethostname():
        return "elsewhere", rec
    if pid == os.getpid():  # an earlier command of this process (library use): it has ended
        return "dead", rec
    if not Path("/proc").is_dir():  # no /proc: ask the kernel (signal 0 delivers nothing)
        try:
            os.kill(pid, 0)
        except ProcessLookupError:
            return "dead", rec
        except OSError:
            return "live", rec
        return "live", rec
    now = _start_ticks(pid)
    alive = now is not None and (rec.get("start") in (None, now))
    return ("live" if alive else "dead"), rec


def describe_partial(work: Path, alt: str) -> str:
    """Why an existing ``.partial`` blocks a command, and what recovers it."""
    state, rec = owner_state(work)
    who = f"pid {rec.get('pid')} on {rec.get('host')}, started {rec.get('started')}"
    if state == "live":
        return (f"out: {work} is being written by a running command ({who}); wait for it to "
                "finish or choose another --out")
    if state == "dead":
        return (f"out: {work} was left by a command that is no longer running ({who}: killed "
                f"or crashed); pass {alt} to recover, or remove it")
    if state == "elsewhere":
        return (f"out: {work} belongs to a command on another host ({who}); if it is not "
                f"running any more pass {alt}, or remove it")
    return (f"out: {work} exists (an interrupted or still running command); remove it or "
            f"pass {alt}")


def _refuse_live(work: Path) -> None:
    """--overwrite / --resume never take a folder a running command writes."""
    if work.is_dir() and owner_state(work)[0] == "live":
        _state, rec = owner_state(work)
        raise PlatoonctlError(f"out: {work} is being written by a running command (pid "
                              f"{rec.get('pid')} on {rec.get('host')}, started "
                              f"{rec.get('started')}); wait for it or choose another --out")


def partial_of(path: Path) -> Path:
    path = Path(path)
    return path.with_name(path.name + PARTIAL)


def unique_name(stem: str) -> str:
    """``stem_YYYYmmdd-HHMMSS-mmm_xxxxxx`` (local time to the millisecond, 24 random bits)."""
    now = time.time()
    ms = int(now * 1000) % 1000
    return f"{stem}_{time.strftime('%Y%m%d-%H%M%S', time.localtime(now))}-{ms:03d}_" \
           f"{secrets.token_hex(3)}"


@dataclass
class OutputDir:
    """``final``: where the result ends up; ``work``: where the command writes meanwhile."""

    final: Path
    work: Path
    replace: bool = False  # finish() replaces an existing final directory

    def finish(self) -> Path:
        """Move the finished work into place (replacing the old result if asked)."""
        (self.work / STATUS).unlink(missing_ok=True)
        (self.work / OWNER).unlink(missing_ok=True)
        if self.work == self.final:
            return self.final
        try:
            publish_dir(self.work, self.final, overwrite=self.replace)
        except FileExistsError:  # appeared meanwhile (another process): keep both
            raise PlatoonctlError(f"out: {self.final} appeared while this run was writing; "
                                  f"the result is in {self.work}") from None
        return self.final

    def mark_incomplete(self, exc: BaseException) -> None:
        """Keep the work in ``.partial`` with status.json; an empty work dir is removed."""
        if not self.work.is_dir():
            return
        content = [p for p in self.work.iterdir() if p.name != OWNER]
        if not content and self.work != self.final:
            shutil.rmtree(self.work, ignore_errors=True)  # nothing but the owner record
            return
        if isinstance(exc, Interrupted):
            reason = f"interrupted by {exc.signame}"
        elif isinstance(exc, KeyboardInterrupt):
            reason = "interrupted"
        else:
            reason = f"error: {one_line(exc)}"
        status = {"complete": False, "reason": reason, "final_dir": str(self.final),
                  "owner": owner_record()}
        try:
            write_json(self.work / STATUS, status)
        except OSError:  # a full or read-only disk: the .partial name still says it
            pass
        exc.kept = self.work  # type: ignore[attr-defined]  # the CLI names it in its line


def one_line(exc: BaseException) -> str:
    text = " ".join(str(exc).split())
    return text or type(exc).__name__


def _mkdir(path: Path, exist_ok: bool = False) -> None:
    try:
        path.mkdir(parents=True, exist_ok=exist_ok)
    except FileExistsError:
        raise
    except OSError as exc:
        raise PlatoonctlError(f"out: cannot create {path} ({exc.strerror})") from None


def reserve_unique(parent: Path, stem: str) -> OutputDir:
    """A brand-new ``parent/<unique name>``; its ``.partial`` is created atomically."""
    for _ in range(1000):
        final = Path(parent) / unique_name(stem)
        if final.exists():
            continue
        try:
            _mkdir(partial_of(final))
        except FileExistsError:
            continue
        _claim_new(partial_of(final))
        return OutputDir(final, partial_of(final))
    raise PlatoonctlError(f"out: could not reserve a new directory under {parent}")


def _holds_result(path: Path) -> bool:
    if path.exists() and not path.is_dir():
        raise PlatoonctlError(f"out: {path} exists and is not a directory")
    return path.is_dir() and any(path.iterdir())


def prepare(out: str | Path | None, *, default_parent: str | Path = "runs",
            default_stem: str = "run", overwrite: bool = False, resume: bool = False,
            resumable: bool = False,
            check_resume: Callable[[Path], None] | None = None) -> OutputDir:
    """Check ``--out`` and create the work directory (before any expensive work).

    ``resumable``: the command has ``--resume`` (named in the refusal); ``check_resume(dir)``
    raises if ``dir`` cannot be resumed (e.g. no or an unreadable checkpoint)."""
    if overwrite and resume:
        raise PlatoonctlError("out: --overwrite and --resume exclude each other")
    if out is None:
        if resume:
            raise PlatoonctlError("resume: give --out DIR, the directory of the run to resume")
        return reserve_unique(Path(default_parent), default_stem)
    final = Path(out)
    if final.name in ("", ".", ".."):  # "--out ." names the folder itself
        final = final.resolve()
    work = partial_of(final)
    has_final, has_partial = _holds_result(final), work.exists()
    if resume:
        src = work if has_partial else final if has_final else None
        if src is None:
            raise PlatoonctlError(f"resume: nothing to resume: neither {final} nor {work} exists")
        _refuse_live(work)
        if check_resume is not None:
            check_resume(src)
        if src == work:
            claim(work)
            return OutputDir(final, work, replace=True)
        try:
            shutil.copytree(final, work, symlinks=True)
        except OSError as exc:
            shutil.rmtree(work, ignore_errors=True)
            raise PlatoonctlError(f"out: cannot copy {final} to {work} ({exc})") from None
        _claim_new(work)
        return OutputDir(final, work, replace=True)
    if overwrite:
        if has_partial:
            _refuse_live(work)
            shutil.rmtree(work)
        _mkdir(work)
        _claim_new(work)
        return OutputDir(final, work, replace=True)
    alt = "--overwrite (replaces it once the new run has succeeded)" + (
        " or --resume" if resumable else "")
    if has_final:
        raise PlatoonctlError(f"out: {final} already holds a result; choose another --out or "
                              f"pass {alt}")
    try:
        _mkdir(work)
    except FileExistsError:
        raise PlatoonctlError(describe_partial(work, alt)) from None
    _claim_new(work)
    return OutputDir(final, work)


def _claim_new(work: Path) -> None:
    """Claim a just-created work folder; if even that cannot be written (a full disk), remove
    it again and say so (nothing is left behind)."""
    try:
        claim(work)
    except OSError as exc:
        shutil.rmtree(work, ignore_errors=True)
        raise PlatoonctlError(f"out: cannot write to {work} ({exc.strerror})") from None
    except BaseException:  # a signal right now: the folder holds nothing yet
        shutil.rmtree(work, ignore_errors=True)
        raise


@contextmanager
def session(od: OutputDir) -> Iterator[OutputDir]:
    """Yield ``od``; on success move the work into place, else keep it marked incomplete."""
    try:
        yield od
    except BaseException as exc:
        od.mark_incomplete(exc)
        raise
    od.finish()


def check_writable_dir(path: str | Path, what: str = "out") -> None:
    """``path`` is (or can be made) a directory this process can write to."""
    p = Path(path)
    probe = p
    while not probe.exists():
        if probe.parent == probe:
            break
        probe = probe.parent
    if not probe.is_dir():
        raise PlatoonctlError(f"{what}: cannot create {p} ({probe} is not a directory)")
    if not os.access(probe, os.W_OK | os.X_OK):
        try:
            ro = bool(os.statvfs(probe).f_flag & os.ST_RDONLY)
        except (OSError, AttributeError):
            ro = False
        why = "read-only file system" if ro else "permission denied"
        at = "" if probe == p else f" at {probe}"
        raise PlatoonctlError(f"{what}: cannot write to {p} ({why}{at})")


def check_file_target(path: str | Path, what: str) -> None:
    """A file the command will write at ``path`` (a screenshot): its folder exists and a file
    can be created in it, tried with a probe file (``os.access`` says yes to root in /proc or
    on a read-only mount), so a target that cannot be written is refused before the run."""
    import tempfile

    p = Path(path)
    if p.is_dir():
        raise PlatoonctlError(f"{what}: {p} is a directory; give a file name")
    parent = p.parent
    if not parent.is_dir():
        why = "is not a directory" if parent.exists() else "does not exist"
        raise PlatoonctlError(f"{what}: cannot write {p} (folder {parent} {why})")
    try:
        fd, probe = tempfile.mkstemp(prefix=".platoonctl-probe-", dir=parent)
    except OSError as exc:
        raise PlatoonctlError(f"{what}: cannot write {p} ({exc.strerror})") from None
    os.close(fd)
    os.unlink(probe)


#: folders this process holds the experiment lock of (path -> descriptor, kept open)
_LOCKS: dict[str, int] = {}
LOCK = ".lock"


def hold_folder_lock(folder: str | Path, what: str = "out") -> None:
    """Take the exclusive lock of a resumable folder (``experiment --out``) until the command
    ends (``release_folder_locks``), or refuse with one line naming its holder: two concurrent experiments would
    otherwise simulate the same task into the same run directory.  The kernel releases the
    lock when the holder exits, however it ends (a SIGKILL included)."""
    import fcntl

    p = Path(folder)
    key = str(p.resolve())
    if key in _LOCKS:
        return
    try:
        p.mkdir(parents=True, exist_ok=True)
        fd = os.open(p / LOCK, os.O_RDWR | os.O_CREAT, 0o644)
    except OSError as exc:
        raise PlatoonctlError(f"{what}: cannot create {p / LOCK} ({exc.strerror})") from None
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        try:
            rec = json.loads(os.pread(fd, 4096, 0) or b"{}")
        except ValueError:
            rec = {}
        os.close(fd)
        who = (f" (pid {rec.get('pid')} on {rec.get('host')}, started {rec.get('started')})"
               if rec else "")
        raise PlatoonctlError(f"{what}: {p} is in use by another running experiment{who}; "
                              "wait for it to finish or choose another --out") from None
    try:
        os.ftruncate(fd, 0)
        os.pwrite(fd, (json.dumps(owner_record()) + "\n").encode(), 0)
    except OSError:
        pass  # the lock holds; only the holder's description is missing
    _LOCKS[key] = fd


def release_folder_locks() -> None:
    """Release the locks this process holds (the CLI calls it when a command ends)."""
    while _LOCKS:
        _key, fd = _LOCKS.popitem()
        try:
            os.close(fd)  # closing the descriptor releases its flock
        except OSError:
            pass
