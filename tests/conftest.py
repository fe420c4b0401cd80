"""Shared fixtures: the real recordings and small simulated ones."""

from __future__ import annotations

from pathlib import Path

import pytest

HERE = Path(__file__).parent
TEST_DATA = HERE / "data"
EXTERNAL = HERE.parent.parent / "shared" / "data" / "external"


def real_file(name: str) -> Path:
    """A real recording: the copy in tests/data, else ../shared/data/external; skip if neither."""
    for folder in (TEST_DATA, EXTERNAL):
        if (folder / name).exists():
            return folder / name
    pytest.skip(f"{name} is in neither tests/data nor ../shared/data/external")


@pytest.fixture
def real():
    return real_file
