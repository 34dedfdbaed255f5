"""Regressions for bugs found in the core while writing its tests."""

from __future__ import annotations

import warnings

import numpy as np

from platoonctl.core import TopologyConfig, build_topology, observe, parse_types, sequence_metrics


def test_infinite_spacing_breaks_only_its_own_join() -> None:
    # was: cumsum differences turned every distance behind an inf into inf - inf = NaN,
    # so nobody behind a vehicle with no measured leader could ever join again
    topo = build_topology(parse_types("CAV CAV CAV CAV CAV"), spacing_m=[0, 10, np.inf, 10, 10])
    assert topo.platoon_id.tolist() == [0, 0, 2, 2, 2]


def test_range_tie_does_not_depend_on_position_along_the_road() -> None:
    # was: the distance f -> e was cum[e] - cum[f], whose rounding depends on how far down
    # the road the pair is, so a pair exactly at the range joined or not by position
    # (about 237 of these 300 identical CHV AV CAV groups joined).
    v = 21.3
    d = v * 1.4 + v * 0.6  # AV keeps 1.4 s, the joining CAV 0.6 s (PA); CHV is f
    types = parse_types("CHV AV CAV HV HV HV " * 300)
    topo = build_topology(types, config=TopologyConfig(comm_range_m=d), v_e=v)
    assert not topo.joined.any()  # distance == range is out of range (strict <)
    above = float(np.nextafter(d, np.inf))
    topo = build_topology(types, config=TopologyConfig(comm_range_m=above), v_e=v)
    assert topo.joined[2::6].all()


def test_empty_sequences_give_empty_results_without_warnings() -> None:
    # was: IndexError for N = 0 and a divide-by-zero RuntimeWarning in the capacity
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        for shape in [(1, 0), (0, 5), (0,), (1, 1)]:
            t = np.zeros(shape, dtype=np.int8)
            topo = build_topology(t, config=TopologyConfig(l_max=3))
            assert topo.z.shape == shape
            assert observe(t, topo).shape == (*shape, 11)
            cap = sequence_metrics(topo).capacity
            assert np.isnan(cap).all()
