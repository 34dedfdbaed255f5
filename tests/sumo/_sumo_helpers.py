from __future__ import annotations

from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
TINY = ROOT / "sumo_scenarios" / "tiny"


def cli(*argv: str) -> int:
    from platoonctl.cli import main

    try:
        return main(list(argv))
    except SystemExit as exc:  # argparse's own usage errors
        return int(exc.code or 0)


def run_fails(capsys, *argv: str, match: str) -> str:
    """``platoonctl run ARGV`` fails with exit 2 and one stderr line (no traceback) that
    contains ``match``; returns that line."""
    rc = cli("run", *argv, "--no-progress")
    err = capsys.readouterr().err
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert rc == 2 and len(lines) == 1 and "Traceback" not in err, err
    assert match in lines[0], lines[0]
    return lines[0]
