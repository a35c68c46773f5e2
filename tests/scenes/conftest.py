"""Shared fixtures of the scene tests: bundled maps, loaded once per session."""

from __future__ import annotations

import warnings
from pathlib import Path

import pytest

from geovla_core.scenes.scene import bundled_maps_dir, load_map_cached

MAPS = bundled_maps_dir()


def map_path(rel: str) -> Path:
    return MAPS / rel


@pytest.fixture(scope="session")
def load():
    def _load(rel: str):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            return load_map_cached(str(map_path(rel)))

    return _load
