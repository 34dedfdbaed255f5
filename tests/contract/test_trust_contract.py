"""Issue 20, items 2-4: one schema check for sidecars and checkpoints, everything knowable
checked before simulating, warnings for legal but suspicious input.

Each error case asserts exit code 2, exactly one stderr line naming the problem, no traceback,
nothing of the user's changed (the inputs byte-identical) and nothing created."""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path

import numpy as np
import pytest

from platoonctl.policy.base import POLICY_DIR
from tests.contract._contract import TINY, cli, one_error_line, snapshot

V1 = POLICY_DIR / "drl_v1"  # observation version 1, hidden [64, 64]
V2 = POLICY_DIR / "drl_general"  # observation version 2


# ------------------------------------------------------------------------ policy files


def _policy(src: Path, side=None, tensors=None):
    """A copy of a shipped policy with its sidecar (``side(dict)``) or weights edited."""
    def make(t: Path) -> Path:
        stem = t / "pol" / "p"
        stem.parent.mkdir()
        shutil.copy(src.with_name(src.name + ".safetensors"), stem.with_name("p.safetensors"))
        shutil.copy(src.with_name(src.name + ".json"), stem.with_name("p.json"))
        if side is not None:
            d = json.loads(stem.with_name("p.json").read_text())
            side(d)
            stem.with_name("p.json").write_text(json.dumps(d))
        if tensors is not None:
            from safetensors.numpy import load, save

            w = load(stem.with_name("p.safetensors").read_bytes())
            tensors(w)
            stem.with_name("p.safetensors").write_bytes(save(w))
        return stem
    return make


def _set(key, value):
    return lambda d: d.__setitem__(key, value)


def _targs(key, value):
    return lambda d: d["training_args"].__setitem__(key, value)


def _scale(name, value):
    def edit(w):
        w[name] = np.full_like(w[name], value)
    return edit


POLICY_CASES = [
    ("hidden-string", _policy(V1, _set("hidden", "64")), "hidden must be a list"),
    ("hidden-bool", _policy(V1, _set("hidden", [True, 64])), "hidden must be a list"),
    ("hidden-huge", _policy(V1, _set("hidden", [10**9])), "hidden must be a list"),
    ("obs-fields-int", _policy(V2, _set("obs_fields", 5)), "context fields 5"),
    ("obs-fields-dict", _policy(V2, _set("obs_fields", {"a": 1})), "context fields"),
    ("obs-version-string", _policy(V1, _set("obs_version", "1")), "unknown observation version"),
    ("format-version-2", _policy(V1, _set("format_version", 2)), "format_version 2"),
    ("threshold-string", _policy(V1, _set("join_threshold", "0.5")), "join_threshold"),
    ("threshold-1", _policy(V1, _set("join_threshold", 1.0)), "join_threshold"),
    ("training-args-list", _policy(V1, _set("training_args", [1, 2])),
     "training_args must be an object"),
    ("rounds-string", _policy(V1, _targs("rounds", "4")), "training_args.rounds"),
    ("v-ref-negative", _policy(V1, _targs("v_ref", -20)), "training_args.v_ref"),
    ("weights-1e38", _policy(V1, tensors=_scale("layers.1.weight", 1e38)),
     "tensor layers.1.weight has |value| up to 1e+38"),
    ("weights-nan", _policy(V1, tensors=_scale("layers.0.bias", np.nan)),
     "tensor layers.0.bias holds non-finite"),
    ("weights-int", _policy(V1, tensors=lambda w: w.__setitem__(
        "layers.2.bias", np.zeros(1, dtype=np.int32))), "not floating point"),
]
COMMANDS = {
    "evaluate": lambda p, t: ["evaluate", "--policy", p, "--seeds", "2", "--n", "20",
                              "--no-oracle", "--out", t / "new"],
    "run": lambda p, t: ["run", TINY, "--policy", p, "--end", "5", "--no-progress",
                         "--out", t / "new"],
    "experiment": lambda p, t: ["experiment", "generalization", "--trials", "4", "--n", "20",
                                "--policies", "drl,ps2", "--workers", "1", "--no-progress",
                                "--policy", p, "--out", t / "new"],
}


@pytest.mark.parametrize("command", COMMANDS)
@pytest.mark.parametrize("make, match", [c[1:] for c in POLICY_CASES],
                         ids=[c[0] for c in POLICY_CASES])
