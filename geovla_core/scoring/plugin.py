"""Built-in plugin: registers the ``pdms`` and ``openloop`` scorers through ``geovla_register_scorers``."""

from __future__ import annotations

from typing import Any

from ..hookspecs import hookimpl


def build_pdms(**options: Any):
    """``PDMScorer(workers=1, cache_dir=None, chunk_size=64, progress=False, executor="local")``."""
    from .pdms import PDMScorer

    return PDMScorer(**options)


def build_openloop(**options: Any):
    from .openloop import OpenLoopScorer

    return OpenLoopScorer(**options)


@hookimpl
def geovla_register_scorers(register) -> None:
    register("pdms", build_pdms, description="NAVSIM v1.1 PDM score (NC, DAC, TTC, C, EP; DDC weight 0)")
    register("openloop", build_openloop, description="open-loop L2 at 1/2/3 s and collision rate")
