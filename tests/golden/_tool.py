"""tools/golden.py loaded as a module (tools/ is not a package): the golden tests and the
other pre-recorded comparisons (tests/model/test_profile.py) share its tolerance."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def _load():
    if "golden_tool" in sys.modules:
        return sys.modules["golden_tool"]
    spec = importlib.util.spec_from_file_location("golden_tool", ROOT / "tools" / "golden.py")
    mod = importlib.util.module_from_spec(spec)
    sys.modules["golden_tool"] = mod
    spec.loader.exec_module(mod)
    return mod


golden = _load()
