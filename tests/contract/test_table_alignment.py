"""Every table a command prints is aligned (issue 28): each column's cells, its header
included, start at one offset (text) or end at one (numbers), and no label runs into its value.

The checker is independent of platoonctl/tables.py: it finds the columns from the text alone
(gutters: runs of >= 2 character positions blank in every line of the table) and is shown to
fail on the misaligned tables printed before the formatter."""

from __future__ import annotations

import re
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from platoonctl import tables
from platoonctl.cli import main

ROOT = Path(__file__).resolve().parents[2]
TINY = ROOT / "sumo_scenarios" / "tiny"


def spans(lines: list[str]) -> list[tuple[int, int]]:
    """The columns [start, end) of a block of lines, split at gutters of >= 2 blank places."""
    width = max(len(ln) for ln in lines)
    pad = [ln.ljust(width) for ln in lines]
    blank = [all(p[i] == " " for p in pad) for i in range(width)] + [True, True]
    out: list[tuple[int, int]] = []
    i = 0
    while i < width:
        if blank[i]:
            i += 1
            continue
        a = i
        while i < width and not (blank[i] and blank[i + 1]):
            i += 1
        end = i
        while end > a and blank[end - 1]:
            end -= 1
        out.append((a, end))
    return out


def check_aligned(lines: list[str], header: bool) -> int:
    """Assert the block is one aligned table; returns its number of columns."""
    assert lines, "no table found"
    width = max(len(ln) for ln in lines)
    pad = [ln.ljust(width) for ln in lines]
    cols = spans(lines)
    for a, b in cols:
        cells = [p[a:b] for p in pad]
        full = [c for c in cells if c.strip()]
        flush_left = all(c[0] != " " for c in full)
        flush_right = all(c[-1] != " " for c in full)
        assert flush_left or flush_right, f"column {a}..{b} ragged: {cells}"
        data = cells[1:] if header else cells
        assert any(c.strip() for c in data), f"column {a}..{b} has no values: {cells}"
        if header:
            assert cells[0].strip(), f"column {a}..{b} has no header: {cells}"
    if header:  # the header's own cells: as many as the columns found
        assert len(re.split(r"\s{2,}", lines[0].strip())) == len(cols), (lines[0], cols)
    return len(cols)


def block(out: str, start: str, stop: str = r"^\s*$") -> list[str]:
    """The lines from the first one matching ``start`` up to (without) one matching ``stop``."""
    lines = out.splitlines()
    k = next(i for i, ln in enumerate(lines) if re.search(start, ln))
    got = []
    for ln in lines[k:]:
        if got and re.search(stop, ln):
            break
        got.append(ln)
    return got


# -- the checker fails on the faces of issue 28 (so the command tests below can fail)
BEFORE = {
    "evaluate's DRL header right of its values": (
        ["metric                                   DRL                     PS2",
         "reward [pts]               -0.054                   0.000           ",
         "capacity [veh/h]         2161.051 (  -1.6 %)     2195.836"], True),
    "run's label into its value": (
        ["  recovery time [s]       22.3",
         "  recovery reference v_recovery [m/s]20",
         "  peak mean TTCI [1/s]    0.01334"], False),
}


@pytest.mark.parametrize("name", list(BEFORE))
def test_checker_catches_the_old_faces(name: str) -> None:
    lines, header = BEFORE[name]
    with pytest.raises(AssertionError):
        assert check_aligned(lines, header) == len(re.split(r"\s{2,}", lines[0].strip()))


cell = st.text(alphabet="abcXYZ019.-+%|[]", min_size=0, max_size=12).map(str.strip)


@settings(max_examples=60, deadline=None)
@given(st.integers(1, 5).flatmap(lambda n: st.tuples(
    st.lists(cell.filter(bool), min_size=n, max_size=n),
    st.lists(st.lists(cell.filter(bool), min_size=n, max_size=n), min_size=1, max_size=6))))
def test_formatter_output_is_aligned(case: tuple[list[str], list[list[str]]]) -> None:
    header, rows = case
    lines = tables.table(header, rows)
    assert check_aligned(lines, header=True) == len(header)


