"""Markdown tables of a ``platoonctl evaluate --mix-sweep --out DIR`` run (docs/training.md §6).

    python tools/generalist_table.py DIR [DIR_OF_ANOTHER_POLICY ...]

One row per v_e and mix bin (then per v_e and family / Dirichlet, per v_e, overall): the DRL's
mean reward, PS2's (0), the oracle's, the DRL's share of the oracle's gain, its penalised share
and its capacity / G_h change; with a second directory, its DRL reward beside it.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path


def rows(d: Path) -> dict[tuple, dict[str, dict]]:
    doc = json.loads((d / "evaluation.json").read_text())
    out: dict[tuple, dict[str, dict]] = {}
    for g in ("cell", "kind", "v_ref", "all"):
        for r in doc["groups"][g]:
            out.setdefault((g, r["v_ref"], r["kind"], r["bin"]), {})[r["method"]] = r
    return out


def main(dirs: list[str]) -> None:
    base = rows(Path(dirs[0]))
    others = [rows(Path(x)) for x in dirs[1:]]
    extra = "".join(f" | DRL ({Path(x).name})" for x in dirs[1:])
    print(f"| v_e | bin | n | DRL reward{extra} | oracle | % of oracle | DRL penalised | "
          "DRL capacity % | DRL G_h % |")
    print("|---|---|---|---|" + "---|" * len(others) + "---|---|---|---|---|")
    for key, m in base.items():
        g, v, kind, label = key
        d, o = m["drl"], m.get("oracle")
        name = label if g == "cell" else (f"**{kind}, all**" if g == "kind" else "**all**")
        share = d.get("share_of_oracle_gain")
        sh = f"{share * 100:.1f} %" if share is not None else "–"
        oth = "".join(f" | {x[key]['drl']['reward']:+.3f}" for x in others if key in x)
        vs = v if isinstance(v, str) else f"{v:g}"
        print(f"| {vs} | {name} | {d['n']} | {d['reward']:+.3f}{oth} | "
              f"{(o['reward'] if o else float('nan')):+.3f} | {sh} | "
              f"{d['penalty_rate'] * 100:.2f} % | {d['r_capacity']:+.2f} | {d['r_stability']:+.2f} |")


if __name__ == "__main__":
    main(sys.argv[1:])
