"""Issue 27, part 3: the bad inputs of the 567-case sweep that were not clean.

Every case runs the real command (in process, as a user would) and asserts exit code 2, exactly
one stderr line naming the problem, no traceback, that nothing was simulated (the checks come
first) and that nothing of the user's was touched (the folder byte-identical, no empty
``OUT.partial`` left)."""

from __future__ import annotations

import json
import shutil
import time
from pathlib import Path

import pytest

from platoonctl.core.profile import builtin_profile_text
from tests.contract._contract import TINY, cli, one_error_line, snapshot
from tests.contract.test_stops_and_disks import _fill, small_fs  # noqa: F401 - a fixture
from tests.contract.test_trust_contract import COMMANDS as POLICY_COMMANDS
from tests.contract.test_trust_contract import V1, _policy, _set


def _refused(tmp_path: Path, capsys, argv: list, match: str) -> str:
    """Run ``argv`` in ``tmp_path``: exit 2, one line with ``match``, the folder unchanged."""
    before = snapshot(tmp_path)
    names = sorted(p.name for p in tmp_path.iterdir())
    rc = cli(*argv)
    out, err = capsys.readouterr()
    assert rc == 2, err
    line = one_error_line(err, match)
    assert snapshot(tmp_path) == before
    assert sorted(p.name for p in tmp_path.iterdir()) == names  # no OUT.partial, no empty dir
    assert "validate: paper" not in out  # nothing simulated before the refusal
    return line


# ------------------------------------------------------------------------ calibrate

CALIBRATE = [  # (id, extra argv, stderr match)
    ("v-e-inf", ["--v-e=19:inf:1"], "speeds must be finite"),
    ("v-e-nan-list", ["--v-e=20,nan"], "speeds must be finite"),
    ("v-e-29-million", ["--v-e=1:30:0.000001"], "29000001 speeds; at most 1000"),
    ("v-e-1001", ["--v-e=1:1001:1"], "1001 speeds; at most 1000"),
    ("at-off-grid", ["--v-e", "19:21:0.5", "--at", "25"],
     "at: 25 m/s is not a speed of the --v-e grid"),
    ("at-between", ["--v-e", "19:21:1", "--at", "20.5"], "is not a speed of the --v-e grid"),
    ("at-nan", ["--at", "nan"], "at: nan is not a speed"),
]


@pytest.mark.parametrize("extra, match", [c[1:] for c in CALIBRATE],
                         ids=[c[0] for c in CALIBRATE])
def test_calibrate_refuses_a_bad_grid_at_once(tmp_path, capsys, extra, match):
    t0 = time.monotonic()
    _refused(tmp_path, capsys, ["calibrate", "tiny", "--out", tmp_path / "p.json", *extra],
             match)
    assert time.monotonic() - t0 < 30  # not the minutes of a 29-million-point grid


def test_calibrate_at_on_the_grid_prints_that_speed(tmp_path, capsys):
    assert cli("calibrate", "tiny", "--v-e", "19:21:0.5", "--at", "20.5",
               "--out", tmp_path / "p.json") == 0
    assert "at v_e = 20.5 m/s:" in capsys.readouterr().out


# ------------------------------------------------------------------------ options files

OPTIONS = [  # (id, files {name: bytes}, the @file given, stderr match)
    ("names-itself", {"a.txt": b"--end 5\n@a.txt\n"}, "a.txt",
     "options file a.txt: @a.txt is already being read (a.txt -> a.txt)"),
    ("two-name-each-other", {"a.txt": b"@b.txt\n", "b.txt": b"--end 5\n@a.txt\n"}, "a.txt",
     "options file b.txt: @a.txt is already being read (a.txt -> b.txt -> a.txt)"),
    ("too-deep", {f"n{i}.txt": f"@n{i + 1}.txt\n".encode() for i in range(12)}, "n0.txt",
     "nests options files more than 8 deep"),
    ("binary", {"b.txt": b"\x7fELF\x02\x01\x01\x00\x00\x00--end 5\n"}, "b.txt",
     "options file b.txt: a binary file, not text"),
    ("latin-1", {"l.txt": "--name caf\u00e9\n".encode("latin-1")}, "l.txt",
     "options file l.txt: not UTF-8 text (byte 0xe9 at offset 10)"),
    ("too-many-arguments", {"big.txt": b"--end 5\n" * 400_000}, "big.txt",
     "options file big.txt: more than 5000 arguments"),
    ("missing", {}, "nope.txt", "options file nope.txt: No such file or directory"),
]


