"""The faces of issue 28 part 6 outside the tables: errors that name the (sub-)command, help
texts that state a default once."""

from __future__ import annotations

import re

import pytest

from platoonctl.cli import build_parser, main

COMMANDS = [["run"], ["replay"], ["plot"], ["analyze"], ["calibrate"], ["train"], ["evaluate"],
            ["compare"], ["scenarios"], ["scenarios", "copy"], ["experiment", "validate"],
            ["experiment", "disturbance"], ["experiment", "generalization"],
            ["experiment", "faults"], ["experiment", "sensitivity"]]


@pytest.mark.parametrize(("argv", "prog"), [
    (["run", "tiny", "--bogus"], "platoonctl run"),
    (["experiment", "validate", "--bogus", "1"], "platoonctl experiment validate"),
    (["scenarios", "list", "--bogus"], "platoonctl scenarios list"),
    (["--bogus"], "platoonctl"),
])
def test_unknown_option_names_the_command(argv: list[str], prog: str, capsys) -> None:
    with pytest.raises(SystemExit) as exc:
        main(argv)
    err = capsys.readouterr().err.strip().splitlines()
    assert exc.value.code == 2 and len(err) == 1
    assert err[0].startswith(f"{prog}: error: unrecognized arguments: --bogus"), err


def _help(argv: list[str]) -> str:
    p = build_parser(argv)
    for name in argv:
        sub = next(a for a in p._actions if a.__class__.__name__ == "_SubParsersAction")
        p = sub.choices[name]
    return " ".join(p.format_help().split())


@pytest.mark.parametrize("argv", COMMANDS, ids=" ".join)
def test_help_states_each_default_once(argv: list[str]) -> None:
    text = _help(argv)
    assert "(default: None)" not in text
    assert "(default: False)" not in text  # a flag is off unless given
    doubled = re.findall(r"default[^()]*\)\s*\(default: [^)]*\)", text, flags=re.I)
    assert not doubled, doubled


def test_gui_binary_help() -> None:
    text = _help(["run"])
    m = re.search(r"--gui-binary PATH ([^\[].*?)(?: --|$)", text)
    assert m and m.group(1).count("default") == 1, m and m.group(1)


@pytest.mark.parametrize(("spec", "want"), [
    ("sumo_scenarios/flows_mixed", "flows_mixed"),
    ("sumo_scenarios/flows_mixed/types.toml", "flows_mixed/types.toml"),
    ("flows_mixed/types.toml", "flows_mixed/types.toml"),
    ("flows_mixed/no_such.toml", None),
    ("sumo_scenarios/no_such", None),
    ("elsewhere/flows_mixed", None),
])
def test_bundled_paths_by_name(spec: str, want: str | None, tmp_path, monkeypatch) -> None:
    from platoonctl.resources import bundled_path, scenarios_dir

    monkeypatch.chdir(tmp_path)  # no checkout here: as from a wheel install
    got = bundled_path(spec)
    assert got == (None if want is None else scenarios_dir() / want)


@pytest.mark.sumo
def test_docs_flows_mixed_command_from_any_folder(tmp_path, monkeypatch, capsys) -> None:
    """docs/sumo.md's command, verbatim, from a folder without the checkout's sumo_scenarios/."""
    monkeypatch.chdir(tmp_path)
    assert main(["run", "sumo_scenarios/flows_mixed", "--type-map",
                 "@sumo_scenarios/flows_mixed/types.toml", "--end", "20", "--no-progress",
                 "--no-plots", "--out", str(tmp_path / "r")]) == 0
    assert "types: acc_car=AV, cav_cacc=CAV" in capsys.readouterr().out


def test_scenarios_says_how_to_copy_one_out(capsys) -> None:
    assert main(["scenarios"]) == 0
    out = capsys.readouterr().out
    assert "copy one out before editing it" in out.splitlines()[0]
    assert "--type-map @flows_mixed/types.toml" in out
    assert "platoonctl scenarios copy NAME DIR" in out.splitlines()[-1]
