"""The output folder of ``train`` and its ``--resume`` checks: the folder holds a loadable
checkpoint of the same algorithm whose settings and actor shape match the resumed run's.

Training's side of ``platoonctl.outdir`` (which stays a general output-folder module that
knows nothing of training): ``outdir.prepare`` calls ``check_resume`` before any work.
"""

from __future__ import annotations

from pathlib import Path

from platoonctl.errors import PlatoonctlError
from platoonctl.outdir import OutputDir, check_writable_dir, prepare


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
