"""The package's bundled files: SUMO scenarios, shipped policies, data files.

Every lookup goes through ``importlib.resources`` on the ``platoonctl`` package, so it does not
depend on the working directory and is the same in a checkout, an editable install and an
installed wheel:

- ``platoonctl/bundled/sumo_scenarios/`` and ``platoonctl/bundled/policies/`` are, in the source
  tree, links to the checkout's ``sumo_scenarios/`` and ``policies/``; the wheel holds copies
  (``[tool.setuptools.package-data]`` in pyproject.toml);
- ``platoonctl/data/`` holds data files (e.g. the VT-Micro coefficients).

SUMO and the policy loader need real files, so every function returns a filesystem ``Path``
(pip installs wheels unpacked; a zipped install is refused with one line).
"""

from __future__ import annotations

import shutil
from importlib import resources
from pathlib import Path

from platoonctl.errors import PlatoonctlError

#: the bundled scenario every command uses by default (``platoonctl run``)
DEFAULT_SCENARIO_NAME = "default"
#: the file of a bundled scenario that SUMO is started with
SCENARIO_FILE = "scenario.sumocfg"


class ResourceError(PlatoonctlError, ValueError):
    """A bundled file that is not there (a broken install) or an unknown bundled name."""


def _package_dir(*parts: str) -> Path:
    t = resources.files("platoonctl").joinpath(*parts)
    if not isinstance(t, Path):  # a zip import: SUMO cannot open files inside an archive
        raise ResourceError(f"resources: platoonctl is installed as {t!s}, not as files on disk; "
                            "reinstall it with pip (unpacked)")
    # resolve: in a checkout the bundled folders are links to sumo_scenarios/ and policies/,
    # so printed paths are the checkout's own
    return t.resolve()


def scenarios_dir() -> Path:
    """The folder of the bundled SUMO scenarios (one sub-folder per scenario)."""
    return _package_dir("bundled", "sumo_scenarios")


def policies_dir() -> Path:
    """The folder of the shipped trained policies (``<stem>.safetensors`` + ``<stem>.json``)."""
    return _package_dir("bundled", "policies")


def data_file(name: str) -> Path:
    """A data file of the package (``platoonctl/data/NAME``)."""
    p = _package_dir("data", name)
    if not p.is_file():
        raise ResourceError(f"resources: data file {name} is not installed ({p})")
    return p


def scenario_names() -> list[str]:
    """Names of the bundled scenarios (folders holding a scenario.sumocfg), sorted."""
    d = scenarios_dir()
    if not d.is_dir():
        return []
    return sorted(p.name for p in d.iterdir() if (p / SCENARIO_FILE).is_file())


def scenario_dir(name: str) -> Path:
    """The folder of the bundled scenario NAME; ResourceError naming the known ones if absent."""
    d = scenarios_dir() / name
    if not name or "/" in name or name.startswith(".") or not (d / SCENARIO_FILE).is_file():
        known = ", ".join(scenario_names()) or "none installed"
        raise ResourceError(f"scenario: {name!r} is not a bundled scenario (bundled: {known})")
    return d


def scenario_file(name: str) -> Path:
    """The .sumocfg of the bundled scenario NAME."""
    return scenario_dir(name) / SCENARIO_FILE


def default_scenario() -> Path:
    """The folder of the bundled default scenario (30 vehicles, 240 s)."""
    return scenarios_dir() / DEFAULT_SCENARIO_NAME


#: the checkout's folder of the bundled scenarios, as the docs' commands name it
CHECKOUT_SCENARIOS = "sumo_scenarios"


def bundled_path(spec: str | Path) -> Path | None:
    """A relative path that does not exist here but names a bundled scenario's file or
    folder: ``flows_mixed/types.toml``, or the docs' checkout form
    ``sumo_scenarios/flows_mixed/types.toml`` (so the docs' commands run from any folder, a
    wheel install included).  None when it names nothing bundled."""
    p = Path(spec)
    if p.is_absolute() or p.exists() or not p.parts:
        return None
    parts = p.parts[1:] if p.parts[0] == CHECKOUT_SCENARIOS else p.parts
    if not parts or parts[0] not in scenario_names():
        return None
    found = scenarios_dir().joinpath(*parts)
    return found if found.exists() else None


def scenario_arg(spec: str | Path) -> Path:
    """A scenario as given on the command line: an existing file or folder as it is, else the
    name of a bundled scenario (``platoonctl run paper_p20`` from any folder) or a path into
    one (bundled_path: ``sumo_scenarios/flows_mixed``)."""
    p = Path(spec)
    if p.exists():
        return p
    if str(spec) in scenario_names():
        return scenario_dir(str(spec))
    return bundled_path(p) or p  # the caller reports a missing path as it always has


def copy_scenario(name: str, dest: str | Path, overwrite: bool = False) -> Path:
    """Write the bundled scenario NAME into the new folder DEST (for a user to edit); returns
    the copied .sumocfg.  An existing non-empty DEST is refused unless ``overwrite``."""
    src = scenario_dir(name)
    out = Path(dest)
    if out.exists() and not out.is_dir():
        raise ResourceError(f"scenarios copy: {out} exists and is not a folder")
    if out.is_dir() and any(out.iterdir()) and not overwrite:
        raise ResourceError(f"scenarios copy: {out} exists and is not empty (give --overwrite)")
    created = not out.exists()
    try:
        out.mkdir(parents=True, exist_ok=True)
        for f in sorted(src.iterdir()):
            if f.is_file():
                _copy_to(f, out / f.name)
    except BaseException:
        if created:  # a folder this copy made holds nothing of the user's
            shutil.rmtree(out, ignore_errors=True)
        raise
    return out / SCENARIO_FILE


def _copy_to(src: Path, target: Path) -> None:
    """Copy one file; a failed write (a full disk) names the target, not the bundled source,
    and leaves no half-written target."""
    try:
        shutil.copyfile(src, target)
    except OSError as exc:
        target.unlink(missing_ok=True)
        raise OSError(exc.errno, exc.strerror or str(exc), str(target)) from None
