"""One observation (issue 26): for the same road at equilibrium under the ``sumo`` profile the
training env builds exactly what the SUMO controller hands the policy, and decides the same
topology -- round after round, range checks binding included.

The controller side is the real ``PlatoonController`` (its ``_context_round``: ``observe`` /
``observe_again``, ``told_v_e``, ``spacing_front_to_front``, ``build_topology`` on the measured
spacings) behind a stand-in for the adapter: no simulation runs.  Between two rounds the road
is put at the equilibrium of the controller's current topology (positions from the profile's
pattern spacings, every speed = v_e), i.e. rounds far enough apart for the road to settle (a
control interval of 60 s, so no range check is held over from the last round).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

pytest.importorskip("libsumo")  # the controller imports the adapter (nothing is simulated)

from platoonctl.core.analytic_metrics import MetricConfig  # noqa: E402
from platoonctl.core.equilibrium import (  # noqa: E402
    equilibrium_spacings,
    loose_patterns,
    loose_spacings,
)
from platoonctl.core.profile import resolve_profile  # noqa: E402
from platoonctl.core.speeds import (  # noqa: E402
    V_E_TRAIN_RANGE_MS,
    V_E_TRAIN_STEP_MS,
    SpeedState,  # noqa: E402
    VeSpec,
)
from platoonctl.core.topology import Topology, TopologyConfig, build_topology  # noqa: E402
from platoonctl.core.types import (  # noqa: E402
    IS_CONNECTED,
    NO_PATTERN,
    Pattern,
    VehicleType,
    parse_types,
)
from platoonctl.policy.base import resolve_policy, v_e_grid  # noqa: E402
from platoonctl.sumo.adapter import VehicleState, VTypeLimits  # noqa: E402
from platoonctl.sumo.controller import (  # noqa: E402
    ControllerConfig,
    PlatoonController,
    spacing_front_to_front,
)
from platoonctl.sumo.decision import told_v_e  # noqa: E402
from platoonctl.sumo.vtypes import Catalog, TypeResolution  # noqa: E402
from platoonctl.train.credit import flip_model  # noqa: E402
from platoonctl.train.env import EnvConfig, TopoVecEnv  # noqa: E402
from platoonctl.train.evaluation import EvalSetting, rollout_policy  # noqa: E402

PROFILE = resolve_profile("sumo")
DRL = resolve_policy("drl", "sumo")  # observation version 2, trained on the v_e grid below
GRID = VeSpec(*V_E_TRAIN_RANGE_MS, V_E_TRAIN_STEP_MS)
INTERVAL_S = 60.0
FIELDS = ("platoon_id", "z", "size", "pattern", "headway_s", "joined")


class NoSumo:
    """What a control round asks of the adapter: each vehicle's vType and the vType's limits;
    every command is accepted and forgotten."""

    def __init__(self, types: np.ndarray) -> None:
        self.vtype = {vid(i): VehicleType(int(t)).name.lower() for i, t in enumerate(types)}

    def type_id(self, v: str) -> str:
        return self.vtype[v]

    def vtype_limits(self, _vt: str) -> VTypeLimits:
        return VTypeLimits(5.0, 2.0, 1.0, 2.6, 4.5, 9.0, 40.0, "passenger")

    def __getattr__(self, name: str) -> Any:
        return lambda *args, **kw: None


def vid(i: int) -> str:
    return f"v{i:03d}"


def controller(types: np.ndarray, policy: Any, comm_range_m: float,
               l_max: int | None = None) -> PlatoonController:
    names = {t.name.lower(): t for t in VehicleType}
    res = TypeResolution(names, dict.fromkeys(names, "test"))
    cfg = ControllerConfig(control_interval_s=INTERVAL_S, comm_range_m=comm_range_m,
                           l_max=l_max)
    return PlatoonController(NoSumo(types), policy, cfg, catalog=Catalog(res, {}))


def road_at(pattern: np.ndarray, v_e: float) -> VehicleState:
    """The road at the equilibrium of ``pattern`` at v_e, as SUMO would hold it: front bumper
    positions from the profile's pattern spacings (read here from the profile itself, not
    through core.equilibrium), every vehicle at v_e."""
    sp = np.where(pattern >= 0, PROFILE.spacings(v_e)[np.maximum(pattern, 0)], 0.0)
    pos = 5000.0 - np.cumsum(sp)
    n = len(pattern)
    return VehicleState([vid(i) for i in range(n)], pos, np.full(n, v_e), np.zeros(n))


def tie_free(pattern: np.ndarray, v_e: float, comm_range_m: float, tol: float = 1e-6) -> bool:
    """No two vehicles of the road at exactly the range apart (within ``tol``): positions and
    their differences round differently from the spacings' sums only at such ties."""
    x = np.cumsum(np.where(pattern >= 0, PROFILE.spacings(v_e)[np.maximum(pattern, 0)], 0.0))
    d = np.abs(x[:, None] - x[None, :])
    return bool(np.abs(d - comm_range_m).min() > tol)


