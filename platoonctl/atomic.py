"""Every file the project writes appears whole or not at all: one place for temp + replace.

``replacing(target)`` is the core: it yields a unique temp path in the target's folder, and
when the body succeeds it fsyncs the file, ``os.replace``s it onto the target and fsyncs the
folder; on any failure (an exception, KeyboardInterrupt) the temp file is removed and the
error re-raised, so the old target stays untouched.  The writers below (text, bytes, JSON,
CSV, parquet, matplotlib figures, torch objects) are thin layers over it.

Errors: an ``OSError`` of the write (a full or read-only disk) is re-raised naming the
*target*, not the temp file, so the CLI's one-line error points at the file the user asked
for.  Missing parent folders are created.

``publish_dir(work, final, overwrite=...)`` is the directory counterpart: a finished work
folder takes the place of ``final``, an old ``final`` is moved aside first and restored if
the move fails.

Bottom layer: only the stdlib at import time; pandas/pyarrow/matplotlib/torch are imported by
the caller's objects or lazily (``torch_save``), so ``platoonctl run`` loads none of them.
"""

from __future__ import annotations

import errno
import json
import os
import secrets
import shutil
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

#: ``open`` mode of a new temp file before the umask: what a plain ``open(path, "w")`` gives
#: (``tempfile.mkstemp`` would make it 0600, unreadable for the group a result is shared with)
_FILE_MODE = 0o666


def _reserve(target: Path) -> Path:
    """Create an empty, uniquely named temp file beside ``target`` (O_EXCL: two writers of
    one target never share a temp file)."""
    while True:
        tmp = target.with_name(f".{target.name}.{os.getpid()}.{secrets.token_hex(4)}.tmp")
        try:
            fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, _FILE_MODE)
        except FileExistsError:
            continue
        os.close(fd)
        return tmp


def _fsync_path(path: Path, flags: int = os.O_RDONLY) -> None:
    """fsync through a fresh descriptor: the writer (savefig, to_parquet, ...) opened and
    closed its own, and fsync flushes the file's pages whichever descriptor asks."""
    fd = os.open(path, flags)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def _fsync_dir(folder: Path) -> None:
    """Make the rename itself durable; best effort (some file systems refuse a folder fsync)."""
    try:
        _fsync_path(folder, os.O_RDONLY | getattr(os, "O_DIRECTORY", 0))
    except OSError:
        pass


def _naming(exc: OSError, target: Path, tmp: Path) -> OSError:
    """``exc`` with ``target`` as its file when it named nothing or only the temp file."""
    if exc.filename is not None and str(exc.filename) != str(tmp):
        return exc
    return OSError(exc.errno, exc.strerror, str(target))


@contextmanager
def replacing(target: Path | str) -> Iterator[Path]:
    """Yield a temp path to write; on success it becomes ``target`` atomically."""
    target = Path(target)
    target.parent.mkdir(parents=True, exist_ok=True)
    tmp = _reserve(target)
    try:
        yield tmp
        _fsync_path(tmp)
        os.replace(tmp, target)
    except OSError as exc:
        tmp.unlink(missing_ok=True)
        named = _naming(exc, target, tmp)
        if named is exc:
            raise
        raise named from None
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    _fsync_dir(target.parent)


def write_bytes(path: Path | str, data: bytes | bytearray | memoryview) -> None:
    with replacing(path) as tmp, open(tmp, "wb") as f:
        f.write(data)


def write_text(path: Path | str, text: str, *, encoding: str | None = None,
               newline: str | None = None) -> None:
    """As ``Path.write_text`` (same default encoding and newline handling), atomically."""
    with replacing(path) as tmp, open(tmp, "w", encoding=encoding, newline=newline) as f:
        f.write(text)


def write_json(path: Path | str, obj: Any, *, indent: int | None = 2, sort_keys: bool = False,
               ensure_ascii: bool = True, allow_nan: bool = True,
               default: Callable[[Any], Any] | None = None, end: str = "\n") -> None:
    """``json.dumps(obj, ...) + end``: the options are json's own, ``end=""`` for no trailing
    newline, so every existing file's bytes can be reproduced."""
    write_text(path, json.dumps(obj, indent=indent, sort_keys=sort_keys,
                                ensure_ascii=ensure_ascii, allow_nan=allow_nan,
                                default=default) + end)


def write_csv(path: Path | str, df: Any, **to_csv: Any) -> None:
    """A pandas DataFrame as ``df.to_csv(**to_csv)`` text (e.g. ``index=False``)."""
    write_text(path, df.to_csv(**to_csv))


def write_parquet(path: Path | str, data: Any, **options: Any) -> None:
    """A pandas DataFrame (``to_parquet``) or a pyarrow Table (``pq.write_table``)."""
    with replacing(path) as tmp:
        if hasattr(data, "to_parquet"):
            data.to_parquet(tmp, **options)
        else:
            import pyarrow.parquet as pq

            pq.write_table(data, tmp, **options)


def save_figure(fig: Any, path: Path | str, **savefig: Any) -> None:
    """``fig.savefig(path, **savefig)``; the format comes from ``path``'s suffix as it would
    without the temp name (matplotlib reads it from the file name it is given)."""
    path = Path(path)
    savefig.setdefault("format", path.suffix.lstrip(".") or None)
    with replacing(path) as tmp:
        fig.savefig(tmp, **savefig)


def torch_save(obj: Any, path: Path | str) -> None:
    """``torch.save`` through memory, then ``write_bytes``: a full or read-only disk is an
    OSError naming ``path`` (torch's own file writer reports it as an opaque RuntimeError)."""
    import io

    import torch

    buf = io.BytesIO()
    torch.save(obj, buf)
    write_bytes(path, buf.getbuffer())


def publish_dir(work: Path | str, final: Path | str, *, overwrite: bool) -> Path:
    """Rename the finished folder ``work`` to ``final``.

    An absent or empty ``final`` is simply replaced.  A non-empty one is a FileExistsError
    unless ``overwrite``; then it is moved aside, ``work`` takes its place and the old one is
    deleted -- or put back if that rename fails, so ``final`` is never lost."""
    work, final = Path(work), Path(final)
    if final.is_dir() and any(final.iterdir()):
        if not overwrite:
            raise FileExistsError(errno.EEXIST, "exists and is not empty", str(final))
        old = final.with_name(f".{final.name}.old-{secrets.token_hex(3)}")
        os.rename(final, old)
        try:
            os.rename(work, final)
        except OSError:
            os.rename(old, final)
            raise
        shutil.rmtree(old, ignore_errors=True)
    else:  # absent or empty: rename replaces an empty directory
        os.replace(work, final)
    return final
