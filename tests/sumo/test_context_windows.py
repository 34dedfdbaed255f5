"""The controller answers a contextual round from the last observations when v_e and the local
mix windows (``mix_windows``) repeat: the windows and the types alone fix the local mix."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from platoonctl.core import build_topology
from platoonctl.core.observation import mix_windows, type_csum
from platoonctl.policy.base import resolve_policy
from platoonctl.sumo.decision import observe, observe_again


@settings(max_examples=80, deadline=None)
@given(st.integers(1, 40).flatmap(lambda n: st.tuples(
    st.lists(st.integers(0, 3), min_size=n, max_size=n),
    st.lists(st.floats(0.0, 120.0), min_size=n, max_size=n),
    st.lists(st.floats(-5.0, 5.0), min_size=n, max_size=n),
    st.lists(st.integers(0, 1), min_size=n, max_size=n),
    st.floats(5.0, 30.0), st.sampled_from([0.0, 50.0, 300.0]))))
def test_same_windows_same_observations(case: tuple) -> None:
    types_l, spacing_l, moves_l, acts_l, v, R = case
    pol = resolve_policy("drl", "sumo")
    types = np.array(types_l, dtype=np.int8)
    topo = build_topology(types, np.array(acts_l, dtype=np.int8))
    a = np.array(spacing_l)
    b = np.maximum(a + np.array(moves_l), 0.0)  # the road a round later
    last = observe(types, topo, pol, a, R, v)
    csum = type_csum(types)
    wa, wb = mix_windows(a, R), mix_windows(b, R)
    # with its windows given, the rebuild is the one observe_again makes without them
    again = observe_again(last, csum, b, R, v, wb)
    assert np.array_equal(again, observe_again(last, csum, b, R, v))
    assert np.array_equal(again, observe(types, topo, pol, b, R, v))
    if np.array_equal(wa[0], wb[0]) and np.array_equal(wa[1], wb[1]):
        assert np.array_equal(again, last)  # what the controller relies on
