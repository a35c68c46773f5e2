"""Building a scene dataset from maps: logged scenes where a map has recorded traffic, generated scenes
on every map, each rendered by the front camera and written with :class:`DatasetWriter`.

Deterministic for a seed whatever the number of worker processes: generated scene ``j`` of a map is
drawn from ``SeedSequence([seed, crc32(map name), j, attempt])`` and results are written in task order.
"""

from __future__ import annotations

import zlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterable, Sequence

import numpy as np

from geovla_core.errors import DatasetError, MapError

from .camera import Camera, CameraConfig
from .dataset import DatasetWriter
from .frames import world_to_ego_poses
from .generated import GeneratorConfig, draw_scene, finish_scenes
from .logged import EGO_TYPES, ego_anchor_times, logged_scenes
from .render import Boxes, render_front
from .scene import MapRef, Scene, load_map_cached

__all__ = ["BuildConfig", "bundled_map_files", "build_dataset", "render_scene", "iter_scenes"]

MAP_SUFFIXES = (".xml", ".xodr", ".osm")
CHUNK = 25
MAX_ATTEMPTS = 25


def bundled_map_files() -> list[Path]:
    """The sample maps shipped with geovla-core and with the installed map-source plugins (Lanelet2's),
    ordered by (format folder, file name)."""
    from geovla_core.maps.samples import installed_sample_maps

    return [p for p in installed_sample_maps() if p.suffix.lower() in MAP_SUFFIXES]


@dataclass
class BuildConfig:
    """What to build. ``n`` is the total number of scenes: every logged scene first (up to ``n``),
    generated scenes spread evenly over the maps for the rest. Maps named in ``holdout`` (by map name,
    file name or stem) get ``split = "holdout"``, the others ``"train"``."""

    maps: list[Path] = field(default_factory=bundled_map_files)
    n: int = 2000
    seed: int = 0
    holdout: list[str] = field(default_factory=list)
    camera: CameraConfig = field(default_factory=CameraConfig)
    include_logged: bool = True
    logged_stride_s: float = 0.5
    workers: int = 1
    generator: GeneratorConfig = field(default_factory=GeneratorConfig)
    #: build no scene at all on the ``holdout`` maps (e.g. a second set of scenes on the training maps only)
    skip_holdout: bool = False
    #: inserted into generated scenes' tokens (``<map>-gen-<tag>-<index>``) so two builds never share a token
    token_tag: str = ""
    #: where the tasks run: ``local`` (``workers`` processes) or ``ray`` (:mod:`geovla_core.executors`);
    #: the dataset is byte-identical either way
    executor: str = "local"


def render_scene(scene: Scene, rmap, camera: Camera) -> Scene:
    """The scene with its front image: map plus the agents visible at frame 0 as boxes."""
    a = scene.agents
    ok = a.valid[0] if a.num_agents else np.zeros(0, bool)
    if ok.any():
        local = world_to_ego_poses(a.poses[0, ok], scene.ego_pose)
        boxes = Boxes.from_agents(local[:, :2], local[:, 2], a.sizes[ok, 0], a.sizes[ok, 1],
                                  [t for t, k in zip(a.types, ok) if k])
    else:
        boxes = None
    return scene.with_image(render_front(rmap, scene.ego_pose, boxes, camera))


def _split_of(path: Path, name: str, holdout: Sequence[str]) -> str:
    keys = {name, path.name, path.stem}
    return "holdout" if any(h in keys for h in holdout) else "train"


def _generated(rmap, ref: MapRef, stem: str, seed: int, indices: Sequence[int], gen_cfg: GeneratorConfig,
               tag: str) -> list[Scene]:
    """Generated scenes ``indices`` of a map: scene ``j`` is the first successful attempt of
    ``SeedSequence([seed, crc32(map name), j, attempt])``. A draw that fails is drawn again at once (its
    next attempt); the drawn scenes are simulated together, and those that fail in the simulation (a
    collision) take their next attempts in another round: the same scenes as trying each ``j`` alone."""
    key = zlib.crc32(rmap.name.encode())
    found: dict[int, Scene] = {}
    attempt = dict.fromkeys(indices, 0)  # each scene's next attempt
    pending = list(indices)
    while pending:
        drawn = []
        for j in pending:
            d = None
            while d is None and attempt[j] < MAX_ATTEMPTS:
                d = draw_scene(rmap, np.random.default_rng(np.random.SeedSequence([seed, key, j, attempt[j]])), gen_cfg)
                attempt[j] += 1
            if d is not None:
                drawn.append((j, d))
        tokens = [f"{stem}-gen-{tag + '-' if tag else ''}{j:06d}" for j, _ in drawn]
        for (j, _), sc in zip(drawn, finish_scenes(ref, tokens, [d for _, d in drawn], gen_cfg)):
            if sc is not None:
                found[j] = sc
        pending = [j for j, _ in drawn if j not in found and attempt[j] < MAX_ATTEMPTS]
    return [found[j] for j in indices if j in found]


