"""The README's main job: build scenes and Geo-QA, train both planners as baseline and as Geo-VLA,
score them on held-out maps and print the paper's Table 1 columns (:func:`run_quickstart`)."""

from .pipeline import QuickstartResult, load_quickstart_config, run_quickstart

__all__ = ["QuickstartResult", "load_quickstart_config", "run_quickstart"]
