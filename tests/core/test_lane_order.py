"""core.lane_order (one order per lane, per-lane topology) and the multi-lane road sums of
core.analytic_metrics (issue 30): pure numpy."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from platoonctl.core.analytic_metrics import MetricConfig, road_metrics, sequence_metrics
from platoonctl.core.lane_order import lane_ctv, lane_order, lane_spacing, lane_topology
from platoonctl.core.topology import TopologyConfig, build_topology
from platoonctl.core.types import IS_CONNECTED


@settings(max_examples=60, deadline=None)
@given(st.lists(st.tuples(st.integers(0, 3), st.floats(0, 5000), st.integers(0, 3)),
                min_size=1, max_size=40), st.sampled_from([None, 3]))
def test_every_vehicle_in_one_lane_block_and_no_platoon_across_lanes(rows, l_max) -> None:
    lane = np.array([r[0] for r in rows], dtype=np.int64)
    pos = np.array([r[1] for r in rows])
    types = np.array([r[2] for r in rows], dtype=np.int8)
    lo = lane_order(lane, pos)
    assert sorted(lo.order.tolist()) == list(range(len(rows)))  # each vehicle exactly once
    k = lo.lane
    assert (np.diff(k) >= 0).all() and len(lo.starts) == len(set(k.tolist()))
    p = pos[lo.order]
    for b in lo.blocks():
        assert (np.diff(p[b]) <= 0).all()  # front to back within the lane
    t = types[lo.order]
    sp = lane_spacing(p, lo.starts)
    assert (sp[lo.starts] == 0).all()
    cfg = TopologyConfig(l_max=l_max)
    topo = lane_topology(t, np.ones(len(t), dtype=np.int8), cfg, lo.starts, sp)
    m = topo.platoon_id >= 0
    assert (k[topo.platoon_id[m]] == k[m]).all()
    if l_max is not None:
        assert (topo.size <= l_max).all()
    ctv = lane_ctv(IS_CONNECTED[t], lo.starts)
    has = ctv >= 0
    assert (k[ctv[has]] == k[has]).all() and (ctv[has] < np.flatnonzero(has)).all()


def test_one_lane_is_the_single_lane_topology() -> None:
    rng = np.random.default_rng(1)
    t = rng.integers(0, 4, 50).astype(np.int8)
    pos = np.sort(rng.uniform(0, 3000, 50))[::-1]
    lo = lane_order(np.zeros(50, dtype=np.int64), pos)
    assert (lo.order == np.arange(50)).all() and lo.starts.tolist() == [0]
    a = rng.integers(0, 2, 50).astype(np.int8)
    sp = lane_spacing(pos, lo.starts)
    one = lane_topology(t, a, TopologyConfig(), lo.starts, sp)
    ref = build_topology(t, a, TopologyConfig(), spacing_m=sp)
    for f in ("platoon_id", "z", "size", "pattern", "headway_s", "joined"):
        assert np.array_equal(getattr(one, f), getattr(ref, f))


def test_road_metrics_sum_the_lanes() -> None:
    rng = np.random.default_rng(2)
    t = rng.integers(0, 4, (6, 100)).astype(np.int8)
    mcfg = MetricConfig()
    m = sequence_metrics(build_topology(t, spacing_m=mcfg.loose_spacing(t)), mcfg)
    r = road_metrics(m, 3)
    assert np.allclose(r.capacity, m.capacity.reshape(2, 3).sum(axis=1), rtol=1e-12)
    assert np.allclose(r.gh, m.gh.reshape(2, 3).sum(axis=1), rtol=1e-12)
    assert (r.max_size == m.max_size.reshape(2, 3).max(axis=1)).all()
    assert road_metrics(m, 1) is m


@settings(max_examples=60, deadline=None)
@given(st.lists(st.tuples(st.integers(0, 3), st.floats(0, 5000)), min_size=1, max_size=40))
def test_sorted_rows_keep_their_order(rows) -> None:
    """Rows already in lane blocks, front to back (the usual read): the shortcut's order is
    lexsort's (ties included: equal positions keep their rows)."""
    rows = sorted(rows, key=lambda r: (r[0], -r[1]))
    lane = np.array([r[0] for r in rows], dtype=np.int64)
    pos = np.array([r[1] for r in rows], dtype=np.float64)
    lo = lane_order(lane, pos)
    want = np.lexsort((-pos, lane)) if (lane != lane[0]).any() else np.argsort(-pos,
                                                                               kind="stable")
    assert np.array_equal(lo.order, want)
    assert np.array_equal(lo.lane, lane[want])


def test_lane_observations_tell_each_lane_its_own_v_e() -> None:
    """Version 2 with one v_e per lane block: each block's rows are that lane's
    ``build_observations`` at its own v_e (and one v_e for all: the old observations)."""
    from platoonctl.core.lane_order import lane_observations
    from platoonctl.core.observation import build_observations

    rng = np.random.default_rng(3)
    types = rng.integers(0, 4, 12).astype(np.int8)
    z = np.zeros(12, dtype=np.int8)
    hw = np.zeros(12)
    sp = rng.uniform(30, 60, 12)
    starts = np.array([0, 5, 9])
    ctx = {"version": 2, "v_e": 20.0, "spacing_m": sp, "comm_range_m": 300.0}
    obs = lane_observations(types, z, hw, starts, lane_v_e=(18.0, 21.0, 24.0), **ctx)
    for (a, b), v in zip([(0, 5), (5, 9), (9, 12)], (18.0, 21.0, 24.0), strict=True):
        want = build_observations(types[a:b], z[a:b], hw[a:b], version=2, v_e=v,
                                  spacing_m=sp[a:b], comm_range_m=300.0)
        np.testing.assert_array_equal(obs[a:b], want)
    assert len({float(x) for x in obs[:, 11]}) == 3  # v_e field: three lanes, three values
    same = lane_observations(types, z, hw, starts, **ctx)
    np.testing.assert_array_equal(same, lane_observations(types, z, hw, starts,
                                                          lane_v_e=(20.0,) * 3, **ctx))
