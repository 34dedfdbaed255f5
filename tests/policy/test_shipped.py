"""The shipped policies resolve by name and act on real observations."""

from __future__ import annotations

import numpy as np
import pytest

from platoonctl.core import build_topology, observe, parse_types
from platoonctl.core.observation import obs_context
from platoonctl.errors import PolicyError
from platoonctl.policy.base import SHIPPED_POLICIES, resolve_policy


@pytest.mark.parametrize("name", sorted(SHIPPED_POLICIES))
def test_shipped_policy_resolves_and_acts(name: str) -> None:
    pol = resolve_policy(name)
    types = parse_types("CAV HV CHV CAV AV HV CAV CHV CHV")
    topo = build_topology(types, actions=np.zeros(types.size, dtype=int))
    obs = observe(types, topo, **obs_context(pol, 20.87))  # the observation version it needs
    act = pol.act(obs[types <= 1])
    assert act.shape == (int((types <= 1).sum()),)
    assert set(np.unique(act)) <= {0, 1}


def test_unknown_policy_name_lists_the_names() -> None:
    with pytest.raises(PolicyError, match="drl"):
        resolve_policy("drlx")


def test_drl_is_the_generalist_and_v1_stays_loadable() -> None:
    assert resolve_policy("drl").obs_version == 2
    assert resolve_policy("drl-v1").obs_version == 1
