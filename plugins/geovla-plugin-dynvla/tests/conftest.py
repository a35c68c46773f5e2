"""Test fixtures: a tiny backbone (not one of geovla's backbones) and a small planning dataset, from
:mod:`geovla_core.testing`."""

from __future__ import annotations

import pytest
import torch

from geovla_core import PlanningInput, Trajectory
from geovla_core.testing import (
    TinyBackbone,
    planning_dataset,
    registered_backbone_family,
    torch_threads,
)

FAMILY = "dynvla-test-tiny"


@pytest.fixture
def dataset() -> list[tuple[PlanningInput, Trajectory]]:
    return planning_dataset(32, seed=0)


@pytest.fixture
def backbone() -> TinyBackbone:
    torch.manual_seed(0)
    return TinyBackbone(family=FAMILY).eval()


@pytest.fixture
def backbone_family():
    """Registers the tiny backbone family on the process-wide manager for the test's duration."""
    with registered_backbone_family(FAMILY) as family:
        yield family


@pytest.fixture(autouse=True)
def _one_thread():
    with torch_threads(1):
        yield
