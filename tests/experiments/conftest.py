import sys
from pathlib import Path

# the task module must be importable by name in spawned workers
sys.path.insert(0, str(Path(__file__).parent))


import shutil  # noqa: E402

import pytest  # noqa: E402

_TINY = Path(__file__).resolve().parents[2] / "sumo_scenarios" / "tiny"


@pytest.fixture
def scen(tmp_path: Path) -> Path:
    """A disturbance-scenarios folder holding the tiny scenario as ``paper_p10/`` (the grid
    looks for paper_pXX/)."""
    d = tmp_path / "scen"
    shutil.copytree(_TINY, d / "paper_p10")
    return d
