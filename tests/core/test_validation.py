"""Bad input: ValueError naming the parameter; the CLI prints one line and exits 2."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from platoonctl.cli import main
from platoonctl.core import (
    MetricConfig,
    Penetration,
    TopologyConfig,
    build_observations,
    build_topology,
    parse_types,
    sample_types,
)
from platoonctl.core.types import check_types

ROOT = Path(__file__).resolve().parents[2]
T3 = np.array([0, 3, 1], dtype=np.int8)

BAD = [
    ("unknown type name", lambda: parse_types("CAV TRUCK HV"), "types"),
    ("unknown type code", lambda: build_topology(np.array([0, 4])), "types"),
    ("negative type code", lambda: build_topology(np.array([0, -1])), "types"),
    ("float types", lambda: build_topology(np.array([0.0, 1.0])), "types"),
    ("3-D types", lambda: build_topology(np.zeros((2, 2, 2), dtype=int)), "types"),
    ("check_types 0-D", lambda: check_types(np.int8(1)), "types"),
    ("actions shape", lambda: build_topology(T3, [1, 1]), "actions"),
    ("actions values", lambda: build_topology(T3, [1, 2, 1]), "actions"),
    ("actions NaN", lambda: build_topology(T3, [1.0, np.nan, 1.0]), "actions"),
    ("spacing shape", lambda: build_topology(T3, spacing_m=[0, 1]), "spacing_m"),
    ("spacing negative", lambda: build_topology(T3, spacing_m=[0, -1, 5]), "spacing_m"),
    ("spacing NaN", lambda: build_topology(T3, spacing_m=[0, np.nan, 5]), "spacing_m"),
    ("v_ref negative", lambda: build_topology(T3, v_e=-1.0), "v_ref"),
    ("v_ref NaN", lambda: build_topology(T3, v_e=float("nan")), "v_ref"),
    ("headways", lambda: build_topology(T3, headways_s=[0.6, 0.8]), "headways_s"),
    ("l_max 1", lambda: TopologyConfig(l_max=1), "l_max"),
    ("l_max 0", lambda: TopologyConfig(l_max=0), "l_max"),
    ("l_max 2.5", lambda: TopologyConfig(l_max=2.5), "l_max"),
    ("l_max bool", lambda: TopologyConfig(l_max=True), "l_max"),
    ("range negative", lambda: TopologyConfig(comm_range_m=-1.0), "comm_range_m"),
    ("range NaN", lambda: TopologyConfig(comm_range_m=float("nan")), "comm_range_m"),
    ("range inf", lambda: TopologyConfig(comm_range_m=float("inf")), "comm_range_m"),
    ("range str", lambda: TopologyConfig(comm_range_m="300"), "comm_range_m"),
    ("scheme", lambda: TopologyConfig(scheme="ps3"), "scheme"),
    ("bridging", lambda: TopologyConfig(bridging="tight"), "bridging"),
    ("penetration negative", lambda: Penetration(-0.1, 0.35, 0.5, 0.25), "p_cav"),
    ("penetration NaN", lambda: Penetration(0.25, float("nan"), 0.25, 0.25), "p_chv"),
    ("penetration sum", lambda: Penetration(0.3, 0.3, 0.3, 0.3), "penetrations"),
    ("paper p_cav", lambda: Penetration.paper(0.6), "p_cav"),
    ("sample n", lambda: sample_types(np.random.default_rng(0), 0, 5, Penetration()), "n"),
    ("sample pen rows",
     lambda: sample_types(np.random.default_rng(0), 2, 5, np.array([[1, 0, 0, 0], [0.5] * 4])),
     "pen"),
    ("sample pen shape",
     lambda: sample_types(np.random.default_rng(0), 2, 5, np.array([0.5, 0.5])), "pen"),
    ("metric v_ref", lambda: MetricConfig(v_e=0.0), "v_ref"),
    ("observation shapes",
     lambda: build_observations(np.zeros((2, 3), int), np.zeros((2, 4), int), np.zeros((2, 3))),
     "z/headway_s"),
]


@pytest.mark.parametrize("make, field", [b[1:] for b in BAD], ids=[b[0] for b in BAD])
def test_bad_input_raises_value_error_naming_the_parameter(make, field: str) -> None:
    with pytest.raises(ValueError) as exc:
        make()
    msg = str(exc.value)
    assert msg.startswith(f"{field}:") or f" {field}" in msg or msg.startswith(field), msg
    assert "\n" not in msg


CLI_BAD = [
    (["--p-cav", "-0.1", "--p-chv", "0.6"], "p_cav"),
    (["--p-cav", "0.3"], "penetrations"),
    (["--l-max", "1"], "l_max"),
    (["--range", "-5"], "range"),
    (["--v-ref", "-1"], "v_ref"),
    (["--v-ref", "40"], "v_ref"),
    (["--n", "1"], "n"),
    (["--seeds", "0"], "seeds"),
    (["--n", "abc"], "--n"),
    (["--bridging", "tight"], "--bridging"),
    (["--scheme", "ps3"], "--scheme"),
]


@pytest.mark.parametrize("argv, word", CLI_BAD, ids=[" ".join(a) for a, _ in CLI_BAD])
def test_cli_bad_values_one_line_exit_2(argv, word, capsys) -> None:
    try:
        rc = main(["analyze", "--n", "20", "--seeds", "2", *argv])
    except SystemExit as e:  # argparse's own errors exit from inside parse_args
        rc = e.code
    out, err = capsys.readouterr()
    assert rc == 2
    assert out == ""
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert "Traceback" not in err and word in lines[0]


def _run_cli(*args: str) -> subprocess.CompletedProcess:
    env = {"PYTHONPATH": str(ROOT), "PATH": "/usr/bin:/bin"}
    return subprocess.run(
        [sys.executable, "-m", "platoonctl", *args], capture_output=True, text=True,
        env=env, cwd=ROOT, timeout=60,
    )


def test_cli_bad_value_in_a_real_process() -> None:
    res = _run_cli("analyze", "--l-max", "1")
    assert res.returncode == 2
    assert res.stdout == ""
    assert res.stderr.strip() == (
        "platoonctl analyze: error: l_max: must be an integer >= 2 or None, got 1"
    )


def test_cli_analyze_json_round_trip() -> None:
    res = _run_cli("analyze", "--n", "200", "--seeds", "3", "--json")
    assert res.returncode == 0, res.stderr
    doc = json.loads(res.stdout)
    assert doc["config"]["n"] == 200 and doc["config"]["seeds"] == 3
    for s in ("ps1", "ps2"):
        for k in ("capacity", "gh", "n_platoons", "mean_size", "max_size"):
            assert np.isfinite(doc["results"][s][k]["mean"])
            assert doc["results"][s][k]["sd"] >= 0
    assert doc["results"]["ps2"]["capacity"]["mean"] > doc["results"]["ps1"]["capacity"]["mean"]


def test_cli_analyze_json_matches_the_core(capsys) -> None:
    # the numbers printed are those of the core on the same seeded sequences
    assert main(["analyze", "--n", "100", "--seeds", "4", "--seed", "7", "--scheme", "ps2",
                 "--l-max", "5", "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    from platoonctl.core import sequence_metrics

    types = sample_types(np.random.default_rng(7), 4, 100, Penetration())
    m = sequence_metrics(build_topology(types, config=TopologyConfig(l_max=5)))
    assert list(doc["results"]) == ["ps2"]
    assert doc["results"]["ps2"]["capacity"]["mean"] == pytest.approx(m.capacity.mean())
    assert doc["results"]["ps2"]["max_size"]["mean"] == pytest.approx(m.max_size.mean())
    assert m.max_size.max() <= 5


def test_cli_analyze_table(capsys) -> None:
    assert main(["analyze", "--n", "100", "--seeds", "2"]) == 0
    out = capsys.readouterr().out
    assert "PS1" in out and "PS2" in out and "capacity [veh/h]" in out and "G_h" in out


@pytest.mark.parametrize(
    "make, field",
    [
        (lambda: build_observations(np.array([0, 7]), np.zeros(2, int), np.zeros(2)), "types"),
        (lambda: build_observations(np.array([0, 1]), np.array([0, -1]), np.zeros(2)), "z"),
        (lambda: build_observations(np.array([0, 1]), np.zeros(2, int), np.zeros(2),
                                    out=np.zeros((2, 11))), "out"),
    ],
    ids=["type code", "negative z", "out dtype"],
)
def test_observation_validation(make, field: str) -> None:
    with pytest.raises(ValueError, match=f"^{field}"):
        make()
