"""The output-directory module: unique names, refusal, replace-after-success, resume."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from platoonctl import outdir
from platoonctl.errors import Interrupted, PlatoonctlError


def _result(d: Path, text: str = "old") -> Path:
    d.mkdir(parents=True)
    (d / "summary.json").write_text(text)
    return d


def test_default_names_are_unique_and_reserved(tmp_path):
    ods = [outdir.prepare(None, default_parent=tmp_path, default_stem="tiny_ps2_sumo")
           for _ in range(50)]
    assert len({od.final for od in ods}) == 50
    for od in ods:
        assert re.fullmatch(r"tiny_ps2_sumo_\d{8}-\d{6}-\d{3}_[0-9a-f]{6}", od.final.name)
        assert od.work.is_dir() and od.work.name == od.final.name + ".partial"
        assert not od.final.exists()


def test_success_renames_partial_into_place(tmp_path):
    od = outdir.prepare(tmp_path / "r")
    with outdir.session(od):
        (od.work / "a.txt").write_text("new")
    assert (tmp_path / "r" / "a.txt").read_text() == "new"
    assert not od.work.exists()


@pytest.mark.parametrize("exc", [Interrupted(15), KeyboardInterrupt(), ValueError("bad x")])
def test_failure_keeps_partial_marked_and_old_result(tmp_path, exc):
    old = _result(tmp_path / "r")
    od = outdir.prepare(old, overwrite=True)
    with pytest.raises(type(exc)), outdir.session(od):
        (od.work / "summary.json").write_text("new, incomplete")
        raise exc
    assert (old / "summary.json").read_text() == "old"
    status = (od.work / "status.json").read_text()
    assert '"complete": false' in status
    assert exc.kept == od.work


def test_failure_before_any_output_leaves_nothing(tmp_path):
    od = outdir.prepare(tmp_path / "r")
    with pytest.raises(ValueError), outdir.session(od):
        raise ValueError("bad")
    assert not od.work.exists() and not od.final.exists()


def test_overwrite_replaces_only_on_success(tmp_path):
    old = _result(tmp_path / "r")
    od = outdir.prepare(old, overwrite=True)
    assert (old / "summary.json").read_text() == "old"  # untouched while the new run works
    with outdir.session(od):
        (od.work / "summary.json").write_text("new")
    assert (old / "summary.json").read_text() == "new"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["r"]  # no .old or .partial left


@pytest.mark.parametrize(
    "setup, kwargs, match",
    [
        (lambda t: _result(t / "r"), {}, "already holds a result"),
        (lambda t: _result(t / "r"), {"resumable": True}, "--overwrite (replaces it once the "
                                                           "new run has succeeded) or --resume"),
        (lambda t: _result(t / "r.partial"), {}, "r.partial exists"),
        (lambda t: (t / "r").write_text("x"), {}, "exists and is not a directory"),
        (lambda t: None, {"resume": True}, "nothing to resume"),
        (lambda t: None, {"resume": True, "overwrite": True}, "exclude each other"),
    ],
    ids=["existing", "existing-resumable", "partial", "file", "resume-nothing", "both-flags"],
)
def test_refusals(tmp_path, setup, kwargs, match):
    setup(tmp_path)
    before = {p.name for p in tmp_path.iterdir()}
    with pytest.raises(PlatoonctlError, match=re.escape(match)):
        outdir.prepare(tmp_path / "r", **kwargs)
    assert {p.name for p in tmp_path.iterdir()} == before


def test_unwritable_parent(tmp_path):
    (tmp_path / "f").write_text("")
    with pytest.raises(PlatoonctlError, match="cannot create"):
        outdir.prepare(tmp_path / "f" / "r")
    with pytest.raises(PlatoonctlError, match="not a directory"):
        outdir.check_writable_dir(tmp_path / "f" / "r")


def test_empty_existing_directory_is_free(tmp_path):
    (tmp_path / "r").mkdir()
    od = outdir.prepare(tmp_path / "r")
    with outdir.session(od):
        (od.work / "a").write_text("1")
    assert (tmp_path / "r" / "a").read_text() == "1"


def test_resume_of_a_finished_result_works_on_a_copy(tmp_path):
    old = _result(tmp_path / "r")
    od = outdir.prepare(old, resume=True, check_resume=lambda d: None)
    assert (od.work / "summary.json").read_text() == "old"
    with pytest.raises(Interrupted), outdir.session(od):
        (od.work / "summary.json").write_text("more")
        raise Interrupted(2)
    assert (old / "summary.json").read_text() == "old"  # the finished result is intact
    od = outdir.prepare(old, resume=True)  # continues the interrupted copy in place
    assert (od.work / "summary.json").read_text() == "more"
    with outdir.session(od):
        pass
    assert (old / "summary.json").read_text() == "more"
    assert not (old / "status.json").exists()


def test_resume_check_runs_before_anything_is_copied(tmp_path):
    old = _result(tmp_path / "r")

    def refuse(d: Path) -> None:
        raise PlatoonctlError("resume: no checkpoint")

    with pytest.raises(PlatoonctlError, match="no checkpoint"):
        outdir.prepare(old, resume=True, check_resume=refuse)
    assert not (tmp_path / "r.partial").exists()
