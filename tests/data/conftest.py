"""Fixtures for the data tests."""

from __future__ import annotations

from pathlib import Path

import pytest
from data_helpers import record


@pytest.fixture
def dataset(tmp_path: Path) -> Path:
    """A dataset of two complete raw episodes, 10 ticks each."""
    root = tmp_path / "ds"
    record(root)
    return root
