"""Pure parts of the replay (no SUMO): vType parsing, role reconstruction, framing, cropping."""

from __future__ import annotations

import pytest

from platoonctl.errors import PlatoonctlError
from platoonctl.replay.colours import CLASSES, PALETTE, _roles_from_patterns, parse_vtype
from platoonctl.replay.fcd import FcdError, read_fcd
from platoonctl.replay.image import crop_box
from platoonctl.replay.layout import LEGEND_H, TARGET_M_PER_PX, screenshot_layout


def test_parse_vtype() -> None:
    assert parse_vtype("cav_PA") == ("cav", "PA")
    assert parse_vtype("cav_PA@v3") == ("cav", "PA")  # SUMO's private copy after setTau
    assert parse_vtype("CHV_ch") == ("chv", "CH")
    assert parse_vtype("hv") == ("hv", None)
    assert parse_vtype("leader") == ("leader", None)
    assert parse_vtype("bus_1") == ("other", None)


def test_palette_distinct() -> None:
    colours = {PALETTE[c.split("_")[0]][c.split("_")[1]] for c in CLASSES if "leader" not in c}
    assert len(colours) == len(CLASSES) - 3  # every non-leader class has its own colour


def _roles(seq: str) -> str:
    """'cav_A chv_PH ...' -> 'LMF...' (Lead, Member, Free)."""
    parsed = [parse_vtype(s) for s in seq.split()]
    inp, linked = _roles_from_patterns([f for f, _ in parsed], [p for _, p in parsed])
    return "".join(
        "M" if i and k else ("L" if i else "F") for i, k in zip(inp, linked, strict=True)
    )


def test_roles_from_patterns() -> None:
    # PS1: CAV leads, CAV + CHV follow; an H ends it; CA starts nothing by itself
    assert _roles("leader cav_A cav_PA chv_PH hv_H cav_CA av_A") == "FLMMFFF"
    # PS2 two-H bridge CAV-H-H-CAV: the bridged H vehicles are members
    assert _roles("hv_H cav_A hv_H av_A cav_PA chv_H") == "FLMMMF"
    # a platoon right behind another: the CA vehicle leads the second one
    assert _roles("cav_A cav_PA cav_CA chv_PH") == "LMLM"
    # CH / CA followers and A / H patterns never join the vehicle ahead
    assert _roles("chv_H chv_CH cav_CA av_A") == "FFFF"


def test_layout_rows_and_scale(tmp_path) -> None:
    # 100 vehicles 40 m apart along x (a real FCD layout, written by hand only for framing)
    n = 100
    lines = ["<fcd-export>", '<timestep time="0.00">']
    for i in range(n):
        x = 5000.0 - 40.0 * i
        lines.append(f'<vehicle id="v{i}" x="{x}" y="-1.6" type="hv_H" pos="{x}" lane="e_0"/>')
    lines += ["</timestep>", "</fcd-export>"]
    p = tmp_path / "fcd.xml"
    p.write_text("\n".join(lines))
    fcd = read_fcd(p)
    lay = screenshot_layout(fcd, 0, (1600, 400))
    width = lay.strip.xmax - lay.strip.xmin
    assert lay.rows == 5 and width / (lay.rows * 1600) <= TARGET_M_PER_PX
    assert lay.row_h == (400 - LEGEND_H) // 5
    assert lay.front_at_max_x
    a, b = lay.segment_x(0)
    assert b == pytest.approx(lay.strip.xmax) and a < 5000.0 < b  # row 1 holds the front
    # aspect of the strip = aspect of the canvas, so the capture is 1:1
    h_m = lay.strip.ymax - lay.strip.ymin
    assert width / h_m == pytest.approx(lay.canvas[0] / lay.canvas[1])
    one = screenshot_layout(fcd, 0, (1600, 400), view_width_m=500.0)
    assert one.rows == 1 and one.strip.xmax > 5000.0 > one.strip.xmax - 600.0
    with pytest.raises(PlatoonctlError, match="rows"):
        screenshot_layout(fcd, 0, (1600, 400), rows=20)


def test_crop_box() -> None:
    # visible 0..100 m x 0..50 m on 200 x 100 px: world y up, image y down
    assert crop_box((0, 0, 100, 50), (25, 10, 75, 40), 200, 100) == (50, 20, 150, 80)
    assert crop_box((0, 0, 100, 50), (-10, -10, 110, 60), 200, 100) == (0, 0, 200, 100)


def test_fcd_parser_errors(tmp_path) -> None:
    p = tmp_path / "f.xml"
    with pytest.raises(FcdError, match="not found"):
        read_fcd(p)
    p.write_text("")
    with pytest.raises(FcdError):
        read_fcd(p)
    p.write_text(
        '<fcd-export><timestep time="1"><vehicle id="a" y="0" type="t"/></timestep></fcd-export>'
    )
    with pytest.raises(FcdError, match="'x'"):
        read_fcd(p)
    p.write_text('<fcd-export><timestep time="2"/><timestep time="1"/></fcd-export>')
    with pytest.raises(FcdError, match="time order"):
        read_fcd(p)
    p.write_text(
        '<fcd-export><timestep time="1"><vehicle id="a" x="inf" y="0" type="t"/></timestep></fcd-export>'
    )
    with pytest.raises(FcdError, match="not finite"):
        read_fcd(p)
