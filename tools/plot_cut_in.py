"""The cut-in picture (docs/img/cut_in.png) from a run of sumo_scenarios/cut_in.

    platoonctl run sumo_scenarios/cut_in --out /tmp/cut_in
    python tools/plot_cut_in.py /tmp/cut_in docs/img/cut_in.png

Reads the run's fcd.xml (positions, speeds, lanes and the controller's platoon params): top,
the bumper gap of the vehicle behind the cut-in (cav4) to the vehicle ahead of it in its lane
and its time gap; bottom, the platoon cav4 is in (its leader) and its pattern over time.
"""

from __future__ import annotations

import sys
import xml.etree.ElementTree as ET
from pathlib import Path


def read(fcd: Path, ids: set[str]) -> dict[str, list[tuple]]:
    out: dict[str, list[tuple]] = {v: [] for v in ids}
    for _ev, el in ET.iterparse(fcd, events=("end",)):
        if el.tag != "timestep":
            continue
        t = float(el.get("time"))
        for v in el.iter("vehicle"):
            vid = v.get("id")
            if vid in out:
                out[vid].append((t, float(v.get("pos")), float(v.get("speed")), v.get("lane"),
                                 v.get("platoon", ""), v.get("pattern", "")))
        el.clear()
    return out


def main(run: str, png: str, follower: str = "cav4", ahead: str = "cav3",
         intruder: str = "hv") -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    from platoonctl import atomic

    d = read(Path(run) / "fcd.xml", {follower, ahead, intruder})
    f = np.array([(r[0], r[1], r[2]) for r in d[follower]])
    a = {r[0]: r for r in d[ahead]}
    h = {r[0]: r for r in d[intruder]}
    lane_f = d[follower][0][3]
    t, gap, tgap, leader, pat = [], [], [], [], []
    for (tt, x, v), r in zip(f, d[follower], strict=True):
        front = h.get(tt) if tt in h and h[tt][3] == lane_f and h[tt][1] > x else a.get(tt)
        if front is None:
            continue
        t.append(tt)
        gap.append(front[1] - x - 5.0)
        tgap.append((front[1] - x - 5.0) / max(v, 0.1))
        leader.append(r[4] or "-")
        pat.append(r[5] or "-")
    t_cut = next((tt for tt in sorted(h) if h[tt][3] == lane_f), None)
    fig, ax = plt.subplots(3, 1, figsize=(8, 7.5), sharex=True)
    ax[0].plot(t, gap, color="C0")
    ax[0].set_ylabel(f"{follower}: gap to the\nvehicle ahead [m]")
    ax[1].plot(t, tgap, color="C1")
    ax[1].set_ylabel("time gap [s]")
    names = sorted(set(leader))
    ax[2].plot(t, [names.index(x) for x in leader], drawstyle="steps-post", color="C2",
               label="platoon (leader id)")
    ax[2].set_yticks(range(len(names)), names)
    ax2 = ax[2].twinx()
    pnames = sorted(set(pat))
    ax2.plot(t, [pnames.index(x) for x in pat], drawstyle="steps-post", color="C3", ls="--",
             label="pattern")
    ax2.set_yticks(range(len(pnames)), pnames)
    ax[2].set_ylabel(f"{follower}'s platoon")
    ax2.set_ylabel("pattern (dashed)")
    for x in ax:
        if t_cut is not None:
            x.axvline(t_cut, color="k", lw=0.8, ls=":")
    ax[0].set_title(f"cut-in of {intruder} between {ahead} and {follower} at "
                    f"{t_cut:g} s" if t_cut is not None else "cut-in")
    ax[2].set_xlabel("time [s]")
    fig.tight_layout()
    atomic.save_figure(fig, png, dpi=110)


if __name__ == "__main__":
    main(*sys.argv[1:3])