def same_topology(a: Topology, b: Topology) -> bool:
    return all(np.array_equal(np.asarray(getattr(a, f)).reshape(-1),
                              np.asarray(getattr(b, f)).reshape(-1)) for f in FIELDS)


def must_be_tie_free(ok: bool) -> None:
    assert ok, "a case must not put two vehicles at exactly the range apart"


def drive_both(types: np.ndarray, v_e: float, comm_range_m: float, rounds: int = 5,
               tie: Callable[[bool], None] = must_be_tie_free,
               l_max: int | None = None) -> list:
    """Run the env and the controller side by side for ``rounds`` rounds; assert equal
    observations (float32, every field) and topologies every round; returns the topologies.
    ``tie`` is told whether each round's road is ``tie_free``."""
    n = len(types)
    env = TopoVecEnv(EnvConfig(n_episodes=1, n_vehicles=n, rounds=rounds, obs_version=2,
                               profile=PROFILE,
                               topology=TopologyConfig(comm_range_m=comm_range_m,
                                                       l_max=l_max)))
    obs, _ = env.reset(types=types[None], v_e=[v_e])
    ctrl = controller(types, DRL, comm_range_m, l_max)
    pattern = loose_patterns(types)  # a SUMO run starts with no platoons
    topos = []
    for k in range(rounds):
        tie(tie_free(pattern, v_e, comm_range_m))
        ctrl.update(k * INTERVAL_S, road_at(pattern, v_e))
        seen = ctrl._last_obs  # what the policy was handed (or answered from) this round
        assert seen is not None and seen.dtype == np.float32 == obs.dtype
        assert np.array_equal(seen, obs[0]), f"round {k}: observations differ"
        mask = IS_CONNECTED[types]
        actions = np.zeros(n, dtype=np.int8)
        actions[mask] = DRL.act(obs[0][mask])
        obs, *_ = env.step(actions[None])
        assert ctrl.topology is not None and env.last_topology is not None
        assert same_topology(ctrl.topology, env.last_topology), f"round {k}: topologies differ"
        pattern = ctrl.topology.pattern
        topos.append(ctrl.topology)
    return topos


# (types front to back, v_e on the training grid, comm range [m], why)
CASES = [
    ("CAV CAV CAV CHV CAV AV CAV HV CHV CAV CAV CHV CHV", 20.0, 30.5,
     "CAV-CAV in range loose (27 m); CAV-CHV only joined (PH 24.3 m, loose CH 32.9 m)"),
    ("CAV AV CAV CAV HV CAV CHV CHV AV AV CAV CAV CAV AV CHV", 20.5, 61.3,
     "CAV-AV-CAV: joined 54-55 m in range, loose over 70 m out"),
    ("CAV AV AV CAV CAV CAV HV HV CAV CHV AV CAV", 21.0, 100.7,
     "CAV-AV-AV-CAV: the two-H bridge, loose ~110 m out, joined ~93 m in"),
    ("HV CAV CHV CAV CAV AV CHV HV CAV CAV CAV CAV AV CAV HV CHV CAV CHV CAV CAV", 21.35, 300.0,
     "the default range: nothing binds, the local mix windows do"),
    ("CHV CHV CAV HV CAV CAV CAV CAV CHV AV CAV CAV CAV CAV CAV HV CAV", 20.05, 47.9,
     "a mixed string at a short range"),
]


