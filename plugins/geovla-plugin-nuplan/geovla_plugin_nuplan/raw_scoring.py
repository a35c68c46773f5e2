"""Raw NAVSIM data as a scoring format: ``geovla evaluate --metric-cache <data root>`` without a metric cache.

A data root holds ``navsim_logs/<split>/<log>.pkl`` and, unless ``NUPLAN_MAPS_ROOT`` names them elsewhere,
``maps/`` (``nuplan-maps-v1.0.json``, ``<location>/<version>/map.gpkg``). Every NAVSIM scene of every log
becomes the scoring scene its metric cache would give (:mod:`.raw_metric_cache`: ego state, 51-frame
observation, drivable map, route lanes, centreline, PDM-Closed's trajectory, the logged expert for
``--human``). The path may also be one split folder (``navsim_logs/<split>``) or one log file.
"""

from __future__ import annotations

import os
from pathlib import Path

from geovla_core.errors import MapError

NAVSIM_LOGS = "navsim_logs"
# NAVSIM's NavSimScenario renames this one location of the logs to its nuPlan map name
_LOCATION_ALIASES = {"las_vegas": "us-nv-las-vegas-strip"}


def _layout(path: Path) -> tuple[Path, list[Path]]:
    """(data root, log files) of a data root, a split folder or one log file."""
    if path.is_file():
        return path.parent.parent.parent, [path]
    if (path / NAVSIM_LOGS).is_dir():
        return path, sorted((path / NAVSIM_LOGS).glob("*/*.pkl"))
    return path.parent.parent, sorted(path.glob("*.pkl"))


def maps_root(data_root: Path) -> Path:
    """``<data root>/maps`` when present, else ``$NUPLAN_MAPS_ROOT``."""
    if (data_root / "maps").is_dir():
        return data_root / "maps"
    env = os.environ.get("NUPLAN_MAPS_ROOT")
    if env:
        return Path(env)
    raise MapError(f"{data_root}: no maps/ folder and NUPLAN_MAPS_ROOT is not set (where are the nuPlan maps?)")


def load_raw_scenes(path: str | Path, progress: bool = True) -> list:
    """The scoring scenes of every NAVSIM scene under ``path`` (see the module docstring)."""
    from .map_api import MapAPI
    from .nuplan_map import find_map_file, read_nuplan_layers
    from .raw_metric_cache import build_metric_cache, log_scenes

    root, logs = _layout(Path(path))
    if not logs:
        raise MapError(f"{path}: no OpenScene logs ({NAVSIM_LOGS}/<split>/<log>.pkl)")
    maps = maps_root(root)
    apis: dict[str, MapAPI] = {}
    out = []
    bar = None
    if progress and len(logs) > 20:
        from tqdm import tqdm

        bar = tqdm(total=len(logs), unit="log", desc="metric caches from raw logs")
    for log in logs:
        for frames in log_scenes(log):
            location = str(frames[3].get("map_location", ""))
            location = _LOCATION_ALIASES.get(location, location)
            if location not in apis:
                apis[location] = MapAPI(read_nuplan_layers(find_map_file(maps, location)))
            out.append(build_metric_cache(frames, apis[location], where=str(log)).to_scoring_scene())
        if bar is not None:
            bar.update(1)
    if bar is not None:
        bar.close()
    return out


class NavsimRawReader:
    """``kind = "scenes"``: a NAVSIM data root with ``navsim_logs/``, a split folder or one log."""

    kind = "scenes"

    def can_read(self, path: Path) -> bool:
        path = Path(path)
        if path.is_file():
            return path.suffix == ".pkl" and path.parent.parent.name == NAVSIM_LOGS
        return path.is_dir() and ((path / NAVSIM_LOGS).is_dir() or path.parent.name == NAVSIM_LOGS)

    def load(self, path: Path) -> list:
        return load_raw_scenes(path)
