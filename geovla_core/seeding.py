"""Seeding: every stage and every experiment row draws from its own seeded generator.

    with isolated_rng(derive_seed(cfg.seed, "stage2", "dynvla")):
        planner = factory(...)          # decoder initialisation
        finetune(planner, ...)          # batch order, dropout, noise draws

Inside :func:`isolated_rng` the global Python, NumPy and torch generators are seeded; on exit they are
put back as they were, so what a block draws never depends on what ran before it and never changes
what runs after it. :func:`derive_seed` turns a base seed and names into an independent 63-bit seed
(a hash, so adding a row never shifts the seeds of the others).

Reproducibility: the same config on the same machine with the same thread count gives bitwise the
same weights on CPU. Bitwise equality across *different* thread counts is not promised: torch's CPU
kernels split reductions (matmul, sums) by thread, so float rounding differs with
``torch.get_num_threads()`` (set ``OMP_NUM_THREADS=1`` or ``torch.set_num_threads(1)`` to compare
runs made on machines with different core counts). On GPU, bitwise equality also needs
``torch.use_deterministic_algorithms(True)`` (and ``CUBLAS_WORKSPACE_CONFIG=:4096:8``).
"""

from __future__ import annotations

import hashlib
import random
from contextlib import contextmanager
from typing import Any, Iterator

import numpy as np

__all__ = ["derive_seed", "isolated_rng", "seed_everything"]


def derive_seed(seed: int, *names: Any) -> int:
    """An independent seed for the stream named ``names`` under ``seed`` (stable across runs and Python versions)."""
    text = "\x1f".join([str(int(seed)), *(str(n) for n in names)])
    return int.from_bytes(hashlib.sha256(text.encode()).digest()[:8], "little") >> 1


def seed_everything(seed: int) -> None:
    """Seed Python's ``random``, NumPy's global generator and torch (CPU and every CUDA device)."""
    random.seed(seed)
    np.random.seed(seed % 2**32)
    import torch

    torch.manual_seed(seed)  # also seeds every CUDA device


@contextmanager
def isolated_rng(seed: int) -> Iterator[None]:
    """Run the block with all global generators seeded by ``seed``; restore them afterwards."""
    import torch

    py_state, np_state = random.getstate(), np.random.get_state()
    torch_state = torch.random.get_rng_state()
    cuda_states = torch.cuda.get_rng_state_all() if torch.cuda.is_available() and torch.cuda.is_initialized() else None
    seed_everything(seed)
    try:
        yield
    finally:
        random.setstate(py_state)
        np.random.set_state(np_state)
        torch.random.set_rng_state(torch_state)
        if cuda_states is not None:
            torch.cuda.set_rng_state_all(cuda_states)
