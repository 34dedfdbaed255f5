"""The run loop's StateReader on real libsumo: its derived reads (x += v dt, a = dv/dt) give
SUMO's getter values bit for bit, with or without a sample in the step (issue 19)."""

from __future__ import annotations

import numpy as np
import pytest
from _sumo_helpers import TINY

from platoonctl.sumo.adapter import SumoAdapter
from platoonctl.sumo.runner import StateReader

pytestmark = pytest.mark.sumo


def _bits(a: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray(a, dtype=np.float64).view(np.int64)


def test_derived_reads_are_the_getters(tmp_path) -> None:
    with SumoAdapter() as ad:
        ad.start(["-c", str(TINY / "scenario.sumocfg"), "--step-length", "0.01",
                  "--no-step-log", "true"], tmp_path / "sumo.stderr")
        ad.raw_step()
        ids = list(ad.vehicle_ids())
        ad.set_speed(ids[0], 15.0)  # a braking leader: speeds and accelerations change
        *_, get_speed = ad.hot_path()
        reads = StateReader(ad, get_speed, 10, euler=True)
        for k in range(2, 300):
            ad.raw_step()
            sample = k % 3 == 0  # derived steps with and without a sample
            state = reads.read(k * 10, ids, sample)
            assert state.ids is ids
            full = ad.read_state(ids, with_accel=True)
            assert full.ids == ids
            np.testing.assert_array_equal(_bits(state.pos), _bits(full.pos))
            np.testing.assert_array_equal(_bits(state.speed), _bits(full.speed))
            if sample:
                np.testing.assert_array_equal(_bits(state.accel), _bits(full.accel))
            else:  # only the recorder reads accelerations, and only in a sample
                assert state.accel.shape == (len(ids),) and not state.accel.any()