@pytest.mark.parametrize("files, given, match", [c[1:] for c in OPTIONS],
                         ids=[c[0] for c in OPTIONS])
def test_bad_options_files_are_one_line(tmp_path, capsys, monkeypatch, files, given, match):
    monkeypatch.chdir(tmp_path)
    for name, data in files.items():
        (tmp_path / name).write_bytes(data)
    _refused(tmp_path, capsys, ["run", "tiny", f"@{given}", "--out", "o", "--no-progress"],
             match)


def test_a_long_options_file_is_read_in_linear_time(tmp_path, capsys, monkeypatch):
    """400k lines of comments and blank lines around a few options are read, not refused
    (argparse's quadratic part sees only the options); measured: 0.4 s, tools-free."""
    monkeypatch.chdir(tmp_path)
    (tmp_path / "o.txt").write_text("# a comment\n" * 200_000 + "\n" * 200_000
                                    + "--gui-delay 5\n")
    # the option it holds is read: the run is refused for it (it needs --gui), before SUMO
    _refused(tmp_path, capsys, ["run", "tiny", "@o.txt", "--out", "o"], "need --gui")


# ------------------------------------------------------------------------ model profiles


def _profile(edit):
    def make(t: Path) -> Path:
        d = json.loads(builtin_profile_text("sumo"))
        edit(d)
        (t / "p.json").write_text(json.dumps(d))
        return t / "p.json"
    return make


def _regime(pattern, i, key, value):
    return lambda d: d["patterns"][pattern][i]["regimes"][0].__setitem__(key, value)


PROFILES = [  # (id, make, stderr match)
    ("schema-string", _profile(_set("schema", "1")), "schema '1', this platoonctl reads"),
    ("schema-true", _profile(_set("schema", True)), "schema True, this platoonctl reads"),
    ("no-hash", _profile(lambda d: d.pop("hash")), 'has no hash; re-run platoonctl calibrate, '
     'or, to use the file as it is, set its "hash" to "'),
    ("edited-coefficient", _profile(_regime("CH", 3, "f_s", 0.5)),
     "its hash does not match its content (edited by hand?)"),
    ("edited-lambda", _profile(_regime("PA", 3, "lambda", 0.5)),
     "pattern PA at v_e 14.75: lambda 0.5 is not what its coefficients give"),
    ("edited-max-gain", _profile(lambda d: d["patterns"]["CH"][3].__setitem__("max_gain", 0.5)),
     "pattern CH at v_e 14.75: max_gain 0.5 is not what its coefficients give"),
    ("edited-omega-peak", _profile(_regime("H", 0, "omega_peak", "fast")),
     "omega_peak 'fast' is not what its coefficients give"),
]


@pytest.mark.parametrize("make, match", [c[1:] for c in PROFILES], ids=[c[0] for c in PROFILES])
def test_bad_profiles_are_refused(tmp_path, capsys, make, match):
    f = make(tmp_path)
    _refused(tmp_path, capsys, ["analyze", "--seeds", "1", "--n", "10", "--model", f], match)


