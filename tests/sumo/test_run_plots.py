"""A run's pictures (platoonctl/run_plots.py): `run` draws time_space.png and speeds.png from
its own tables unless --no-plots, `platoonctl plot RUN_DIR` draws them again; roles.parquet
agrees with the roles the replay reads from the FCD's params."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest
from _sumo_helpers import TINY, cli

from platoonctl.replay.colours import FAMILIES, PALETTE, ROLES, assign_roles
from platoonctl.replay.fcd import read_fcd
from platoonctl.run_plots import PICTURES, colour_runs, stride
from platoonctl.sumo.recorder import ABSENT_ROLE, ROLE_CODES

pytestmark = pytest.mark.sumo
SIZES = {"time_space.png": (1600, 900), "speeds.png": (1600, 600)}


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("plots") / "run"
    assert cli("run", str(TINY), "--no-progress", "--out", str(out)) == 0
    return out


def _colours(png: Path) -> set[tuple[int, int, int]]:
    from PIL import Image

    with Image.open(png) as im:
        assert im.size == SIZES[png.name]
        px = np.asarray(im.convert("RGB")).reshape(-1, 3)
    return {tuple(int(c) for c in p) for p in np.unique(px, axis=0)}


def test_run_draws_its_pictures(tiny_run: Path, capsys) -> None:
    for name in PICTURES:
        colours = _colours(tiny_run / name)
        assert len(colours) > 20 and colours != {(255, 255, 255)}, name
        assert PALETTE["leader"]["lead"] in colours, name  # the disturbance vehicle, red
    ts = _colours(tiny_run / "time_space.png")
    # tiny's PS2 run forms one platoon of 9 behind the leader: members in their type's colour
    assert PALETTE["cav"]["member"] in ts and PALETTE["chv"]["member"] in ts


def test_plot_redraws_them_elsewhere(tiny_run: Path, tmp_path: Path, capsys) -> None:
    assert cli("plot", str(tiny_run), "--out", str(tmp_path)) == 0
    out = capsys.readouterr().out
    assert out.startswith("pictures: ") and "s)" in out
    for name in PICTURES:
        assert _colours(tmp_path / name) == _colours(tiny_run / name)  # same tables, same PNG


def test_no_plots(tmp_path: Path, capsys) -> None:
    out = tmp_path / "run"
    assert cli("run", str(TINY), "--end", "5", "--no-progress", "--no-plots", "--out",
               str(out)) == 0
    assert "pictures:" not in capsys.readouterr().out
    assert not any((out / name).exists() for name in PICTURES)
    assert (out / "roles.parquet").is_file()  # `platoonctl plot` can draw them later


@pytest.mark.parametrize(("make", "match"), [
    (lambda p: p / "missing", "run directory not found"),
    (lambda p: (p / "f.txt").write_text("x") and p / "f.txt", "not a directory"),
    (lambda p: p, "no positions.parquet"),
])
def test_plot_bad_input(tmp_path: Path, capsys, make, match: str) -> None:
    assert cli("plot", str(make(tmp_path))) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("platoonctl plot: error: ") and match in err[0]


def test_roles_table_agrees_with_the_fcd(tiny_run: Path) -> None:
    """roles.parquet (the recorder, from the topology) = the replay's roles (the FCD's z
    params) for every vehicle record at a sampled time, except the disturbance vehicle, which
    carries no z param (the replay draws it red whatever its role)."""
    fcd = read_fcd(tiny_run / "fcd.xml")
    r = assign_roles(fcd)
    table = pq.ParquetFile(tiny_run / "roles.parquet").read()
    t = table.column(0).to_numpy()
    ids = table.column_names[1:]
    R = np.column_stack([table.column(j + 1).to_numpy() for j in range(len(ids))])
    assert set(np.unique(R).tolist()) <= {ABSENT_ROLE, *ROLE_CODES.values()}
    code = np.array([ROLE_CODES[role] for role in ROLES])
    col = {v: j for j, v in enumerate(ids)}
    rec_t = fcd.times[fcd.t_idx]
    k = np.clip(np.searchsorted(t, rec_t - 1e-6), 0, len(t) - 1)
    sampled = np.abs(t[k] - rec_t) < 1e-6
    not_leader = r.family != FAMILIES.index("leader")
    use = sampled & not_leader
    assert use.sum() > 5000
    cols = np.array([col[fcd.veh_ids[v]] for v in fcd.veh])
    np.testing.assert_array_equal(R[k[use], cols[use]], code[r.role[use]])
    assert (R[k[use], cols[use]] == ROLE_CODES["member"]).mean() > 0.5  # the platoon formed


@pytest.mark.parametrize(("cls", "want"), [
    ([0, 0, 0, 0], {0: [[0, 3]]}),
    ([0, 0, 1, 1], {0: [[0, 2]], 1: [[2, 3]]}),  # the first stretch ends on the next's start
    ([-1, 2, 2, -1, 2, 2], {2: [[1, 2], [4, 5]]}),  # absent: a gap, not a line
    ([-1, 3, -1], {}),  # one sample: nothing to draw
])
def test_colour_runs(cls: list[int], want: dict[int, list[list[int]]]) -> None:
    t = np.arange(len(cls), dtype=np.float64)
    got = colour_runs(t, t * 10, np.array(cls))
    assert {c: [[int(a[0, 0]), int(a[-1, 0])] for a in lines] for c, lines in got.items()} == want


@pytest.mark.parametrize(("n", "px", "want"), [(90_000, 1248, 73), (600, 1248, 1), (1249, 1248, 2)])
def test_stride_one_sample_per_pixel(n: int, px: float, want: int) -> None:
    assert stride(n, px) == want


def test_plot_of_a_run_without_roles(tiny_run: Path, tmp_path: Path, capsys) -> None:
    """A run directory written before roles.parquet / vehicles.parquet existed: drawn by type
    'not recorded' (the disturbance vehicle still red), not refused."""
    import shutil

    old = tmp_path / "old"
    shutil.copytree(tiny_run, old)
    for name in ("roles.parquet", "vehicles.parquet", *PICTURES):
        (old / name).unlink()
    assert cli("plot", str(old)) == 0
    ts = _colours(old / "time_space.png")
    assert PALETTE["other"]["free"] in ts and PALETTE["leader"]["lead"] in ts
    assert PALETTE["cav"]["member"] not in ts
