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

from platoonctl.errors import Interrupted, PlatoonctlError

PARTIAL = ".partial"
STATUS = "status.json"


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
        if self.work == self.final:
            return self.final
        if self.final.is_dir() and any(self.final.iterdir()):
            if not self.replace:  # appeared meanwhile (another process): keep both
                raise PlatoonctlError(f"out: {self.final} appeared while this run was writing; "
                                      f"the result is in {self.work}")
            old = self.final.with_name(f".{self.final.name}.old-{secrets.token_hex(3)}")
            os.rename(self.final, old)
            try:
                os.rename(self.work, self.final)
            except OSError:
                os.rename(old, self.final)
                raise
            shutil.rmtree(old, ignore_errors=True)
        else:  # absent or empty: rename replaces an empty directory
            os.replace(self.work, self.final)
        return self.final

    def mark_incomplete(self, exc: BaseException) -> None:
        """Keep the work in ``.partial`` with status.json; an empty work dir is removed."""
        if not self.work.is_dir():
            return
        if not any(self.work.iterdir()) and self.work != self.final:
            self.work.rmdir()
            return
        if isinstance(exc, Interrupted):
            reason = f"interrupted by {exc.signame}"
        elif isinstance(exc, KeyboardInterrupt):
            reason = "interrupted"
        else:
            reason = f"error: {one_line(exc)}"
        write_json(self.work / STATUS, {"complete": False, "reason": reason,
                                        "final_dir": str(self.final)})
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
        if check_resume is not None:
            check_resume(src)
        if src == work:
            return OutputDir(final, work, replace=True)
        try:
            shutil.copytree(final, work, symlinks=True)
        except OSError as exc:
            shutil.rmtree(work, ignore_errors=True)
            raise PlatoonctlError(f"out: cannot copy {final} to {work} ({exc})") from None
        return OutputDir(final, work, replace=True)
    if overwrite:
        if has_partial:
            shutil.rmtree(work)
        _mkdir(work)
        return OutputDir(final, work, replace=True)
    alt = "--overwrite (replaces it once the new run has succeeded)" + (
        " or --resume" if resumable else "")
    if has_final:
        raise PlatoonctlError(f"out: {final} already holds a result; choose another --out or "
                              f"pass {alt}")
    try:
        _mkdir(work)
    except FileExistsError:
        raise PlatoonctlError(f"out: {work} exists (an interrupted or still running command); "
                              f"remove it or pass {alt}") from None
    return OutputDir(final, work)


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
        raise PlatoonctlError(f"{what}: cannot write to {probe} (permission denied)")


def write_json(path: Path, data: dict) -> None:
    """Atomic JSON write (temp file in the same folder + os.replace)."""
    tmp = path.with_name(f".{path.name}.{secrets.token_hex(3)}.tmp")
    tmp.write_text(json.dumps(data, indent=2) + "\n")
    os.replace(tmp, path)


def check_training_resumable(d: Path, algo: str, args: object | None = None) -> None:
    """``d`` holds a loadable, well-formed checkpoint of ``algo`` whose settings (args.json, else
    the checkpoint's own copy) and actor shape match ``args`` (platoonctl.schema)."""
    from platoonctl.schema import check_checkpoint, check_resume_settings
    from platoonctl.train.common import load_checkpoint

    ck_path = Path(d) / "checkpoint.pt"
    if not ck_path.is_file():
        raise PlatoonctlError(f"resume: {ck_path}: no checkpoint to resume from "
                              "(start a new training without --resume)")
    ck = load_checkpoint(ck_path)
    found = ck.get("algo", "ppo" if "actor" in ck else "unknown")
    if found != algo:
        raise PlatoonctlError(f"resume: {ck_path} is a {found} checkpoint, not {algo}")
    check_checkpoint(ck, ck_path)
    if args is not None:
        check_resume_settings(Path(d), ck, args)


def prepare_training(targs: object, algo: str, out: str | Path | None, *, overwrite: bool,
                     export: str | None = None) -> OutputDir:
    """The output directory of ``train`` (checks --export and a --resume checkpoint first)."""
    if export:
        check_writable_dir(Path(export).parent, "export")
    resume = bool(getattr(targs, "resume", False))
    return prepare(out, default_stem=algo, overwrite=overwrite, resume=resume, resumable=True,
                   check_resume=lambda d: check_training_resumable(d, algo, targs))


def worker_signals() -> None:
    """Pool-worker initializer: SIGTERM raises Interrupted there too (a trainer checkpoints)."""
    import signal

    def handler(signum: int, _frame: object) -> None:
        raise Interrupted(signum)

    signal.signal(signal.SIGTERM, handler)


@contextmanager
def stop_pool_on_interrupt(pool: object) -> Iterator[None]:
    """On SIGINT/SIGTERM in the parent: SIGTERM every worker (each flushes), cancel the rest,
    instead of waiting for the running tasks to finish."""
    try:
        yield
    except KeyboardInterrupt:
        for proc in list((getattr(pool, "_processes", None) or {}).values()):
            if proc.is_alive():
                proc.terminate()
        pool.shutdown(wait=True, cancel_futures=True)  # type: ignore[attr-defined]
        raise
