from __future__ import annotations

import shutil
from pathlib import Path

import pytest

CACHE = Path(__file__).resolve().parent / "data" / "navsim-metric-cache" / "metric_cache"


@pytest.fixture
def cache_copy(tmp_path: Path) -> Path:
    """A writable copy of the reference metric cache (its CSV rows are relative: metric_cache/...)."""
    dst = tmp_path / "metric_cache"
    shutil.copytree(CACHE, dst)
    return dst
