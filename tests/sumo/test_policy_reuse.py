"""A contextual (observation-version-2) policy is asked only when its observations change, and
the observations a round rebuilds from its context alone are the ones ``observe`` builds."""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pytest
from _sumo_helpers import ROOT
from hypothesis import given, settings
from hypothesis import strategies as st

from platoonctl.core import build_topology
from platoonctl.core.observation import type_csum
from platoonctl.policy.base import resolve_policy, v_e_grid
from platoonctl.sumo.decision import observe, observe_again
from platoonctl.sumo.runner import RunConfig, run

DEFAULT = ROOT / "sumo_scenarios" / "default" / "scenario.sumocfg"


@settings(max_examples=60, deadline=None)
@given(st.integers(1, 40).flatmap(lambda n: st.tuples(
    st.lists(st.integers(0, 3), min_size=n, max_size=n),
    st.lists(st.floats(0.0, 120.0), min_size=n, max_size=n),
    st.lists(st.integers(0, 1), min_size=n, max_size=n),
    st.floats(5.0, 30.0), st.sampled_from([0.0, 50.0, 300.0]))))
def test_context_only_rebuild_equals_observe(case: tuple) -> None:
    types_l, spacing_l, acts_l, v, R = case
    pol = resolve_policy("drl", "sumo")
    types = np.array(types_l, dtype=np.int8)
    spacing = np.array(spacing_l)
    topo = build_topology(types, np.array(acts_l, dtype=np.int8))
    full = observe(types, topo, pol, spacing, R, v)
    # the last round observed the same topology at another speed and spacing
    last = observe(types, topo, pol, spacing * 0.5 + 3.0, R, v + 1.0)
    again = observe_again(last, type_csum(types), spacing, R, v)
    assert again.dtype == full.dtype and np.array_equal(again, full)


def test_shipped_generalists_have_a_v_e_grid() -> None:
    for dyn in ("paper", "sumo"):
        lo, step = v_e_grid(resolve_policy("drl", dyn))
        assert lo == 20.0 and step == pytest.approx(0.05)
    assert v_e_grid(resolve_policy("ps2")) is None


@dataclass(frozen=True)
class AlwaysAsk:
    """The shipped generalist, declared non-deterministic: the controller asks it every round."""

    inner: Any
    deterministic: bool = False
    meta: dict = field(default_factory=dict)

    @property
    def obs_version(self) -> int:
        return self.inner.obs_version

    @property
    def scheme(self):
        return self.inner.scheme

    def act(self, obs: np.ndarray) -> np.ndarray:
        return self.inner.act(obs)


def test_rounds_answered_from_the_last_call_change_nothing(tmp_path: Path) -> None:
    pol = resolve_policy("drl", "sumo")
    runs = {}
    for name, p in (("reuse", pol), ("ask", AlwaysAsk(pol, meta=pol.meta))):
        out = tmp_path / name
        run(RunConfig(scenario=DEFAULT, policy="drl", out=out, end_s=150, fcd_period_s=0),
            progress=False, policy=p)
        runs[name] = (json.loads((out / "summary.json").read_text()),
                      pd.read_parquet(out / "speeds.parquet"))
    (s_reuse, v_reuse), (s_ask, v_ask) = runs["reuse"], runs["ask"]
    c_reuse, c_ask = s_reuse["control"], s_ask["control"]
    assert c_ask["policy_calls_reused"] == 0 and c_ask["policy_calls"] == c_ask["rounds"]
    assert c_reuse["policy_calls_reused"] > 0.5 * c_reuse["rounds"]  # a settled road
    assert c_reuse["policy_calls"] + c_reuse["policy_calls_reused"] == c_reuse["rounds"]
    pd.testing.assert_frame_equal(v_reuse, v_ask)  # every speed of every vehicle, bit for bit
    assert s_reuse["platoons"] == s_ask["platoons"]