def test_markdown_pipes_line_up() -> None:
    md = tables.markdown(["method", "reward", "gap to oracle"],
                         [["PPO", "1.25 ± 0.10", "0.500"], ["oracle", "3.50", "–"]])
    bars = {tuple(m.start() for m in re.finditer(r"\|", ln)) for ln in md.splitlines()}
    assert len(bars) == 1, md


@pytest.mark.parametrize(("value", "want"), [(float("nan"), "-"), (None, "-"), (0.5, "+0.500")])
def test_num_never_prints_nan(value, want: str) -> None:
    assert tables.num(value, "+.3f") == want


# -- every command's printed tables
def _out(capsys, *argv: str) -> str:
    capsys.readouterr()
    assert main(list(argv)) == 0
    return capsys.readouterr().out


@pytest.mark.sumo
def test_run_summary(tmp_path: Path, capsys) -> None:
    out = _out(capsys, "run", str(TINY), "--end", "30", "--no-progress", "--no-plots", "--out",
               str(tmp_path / "r"))
    lines = block(out, r"^  complete ", r"^\s*$|^  note:")
    assert any("recovery reference" in ln for ln in lines)
    assert check_aligned(lines, header=False) == 2


def test_scenarios(capsys) -> None:
    out = _out(capsys, "scenarios")
    lines = block(out, r"^  \S", r"^\S")
    assert len(lines) >= 5 and check_aligned(lines, header=False) == 2


def test_analyze(capsys) -> None:
    lines = block(_out(capsys, "analyze", "--seeds", "2", "--n", "200"), r"^metric ")
    assert check_aligned(lines, header=True) == 3


@pytest.mark.sumo
def test_calibrate(tmp_path: Path, capsys) -> None:
    out = _out(capsys, "calibrate", str(TINY), "--out", str(tmp_path / "p.json"))
    assert check_aligned(block(out, r"^pattern ", r"^regimes:"), header=True) == 8


def test_evaluate(tmp_path: Path, capsys, monkeypatch) -> None:
    monkeypatch.chdir(tmp_path)
    out = _out(capsys, "evaluate", "--policy", "drl", "--seeds", "5")
    assert check_aligned(block(out, r"^metric ", r"^oracle gain|^DRL reward"), header=True) == 8


@pytest.mark.slow
def test_evaluate_mix_sweep(tmp_path: Path, capsys, monkeypatch) -> None:
    monkeypatch.chdir(tmp_path)
    out = _out(capsys, "evaluate", "--policy", "drl", "--mix-sweep", "--v-e", "20", "--seeds",
               "1")
    assert check_aligned(block(out, r"^v_e ", r"^% oracle:"), header=True) == 9


@pytest.mark.sumo
@pytest.mark.slow
def test_experiment_validate(tmp_path: Path, capsys) -> None:
    out = _out(capsys, "experiment", "validate", "--dynamics", "paper", "--patterns", "PA,A",
               "--followers", "3", "--no-orders", "--no-progress", "--out", str(tmp_path / "v"))
    lines = block(out, r"^dynamics ", r"^within tol:")
    assert len(lines) == 3 and check_aligned(lines, header=True) == 9


def test_compare_markdown() -> None:
    """compare's final_values.md (its training is too long for this test: the real formatter
    of compare on rows of its summary's shape)."""
    from platoonctl.train.compare import CompareConfig, markdown

    row = {"method": "PPO", **{f"{p}_{k}": 1.5 for p in ("train", "eval")
                               for k in ("reward", "capacity", "gh", "mean_size", "max_size",
                                         "n_platoons", "join_rate", "steps_to_90_reward",
                                         "steps_to_90_capacity", "gap_to_oracle")}}
    row |= {f"{k}_sd": 0.25 for k in list(row) if k != "method"}
    md = markdown(CompareConfig(algos=("ppo",), seeds=2),
                  [row, {"method": "PS2", "eval_reward": 0.0}], None)
    for table_lines in re.findall(r"((?:^\|.*\n)+)", md, flags=re.M):
        bars = {tuple(m.start() for m in re.finditer(r"\|", ln))
                for ln in table_lines.splitlines()}
        assert len(bars) == 1, table_lines
