"""Replay inputs from a real FCD: parsing, colour classes, class changes, replay files.

The FCD comes from a tiny real SUMO run (conftest.make_run); the replay files are checked by
running SUMO's own fcd-replay device on them (no GUI) and reading its FCD output back.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from platoonctl.replay.colours import CLASSES, assign_roles, class_index, road_order
from platoonctl.replay.fcd import read_fcd, subset
from platoonctl.replay.files import net_boundary, type_changes, write_replay_files

from .conftest import SPACING_M, VEHICLES

pytestmark = pytest.mark.sumo

#: expected class of each vehicle before and after v2's switch to cav_CA (see conftest)
BEFORE = {
    "v0": "leader_free", "v1": "cav_lead", "v2": "cav_member", "v3": "chv_member",
    "v4": "hv_member", "v5": "cav_member", "v6": "av_free", "v7": "chv_free",
    "v8": "cav_lead", "v9": "cav_member", "v10": "hv_free", "v11": "chv_free",
}  # fmt: skip
AFTER = dict(BEFORE, v1="cav_free", v2="cav_lead")


def _classes_at(fcd, cls, t: float) -> dict[str, str]:
    k = int(np.argmin(np.abs(fcd.times - t)))
    rows = np.flatnonzero(fcd.t_idx == k)
    return {fcd.veh_ids[fcd.veh[r]]: CLASSES[cls[r]] for r in rows}


def _leader_family_as_role(d: dict[str, str]) -> dict[str, str]:
    # the scenario leader has one colour whatever its role
    return {k: ("leader_free" if v.startswith("leader") else v) for k, v in d.items()}


def _split_time(fcd) -> float:
    v2 = fcd.veh_ids.index("v2")
    rows = np.flatnonzero((fcd.veh == v2) & (np.array(fcd.vtypes)[fcd.vtype] == "cav_CA"))
    return float(fcd.times[fcd.t_idx[rows[0]]])


@pytest.mark.parametrize("run", ["run_params", "run_patterns"])
def test_read_fcd(run: str, request: pytest.FixtureRequest) -> None:
    fcd = read_fcd(request.getfixturevalue(run) / "fcd.xml")
    assert fcd.period() == pytest.approx(0.1)
    assert set(fcd.veh_ids) == {v for v, _ in VEHICLES}
    assert fcd.n_records == len(VEHICLES) * fcd.times.shape[0]
    assert {"leader", "cav_PA", "cav_CA", "hv_H"} <= set(fcd.vtypes)
    has = fcd.has_params()
    assert has.any() == (run == "run_params")
    # road order at t = 0 is the insertion order, front first, 30 m apart
    rows = road_order(fcd, np.flatnonzero(fcd.t_idx == 0))
    assert [fcd.veh_ids[fcd.veh[r]] for r in rows] == [v for v, _ in VEHICLES]
    np.testing.assert_allclose(-np.diff(fcd.pos[rows]), SPACING_M, atol=0.01)


@pytest.mark.parametrize("run", ["run_params", "run_patterns"])
def test_roles_before_and_after_split(run: str, request: pytest.FixtureRequest) -> None:
    fcd = read_fcd(request.getfixturevalue(run) / "fcd.xml")
    roles = assign_roles(fcd)
    split = _split_time(fcd)
    assert _leader_family_as_role(_classes_at(fcd, roles.cls, split - 0.5)) == BEFORE
    assert _leader_family_as_role(_classes_at(fcd, roles.cls, split + 0.5)) == AFTER
    if run == "run_params":  # params are set from the first step on
        assert roles.from_params[1:].all() and not roles.from_params[0]
    else:
        assert not roles.from_params.any()


def test_params_and_patterns_agree(run_params: Path, run_patterns: Path) -> None:
    a = read_fcd(run_params / "fcd.xml")
    b = read_fcd(run_patterns / "fcd.xml")
    ca, cb = assign_roles(a).cls, assign_roles(b).cls
    assert a.n_records == b.n_records
    np.testing.assert_array_equal(ca, cb)


def test_type_changes(run_params: Path) -> None:
    fcd = read_fcd(run_params / "fcd.xml")
    changes = type_changes(fcd, assign_roles(fcd).cls)
    split = _split_time(fcd)
    got = {(c.veh_id, c.type_id) for c in changes}
    assert got == {("v1", "pc_cav_free"), ("v2", "pc_cav_lead")}
    assert all(c.time == pytest.approx(split) for c in changes)


def test_subset_and_window(run_params: Path) -> None:
    fcd = read_fcd(run_params / "fcd.xml")
    win = read_fcd(run_params / "fcd.xml", begin=1.0, end=1.5)
    np.testing.assert_allclose(win.times, [1.0, 1.1, 1.2, 1.3, 1.4, 1.5])
    sub = subset(fcd, 1.0, 1.5)
    np.testing.assert_array_equal(sub.t_idx, win.t_idx)
    np.testing.assert_array_equal(sub.x, win.x)


def test_replay_files_drive_sumo_exactly(run_params: Path, tmp_path: Path) -> None:
    """SUMO's fcd-replay device on our files puts every vehicle on its recorded position and
    gives it the class of its first appearance."""
    fcd = read_fcd(run_params / "fcd.xml")
    cls = assign_roles(fcd).cls
    net = run_params / "scenario" / "net.net.xml"
    assert net_boundary(net)[2] == pytest.approx(2000.0)
    files = write_replay_files(fcd, cls, net, tmp_path / "replay")
    text = files.fcd.read_text()
    assert "platoon=" not in text and 'type="pc_' in text
    out = tmp_path / "out.xml"
    sumo = Path(sys.executable).parent / "sumo"
    subprocess.run(
        [str(sumo), "-c", str(files.sumocfg), "--fcd-output", str(out)],
        check=True, capture_output=True, timeout=60,
    )  # fmt: skip
    back = read_fcd(out)
    orig = {
        (round(float(fcd.times[fcd.t_idx[r]]), 2), fcd.veh_ids[fcd.veh[r]]): (fcd.x[r], cls[r])
        for r in range(fcd.n_records)
    }
    seen = 0
    first_cls = {}
    for r in range(back.n_records):
        key = (round(float(back.times[back.t_idx[r]]), 2), back.veh_ids[back.veh[r]])
        if key not in orig:
            continue
        seen += 1
        assert back.x[r] == pytest.approx(orig[key][0], abs=0.01), key
        first_cls.setdefault(key[1], back.vtypes[back.vtype[r]])
    assert seen == fcd.n_records
    assert first_cls["v1"] == "pc_cav_lead" and first_cls["v6"] == "pc_av_free"
    assert class_index("cav", "lead") == CLASSES.index("cav_lead")
