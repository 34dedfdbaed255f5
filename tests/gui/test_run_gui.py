"""``platoonctl run --gui``: the same co-simulation in sumo-gui over TraCI (under Xvfb), the
vehicles coloured as in the replay, a screenshot at the run's last step."""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from platoonctl.cli import main
from platoonctl.replay.colours import PALETTE

ROOT = Path(__file__).resolve().parents[2]
TINY = ROOT / "sumo_scenarios" / "tiny"
HAVE_X = bool(os.environ.get("DISPLAY")) or shutil.which("Xvfb") is not None
pytestmark = [pytest.mark.sumo,
              pytest.mark.skipif(not HAVE_X, reason="no DISPLAY and Xvfb is not installed")]


def test_run_gui_same_run_coloured_screenshot(tmp_path: Path, capsys) -> None:
    from PIL import Image

    png = tmp_path / "view.png"
    assert main(["run", str(TINY), "--gui", "--gui-screenshot", str(png), "--gui-delay", "1",
                 "--end", "6", "--no-progress", "--out", str(tmp_path / "gui")]) == 0
    assert main(["run", str(TINY), "--end", "6", "--no-progress", "--out",
                 str(tmp_path / "lib")]) == 0
    capsys.readouterr()
    # the same co-simulation as libsumo's
    a = pd.read_parquet(tmp_path / "gui" / "speeds.parquet")
    b = pd.read_parquet(tmp_path / "lib" / "speeds.parquet")
    np.testing.assert_array_equal(a.to_numpy(), b.to_numpy())
    sa, sb = (json.loads((tmp_path / d / "summary.json").read_text()) for d in ("gui", "lib"))
    assert sa["platoons"] == sb["platoons"] and sa["energy"] == sb["energy"]
    assert json.loads((tmp_path / "gui" / "config.json").read_text())["run"]["gui"] is True
    # the screenshot: the replay's size, legend band and colours
    from platoonctl.replay.layout import LEGEND_H, SCREENSHOT_SIZE

    img = Image.open(png).convert("RGB")
    assert img.size == SCREENSHOT_SIZE == (1600, 400)
    band = np.asarray(img)[:LEGEND_H].reshape(-1, 3)
    band_colours = {tuple(int(c) for c in px) for px in np.unique(band, axis=0)}
    for fam in ("cav", "chv", "av", "hv"):  # the legend's swatches: every type x role
        assert set(PALETTE[fam].values()) <= band_colours, fam
    road = np.asarray(img)[LEGEND_H:].reshape(-1, 3)
    car_px = np.count_nonzero((road != 255).any(axis=1) & (road != 0).any(axis=1))
    assert car_px > 2000, f"vehicles cover only {car_px} px"  # not dash-sized
    im = road
    colours = {tuple(int(c) for c in px) for px in np.unique(im, axis=0)}
    assert PALETTE["leader"]["lead"] in colours  # the disturbance vehicle
    cav = set(PALETTE["cav"].values())
    assert colours & cav, "no CAV colour in the screenshot"


def test_gui_options_need_gui(capsys) -> None:
    assert main(["run", str(TINY), "--gui-delay", "5", "--no-progress"]) == 2
    assert "need --gui" in capsys.readouterr().err


def test_replay_of_a_road_that_emptied_with_trucks(tmp_path: Path, capsys) -> None:
    """The default screenshot time is the last time with vehicles (the FCD ends with an empty
    timestep once the road emptied); trucks are drawn with their vType's 12 m and vClass."""
    import re

    trucks = ROOT / "tests" / "sumo" / "data" / "trucks"
    run = tmp_path / "run"
    assert main(["run", str(trucks / "trucks.sumocfg"), "--type-map", f"@{trucks / 'types.toml'}",
                 "--end", "900", "--no-progress", "--out", str(run)]) == 0
    s = json.loads((run / "summary.json").read_text())
    assert s["end_reason"] == "network_empty"
    last_with = s["vehicles"]["last_sample_with_vehicles_s"]
    assert last_with < s["simulated_until_s"]
    capsys.readouterr()
    png = tmp_path / "shot.png"
    assert main(["replay", str(run), "--screenshot", str(png)]) == 0
    out = capsys.readouterr().out
    t_shot = float(re.search(r"t = ([\d.]+) s", out).group(1))
    assert abs(t_shot - last_with) <= 0.1 + 1e-9 and png.stat().st_size > 0
    types = (run / "replay" / "types.add.xml").read_text()
    truck_types = re.findall(r'<vType id="(pc_\w+~g\d+)"[^>]*length="12"[^>]*vClass="truck"', types)
    assert truck_types
    fcd = (run / "replay" / "fcd_replay.xml").read_text()
    assert any(f'type="{t}"' in fcd for t in truck_types)  # a truck on the road then
