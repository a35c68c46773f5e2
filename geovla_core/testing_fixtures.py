"""Ready pytest fixtures for a planner plugin's tests, built on :mod:`geovla_core.testing` (needs pytest).

Import them into the plugin's ``tests/conftest.py``::

    from geovla_core.testing_fixtures import *  # backbone, backbone_family, dataset, one_torch_thread

``dataset``: 32 :func:`~geovla_core.testing.planning_dataset` samples (seed 0); ``backbone``: a seeded
:class:`~geovla_core.testing.TinyBackbone` in eval mode; ``backbone_family``: its family registered for the
test (yields the name); ``one_torch_thread`` (autouse): each test on one torch thread.
"""

from __future__ import annotations

from collections.abc import Iterator

import pytest
import torch

from .testing import (
    TINY_FAMILY,
    TinyBackbone,
    planning_dataset,
    registered_backbone_family,
    torch_threads,
)
from .types import PlanningInput, Trajectory

__all__ = ["backbone", "backbone_family", "dataset", "one_torch_thread"]


@pytest.fixture
def dataset() -> list[tuple[PlanningInput, Trajectory]]:
    return planning_dataset(32, seed=0)


@pytest.fixture
def backbone() -> TinyBackbone:
    torch.manual_seed(0)
    return TinyBackbone(family=TINY_FAMILY).eval()


@pytest.fixture
def backbone_family() -> Iterator[str]:
    """Registers the tiny backbone's family on the process-wide plugin manager for the test's duration."""
    with registered_backbone_family(TINY_FAMILY) as family:
        yield family


@pytest.fixture(autouse=True)
def one_torch_thread() -> Iterator[None]:
    """Tiny models on a small shared machine run several times faster on one thread (no contention)."""
    with torch_threads(1):
        yield