def _task(args: tuple) -> list[Scene]:
    kind, map_path, name, split, seed, indices, cam_cfg, gen_cfg, stride, tag = args
    rmap = load_map_cached(map_path)
    ref = MapRef.for_file(map_path, rmap.name)
    cam = Camera(cam_cfg)
    out: list[Scene] = []
    if kind == "logged":
        from geovla_core.maps import load_tracks

        scenes = logged_scenes(rmap, ref, load_tracks(map_path), stride)
        scenes = [scenes[i] for i in indices if i < len(scenes)]
    else:
        scenes = _generated(rmap, ref, Path(map_path).stem, seed, indices, gen_cfg, tag)
    for sc in scenes:
        sc = render_scene(sc, rmap, cam)
        out.append(Scene(**{**sc.__dict__, "split": split}))
    return out


def _count_logged(path: Path, stride: float) -> int:
    from geovla_core.maps import load_tracks

    try:
        tracks = load_tracks(path)
    except MapError:
        raise
    return sum(len(ego_anchor_times(t, stride)) for t in tracks if t.obstacle_type in EGO_TYPES)


def iter_scenes(cfg: BuildConfig) -> tuple[int, Iterable[list[Scene]], dict[str, Any]]:
    """``(expected count, iterator over lists of rendered scenes, info)`` for ``cfg``."""
    if cfg.n < 1:
        raise DatasetError(f"number of scenes must be positive, got {cfg.n}")
    if cfg.token_tag and not str(cfg.token_tag).replace("_", "").isalnum():
        raise DatasetError(f"token_tag must be letters, digits or '_' (it becomes part of file names), got {cfg.token_tag!r}")
    maps = [Path(p) for p in cfg.maps]
    if not maps:
        raise DatasetError("no maps given")
    names = {}
    for p in maps:
        names[p] = load_map_cached(str(p)).name  # fails early, naming the file, on a bad map
    if cfg.skip_holdout:
        maps = [p for p in maps if _split_of(p, names[p], cfg.holdout) == "train"]
        if not maps:
            raise DatasetError(f"every map is held out ({list(cfg.holdout)}), so skip_holdout leaves none")
    tasks: list[tuple] = []
    n_logged = 0
    if cfg.include_logged:
        for p in maps:
            k = min(_count_logged(p, cfg.logged_stride_s), cfg.n - n_logged)
            if k > 0:  # one task per map: its logged scenes share the track set
                tasks.append(("logged", str(p), names[p], _split_of(p, names[p], cfg.holdout), cfg.seed,
                              list(range(k)), cfg.camera, cfg.generator, cfg.logged_stride_s, cfg.token_tag))
                n_logged += k
    n_gen = cfg.n - n_logged
    per_map = [n_gen // len(maps) + (1 if i < n_gen % len(maps) else 0) for i in range(len(maps))]
    for p, q in zip(maps, per_map):
        for c in range(0, q, CHUNK):
            tasks.append(("generated", str(p), names[p], _split_of(p, names[p], cfg.holdout), cfg.seed,
                          list(range(c, min(c + CHUNK, q))), cfg.camera, cfg.generator, cfg.logged_stride_s, cfg.token_tag))
    info = {"seed": cfg.seed, "maps": [MapRef.for_file(p, names[p]).path for p in maps],
            "holdout_maps": sorted({names[p] for p in maps if _split_of(p, names[p], cfg.holdout) == "holdout"}),
            "requested": cfg.n}

    def run() -> Iterable[list[Scene]]:
        if cfg.executor == "local" and cfg.workers <= 1:
            for t in tasks:
                yield _task(t)
            return
        from ..executors import get_executor

        with get_executor(cfg.executor, cfg.workers) as ex:  # a killed worker: one ExecutorError, no hang
            yield from ex.map(_task, tasks)

    return cfg.n, run(), info


def build_dataset(cfg: BuildConfig, out: str | Path, *, overwrite: bool = False,
                  progress: Callable[[int], None] | None = None) -> dict[str, Any]:
    """Build the dataset into ``out``; returns the manifest. ``progress(k)`` is called as scenes land."""
    total, batches, info = iter_scenes(cfg)
    with DatasetWriter(out, cfg.camera, overwrite=overwrite, info=info) as writer:
        for batch in batches:
            for sc in batch:
                writer.add(sc)
            if progress is not None:
                progress(len(batch))
        manifest = writer.close()
    manifest["turning"] = sum(v for k, v in manifest["counts"]["scenario"].items() if k.endswith("_turn"))
    return manifest
