"""Errors of the scoring package; all derive from :class:`geovla_core.errors.GeovlaError`."""

from __future__ import annotations

from ..errors import DatasetError, GeovlaError, TrajectoryError


class ScoringError(GeovlaError):
    """Scoring could not run (bad option, missing reference, inconsistent inputs)."""


class SceneFormatError(DatasetError, ScoringError):
    """A scoring scene is malformed; the message names the file/line, scene token and field."""


class PredictionError(TrajectoryError, ScoringError):
    """A prediction is malformed, missing, or names an unknown scene token."""
