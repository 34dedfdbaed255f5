from __future__ import annotations

import shutil
from pathlib import Path

import pytest
from _sumo_helpers import TINY


@pytest.fixture
def tiny_copy(tmp_path: Path) -> Path:
    """A writable copy of the tiny scenario folder."""
    dst = tmp_path / "tiny"
    shutil.copytree(TINY, dst)
    return dst