def test_an_accepted_hand_edit_is_used_and_recorded(tmp_path, capsys):
    """The documented way to use a hand-edited profile: set the hash the refusal names (and
    drop the derived figures it names); the edit is then what runs and what is recorded."""
    from platoonctl.core.profile import load_profile

    d = json.loads(builtin_profile_text("sumo"))
    d["patterns"]["CH"][3]["regimes"][0]["f_s"] *= 1.5
    (tmp_path / "p.json").write_text(json.dumps(d))
    assert cli("analyze", "--seeds", "1", "--n", "10", "--model", tmp_path / "p.json") == 2
    line = capsys.readouterr().err
    new_hash = line.split('set its "hash" to "')[1].split('"')[0]
    d["hash"] = new_hash
    for e in d["patterns"]["CH"]:
        e.pop("max_gain", None)
        for r in e["regimes"]:
            for k in ("lambda", "max_gain", "omega_peak"):
                r.pop(k, None)
    (tmp_path / "p.json").write_text(json.dumps(d))
    prof = load_profile(tmp_path / "p.json")
    assert prof.hash == new_hash
    assert prof.points[3][3].regimes[0].f_s == d["patterns"]["CH"][3]["regimes"][0]["f_s"]


EMPTY_MODEL = {
    "analyze": ["analyze", "--seeds", "1", "--n", "10"],
    "run": ["run", TINY, "--policy", "oracle", "--end", "5", "--no-progress"],
    "validate": ["experiment", "validate", "--quick", "--no-progress"],
    "disturbance": ["experiment", "disturbance", "--quick", "--no-progress"],
    "train": ["train", "--iterations", "1", "--no-progress"],
}


@pytest.mark.parametrize("command", EMPTY_MODEL)
def test_an_empty_model_is_refused(tmp_path, capsys, monkeypatch, command):
    monkeypatch.chdir(tmp_path)
    _refused(tmp_path, capsys, [*EMPTY_MODEL[command], "--model", ""],
             "argument --model: empty; give paper, sumo or a profile JSON file")


SIDECARS = [  # (id, make, stderr match)
    ("model-profile-string", _policy(V1, _set("model_profile", "sumo")),
     "model_profile must be an object, got string"),
    ("model-profile-list", _policy(V1, _set("model_profile", ["sumo"])),
     "model_profile must be an object, got list"),
    ("model-profile-name-int", _policy(V1, _set("model_profile", {"name": 3})),
     "model_profile.name must be a string, got integer"),
    ("model-profile-analytic-string", _policy(V1, _set("model_profile", {"analytic": "no"})),
     "model_profile.analytic must be true or false, got string"),
]


@pytest.mark.parametrize("command", ["evaluate", "run"])
@pytest.mark.parametrize("make, match", [c[1:] for c in SIDECARS], ids=[c[0] for c in SIDECARS])
def test_a_sidecars_model_profile_is_type_checked(tmp_path, capsys, command, make, match):
    stem = make(tmp_path)
    spelling = str(stem) + (".json" if command == "evaluate" else ".safetensors")
    _refused(tmp_path, capsys, POLICY_COMMANDS[command](spelling, tmp_path), match)


# ------------------------------------------------------------------------ targets


@pytest.mark.parametrize("target, match", [
    ("/dev/null/x.png", "cannot write /dev/null/x.png (folder /dev/null is not a directory)"),
    ("nodir/x.png", "cannot write nodir/x.png (folder nodir does not exist)"),
    (".", ". is a directory; give a file name"),
])
def test_a_gui_screenshot_that_cannot_be_written_is_refused_before_sumo(
        tmp_path, capsys, monkeypatch, target, match):
    monkeypatch.chdir(tmp_path)
    _refused(tmp_path, capsys, ["run", TINY, "--gui", "--gui-screenshot", target, "--out", "o",
                                "--no-progress"], f"gui-screenshot: {match}")


@pytest.mark.skipif(not Path("/proc/self").is_dir(), reason="needs /proc")
def test_a_gui_screenshot_in_proc_is_refused(tmp_path, capsys, monkeypatch):
    """/proc: os.access says writable to root; the probe file says otherwise."""
    monkeypatch.chdir(tmp_path)
    _refused(tmp_path, capsys, ["run", TINY, "--gui", "--gui-screenshot", "/proc/x.png",
                                "--out", "o", "--no-progress"], "gui-screenshot: cannot write")


