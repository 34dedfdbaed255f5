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
