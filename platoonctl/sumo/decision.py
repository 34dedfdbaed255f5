"""One control round as pure functions: observations -> policy actions -> topology.

``observe`` is the one place a SUMO run builds the policy's observations (the controller's
``decide`` and the fault monitor both call it), from the previous round's topology, the
measured front-to-front spacings and ``told_v_e``, the front vehicle's held speed on the
policy's v_e grid (``core.speeds.OperatingSpeed``).  At equilibrium these are what the training env builds for the same road
(``core.equilibrium``; tests/train/test_one_observation.py).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from platoonctl.core.lane_order import lane_observations
from platoonctl.core.observation import OBS_DIM, build_observations, obs_context, road_context
from platoonctl.core.speeds import V_E_TRAIN_STEP_MS, OperatingSpeed, SpeedState, on_grid
from platoonctl.core.topology import Topology, TopologyConfig, build_topology
from platoonctl.core.types import IS_CONNECTED
from platoonctl.errors import PolicyError
from platoonctl.policy.base import ConstantPolicy, Policy


def observe(types: NDArray[np.int8], prev: Topology, policy: Policy,
            spacing_m: NDArray[np.float64], comm_range_m: float,
            v_e: float | tuple[float, ...] | None, starts: NDArray[np.intp] | None = None
            ) -> NDArray[np.float32]:
    """The observations of every vehicle (road order) for this round's policy call.

    The policy's observation version decides the fields (core.observation.obs_context):
    version 2 adds v_e, the operating speed [m/s], and the local type mix within
    comm_range_m of the measured front-to-front distances.  ``starts``: the lane blocks of
    a multi-lane road (``core.lane_order``; None = one lane): every field is of the
    vehicle's own lane (predecessor, follower, local mix; ``v_e`` a tuple: one per block)."""
    lane_v = v_e if isinstance(v_e, tuple) else None
    ctx = obs_context(policy, lane_v[0] if lane_v else v_e, spacing_m,  # type: ignore[arg-type]
                      comm_range_m)
    if starts is not None and len(starts) > 1:
        return lane_observations(types, prev.z, prev.headway_s, starts, lane_v_e=lane_v,
                                 **ctx)
    return build_observations(types, prev.z, prev.headway_s, **ctx)


def told_v_e(speed: NDArray[np.float64], grid: tuple[float, float] | None, t_s: float,
             state: SpeedState, rule: OperatingSpeed | None = None) -> float | None:
    """The v_e a contextual policy is told (``core.speeds.OperatingSpeed``): the front
    vehicle's speed (road row 0) on the policy's training grid (lo, step; ``on_grid``, the
    values the env drew; 0.05 m/s for a policy without one), a new value told once held for
    ``rule.hold_s``; None for an empty road.  At equilibrium every vehicle drives at v_e, so
    a road at the env's v_e gives that v_e bit for bit (tests/train/test_one_observation.py).
    ``t_s``: the control time of the round; ``state``: the road's, updated in place."""
    if not len(speed):
        return None
    lo, step = (0.0, V_E_TRAIN_STEP_MS) if grid is None else grid
    front = on_grid(float(speed[0]), lo, step)
    if front <= 0.0:
        # a standing front (a lane's queue, the end of an acceleration lane): the grid's
        # smallest positive speed.  Observation version 2 needs v_e > 0, and it encodes
        # every v_e <= VE_LO_MS (15 m/s) alike, so the policy sees what 0 would give it
        front = float(np.round(lo + (math.floor(-lo / step) + 1) * step, 6))
    return (rule or OperatingSpeed()).next(front, t_s, state)


def observe_again(last: NDArray[np.float32], csum: NDArray[np.int64],
                  spacing_m: NDArray[np.float64], comm_range_m: float,
                  v_e: float, windows: tuple[NDArray[np.intp], NDArray[np.intp]] | None = None,
                  ) -> NDArray[np.float32]:
    """``observe`` for a round whose previous topology is the one ``last`` was built from:
    only the context fields (measured speed, local mix) can differ; equal to ``observe``.
    ``csum``: ``core.observation.type_csum`` of the road's types; ``windows``:
    ``mix_windows(spacing_m, comm_range_m)`` if the caller has them."""
    obs = last.copy()
    obs[:, OBS_DIM:] = road_context(csum, spacing_m, v_e, comm_range_m, windows)
    return obs


def decide(
    types: NDArray[np.int8],
    prev: Topology,
    policy: Policy,
    topo_cfg: TopologyConfig,
    spacing_m: NDArray[np.float64],
    observable: NDArray[np.bool_] | None = None,
    obs: NDArray[np.float32] | None = None,
    v_e: float | None = None,
) -> Topology:
    """One control round: observations from the previous topology -> actions -> new topology.

    observable / obs: the fault hooks (``platoonctl.sumo.faults``): the integrity-rule join
    mask and the observations as the members see them (latency); None = ideal.
    v_e: the operating speed [m/s] for observation-version-2 policies.
    """
    if obs is None and not isinstance(policy, ConstantPolicy):
        obs = observe(types, prev, policy, spacing_m, topo_cfg.comm_range_m, v_e)
    actions = join_actions(types, policy, obs)
    return build_topology(types, actions, topo_cfg, spacing_m=spacing_m, observable=observable)


def join_actions(types: NDArray[np.int8], policy: Policy,
                 obs: NDArray[np.float32] | None) -> NDArray[np.int8]:
    """The policy's 0/1 join action of every vehicle (road order; 0 for H rows), checked.

    The one route by which a SUMO run asks a policy (``decide``, the fault rounds and the
    controller's cached rounds all come here).  PS1 / PS2 / none (``ConstantPolicy``) take
    the same action in every C row whatever they observe: ``obs`` may be None for them."""
    c_rows = IS_CONNECTED[types]
    actions = np.zeros(len(types), dtype=np.int8)
    if isinstance(policy, ConstantPolicy):
        actions[c_rows] = policy.action
        return actions
    if obs is None:
        raise ValueError("join_actions: a policy that reads observations needs obs")
    if c_rows.any():
        a = np.asarray(policy.act(obs[c_rows]))
        if a.shape != (int(c_rows.sum()),) or not np.isin(a, (0, 1)).all():
            raise PolicyError(
                f"policy {policy.name!r}: act() must return "
                f"{int(c_rows.sum())} actions in {{0, 1}}, got shape {a.shape}")
        actions[c_rows] = a
    return actions
