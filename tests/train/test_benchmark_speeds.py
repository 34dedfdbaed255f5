"""The benchmark and the training validation visit every 0.1 m/s of a trained v_e range, and
the benchmark names its worst v_e x mix cell (issue 26, part 2)."""

from __future__ import annotations

import numpy as np
import pytest

from platoonctl.core.speeds import VeSpec
from platoonctl.train import benchmark as bm


@pytest.mark.parametrize(("spec", "want"), [
    (VeSpec(20.87), [20.87]),
    (VeSpec(20.0, 20.5, 0.05), [20.0, 20.1, 20.2, 20.3, 20.4, 20.5]),
    (VeSpec(20.0, 20.25, 0.05), [20.0, 20.1, 20.2, 20.25]),  # hi always visited
])
def test_visited_speeds(spec, want):
    assert spec.visited() == pytest.approx(want, abs=1e-9)


def test_sweep_covers_the_zone_where_the_sumo_baseline_crosses_zero():
    v = bm.sweep_speeds(VeSpec(20.0, 21.5, 0.05))
    assert len(v) == 16 and max(np.diff(v)) <= 0.1 + 1e-9
    for zone in (21.0, 21.1, 21.2, 21.3):
        assert min(abs(x - zone) for x in v) < 1e-9
    # a one-speed policy: the generalists' grid and its own speed
    assert 20.87 in bm.sweep_speeds(VeSpec(20.87)) and 21.2 in bm.sweep_speeds(None)


def _rows(cells: str) -> list[dict]:
    """'v bin drl oracle pen; ...' -> summary rows of the three methods (PS2 reward 0)."""
    rows = []
    for cell in cells.split(";"):
        v, label, drl, orc, pen = cell.split()
        for m, r, p in (("drl", drl, pen), ("oracle", orc, "0"), ("ps2", "0", "0")):
            rows.append({"v_ref": float(v), "kind": "paper", "bin": label, "method": m,
                         "n": 10, "reward": float(r), "penalty_rate": float(p)})
    return rows


@pytest.mark.parametrize(("cells", "want"), [
    ("20.0 p=0.25 4 5 0; 21.2 p=0.25 1 5 0.5; 21.5 p=0.45 3 4 0", (21.2, "p=0.25")),
    # a cell where the oracle gains < 0.1 points has no share: never the worst
    ("20.0 p=0.25 4 5 0; 21.2 p=0.05 -3 0.05 1", (20.0, "p=0.25")),
    # equal shares: the more penalised cell
    ("20.0 p=0.25 2 4 0; 21.0 p=0.10 1 2 0.2", (21.0, "p=0.10")),
])
def test_worst_cell(cells, want):
    w = bm.worst_cell(_rows(cells))
    assert (w["v_e"], w["bin"]) == want


def test_no_worst_cell_without_oracle_gain():
    assert bm.worst_cell(_rows("20.0 p=0.25 0 0.01 0")) is None


def test_training_validation_visits_every_speed_of_its_range(tmp_path):
    from platoonctl.train import ppo

    args = ppo.Args(out=str(tmp_path), n_vehicles=20, mix="general", v_e_range=(20.0, 21.5),
                    obs_version=2, val_episodes=40, progress=False, plot=False)
    val = ppo._validation_set(args, args.env_config())
    assert sorted(set(np.round(val.v, 6))) == pytest.approx(VeSpec(20.0, 21.5, 0.05).visited())
