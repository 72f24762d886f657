"""Shared test fixtures: locating ../shared (third-party test data) and small meshes."""

from __future__ import annotations

from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
SHARED = (REPO.parent / "shared").resolve()


def shared_path(*parts: str) -> Path:
    """Path into ../shared, skipping the calling test when it is absent."""
    p = SHARED.joinpath(*parts)
    if not p.exists():
        pytest.skip(f"third-party test data not available: {p}")
    return p


@pytest.fixture
def shared():
    return shared_path
