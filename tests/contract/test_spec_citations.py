"""Every "SPEC §X" in the package names a section docs/spec.md has.

The code cites the resolved specification by section ("SPEC §6", "SPEC §8.2-8.4",
"SPEC §3, §6, §7"); a citation that names no heading of docs/spec.md points nowhere.  Ranges
and lists are expanded, so "SPEC §3-5" needs sections 3, 4 and 5.
"""

from __future__ import annotations

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
SPEC = ROOT / "docs" / "spec.md"

_NUM = r"\d+(?:\.\d+)*"
#: "SPEC §3", "SPEC §8.2-8.4", "SPEC §3, §6, §7", "SPEC §6-7" (the whole chain after SPEC)
_CITATION = re.compile(rf"SPEC\s*§\s*({_NUM}(?:\s*(?:[-–]\s*§?|,\s*§)\s*{_NUM})*)")
#: a heading that names a section: "## 6. Analytic ...", "### 8.2 Disturbance ..."
_HEADING = re.compile(rf"^#+\s*§?\s*({_NUM})\.?(?:\s|$)", re.M)


def _expand_range(lo: str, hi: str) -> list[str]:
    """"3"-"5" -> 3, 4, 5; "8.2"-"8.4" -> 8.2, 8.3, 8.4 (same parent); else both ends."""
    a, b = lo.split("."), hi.split(".")
    if len(a) == len(b) and a[:-1] == b[:-1] and int(a[-1]) <= int(b[-1]):
        head = ".".join(a[:-1])
        return [f"{head}.{i}" if head else str(i) for i in range(int(a[-1]), int(b[-1]) + 1)]
    return [lo, hi]


def cited_sections(text: str) -> list[str]:
    """Every section a text cites as "SPEC §...", ranges and lists expanded, in order."""
    out: list[str] = []
    for m in _CITATION.finditer(text):
        chain = m.group(1)
        for part in re.split(r",\s*§", chain):
            ends = re.findall(_NUM, part)
            out.extend(_expand_range(ends[0], ends[1]) if len(ends) == 2 else ends)
    return out


def spec_sections(text: str) -> set[str]:
    return set(_HEADING.findall(text))


def missing_citations(package: Path, spec_text: str) -> list[str]:
    """``path:line: SPEC §X`` for every citation naming a section the spec does not have."""
    have = spec_sections(spec_text)
    bad = []
    for path in sorted(package.rglob("*.py")):
        for n, line in enumerate(path.read_text().splitlines(), 1):
            for sec in cited_sections(line):
                if sec not in have:
                    bad.append(f"{path.relative_to(package.parent)}:{n}: SPEC §{sec}")
    return bad


def test_every_citation_names_a_section_of_docs_spec() -> None:
    assert SPEC.is_file(), "docs/spec.md is missing"
    bad = missing_citations(ROOT / "platoonctl", SPEC.read_text())
    assert not bad, "citations naming no section of docs/spec.md:\n" + "\n".join(bad)


def test_the_package_does_cite_the_spec() -> None:
    # guards the regex: if it stopped matching, the test above would pass vacuously
    cites = [s for p in (ROOT / "platoonctl").rglob("*.py") for s in cited_sections(p.read_text())]
    assert len(cites) >= 40
    assert {"3", "4", "5", "6", "7", "8.2"} <= set(cites)


def test_a_missing_section_is_reported(tmp_path: Path) -> None:
    pkg = tmp_path / "pkg"
    pkg.mkdir()
    (pkg / "m.py").write_text('"""Uses SPEC §8.2-8.4 and SPEC §3, §6."""\n')
    spec = "# Spec\n\n## 3. Topology\n\n## 6. Metrics\n\n### 8.2 Disturbance\n\n### 8.4 VT\n"
    bad = missing_citations(pkg, spec)
    assert bad == ["pkg/m.py:1: SPEC §8.3"]


def test_citation_forms_are_expanded() -> None:
    assert cited_sections("SPEC §3-5 applied") == ["3", "4", "5"]
    assert cited_sections("(SPEC §8.3-8.4).") == ["8.3", "8.4"]
    assert cited_sections("Problem (SPEC §3, §6, §7).") == ["3", "6", "7"]
    assert cited_sections("SPEC §7's terms; SPEC §6.") == ["7", "6"]
    assert spec_sections("## 6. Analytic\n### 8.2 Dist\n## Known departures\n") == {"6", "8.2"}
