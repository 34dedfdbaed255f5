"""Table-driven topology cases: one per structure of SPEC §3 (allowed and forbidden) and one
per follower cell of the SPEC §4 pattern table.

Each case: the expected layout (brackets = platoons, so platoon ids and Z are implied), the
expected pattern of each vehicle, and the options.  Every case is also checked against the
naive reference implementation in tests/core/reference.py.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import pytest

from platoonctl.core import TopologyConfig, build_topology, parse_types
from tests.core.notation import (
    normalize_layout,
    parse_actions,
    parse_layout,
    render_layout,
    render_patterns,
)
from tests.core.reference import reference_topology


@dataclass(frozen=True)
class Case:
    name: str
    expect: str  # layout with brackets around platoons
    patterns: str  # one pattern per vehicle, "-" for the first
    actions: str | None = None
    scheme: str = "ps2"
    l_max: int | None = None
    comm_range: float = 300.0
    bridging: str = "table2"
    spacing: tuple[float, ...] | None = None
    v_e: float = 20.0
    extra: dict = field(default_factory=dict)


CASES = [
    # --- SPEC §3 Table 2, allowed structures
    Case("C-C cav cav", "[CAV CAV]", "- PA"),
    Case("C-C chv chv", "[CHV CHV]", "- PH"),
    Case("C-C cav chv", "[CAV CHV]", "- PH"),
    Case("C-C chv cav", "[CHV CAV]", "- PA"),
    Case("CAV-H-CHV", "[CAV HV CHV]", "- H PH"),
    Case("CAV-AV-CHV", "[CAV AV CHV]", "- A PH"),
    Case("CHV-H-CAV", "[CHV AV CAV]", "- A PA"),
    Case("CAV-H-CAV", "[CAV HV CAV]", "- H PA"),
    Case("CAV-H-H-CAV", "[CAV AV HV CAV]", "- A H PA"),
    Case("chain of structures", "[CAV HV CHV CHV AV CAV HV HV CAV]", "- H PH PH A PA H H PA"),
    # --- forbidden structures
    Case("CHV-H-CHV forbidden", "CHV HV CHV", "- H H"),
    Case("CHV-H-CHV splits a chain", "[CAV CHV] AV [CHV CAV]", "- PH A H PA"),
    Case("H at head is out", "HV [CAV CAV]", "- A PA"),
    Case("H at tail is out", "[CAV CAV] HV", "- PA H"),
    Case("H at head and tail", "AV [CAV HV CAV] AV", "- A H PA A"),
    Case("three H in a row", "CAV HV AV HV CAV", "- H A H A"),
    Case("three H between CHVs", "CHV HV HV HV CHV", "- H H H H"),
    Case("H with no adjacent CAV (CHV-H-H-CAV)", "CHV AV HV CAV", "- A H A"),
    Case("CAV-H-H-CHV forbidden (table2)", "CAV HV HV CHV", "- H H H"),
    Case("CAV-H-H-CHV loose", "[CAV HV HV CHV]", "- H H PH", bridging="loose"),
    Case("CHV-H-H-CAV loose", "[CHV AV HV CAV]", "- A H PA", bridging="loose"),
    Case("CHV-H-H-CHV forbidden even loose", "CHV HV HV CHV", "- H H H", bridging="loose"),
    Case("CHV-H-CHV forbidden even loose", "CHV HV CHV", "- H H", bridging="loose"),
    # --- PS1 vs PS2
    Case("PS1 no bridge", "CAV HV [CAV CAV]", "- H A PA", scheme="ps1"),
    Case("PS2 bridge", "[CAV HV CAV CAV]", "- H PA PA", scheme="ps2"),
    Case("PS1 C-C", "[CHV CAV] AV [CHV CHV]", "- PA A H PH", scheme="ps1"),
    # --- l_max: greedy split front to back
    Case("l_max 2", "[CAV CAV] [CAV CAV] CAV", "- PA CA PA CA", l_max=2),
    Case("l_max 3", "[CAV CAV CAV] [CAV CAV]", "- PA PA CA PA", l_max=3),
    Case("l_max counts bridged H", "[CAV HV CAV] [CAV CHV]", "- H PA CA PH", l_max=3),
    # the bridge CAV CAV HV CAV would be 4 > 3: the join is refused, the CAV behind the HV
    # starts a new platoon and the HV is in neither
    Case("H bridge overflowing l_max", "[CAV CAV] HV [CAV CAV]", "- PA H A PA", l_max=3),
    Case("H bridge fitting l_max", "[CAV CAV HV CAV] CAV", "- PA H PA CA", l_max=4),
    Case("two-H bridge overflowing l_max", "[CAV CAV] AV HV [CAV CAV]", "- PA A H A PA", l_max=4),
    # --- communication range (strict: distance < range); analytic distance = v_ref x the
    # joined headways of the followers: CAV CAV at 20 m/s = 20 * 0.6 = 12 m
    Case("range just over (v_ref)", "[CAV CAV]", "- PA", comm_range=12.001),
    Case("range just under (v_ref)", "CAV CAV", "- CA", comm_range=12.0),
    # CAV HV CAV: 20 * 1.8 + 20 * 0.6 = 48 m
    Case("bridge range over (v_ref)", "[CAV HV CAV]", "- H PA", comm_range=48.001),
    Case("bridge range under (v_ref)", "CAV HV CAV", "- H A", comm_range=48.0),
    # at v_ref = 10 m/s the same bridge spans 24 m
    Case("bridge range over (v_ref 10)", "[CAV HV CAV]", "- H PA", comm_range=30.0, v_e=10.0),
    Case("bridge range under (v_ref 40)", "CAV HV CAV", "- H A", comm_range=95.9, v_e=40.0),
    # measured front-to-front spacings [m]; column 0 (nothing ahead) is ignored
    Case("range over (spacing)", "[CAV CAV]", "- PA", comm_range=50.001, spacing=(999, 50)),
    Case("range under (spacing)", "CAV CAV", "- CA", comm_range=50.0, spacing=(0, 50)),
    Case("bridge over (spacing)", "[CAV HV CHV]", "- H PH", comm_range=60.5, spacing=(0, 30, 30)),
    Case("bridge under (spacing)", "CAV HV CHV", "- H H", comm_range=60.0, spacing=(0, 30, 30)),
    Case("spacing far car", "[CAV CAV] [CAV CAV]", "- PA CA PA", comm_range=100.0,
         spacing=(0, 20, 150, 20)),
    Case("zero range", "CAV CAV", "- CA", comm_range=0.0),
    # --- actions: 0 = do not join (leads a new group); H actions are ignored
    Case("action 0 breaks a platoon", "[CAV CAV] [CAV CAV]", "- PA CA PA", actions="1 1 0 1"),
    Case("action of the road's first is moot", "[CAV CAV CAV]", "- PA PA", actions="0 1 1"),
    Case("action 0 behind a bridge", "CAV HV CAV", "- H A", actions="1 1 0"),
    Case("H action ignored", "[CAV HV CAV]", "- H PA", actions="1 0 1"),
    Case("all zero", "CAV CHV HV CAV", "- CH H A", actions="0 0 0 0"),
    Case("zero then lead", "CHV [CHV CAV]", "- CH PA", actions="1 0 1"),
    # --- SPEC §4: every follower cell (leader = vehicle directly ahead)
    Case("CAV same platoon -> PA", "[CHV CAV]", "- PA"),
    Case("CAV behind C, other platoon -> CA", "CHV CAV", "- CA", actions="1 0"),
    Case("CAV behind H, other platoon -> A", "HV CAV", "- A"),
    Case("CAV behind H inside its platoon -> PA", "[CHV HV CAV]", "- H PA"),
    Case("CHV same platoon -> PH", "[CAV CHV]", "- PH"),
    Case("CHV behind C, other platoon -> CH", "CAV CHV", "- CH", actions="1 0"),
    Case("CHV behind H, other platoon -> H", "AV CHV", "- H"),
    Case("CHV behind H inside its platoon -> PH", "[CAV AV CHV]", "- A PH"),
    Case("AV always A", "[CAV AV CAV] AV AV", "- A PA A A"),
    Case("HV always H", "[CAV HV CAV] HV HV", "- H PA H H"),
    Case("CA behind a platoon's tail", "[CAV CAV] [CAV CAV]", "- PA CA PA", l_max=2),
    Case("single vehicle", "CAV", "-"),
]


def _run(case: Case):
    types_s, *_ = parse_layout(case.expect)
    types = parse_types(" ".join(types_s))
    actions = None if case.actions is None else np.array(parse_actions(case.actions))
    cfg = TopologyConfig(
        scheme=case.scheme, l_max=case.l_max, comm_range_m=case.comm_range,
        bridging=case.bridging,
    )
    spacing = None if case.spacing is None else np.array(case.spacing, dtype=float)
    topo = build_topology(types, actions, cfg, spacing_m=spacing, v_e=case.v_e)
    return types_s, types, topo


@pytest.mark.parametrize("case", CASES, ids=[c.name for c in CASES])
def test_topology_case(case: Case) -> None:
    types_s, types, topo = _run(case)
    _, pid, z, size = parse_layout(case.expect)
    got = render_layout(types, topo)
    assert got == normalize_layout(case.expect)
    assert topo.platoon_id.tolist() == pid
    assert topo.z.tolist() == z
    assert topo.size.tolist() == size
    assert render_patterns(topo) == case.patterns


@pytest.mark.parametrize("case", CASES, ids=[c.name for c in CASES])
def test_topology_case_matches_reference(case: Case) -> None:
    types_s, types, topo = _run(case)
    ref = reference_topology(
        types_s,
        None if case.actions is None else parse_actions(case.actions),
        scheme=case.scheme, l_max=case.l_max, comm_range=case.comm_range,
        bridging=case.bridging, spacing=None if case.spacing is None else list(case.spacing),
        v_e=case.v_e,
    )
    assert topo.platoon_id.tolist() == ref.platoon_id
    assert topo.z.tolist() == ref.z
    assert render_patterns(topo) == " ".join(p or "-" for p in ref.pattern)


def test_explicit_ids_and_z() -> None:
    # the bracket notation written out once: ids are the leader's index, Z counts from 1
    topo = build_topology(parse_types("HV CAV HV CHV CHV HV HV CHV CAV"))
    assert topo.platoon_id.tolist() == [-1, 1, 1, 1, 1, -1, -1, 7, 7]
    assert topo.z.tolist() == [0, 1, 2, 3, 4, 0, 0, 1, 2]
    assert topo.size.tolist() == [0, 4, 4, 4, 4, 0, 0, 2, 2]
    assert topo.joined.tolist() == [False, False, False, True, True, False, False, False, True]
    assert topo.headway_s.tolist() == [0.0, 1.4, 1.8, 0.8, 0.8, 1.8, 1.8, 1.8, 0.6]


def test_ps1_ps2_defaults_are_all_ones() -> None:
    types = parse_types("CAV HV CAV CHV AV CHV")
    for scheme in ("ps1", "ps2"):
        cfg = TopologyConfig(scheme=scheme)
        a = build_topology(types, None, cfg)
        b = build_topology(types, np.ones(6, dtype=int), cfg)
        assert a.platoon_id.tolist() == b.platoon_id.tolist()