def test_bad_policy_files_are_one_line_before_any_work(tmp_path, capsys, command, make, match):
    stem = make(tmp_path)
    before = snapshot(tmp_path)
    spelling = str(stem) + (".json" if command == "evaluate" else ".safetensors")
    rc = cli(*COMMANDS[command](spelling, tmp_path))
    err = capsys.readouterr().err
    assert rc == 2, err
    one_error_line(err, match)
    assert snapshot(tmp_path) == before  # nothing changed, nothing created
    assert sorted(p.name for p in tmp_path.iterdir()) == ["pol"]


# ------------------------------------------------------------------------ checkpoints

TRAIN = ("--n", "20", "--episodes-per-iter", "2", "--rounds", "2", "--val-episodes", "2",
         "--threads", "1", "--no-progress")


@pytest.fixture(scope="module")
def trained(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("ck") / "h16"
    assert cli("train", "--out", out, "--iterations", "2", "--hidden", "16", *TRAIN) == 0
    return out


def _edit_ck(edit):
    def make(d: Path) -> None:
        import torch

        ck = torch.load(d / "checkpoint.pt", weights_only=True)
        edit(ck)
        torch.save(ck, d / "checkpoint.pt")
    return make


def _drop_copy(ck):  # a checkpoint of an older platoonctl: no copy of its settings
    ck.pop("args_json")


def _no_args(d: Path) -> None:
    (d / "args.json").unlink()


def _both(*fs):
    def make(d: Path) -> None:
        for f in fs:
            f(d)
    return make


CK_CASES = [
    ("args-json-list", lambda d: (d / "args.json").write_text("[1, 2]"), (),
     "args.json: the settings must be a JSON object"),
    ("args-json-garbage", lambda d: (d / "args.json").write_text("{nope"), (),
     "unreadable settings"),
    ("no-args-json-other-hidden", _no_args, (),  # the checkpoint's own copy says --hidden 16
     "settings differ from the checkpointed run: hidden (see the copy in"),
    ("no-args-json-no-copy", _both(_no_args, _edit_ck(_drop_copy)), ("--hidden", "16"),
     "args.json is missing and the checkpoint holds no copy"),
    ("args-json-says-32-actor-16", _both(_edit_ck(_drop_copy), lambda d: (d / "args.json")
                                         .write_text(json.dumps({"hidden": 32}))), (),
     "its actor has 16 inputs and hidden widths [16, 16], these settings ask for 16 inputs "
     "and --hidden 32"),
    ("iteration-string", _edit_ck(lambda ck: ck.__setitem__("iteration", "abc")),
     ("--hidden", "16"), "iteration must be a non-negative integer, got 'abc'"),
    ("iteration-negative", _edit_ck(lambda ck: ck.__setitem__("iteration", -3)),
     ("--hidden", "16"), "iteration must be a non-negative integer"),
    ("wall-nan", _edit_ck(lambda ck: ck.__setitem__("wall_s", float("nan"))),
     ("--hidden", "16"), "wall_s must be a non-negative number"),
    ("actor-1e38", _edit_ck(lambda ck: ck["actor"]["net.0.weight"].fill_(1e38)),
     ("--hidden", "16"), "tensor actor.net.0.weight has |value| up to 1e+38"),
    ("opt-nan", _edit_ck(lambda ck: next(iter(ck["opt"]["state"].values()))["exp_avg"]
                         .fill_(float("nan"))), ("--hidden", "16"), "holds non-finite"),
    ("rng-garbage", _edit_ck(lambda ck: ck.__setitem__("np_rng", "x")), ("--hidden", "16"),
     "np_rng is not a saved numpy generator state"),
]


@pytest.mark.parametrize("edit, extra, match", [c[1:] for c in CK_CASES],
                         ids=[c[0] for c in CK_CASES])
def test_bad_checkpoints_are_one_line_before_any_work(trained, tmp_path, capsys, edit, extra,
                                                      match):
    d = tmp_path / "h16"
    shutil.copytree(trained, d)
    edit(d)
    before = snapshot(tmp_path)
    rc = cli("train", "--out", d, "--resume", "--iterations", "4", *extra, *TRAIN)
    err = capsys.readouterr().err
    assert rc == 2, err
    one_error_line(err, match)
    assert snapshot(tmp_path) == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["h16"]  # no h16.partial copy


def test_resume_without_args_json_uses_the_checkpoints_copy(trained, tmp_path, capsys):
    d = tmp_path / "h16"
    shutil.copytree(trained, d)
    _no_args(d)
    assert cli("train", "--out", d, "--resume", "--iterations", "3", "--hidden", "16",
               *TRAIN) == 0
    capsys.readouterr()
    assert json.loads((d / "args.json").read_text())["hidden"] == 16


# ------------------------------------------------------------------------ scenarios


def _scenario(edit):
    def make(t: Path) -> Path:
        d = t / "scen"
        shutil.copytree(TINY, d)
        r = d / "routes.rou.xml"
        r.write_text(edit(r.read_text()))
        return d / "scenario.sumocfg"
    return make


def _only(flow: str):
    """The tiny scenario's vehicles replaced by one flow."""
    def edit(s: str) -> str:
        i, j = s.index("    <vehicle "), s.index("</routes>")
        return s[:i] + f'    <flow id="f" type="hv" route="r0" {flow} departSpeed="20"/>\n' + s[j:]
    return edit


def _loop(t: Path) -> Path:
    (t / "scen").mkdir()
    os.symlink("b.sumocfg", t / "scen" / "a.sumocfg")
    os.symlink("a.sumocfg", t / "scen" / "b.sumocfg")
    return t / "scen" / "a.sumocfg"


SCEN_CASES = [
    ("vehicle-param-XAV", _scenario(lambda s: s.replace(
        '<param key="platoonctl.type" value="CHV"/>\n    </vehicle>',
        '<param key="platoonctl.type" value="XAV"/>\n    </vehicle>')),
     "vehicle 'v0': param platoonctl.type='XAV' is not CAV, CHV, AV or HV"),
    ("depart-triggered", _scenario(lambda s: s.replace('id="v3" type="cav" route="r0" depart="0"',
                                                       'id="v3" type="cav" route="r0" '
                                                       'depart="triggered"')),
     'depart="triggered" waits for a person'),
    ("depart-containerTriggered", _scenario(lambda s: s.replace(
        'id="v3" type="cav" route="r0" depart="0"',
        'id="v3" type="cav" route="r0" depart="containerTriggered"')), "waits for a container"),
    ("flow-number-0", _scenario(_only('begin="0" end="10" number="0"')),
     "yield no vehicle (as an empty route file): flow 'f' (number=\"0\")"),
    ("flow-begin-is-end", _scenario(_only('begin="5" end="5" vehsPerHour="100"')),
     "flow 'f' (begin=\"5\" = end=\"5\")"),
    ("flow-vehs-per-hour-0", _scenario(_only('begin="0" end="10" vehsPerHour="0"')),
     "vehsPerHour=\"0\""),
    ("flow-probability-0", _scenario(_only('begin="0" end="10" probability="0"')),
     "probability=\"0\""),
    ("sumocfg-symlink-loop", _loop, "(a symlink loop)"),
]


@pytest.mark.sumo
@pytest.mark.parametrize("make, match", [c[1:] for c in SCEN_CASES],
                         ids=[c[0] for c in SCEN_CASES])
def test_scenarios_that_cannot_work_are_refused_before_simulating(tmp_path, capsys, make, match):
    cfg = make(tmp_path)
    before = {p: os.readlink(p) if p.is_symlink() else p.read_bytes()
              for p in tmp_path.rglob("*") if p.is_symlink() or p.is_file()}
    rc = cli("run", cfg, "--end", "5", "--no-progress", "--out", tmp_path / "new")
    err = capsys.readouterr().err
    assert rc == 2, err
    one_error_line(err, match)
    assert {p: os.readlink(p) if p.is_symlink() else p.read_bytes()
            for p in tmp_path.rglob("*") if p.is_symlink() or p.is_file()} == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["scen"]  # no run directory


def test_a_number_0_flow_yields_nothing_in_sumo_too():
    """The rule's premise, checked with SUMO's own parser: no vehicle from such a flow."""
    import xml.etree.ElementTree as ET

    from platoonctl.sumo.inputs import flow_without_vehicles

    def why(attrs: str) -> str | None:
        return flow_without_vehicles(ET.fromstring(f'<flow id="f" {attrs}/>'))

    assert why('number="0"') and why('begin="5" end="5" period="1"')
    assert why('begin="5" end="5" number="3"') is None  # SUMO inserts 3 at t=5 (measured)
    assert why('begin="0" end="10" number="2"') is None and why('vehsPerHour="10"') is None


# ------------------------------------------------------------------------ warnings


def _untyped_hv(t: Path) -> Path:
    d = t / "scen"
    shutil.copytree(TINY, d)
    r = d / "routes.rou.xml"
    s = r.read_text()
    i = s.index('<vType id="hv"')
    j = s.index("</vType>", i)
    r.write_text(s[:i] + s[i:j].replace('<param key="platoonctl.type" value="HV"/>', "")
                 + s[j:])
    return d / "scenario.sumocfg"


def _zero_flow_beside(t: Path) -> Path:
    cfg = _untyped_hv(t)
    r = cfg.parent / "routes.rou.xml"
    s = r.read_text()
    r.write_text(s.replace("</routes>", '    <flow id="z" type="hv" route="r0" begin="0" '
                           'end="10" number="0"/>\n</routes>'))
    return cfg


RUN_WARNINGS = [
    ("type-map-contradiction", _untyped_hv, ("--type-map", "hv=HV,hv=CAV"),
     "--type-map entry 'hv=CAV' contradicts (first wins: HV) the earlier 'hv=HV'"),
    ("type-map-repeat", _untyped_hv, ("--type-map", "hv=HV,hv=HV"), "repeats the earlier"),
    ("type-map-shadowed", _untyped_hv, ("--type-map", "h*=HV,hv=AV"),
     "--type-map entry 'hv=AV' is shadowed"),
    ("zero-flow-beside-others", _zero_flow_beside, ("--type-map", "hv=HV"),
     "flow 'z' (number=\"0\") yields no vehicle: left out"),
]


@pytest.mark.sumo
@pytest.mark.parametrize("make, extra, match", [c[1:] for c in RUN_WARNINGS],
                         ids=[c[0] for c in RUN_WARNINGS])
def test_suspicious_run_input_is_warned_and_recorded(tmp_path, capsys, make, extra, match):
    cfg = make(tmp_path)
    assert cli("run", cfg, "--end", "3", "--no-progress", "--fcd-period", "0", "--out",
               tmp_path / "r", *extra) == 0
    out = capsys.readouterr().out
    assert match in out
    assert any(match in w for w in json.loads((tmp_path / "r" / "summary.json").read_text())
               ["warnings"])


EVAL_WARNINGS = [
    ("v-e-15-30", "drl", ("--v-ref", "15", "30"),
     "v_e 15, 30 m/s is outside the v_e policy drl-paper was trained on (20-21.5 m/s)"),
    ("v-e-single-trained", "drl-v1", ("--v-ref", "21"),
     "v_e 21 m/s is outside the v_e policy drl-v1 was trained on (20 m/s)"),
    ("never-joins", _policy(V1, tensors=_scale("layers.2.bias", -1000.0)), (),
     "formed no platoon in any evaluated sequence"),
]


@pytest.mark.parametrize("pol, extra, match", [c[1:] for c in EVAL_WARNINGS],
                         ids=[c[0] for c in EVAL_WARNINGS])
def test_suspicious_evaluate_input_is_warned_and_recorded(tmp_path, capsys, pol, extra, match):
    spec = pol if isinstance(pol, str) else str(pol(tmp_path)) + ".json"
    assert cli("evaluate", "--policy", spec, "--seeds", "3", "--n", "30", "--no-oracle",
               "--out", tmp_path / "ev", *extra) == 0
    out, err = capsys.readouterr()
    line = next(ln for ln in out.splitlines() if match in ln)
    assert line.startswith("warning: ") and not err.strip()  # stderr: errors only
    doc = json.loads((tmp_path / "ev" / "evaluation.json").read_text())
    assert any(match in w for w in doc["warnings"])


def test_no_warning_inside_the_training_range(tmp_path, capsys):
    assert cli("evaluate", "--policy", "drl", "--v-ref", "20", "21.5", "--seeds", "2", "--n",
               "20", "--no-oracle", "--out", tmp_path / "ev") == 0
    assert "warning:" not in capsys.readouterr().out
    assert json.loads((tmp_path / "ev" / "evaluation.json").read_text())["warnings"] == []
