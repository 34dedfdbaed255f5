"""Shared fixtures of the contract tables."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest


@pytest.fixture
def prev(previous: Path, tmp_path: Path) -> Path:
    """A private copy of the module's finished result (its ``previous`` fixture): the
    'previous result' each case must leave byte-identical."""
    dst = tmp_path / "prev"
    shutil.copytree(previous, dst)
    return dst
