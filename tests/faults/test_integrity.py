"""The integrity rule as table-driven topology cases, written as readable strings.

Each case: vehicle types front to back, the vehicles whose V2V link from their CTV is lost
(``lost``), the CAVs whose sensing of adjacent H vehicles dropped out (``dropped``), and the
expected platoons in brackets (vehicles outside brackets are in no platoon).
"""

from __future__ import annotations

import numpy as np
import pytest

from platoonctl.core.faults import observable_mask
from platoonctl.core.topology import TopologyConfig, build_topology
from platoonctl.core.types import PATTERN_NAMES, format_types, parse_types


def render(types: np.ndarray, pid: np.ndarray) -> str:
    """'[CAV HV CHV] CAV': brackets around each platoon."""
    names = format_types(types).split()
    out, i, n = [], 0, len(names)
    while i < n:
        if pid[i] < 0:
            out.append(names[i])
            i += 1
            continue
        j = i
        while j + 1 < n and pid[j + 1] == pid[i]:
            j += 1
        out.append("[" + " ".join(names[i:j + 1]) + "]")
        i = j + 1
    return " ".join(out)


def faulted(seq: str, lost=(), dropped=(), **cfg):
    t = np.asarray(parse_types(seq), dtype=np.int8)
    link = np.ones(len(t), bool)
    link[list(lost)] = False
    sens = np.ones(len(t), bool)
    sens[list(dropped)] = False
    mask = observable_mask(t[None], link[None], sens[None])[0]
    return t, build_topology(t, None, TopologyConfig(**cfg), observable=mask)


CASES = [
    # seq, lost, dropped, expected, scheme
    pytest.param("CAV HV CHV", (), (), "[CAV HV CHV]", "ps2", id="no_fault_bridge"),
    pytest.param("CAV HV CHV", (2,), (), "CAV HV CHV", "ps2", id="lost_link_cav_to_chv"),
    pytest.param("CAV HV CHV", (1,), (), "[CAV HV CHV]", "ps2", id="loss_on_h_row_irrelevant"),
    pytest.param("CAV CAV CAV", (1,), (), "CAV [CAV CAV]", "ps2", id="lost_first_link"),
    pytest.param("CAV CAV CAV", (2,), (), "[CAV CAV] CAV", "ps2", id="lost_last_link"),
    pytest.param("CAV HV CHV", (), (0,), "CAV HV CHV", "ps2", id="relay_dropout_splits"),
    pytest.param("CHV HV CAV", (), (2,), "CHV HV CAV", "ps2", id="rear_relay_dropout_splits"),
    pytest.param("CAV HV CAV", (), (0,), "[CAV HV CAV]", "ps2", id="cav_h_cav_redundant"),
    pytest.param("CAV HV CAV", (), (0, 2), "CAV HV CAV", "ps2", id="cav_h_cav_both_drop"),
    pytest.param("CAV HV HV CAV", (), (0,), "CAV HV HV CAV", "ps2", id="two_h_front_relay"),
    pytest.param("CAV HV HV CAV", (), (3,), "CAV HV HV CAV", "ps2", id="two_h_rear_relay"),
    pytest.param("CAV CHV CAV", (), (0, 1, 2), "[CAV CHV CAV]", "ps2", id="no_h_no_relay"),
    pytest.param("CAV AV CHV CAV HV CAV", (3,), (), "[CAV AV CHV] [CAV HV CAV]", "ps2",
                 id="split_mid_platoon"),
    pytest.param("CAV AV CHV CAV HV CAV", (), (3,), "[CAV AV CHV CAV HV CAV]", "ps2",
                 id="dropout_covered_by_other_cav"),
    pytest.param("CAV AV CHV CAV HV CHV", (), (3,), "[CAV AV CHV CAV] HV CHV", "ps2",
                 id="dropout_splits_tail"),
    pytest.param("CAV CHV CAV", (1,), (), "CAV [CHV CAV]", "ps1", id="ps1_lost_link"),
    pytest.param("CAV CHV HV CAV", (), (0, 3), "[CAV CHV] HV CAV", "ps1",
                 id="ps1_sensors_irrelevant"),
    pytest.param("CAV CAV CAV CAV CAV", (1, 2, 3, 4), (), "CAV CAV CAV CAV CAV", "ps2",
                 id="all_links_lost"),
]


@pytest.mark.parametrize(("seq", "lost", "dropped", "expected", "scheme"), CASES)
def test_integrity_rule(seq, lost, dropped, expected, scheme):
    t, topo = faulted(seq, lost, dropped, scheme=scheme)
    assert render(t, topo.platoon_id) == expected


def test_loose_bridge_relay():
    # CAV-H-H-CHV (loose reading): the CAV relays both H; its dropout splits
    t, topo = faulted("CAV HV HV CHV", bridging="loose")
    assert render(t, topo.platoon_id) == "[CAV HV HV CHV]"
    t, topo = faulted("CAV HV HV CHV", dropped=(0,), bridging="loose")
    assert render(t, topo.platoon_id) == "CAV HV HV CHV"


@pytest.mark.parametrize(("seq", "lost", "dropped", "patterns"), [
    # the split-off vehicles fall back to their non-platoon patterns (SPEC §4)
    ("CAV HV CHV", (2,), (), "- H H"),  # CHV behind an H, not in a platoon: demoted H
    ("CAV HV CAV", (), (0, 2), "- H A"),  # CAV behind an H: demoted A (ACC)
    ("CAV CAV CHV", (2,), (), "- PA CH"),  # CHV behind a C vehicle, not same platoon: CH
    ("CAV CHV CAV", (2,), (), "- PH CA"),
])
def test_split_vehicles_fall_back(seq, lost, dropped, patterns):
    _t, topo = faulted(seq, lost, dropped)
    got = " ".join("-" if p < 0 else PATTERN_NAMES[p] for p in topo.pattern)
    assert got == patterns


def test_lmax_with_a_lost_link():
    t, topo = faulted("CAV CAV CAV CAV", lost=(1,), l_max=2)
    assert render(t, topo.platoon_id) == "CAV [CAV CAV] CAV"


def test_mask_shape_checked():
    t = np.asarray(parse_types("CAV CAV"), dtype=np.int8)
    with pytest.raises(ValueError, match="observable"):
        build_topology(t, None, observable=np.ones(3, bool))
