"""Hypothesis properties of the topology builder and the observation, over random sequences,
actions, l_max, ranges and spacings; plus vectorised == the naive reference (the oracle)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from hypothesis import given, note
from hypothesis import strategies as st

from platoonctl.core import TopologyConfig, build_topology
from platoonctl.core.observation import OBS_DIM, build_observations
from platoonctl.core.types import IS_CONNECTED, PATTERN_NAMES, TYPE_NAMES, VehicleType
from tests.core.notation import render_layout
from tests.core.reference import MEMBER_HEADWAY, reference_topology

CAV, CHV, AV, HV = (int(t) for t in VehicleType)


@dataclass
class Problem:
    types: np.ndarray  # (E, N) int8
    actions: np.ndarray | None
    cfg: TopologyConfig
    spacing: np.ndarray | None
    v_e: float

    def build(self, rows=slice(None)):
        return build_topology(
            self.types[rows],
            None if self.actions is None else self.actions[rows],
            self.cfg,
            spacing_m=None if self.spacing is None else self.spacing[rows],
            v_e=self.v_e,
        )


@st.composite
def problems(draw, max_e: int = 4, max_n: int = 40) -> Problem:
    e = draw(st.integers(1, max_e))
    n = draw(st.integers(0, max_n))
    # a per-problem type mix, so long H runs and all-C roads both occur
    weights = draw(st.lists(st.integers(0, 4), min_size=4, max_size=4).filter(any))
    pool = [t for t, w in enumerate(weights) for _ in range(w)]
    types = np.array(
        draw(st.lists(st.lists(st.sampled_from(pool), min_size=n, max_size=n),
                      min_size=e, max_size=e)),
        dtype=np.int8,
    ).reshape(e, n)
    actions = draw(st.one_of(
        st.none(),
        st.lists(st.lists(st.sampled_from([0, 1, 1, 1]), min_size=n, max_size=n),
                 min_size=e, max_size=e).map(lambda a: np.array(a, dtype=np.int8).reshape(e, n)),
    ))
    l_max = draw(st.one_of(st.none(), st.integers(2, 8)))
    v_e = draw(st.sampled_from([20.0, 21.3, 10.0, 0.0, 33.0]))
    use_spacing = draw(st.booleans())
    if use_spacing:
        spacing = np.array(
            draw(st.lists(st.lists(st.one_of(st.floats(0, 80), st.just(np.inf)),
                                   min_size=n, max_size=n), min_size=e, max_size=e)),
            dtype=np.float64,
        ).reshape(e, n)
        ties = spacing[np.isfinite(spacing)].tolist()
    else:
        spacing = None
        ties = [v_e * h for h in MEMBER_HEADWAY.values()]
    # ranges exactly at a possible distance (tie: strict <) as well as arbitrary ones
    tie = draw(st.lists(st.sampled_from(ties or [0.0]), min_size=1, max_size=3))
    tie_sum = 0.0
    for x in tie:
        tie_sum += x
    comm = draw(st.one_of(st.floats(0, 150), st.just(tie_sum), st.just(300.0)))
    cfg = TopologyConfig(
        scheme=draw(st.sampled_from(["ps1", "ps2"])), l_max=l_max, comm_range_m=comm,
        bridging=draw(st.sampled_from(["table2", "loose"])),
    )
    return Problem(types, actions, cfg, spacing, v_e)


def _describe(p: Problem, topo, row: int) -> None:
    note(f"cfg={p.cfg}, v_e={p.v_e}")
    note("layout: " + render_layout(p.types[row], _row(topo, row)))


def _row(topo, r: int):
    return type(topo)(*(getattr(topo, f)[r] for f in topo.__dataclass_fields__))


@given(problems())
def test_vectorised_equals_reference(p: Problem) -> None:
    topo = p.build()
    for r in range(p.types.shape[0]):
        _describe(p, topo, r)
        ref = reference_topology(
            [TYPE_NAMES[t] for t in p.types[r]],
            None if p.actions is None else p.actions[r].tolist(),
            scheme=p.cfg.scheme.value, l_max=p.cfg.l_max, comm_range=p.cfg.comm_range_m,
            bridging=p.cfg.bridging.value,
            spacing=None if p.spacing is None else p.spacing[r].tolist(), v_e=p.v_e,
        )
        assert topo.platoon_id[r].tolist() == ref.platoon_id
        assert topo.z[r].tolist() == ref.z
        assert topo.size[r].tolist() == ref.size
        assert topo.joined[r].tolist() == ref.joined
        assert [None if q < 0 else PATTERN_NAMES[q] for q in topo.pattern[r]] == ref.pattern


@given(problems())
def test_platoon_structure_invariants(p: Problem) -> None:
    topo = p.build()
    E, N = p.types.shape
    for r in range(E):
        _describe(p, topo, r)
        t, pid, z, size = p.types[r], topo.platoon_id[r], topo.z[r], topo.size[r]
        is_c = IS_CONNECTED[t]
        members = np.flatnonzero(pid >= 0)
        assert ((z > 0) == (pid >= 0)).all() and ((size > 0) == (pid >= 0)).all()
        covered = np.zeros(N, dtype=int)
        for lead in np.unique(pid[members]):
            idx = np.flatnonzero(pid == lead)
            n = len(idx)
            # contiguous run starting at its leader, z = 1..size, size >= 2
            assert idx.tolist() == list(range(lead, lead + n))
            assert z[idx].tolist() == list(range(1, n + 1))
            assert (size[idx] == n).all() and n >= 2
            covered[idx] += 1
            # no H leader or tail
            assert is_c[idx[0]] and is_c[idx[-1]]
            if p.cfg.l_max is not None:
                assert n <= p.cfg.l_max
            h_in = idx[~is_c[idx]]
            if p.cfg.scheme.value == "ps1":
                assert len(h_in) == 0
            if p.cfg.bridging.value == "table2":
                # every H inside a platoon has a CAV of the same platoon next to it
                for i in h_in:
                    assert t[i - 1] == CAV or t[i + 1] == CAV
            # never three H in a row inside a platoon
            run = 0
            for i in idx:
                run = run + 1 if not is_c[i] else 0
                assert run <= 2
        # each vehicle in at most one platoon
        assert covered.max(initial=0) <= 1
        assert covered.sum() == len(members)
        # joined is exactly "a C member that is not its platoon's leader"
        assert (topo.joined[r] == (is_c & (z > 1))).all()


@given(problems())
def test_batched_equals_per_sequence(p: Problem) -> None:
    topo = p.build()
    for r in range(p.types.shape[0]):
        one = p.build(rows=r)  # 1-D inputs: the (N,) path
        for f in topo.__dataclass_fields__:
            assert np.array_equal(getattr(topo, f)[r], getattr(one, f)), f


@given(problems())
def test_all_zero_actions_give_no_platoons(p: Problem) -> None:
    p.actions = np.zeros_like(p.types)
    topo = p.build()
    assert (topo.platoon_id == -1).all() and (topo.z == 0).all() and not topo.joined.any()


@given(problems())
def test_ps1_platoons_contain_no_h(p: Problem) -> None:
    p.cfg = TopologyConfig("ps1", p.cfg.l_max, p.cfg.comm_range_m, p.cfg.bridging)
    topo = p.build()
    assert not (topo.in_platoon & ~IS_CONNECTED[p.types]).any()


@given(problems())
def test_observation_shape_dtype_and_bounds(p: Problem) -> None:
    topo = p.build()
    obs = build_observations(p.types, topo.z, topo.headway_s)
    assert obs.shape == (*p.types.shape, OBS_DIM) and obs.dtype == np.float32
    assert (obs >= 0).all() and (obs <= 1).all()


@st.composite
def observation_inputs(draw):
    n = draw(st.integers(1, 30))
    types = np.array(draw(st.lists(st.integers(0, 3), min_size=n, max_size=n)), dtype=np.int8)
    z = np.array(draw(st.lists(st.integers(0, 60), min_size=n, max_size=n)), dtype=np.int32)
    hw = np.array(draw(st.lists(st.floats(0, 3), min_size=n, max_size=n)), dtype=np.float64)
    i = draw(st.integers(0, n - 1))
    far = [j for j in range(n) if abs(j - i) > 2]
    changed = draw(st.lists(st.sampled_from(far), unique=True)) if far else []
    return types, z, hw, i, changed, draw(st.randoms(use_true_random=False))


@given(observation_inputs())
def test_observation_locality(args) -> None:
    types, z, hw, i, changed, rnd = args
    base = build_observations(types[None], z[None], hw[None])[0]
    t2, z2, h2 = types.copy(), z.copy(), hw.copy()
    for j in changed:
        t2[j] = rnd.randrange(4)
        z2[j] = rnd.randrange(60)
        h2[j] = rnd.uniform(0, 3)
    after = build_observations(t2[None], z2[None], h2[None])[0]
    assert np.array_equal(base[i], after[i])
    assert base.shape == (len(types), OBS_DIM)


def test_observation_row_by_hand() -> None:
    # one row written out: vehicle 2 of CAV HV CHV AV CAV, Z = 1 2 3 0 0, dT = 0 1.8 0.8 ...
    types = np.array([CAV, HV, CHV, AV, CAV], dtype=np.int8)
    z = np.array([1, 2, 3, 0, 0])
    hw = np.array([0.0, 1.8, 0.8, 1.4, 1.4])
    o = build_observations(types, z, hw)
    # (Y_i, Z_i, dT_i, Y_i+2, Z_i+2, Y_i+1, Z_i+1, Y_i-1, Z_i-1, Y_i-2, Z_i-2)
    expect = [0.5, 3 / 32, 0.4, 0.25, 0.0, 0.75, 0.0, 1.0, 2 / 32, 0.25, 1 / 32]
    np.testing.assert_allclose(o[2], expect, rtol=1e-6)
    # missing neighbours are padded with 0 (front vehicle: nothing ahead)
    assert o[0, 7:].tolist() == [0.0] * 4
    assert o[4, 3:7].tolist() == [0.0] * 4


def test_observation_out_buffer_and_1d() -> None:
    types = np.array([CAV, HV, CHV, AV, CAV], dtype=np.int8)
    topo = build_topology(types)
    fresh = build_observations(types, topo.z, topo.headway_s)
    buf = np.full((5, OBS_DIM), 7.0, dtype=np.float32)  # stale content must be cleared
    got = build_observations(types, topo.z, topo.headway_s, out=buf)
    assert np.shares_memory(got, buf) and np.array_equal(got, fresh)
    batch = build_observations(types[None], topo.z[None], topo.headway_s[None])
    assert np.array_equal(batch[0], fresh)
