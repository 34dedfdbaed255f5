"""Bundled files (platoonctl.resources): found from any working directory, all of them in the
wheel's package data, `platoonctl scenarios` lists and copies them, `--version`."""

from __future__ import annotations

import fnmatch
import subprocess
import sys
import tomllib
from importlib import metadata
from pathlib import Path

import pytest

import platoonctl
from platoonctl import resources
from platoonctl.cli import main
from platoonctl.policy.base import POLICY_DIR, SHIPPED_POLICIES, trained_policy_path

ROOT = Path(__file__).resolve().parents[2]
#: the scenarios issue 21 names as bundled (more may ship)
REQUIRED = ("default", "tiny", "paper_p10", "paper_p20", "paper_p30", "paper_p40", "flows_mixed",
            "multi_edge")


def test_bundled_scenarios_and_policies_are_the_checkouts() -> None:
    assert set(REQUIRED) <= set(resources.scenario_names())
    # in a checkout the package's bundled folders are the checkout's own (links)
    assert resources.scenarios_dir() == (ROOT / "sumo_scenarios").resolve()
    assert resources.policies_dir() == POLICY_DIR == (ROOT / "policies").resolve()
    for name in REQUIRED:
        assert resources.scenario_file(name).is_file()
    assert resources.default_scenario() == resources.scenario_dir("default")
    for fname in SHIPPED_POLICIES.values():
        assert (POLICY_DIR / fname).is_file()
        assert (POLICY_DIR / fname.replace(".safetensors", ".json")).is_file()
    assert resources.data_file("vt_micro_coefficients.json").is_file()


def test_lookups_do_not_depend_on_the_working_directory(tmp_path: Path,
                                                        monkeypatch: pytest.MonkeyPatch) -> None:
    before = (resources.scenarios_dir(), resources.policies_dir(), trained_policy_path("drl"))
    monkeypatch.chdir(tmp_path)
    (tmp_path / "sumo_scenarios" / "default").mkdir(parents=True)  # a decoy: not used
    after = (resources.scenarios_dir(), resources.policies_dir(), trained_policy_path("drl"))
    assert before == after and all(p.is_absolute() for p in after)
    from platoonctl.experiments.dist_design import default_scenarios_dir
    from platoonctl.experiments.faults import default_scenario

    assert default_scenarios_dir() == resources.scenarios_dir()
    assert default_scenario(0.3) == resources.scenario_file("paper_p30")


def test_package_data_globs_cover_every_bundled_file() -> None:
    """pyproject's package-data puts every file of sumo_scenarios/ and every shipped policy into
    the wheel (CI builds and installs the wheel; this catches a new file kind early)."""
    cfg = tomllib.loads((ROOT / "pyproject.toml").read_text())
    globs = cfg["tool"]["setuptools"]["package-data"]["platoonctl"]
    pkg = Path(platoonctl.__file__).parent

    def shipped(rel: str) -> bool:
        return any(fnmatch.fnmatch(rel, g) and rel.count("/") == g.count("/") for g in globs)

    bundled = pkg / "bundled"
    files = [p for d in ("sumo_scenarios", "policies") for p in (bundled / d).glob("**/*")
             if p.is_file() and "training" not in p.relative_to(bundled / d).parts]
    files += [p for p in (pkg / "data").rglob("*") if p.is_file() and p.suffix != ".pyc"]
    assert len(files) > 50
    missing = [str(p.relative_to(pkg)) for p in files if not shipped(str(p.relative_to(pkg)))]
    assert missing == []
    assert shipped("py.typed")


def test_scenario_argument_takes_a_bundled_name(tmp_path: Path,
                                                monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)
    assert resources.scenario_arg("paper_p20") == resources.scenario_dir("paper_p20")
    (tmp_path / "paper_p20").mkdir()  # an existing path wins over the bundled name
    assert resources.scenario_arg("paper_p20") == Path("paper_p20")
    assert resources.scenario_arg("nowhere/x.sumocfg") == Path("nowhere/x.sumocfg")
    with pytest.raises(resources.ResourceError, match="bundled: .*paper_p10"):
        resources.scenario_dir("nope")
    for bad in ("", "../policies", ".hidden", "default/../tiny"):
        with pytest.raises(resources.ResourceError):
            resources.scenario_dir(bad)


def test_scenarios_command_lists_and_copies(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    assert main(["scenarios"]) == 0
    out = capsys.readouterr().out
    for name in REQUIRED:
        assert f"  {name} " in out
    assert "100 vehicles, CAV/CHV/AV/HV 20/20/30/30 %, step 0.01 s, end 900 s" in out
    assert main(["scenarios", "list"]) == 0
    assert capsys.readouterr().out == out

    dest = tmp_path / "mine"
    assert main(["scenarios", "copy", "tiny", str(dest)]) == 0
    assert "copied tiny" in capsys.readouterr().out
    src = resources.scenario_dir("tiny")
    assert sorted(p.name for p in dest.iterdir()) == sorted(p.name for p in src.iterdir())
    for p in src.iterdir():
        assert (dest / p.name).read_bytes() == p.read_bytes()
    # refused: non-empty target, unknown name, a file as target; one line, exit 2
    for argv in (["copy", "tiny", str(dest)], ["copy", "nope", str(tmp_path / "n")],
                 ["copy", "tiny", str(dest / "scenario.sumocfg")]):
        assert main(["scenarios", *argv]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and "platoonctl scenarios: error:" in err
    assert main(["scenarios", "copy", "tiny", str(dest), "--overwrite"]) == 0


def test_version_is_the_package_metadata() -> None:
    out = subprocess.run([sys.executable, "-m", "platoonctl", "--version"], capture_output=True,
                         text=True, timeout=60, check=True).stdout
    assert out.strip() == f"platoonctl {platoonctl.__version__}"
    assert metadata.version("platoonctl") == platoonctl.__version__
    md = metadata.metadata("platoonctl")
    assert md["Requires-Python"] == ">=3.11"
    assert md["License-Expression"] == "EPL-2.0"
    assert any(c.startswith("Programming Language :: Python :: 3.11")
               for c in md.get_all("Classifier"))
    reqs = md.get_all("Requires-Dist")
    # torch only through the extras, pinned exactly (a looser range pulls a CUDA build)
    torch_reqs = [r for r in reqs if r.startswith("torch")]
    assert torch_reqs and all(r.startswith("torch==2.13.0;") and "extra ==" in r
                              for r in torch_reqs)