VALIDATE = [  # (id, extra argv, stderr match)
    ("penetration-1.5", ["--penetrations", "1.5"], "penetrations: P_CAV must be in [0, 0.5]"),
    ("replications-0", ["--replications", "0"], "replications: must be in [1, 1000], got 0"),
    ("warmup-negative", ["--warmup=-5"], "warmup: must be > 0 s, got -5.0"),
    ("end-before-warmup", ["--warmup", "200", "--end", "100"], "end: must be after the warm-up"),
    ("out-not-a-folder", ["--out", "/dev/null/v"], "out: cannot write to /dev/null/v.partial"),
    ("out-in-proc", ["--out", "/proc/v"], "out: cannot write to /proc/v.partial"),
]


@pytest.mark.parametrize("extra, match", [c[1:] for c in VALIDATE], ids=[c[0] for c in VALIDATE])
def test_validate_checks_everything_before_simulating(tmp_path, capsys, monkeypatch, extra,
                                                      match):
    monkeypatch.chdir(tmp_path)
    t0 = time.monotonic()
    _refused(tmp_path, capsys, ["experiment", "validate", "--quick", "--no-progress",
                                "--out", "v", *extra], match)
    assert time.monotonic() - t0 < 30  # the strings took ~50 s before the grid was checked


def test_validate_on_a_read_only_out_is_one_line_and_leaves_nothing(small_fs, capsys):  # noqa: F811
    import subprocess

    subprocess.run(["mount", "-o", "remount,ro", str(small_fs)], check=True)
    try:
        line = _refused(small_fs, capsys, ["experiment", "validate", "--quick",
                                           "--no-progress", "--out", small_fs / "v"],
                        "out: cannot write to")
        assert "Read-only file system" in line
    finally:
        subprocess.run(["mount", "-o", "remount,rw", str(small_fs)], check=True)


# ------------------------------------------------------------------------ full disks


def test_scenarios_copy_onto_a_full_disk_names_the_target(small_fs, capsys):  # noqa: F811
    _fill(small_fs, leave=8 * 1024)
    rc = cli("scenarios", "copy", "default", small_fs / "sc")
    err = capsys.readouterr().err
    assert rc == 2, err
    line = one_error_line(err, "No space left on device")
    assert f"cannot write {small_fs / 'sc'}/" in line  # the target, not the bundled file
    assert "sumo_scenarios" not in line
    assert not (small_fs / "sc").exists()  # the folder it made is gone again


@pytest.mark.sumo
def test_validate_on_a_full_disk_says_what_it_kept(small_fs, capsys):  # noqa: F811
    _fill(small_fs)
    out = small_fs / "v"
    rc = cli("experiment", "validate", "--no-orders", "--patterns", "PA", "--followers", "2",
             "--dynamics", "paper", "--no-progress", "--out", out)
    err = capsys.readouterr().err
    assert rc == 2, err
    line = one_error_line(err, "No space left on device")
    part = small_fs / "v.partial"
    if part.exists():  # kept work is named and has its status
        assert f"partial outputs kept in {part}/ (complete=false)" in line
        status = json.loads((part / "status.json").read_text())
        assert status["complete"] is False and "No space left" in status["reason"]
    assert not [p for p in small_fs.rglob("*.tmp")]


# ------------------------------------------------------------------------ warnings on stdout


def test_experiment_notes_go_to_stdout(tmp_path, capsys):
    """The 'trained on other dynamics' note of experiment disturbance: stdout, so stderr
    keeps the one error line (here the refused --out, found before any run)."""
    rc = cli("experiment", "disturbance", "--quick", "--dynamics", "sumo", "--policy",
             "drl-general", "--no-progress", "--out", "/dev/null/x")
    out, err = capsys.readouterr()
    assert rc == 2
    one_error_line(err, "out: cannot create /dev/null/x")
    assert "note: policy drl_general.safetensors was trained on model profile 'paper'" in out


def test_a_copy_into_a_new_folder_still_works(tmp_path, capsys):
    cfg = tmp_path / "sc"
    assert cli("scenarios", "copy", "tiny", cfg) == 0
    assert sorted(p.name for p in cfg.iterdir()) == sorted(
        p.name for p in TINY.iterdir() if p.is_file())
    shutil.rmtree(cfg)
