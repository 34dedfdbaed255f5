"""The paper's 32 car-following configurations (Appendix A) -> the 6 headway patterns."""

from __future__ import annotations

import pytest

from platoonctl.core import TopologyConfig, build_topology, parse_types
from platoonctl.core.types import (
    PATTERN_HEADWAY_S,
    PATTERN_MODEL,
    PATTERN_NAMES,
    PATTERN_TABLE,
    Model,
    VehicleType,
)

# Appendix A, written as "leader-follower" pairs; "pla" = both in the same platoon
APPENDIX_A = {
    "A": "AV-CAV HV-CAV CAV-AV CAVpla-AVpla CHV-AV CHVpla-AVpla AV-AV AVpla-AVpla HV-AV HVpla-AVpla",
    "H": "AV-CHV HV-CHV CAV-HV CAVpla-HVpla CHV-HV CHVpla-HVpla AV-HV AVpla-HVpla HV-HV HVpla-HVpla",
    "CA": "CAV-CAV CHV-CAV",
    "CH": "CAV-CHV CHV-CHV",
    "PA": "CAVpla-CAVpla CHVpla-CAVpla AVpla-CAVpla HVpla-CAVpla",
    "PH": "CAVpla-CHVpla CHVpla-CHVpla AVpla-CHVpla HVpla-CHVpla",
}
CONFIGS = [(pair, pat) for pat, pairs in APPENDIX_A.items() for pair in pairs.split()]


@pytest.mark.parametrize("pair, pattern", CONFIGS, ids=[c[0] for c in CONFIGS])
def test_appendix_a_mapping(pair: str, pattern: str) -> None:
    lead, follow = pair.split("-")
    same = lead.endswith("pla")
    lt, ft = VehicleType[lead.removesuffix("pla")], VehicleType[follow.removesuffix("pla")]
    connected = lt in (VehicleType.CAV, VehicleType.CHV)
    assert PATTERN_NAMES[PATTERN_TABLE[ft, int(same), int(connected)]] == pattern


def test_the_32_configurations() -> None:
    # 16 non-platoon pairs + 16 intra-platoon pairs, each listed once
    pairs = [p for p, _ in CONFIGS]
    assert len(pairs) == len(set(pairs)) == 32
    assert sum(p.endswith("pla") for p in pairs) == 16


@pytest.mark.parametrize("pair, pattern", CONFIGS, ids=[c[0] for c in CONFIGS])
def test_appendix_a_mapping_through_the_topology(pair: str, pattern: str) -> None:
    # build a road where the pair occurs as written and read the follower's pattern back
    lead, follow = pair.split("-")
    same = lead.endswith("pla")
    lead, follow = lead.removesuffix("pla"), follow.removesuffix("pla")
    h = {"AV", "HV"}
    if not same:
        road, actions, i = f"{lead} {follow}", [1, 0], 1
    elif lead in h and follow in h:  # two H inside a platoon: CAV H H CAV
        road, actions, i = f"CAV {lead} {follow} CAV", None, 2
    elif lead in h:  # CAV H C
        road, actions, i = f"CAV {lead} {follow}", None, 2
    elif follow in h:  # C H CAV
        road, actions, i = f"{lead} {follow} CAV", None, 1
    else:
        road, actions, i = f"{lead} {follow}", None, 1
    types = parse_types(road)
    topo = build_topology(types, actions, TopologyConfig())
    assert (topo.platoon_id[i] == topo.platoon_id[i - 1] >= 0) == same, road
    assert PATTERN_NAMES[topo.pattern[i]] == pattern


def test_pattern_headways_models_and_order() -> None:
    # SPEC §4: H > A > CH > CA > PH > PA
    order = [PATTERN_HEADWAY_S[PATTERN_NAMES.index(p)] for p in ("H", "A", "CH", "CA", "PH", "PA")]
    assert order == sorted(order, reverse=True) == [1.8, 1.4, 1.2, 1.0, 0.8, 0.6]
    models = {p: Model(PATTERN_MODEL[i]).name for i, p in enumerate(PATTERN_NAMES)}
    assert models == {"PA": "CACC", "PH": "IDM", "CA": "CACC", "CH": "IDM", "A": "ACC", "H": "IDM"}
