"""The geovla plugin: NAVSIM v1.1 metric caches and submission pickles as scoring formats.

``geovla evaluate --metric-cache DIR --predictions submission.pkl`` reaches these readers through the
``geovla_register_scoring_formats`` hook. Neither reader imports nuplan-devkit or navsim.
"""

from __future__ import annotations

from pathlib import Path

from geovla_core import hookimpl

geovla_api = ">=1.0,<2"

_PICKLE_PROTOCOL_2_PLUS = b"\x80"


class MetricCacheReader:
    """A NAVSIM metric-cache folder (``metadata/*.csv`` or ``<log>/<type>/<token>/metric_cache.pkl``), or
    one ``metric_cache.pkl``."""

    kind = "scenes"

    def can_read(self, path: Path) -> bool:
        path = Path(path)
        if path.is_file():
            return path.name == "metric_cache.pkl"
        return path.is_dir() and (any((path / "metadata").glob("*.csv")) or any(path.glob("*/*/*/metric_cache.pkl")))

    def load(self, path: Path, workers: int = 1) -> list:
        from .metric_cache import load_metric_cache, read_metric_cache

        path = Path(path)
        return [read_metric_cache(path).to_scoring_scene()] if path.is_file() else load_metric_cache(path, workers)


class SubmissionReader:
    """A NAVSIM submission pickle (``{"team_name", ..., "predictions": [{token: Trajectory}]}``)."""

    kind = "predictions"

    def can_read(self, path: Path) -> bool:
        path = Path(path)
        if not path.is_file() or path.suffix not in (".pkl", ".pickle"):
            return False
        with open(path, "rb") as f:
            return f.read(1) == _PICKLE_PROTOCOL_2_PLUS

    def load(self, path: Path) -> dict:
        from .submission import read_submission

        return read_submission(path)


@hookimpl
def geovla_register_scoring_formats(register) -> None:
    register("navsim-metric-cache", MetricCacheReader(),
             description="NAVSIM v1.1 metric caches (<cache>/<log>/<scenario_type>/<token>/metric_cache.pkl)")
    register("navsim-submission", SubmissionReader(), description="NAVSIM v1.1 submission pickles")
