"""The operating speed told to contextual policies and the oracle (core.speeds.OperatingSpeed):
the front vehicle's speed, a new value once held for hold_s; a braking front is not told."""

from __future__ import annotations

import pytest

from platoonctl.core.speeds import OperatingSpeed, SpeedState


def _told(fronts: str, hold_s: float = 3.0, dt: float = 1.0) -> list[float]:
    """'20 20 18 18 18 18 20' (the front's speed each round, dt apart) -> the told v_e."""
    rule, st = OperatingSpeed(hold_s), SpeedState()
    return [rule.next(float(v), k * dt, st) for k, v in enumerate(fronts.split())]


@pytest.mark.parametrize(("fronts", "want"), [
    ("20 20 20", "20 20 20"),  # first round: at once
    ("20 17 15 17 19 20 20", "20 20 20 20 20 20 20"),  # a braking front: never told
    ("20 21 21 21 21 21", "20 20 20 20 21 21"),  # a new cruising speed: told after 3 s
    ("20 21 22 21 22 21", "20 20 20 20 20 20"),  # no speed held: the last one stays
])
def test_told_v_e(fronts, want):
    assert _told(fronts) == [float(x) for x in want.split()]


def test_held_rounds_counts_rounds_told_another_speed_than_the_front():
    rule, st = OperatingSpeed(10.0), SpeedState()
    for k, v in enumerate((20.0, 19.0, 18.0, 20.0)):
        rule.next(v, float(k), st)
    assert st.held_rounds == 2 and st.v_e == 20.0


def test_a_negative_hold_is_refused():
    with pytest.raises(ValueError, match="v_e hold"):
        OperatingSpeed(-1.0)
