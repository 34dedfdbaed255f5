"""The one formatter of every table a command prints: columns as wide as their widest cell
(header included), text left-aligned, numbers right-aligned, the header aligned as its column,
two spaces between columns.  Cells arrive as strings (each call site formats its own numbers:
digits and units are its business); this module only lines them up.

    >>> print("\\n".join(table(["pattern", "lambda"], [["PA", "+0.120"], ["H", "-1.000"]])))
    pattern  lambda
    PA       +0.120
    H        -1.000
"""

from __future__ import annotations

import math
from collections.abc import Sequence

GAP = "  "
#: how a missing or NaN value is shown (a call site's legend says why it is missing)
MISSING = "-"


def is_numeric(cell: str) -> bool:
    """A cell that reads as a number (with a sign, %, unit suffix or ± part): right-aligned."""
    s = cell.strip()
    if not s or s == MISSING:
        return True  # a missing number sits where the numbers are
    head = s.split()[0].rstrip("%!*")
    try:
        float(head.replace(",", ""))
    except ValueError:
        return False
    return True


def num(value: float | int | None, spec: str = ".3f", missing: str = MISSING) -> str:
    """``format(value, spec)``, or ``missing`` for None / NaN (never ``nan`` or ``+nan``)."""
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return missing
    return format(value, spec)


def _aligns(header: Sequence[str], rows: Sequence[Sequence[str]], align: str | None) -> str:
    if align is not None:
        if len(align) != len(header):
            raise ValueError(f"table: {len(header)} columns, align {align!r}")
        return align
    out = []
    for j in range(len(header)):
        cells = [r[j] for r in rows if j < len(r)]
        out.append(">" if cells and all(is_numeric(c) for c in cells) else "<")
    return "".join(out)


def table(header: Sequence[str], rows: Sequence[Sequence[str]], align: str | None = None,
          indent: str = "") -> list[str]:
    """The lines of an aligned table.  ``align``: one of ``<`` / ``>`` per column (default:
    ``>`` for columns whose every cell is a number, see ``is_numeric``); a header of ``""``
    everywhere prints no header line."""
    rows = [[str(c) for c in r] for r in rows]
    for r in rows:
        if len(r) != len(header):
            raise ValueError(f"table: a row of {len(r)} cells under {len(header)} columns: {r}")
    al = _aligns(header, rows, align)
    widths = [max([len(h), *(len(r[j]) for r in rows)]) for j, h in enumerate(header)]

    def line(cells: Sequence[str]) -> str:
        return (indent + GAP.join(f"{c:{a}{w}}" for c, a, w in zip(cells, al, widths, strict=True))
                ).rstrip()

    out = [line(header)] if any(header) else []
    return out + [line(r) for r in rows]


def pairs(rows: Sequence[tuple[str, str]], indent: str = "  ") -> list[str]:
    """``label  value`` lines, the values in one column after the longest label."""
    return table(["", ""], [[k, v] for k, v in rows], align="<<", indent=indent)


def markdown(header: Sequence[str], rows: Sequence[Sequence[str]],
             align: str | None = None) -> str:
    """A GitHub markdown table, its cells padded to line up in plain text too."""
    rows = [[str(c) for c in r] for r in rows]
    al = _aligns(header, rows, align)
    widths = [max([3, len(h), *(len(r[j]) for r in rows)]) for j, h in enumerate(header)]

    def line(cells: Sequence[str]) -> str:
        return "| " + " | ".join(f"{c:{a}{w}}" for c, a, w in zip(cells, al, widths,
                                                                  strict=True)) + " |"

    rule = "|" + "|".join(("-" * (w + 1) + ":") if a == ">" else ("-" * (w + 2))
                          for a, w in zip(al, widths, strict=True)) + "|"
    return "\n".join([line(header), rule, *(line(r) for r in rows)]) + "\n"