@pytest.mark.parametrize(("text", "v_e", "comm_range_m", "why"), CASES,
                         ids=[c[3][:40] for c in CASES])
def test_env_and_controller_see_and_decide_the_same(text: str, v_e: float,
                                                    comm_range_m: float, why: str) -> None:
    types = parse_types(text)
    assert v_e == GRID.snap(v_e)  # on the policy's training grid, as the env draws it
    drive_both(types, v_e, comm_range_m)


def test_short_ranges_bind_where_only_the_joined_spacing_would_pass() -> None:
    """The range check is measured on the road the vehicle is in: one that has not joined is
    at its loose spacing, and a join that only its joined spacing would bring in range is
    refused -- by the controller and by the env (the CAV behind the AV, case 2)."""
    text, v_e, R, _ = CASES[1]
    types = parse_types(text)
    final = drive_both(types, v_e, R)[-1]
    table = PROFILE.spacings(v_e)
    joined = equilibrium_spacings(_joined_patterns(types), table)
    optimistic = build_topology(types, None, TopologyConfig(comm_range_m=R), spacing_m=joined)
    measured = build_topology(types, None, TopologyConfig(comm_range_m=R),
                              spacing_m=loose_spacings(types, table))
    assert optimistic.joined[2] and not measured.joined[2]  # CAV AV [CAV]
    assert not final.joined[2]


@settings(max_examples=40, deadline=None)
@given(st.integers(2, 40).flatmap(lambda n: st.tuples(
    st.lists(st.integers(0, 3), min_size=n, max_size=n),
    st.integers(0, 30),
    st.sampled_from([25.3, 33.7, 48.1, 61.9, 77.7, 101.3, 300.0]),
    st.sampled_from([None, None, 2, 3, 5]))))
def test_property_same_observations_and_topologies(case: tuple) -> None:
    types_l, k, R, l_max = case
    types = np.array(types_l, dtype=np.int8)
    v_e = GRID.snap(20.0 + k * 0.05)
    # a road at a range tie: not an example
    drive_both(types, v_e, R, rounds=4, tie=assume, l_max=l_max)


def _joined_patterns(types: np.ndarray) -> np.ndarray:
    """Every vehicle in its platoon pattern (PA, PH; A, H): the road of a whole platoon."""
    out = np.array([Pattern.PA, Pattern.PH, Pattern.A, Pattern.H], dtype=np.int8)[types]
    out[0] = NO_PATTERN
    return out


# ----------------------------------------------------------------- the v_e a policy is told


@pytest.mark.parametrize("n", [2, 17, 300, 1001])
def test_told_v_e_is_the_env_v_e_at_equilibrium(n: int) -> None:
    """Every v_e the env draws on the training grid is what the controller tells the policy
    when every vehicle on the road drives at it (the mean of n equal speeds need not be that
    speed bit for bit; the grid snap makes it so)."""
    grid = v_e_grid(DRL)
    assert grid == (GRID.lo, GRID.step)
    drawn = np.unique(GRID.draw(np.random.default_rng(0), 4000))
    assert len(drawn) == 31
    for v in drawn:
        assert told_v_e(np.full(n, v), grid, 0.0, SpeedState()) == v
        assert told_v_e(np.full(n, v) + 1e-9 * np.sin(np.arange(n)), grid, 0.0,
                        SpeedState()) == v


def test_told_v_e_is_the_front_vehicle_s_not_the_mean() -> None:
    """While platoons form the followers close their gaps faster than the front (the mean
    overstates the speed the string settles to); the front vehicle's speed is told."""
    speed = np.array([20.0, 20.0, 20.6, 21.2])  # two followers catching up
    assert told_v_e(speed, (20.0, 0.05), 0.0, SpeedState()) == 20.0
    assert told_v_e(speed + 0.01, None, 0.0, SpeedState()) == 20.0  # 0.05 m/s grid
    assert told_v_e(np.zeros(0), (20.0, 0.05), 0.0, SpeedState()) is None


