"""``platoonctl replay`` end to end: a real headless screenshot, the interactive path under Xvfb
(read back through sumo-gui's own FCD output) and bad inputs (one line, exit 2)."""

from __future__ import annotations

import json
import os
import shutil
import sys
from pathlib import Path

import numpy as np
import pytest

from platoonctl.cli import main
from platoonctl.replay.colours import PALETTE
from platoonctl.replay.fcd import read_fcd
from platoonctl.replay.layout import LEGEND_H

pytestmark = pytest.mark.sumo

HAVE_X = bool(os.environ.get("DISPLAY")) or shutil.which("Xvfb") is not None
needs_x = pytest.mark.skipif(not HAVE_X, reason="no DISPLAY and Xvfb is not installed")
GUI = str(Path(sys.executable).parent / "sumo-gui")

#: colour classes on the road at t = 3 s (after the split, see conftest)
EXPECTED_AT_3S = [
    ("leader", "lead"), ("cav", "free"), ("cav", "lead"), ("chv", "member"), ("hv", "member"),
    ("cav", "member"), ("av", "free"), ("chv", "free"), ("hv", "free"),
]  # fmt: skip


def _cli(argv: list[str]) -> int:
    """main() as the shell sees it: argparse's own usage errors exit via SystemExit."""
    try:
        return main(argv)
    except SystemExit as exc:
        return int(exc.code or 0)


def _one_line_error(capsys: pytest.CaptureFixture, code: int) -> str:
    assert code == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("platoonctl replay: error:"), err
    assert "\n" not in err and "Traceback" not in err
    return err


