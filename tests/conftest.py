"""Shared pytest set-up: the hypothesis profiles.

"ci" (default): derandomized, so every run checks the same examples, and modest in size so
the pure-core suite stays fast.  "dev": random and larger, for hunting bugs locally:
HYPOTHESIS_PROFILE=dev python -m pytest tests/core
"""

from __future__ import annotations

import os
import tempfile

from hypothesis import HealthCheck, settings
from hypothesis.configuration import set_hypothesis_home_dir

# hypothesis' own files (its constants cache) outside the checkout
set_hypothesis_home_dir(os.path.join(tempfile.gettempdir(), f"platoonctl-hypothesis-{os.getuid()}"))

settings.register_profile(
    "ci",
    derandomize=True,
    database=None,  # derandomized: no example database (and no .hypothesis/ in the checkout)
    max_examples=60,
    deadline=None,
    print_blob=True,
    suppress_health_check=[HealthCheck.too_slow],
)
settings.register_profile("dev", max_examples=1000, deadline=None, print_blob=True)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "ci"))


# ------------------------------------------------------------------ nothing written to the checkout
# The suite writes only to temporary folders (issue 18): at the end of the session every file
# that appeared in the checkout (git status: untracked or ignored, caches of Python, pytest and
# ruff and the venv aside) fails the session, naming them.

_ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
_CACHES = ("__pycache__", ".pytest_cache", ".ruff_cache", ".venv", "venv/", ".egg-info")


def _checkout_files() -> set[str] | None:
    import subprocess

    try:
        r = subprocess.run(["git", "status", "--porcelain", "--ignored", "-uall"], cwd=_ROOT,
                           capture_output=True, text=True, timeout=30, check=True)
    except (OSError, subprocess.SubprocessError):
        return None  # not a git checkout (an sdist): nothing to compare
    paths = {ln[3:] for ln in r.stdout.splitlines() if ln[:2] in ("??", "!!")}
    return {p for p in paths if not any(c in p for c in _CACHES)}


def pytest_sessionstart(session) -> None:
    session.config._checkout_before = _checkout_files()


def pytest_sessionfinish(session, exitstatus) -> None:
    before = getattr(session.config, "_checkout_before", None)
    after = _checkout_files() if before is not None else None
    if before is None or after is None:
        return
    new = sorted(after - before)
    if new:
        session.config.get_terminal_writer().line(
            f"\nERROR: the test suite wrote into the checkout {_ROOT}: {', '.join(new[:10])}"
            + (" ..." if len(new) > 10 else ""), red=True)
        session.exitstatus = 1