# ------------------------------------------------------- one road, every analytic consumer


def test_spacing_front_to_front_of_the_equilibrium_road_is_the_profile_s() -> None:
    types = parse_types(CASES[0][0])
    for pat in (loose_patterns(types), _joined_patterns(types)):
        measured = spacing_front_to_front(road_at(pat, 20.5).pos)
        np.testing.assert_allclose(measured, equilibrium_spacings(pat, PROFILE.spacings(20.5)),
                                   rtol=0, atol=1e-9)
        assert measured[0] == 0.0


def test_ps2_in_sumo_is_the_one_shot_topology() -> None:
    """PS2's topology in the controller, round after round on the equilibrium road, is the one
    every analytic consumer builds for it (MetricConfig.loose_spacing)."""
    text, v_e, R, _ = CASES[1]
    types = parse_types(text)
    cfg = TopologyConfig(comm_range_m=R)
    ps2 = resolve_policy("ps2")
    ctrl = controller(types, ps2, R)
    pattern = loose_patterns(types)
    for k in range(3):
        ctrl.update(k * INTERVAL_S, road_at(pattern, v_e))
        assert ctrl.topology is not None
        pattern = ctrl.topology.pattern
    one_shot = build_topology(types, None, cfg,
                              spacing_m=MetricConfig(v_e, profile=PROFILE).loose_spacing(types))
    assert same_topology(ctrl.topology, one_shot)
    env = TopoVecEnv(EnvConfig(n_episodes=1, n_vehicles=len(types), obs_version=2,
                               profile=PROFILE, topology=cfg))
    env.reset(types=types[None], v_e=[v_e])
    _, _, _, _, info = env.step(np.ones((1, len(types)), np.int8))
    assert info["capacity"][0] == info["capacity_base"][0]  # the env's PS2 baseline, the same


def test_evaluation_rollout_is_the_env_s() -> None:
    text, v_e, R, _ = CASES[4]
    types = parse_types(text)
    final = drive_both(types, v_e, R, rounds=4)[-1]
    s = EvalSetting(v_e=v_e, rounds=4, topology=TopologyConfig(comm_range_m=R), profile=PROFILE)
    topo, _ = rollout_policy(DRL.act, types, s)
    assert same_topology(topo, final)


def test_credit_and_oracle_default_to_the_loose_road() -> None:
    text, v_e, R, _ = CASES[2]
    types = parse_types(text)[None]
    cfg = TopologyConfig(comm_range_m=R)
    v = np.array([v_e])
    env = TopoVecEnv(EnvConfig(n_episodes=1, n_vehicles=types.shape[1], obs_version=2,
                               profile=PROFILE, topology=cfg))
    env.reset(types=types, v_e=v)
    from platoonctl.core.models import ModelParams

    a = flip_model(types, v, cfg, ModelParams(), env._spacing, PROFILE)
    b = flip_model(types, v, cfg, ModelParams(), None, PROFILE)
    assert np.array_equal(a.eligible, b.eligible)
    assert not a.eligible[0, 3]  # CAV AV AV [CAV]: out of range on the road it is in
    assert a.eligible[0, 5]  # CAV CAV [CAV]: in range
    from platoonctl.core.oracle import solve_oracle

    mc = MetricConfig(v_e, profile=PROFILE)
    res = solve_oracle(types, cfg, mc)
    ref = solve_oracle(types, cfg, mc, spacing_m=loose_spacings(types, PROFILE.spacings(v_e)))
    assert np.array_equal(res.actions, ref.actions) and np.array_equal(res.reward, ref.reward)
    joined = equilibrium_spacings(_joined_patterns(types), PROFILE.spacings(v_e))
    other = solve_oracle(types, cfg, mc, spacing_m=joined)
    assert not np.array_equal(other.reward, res.reward)  # the range binds here