@needs_x
def test_screenshot(run_params: Path, tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    png = tmp_path / "shot.png"
    code = main(
        ["replay", str(run_params), "--screenshot", str(png), "--screenshot-time", "3",
         "--size", "1200x300", "--gui-binary", GUI, "--out-dir", str(tmp_path / "replay")]
    )  # fmt: skip
    out = capsys.readouterr().out
    assert code == 0 and str(png) in out
    from PIL import Image

    with Image.open(png) as im:
        assert im.size == (1200, 300)
        rgb = np.asarray(im.convert("RGB")).astype(np.int16)
    road = rgb[LEGEND_H:, :, :]  # below the legend band
    non_white = np.any(road < 250, axis=-1).mean()
    assert non_white > 0.01, "screenshot is blank"
    flat = road.reshape(-1, 3)
    for fam, role in EXPECTED_AT_3S:
        colour = np.array(PALETTE[fam][role])
        hits = np.all(np.abs(flat - colour) <= 2, axis=1).sum()
        assert hits >= 20, f"{fam}/{role} colour {tuple(colour)} not on the road ({hits} px)"
    # a class that is not on the road at t = 3 s (no AV is in a platoon) must not appear
    absent = np.array(PALETTE["av"]["member"])
    assert np.all(np.abs(flat - absent) <= 2, axis=1).sum() == 0


@needs_x
def test_screenshot_folds_rows_front_first(
    run_params: Path, tmp_path: Path, capsys: pytest.CaptureFixture
) -> None:
    """--rows 2: the road is folded into two rows; the scenario leader (front) is in row 1 at
    the right (driving towards +x), the last vehicles are in row 2."""
    png = tmp_path / "rows.png"
    code = main(
        ["replay", str(run_params), "--screenshot", str(png), "--screenshot-time", "1",
         "--size", "800x300", "--rows", "2", "--gui-binary", GUI,
         "--out-dir", str(tmp_path / "replay")]
    )  # fmt: skip
    assert code == 0
    from PIL import Image

    with Image.open(png) as im:
        assert im.size == (800, 300)
        rgb = np.asarray(im.convert("RGB")).astype(np.int16)
    row_h = (300 - LEGEND_H) // 2
    rows = [rgb[LEGEND_H + i * row_h : LEGEND_H + (i + 1) * row_h] for i in range(2)]

    def hits(img: np.ndarray, fam: str, role: str) -> np.ndarray:
        return np.all(np.abs(img - np.array(PALETTE[fam][role])) <= 2, axis=-1)

    red = [hits(r, "leader", "lead") for r in rows]
    assert red[0].sum() >= 20 and red[1].sum() == 0
    assert np.flatnonzero(red[0].any(axis=0)).min() > 400  # right half of row 1
    # before the split v1 leads a platoon and v8 leads another (dark blue in both rows)
    assert hits(rows[0], "cav", "lead").sum() >= 20 and hits(rows[1], "cav", "lead").sum() >= 20
    assert hits(rows[1], "chv", "free").sum() >= 20  # v7 / v11 at the back
    err = _one_line_error(
        capsys,
        _cli(["replay", str(run_params), "--screenshot", str(png), "--rows", "9",
              "--gui-binary", GUI]),
    )  # fmt: skip
    assert "--rows" in err


@needs_x
def test_interactive_replay_applies_class_changes(
    run_patterns: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The GUI run itself (TraCI-driven, as for a user) writes its FCD: positions are the
    recorded ones and v1 / v2 switch class at the split."""
    from platoonctl.replay.display import xvfb
    from platoonctl.replay.session import ReplayOptions, replay

    gui_fcd = tmp_path / "gui_fcd.xml"
    opts = ReplayOptions(
        run_dir=run_patterns, gui_binary=Path(GUI), delay_ms=0, out_dir=tmp_path / "replay",
        extra_args=("--fcd-output", str(gui_fcd), "--quit-on-end"), wait_for_exit=False,
    )  # fmt: skip
    if os.environ.get("DISPLAY"):
        replay(opts)
    else:
        with xvfb(1800, 1000) as disp:
            monkeypatch.setenv("DISPLAY", disp)
            replay(opts)
    orig, shown = read_fcd(run_patterns / "fcd.xml"), read_fcd(gui_fcd)
    pos = {
        (round(float(orig.times[orig.t_idx[r]]), 2), orig.veh_ids[orig.veh[r]]): orig.x[r]
        for r in range(orig.n_records)
    }
    types: dict[str, list[str]] = {}
    matched = 0
    for r in range(shown.n_records):
        key = (round(float(shown.times[shown.t_idx[r]]), 2), shown.veh_ids[shown.veh[r]])
        if key in pos:
            matched += 1
            assert shown.x[r] == pytest.approx(pos[key], abs=0.01)
        seq = types.setdefault(key[1], [])
        t = shown.vtypes[shown.vtype[r]]
        if not seq or seq[-1] != t:
            seq.append(t)
    assert matched == orig.n_records
    assert types["v1"] == ["pc_cav_lead", "pc_cav_free"]
    assert types["v2"] == ["pc_cav_member", "pc_cav_lead"]
    assert types["v6"] == ["pc_av_free"]


def test_missing_run_dir(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    err = _one_line_error(capsys, main(["replay", str(tmp_path / "nope"), "--gui-binary", GUI]))
    assert "not found" in err


def test_missing_fcd(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    err = _one_line_error(capsys, main(["replay", str(tmp_path), "--gui-binary", GUI]))
    assert "fcd.xml" in err


@pytest.mark.parametrize(
    "damage",
    ["truncate", "garbage", "wrong_root", "no_vehicles", "bad_number"],
)
def test_malformed_fcd(
    run_params: Path, tmp_path: Path, capsys: pytest.CaptureFixture, damage: str
) -> None:
    run = tmp_path / "run"
    shutil.copytree(run_params, run, ignore=shutil.ignore_patterns("replay"))
    fcd = run / "fcd.xml"
    text = fcd.read_text()
    if damage == "truncate":  # what a killed SUMO leaves behind
        fcd.write_text(text[: len(text) // 2])
    elif damage == "garbage":
        fcd.write_text("this is not xml <<<")
    elif damage == "wrong_root":
        fcd.write_text(text.replace("fcd-export", "routes"))
    elif damage == "no_vehicles":
        head = text[: text.index("<timestep")]
        fcd.write_text(head + '<timestep time="0.00"/>\n</fcd-export>\n')
    else:
        fcd.write_text(text.replace('x="', 'x="abc', 1))
    err = _one_line_error(capsys, main(["replay", str(run), "--gui-binary", GUI]))
    assert "fcd.xml" in err


def test_net_not_found(run_params: Path, tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    run = tmp_path / "run"
    shutil.copytree(run_params, run, ignore=shutil.ignore_patterns("replay"))
    (run / "config.json").write_text(json.dumps({"scenario": "/nonexistent/x.sumocfg"}))
    err = _one_line_error(capsys, main(["replay", str(run), "--gui-binary", GUI]))
    assert "config.json" in err
    (run / "config.json").write_text("{not json")
    err = _one_line_error(capsys, main(["replay", str(run), "--gui-binary", GUI]))
    assert "malformed JSON" in err


def test_bad_options(run_params: Path, tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    base = ["replay", str(run_params), "--gui-binary", GUI]
    _one_line_error(capsys, _cli([*base, "--size", "big"]))
    _one_line_error(capsys, _cli([*base, "--begin", "3", "--end", "1"]))
    _one_line_error(capsys, _cli([*base, "--screenshot", str(tmp_path / "a.jpg")]))
    _one_line_error(capsys, _cli([*base, "--gui-binary", str(tmp_path / "no-gui")]))
    err = _one_line_error(
        capsys,
        _cli([*base, "--screenshot", str(tmp_path / "a.png"), "--screenshot-time", "99"]),
    )
    assert "outside" in err


@needs_x
def test_screenshot_from_gzipped_fcd(
    run_patterns: Path, tmp_path: Path, capsys: pytest.CaptureFixture
) -> None:
    import gzip

    run = tmp_path / "run"
    shutil.copytree(run_patterns, run, ignore=shutil.ignore_patterns("replay", "fcd.xml"))
    with open(run_patterns / "fcd.xml", "rb") as src, gzip.open(run / "fcd.xml.gz", "wb") as dst:
        shutil.copyfileobj(src, dst)
    png = tmp_path / "gz.png"
    assert main(["replay", str(run), "--screenshot", str(png), "--gui-binary", GUI]) == 0
    last = float(read_fcd(run_patterns / "fcd.xml").times[-1])
    assert f"t = {last:g} s" in capsys.readouterr().out  # default: the last FCD time
    assert png.stat().st_size > 0


@needs_x
def test_failing_gui_binary(
    run_params: Path, tmp_path: Path, capsys: pytest.CaptureFixture
) -> None:
    fake = tmp_path / "sumo-gui"
    fake.write_text('#!/bin/sh\necho "Error: cannot open display" >&2\nexit 1\n')
    fake.chmod(0o755)
    err = _one_line_error(
        capsys,
        main(["replay", str(run_params), "--screenshot", str(tmp_path / "s.png"),
              "--gui-binary", str(fake), "--out-dir", str(tmp_path / "replay")]),
    )  # fmt: skip
    assert "sumo-gui did not start" in err and "cannot open display" in err
    assert not (tmp_path / "s.png").exists()


def test_no_display_without_screenshot(
    run_params: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture
) -> None:
    monkeypatch.delenv("DISPLAY", raising=False)
    err = _one_line_error(capsys, main(["replay", str(run_params), "--gui-binary", GUI]))
    assert "DISPLAY" in err
