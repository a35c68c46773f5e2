"""The first phase of a Geo-QA build: what each scene can answer, computed once per scene.

For every category a scene is *eligible* when one of the category's generators answers there (drawn
with the scene's own stream ``[seed, index]``, exactly as :func:`geovla_core.qa.sampling.eligible_scenes`
does), and each generator's facts (its map queries at the pose) are kept, pickled, so that drawing the
samples afterwards needs neither the scene nor its map. Scenes are independent of one another, so this
phase runs in chunks on any executor (:mod:`geovla_core.executors`) with the same result.
"""

from __future__ import annotations

import contextlib
import gc
import io
import os
import pickle
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterator, Mapping, Sequence

import numpy as np

from ..errors import DatasetError
from .categories import builtin_categories
from .generators.base import QAGenerator
from .scene import QAScene, front_image

__all__ = ["SceneFacts", "ScanTask", "fact_based", "scan_scene", "scan_chunk", "encode_chunk", "encode_jpeg",
           "JPEG_QUALITY", "select_generators"]

JPEG_QUALITY = 92


def fact_based(gen: Any) -> bool:
    """True for a generator whose answers depend on the scene only through its memoised facts (every
    built-in one): its samples can then be drawn from a :class:`SceneFacts`."""
    return isinstance(gen, QAGenerator) and type(gen).generate is QAGenerator.generate


@dataclass(frozen=True)
class SceneFacts:
    """One scene as the sampling phase sees it: token, eligibility per category (in the build's category
    order), each fact-based generator's facts (pickled) and where its front image comes from."""

    index: int
    token: str
    eligible: tuple[bool, ...]
    facts: Mapping[str, bytes]
    image: tuple[str, Any] | None = None  # ("link", jpeg path) | ("encode", loader) | None

    def memo(self, key: str, fn: Any = None) -> Any:
        """The facts under ``key`` (a fresh copy each call: variants only read them)."""
        try:
            return pickle.loads(self.facts[key])
        except KeyError:
            raise DatasetError(f"scene {self.token}: no facts recorded for {key!r}") from None


def scan_scene(scene: QAScene, index: int, groups: Mapping[str, Sequence[tuple[str, Any]]], seed: int,
               image: tuple[str, Any] | None = None, *, keep_facts: bool = True) -> SceneFacts:
    """``scene``'s eligibility per category and (with ``keep_facts``) its generators' pickled facts."""
    eligible = []
    for gens in groups.values():
        rng = np.random.default_rng([seed & 0xFFFFFFFF, index])
        eligible.append(any(g.generate(scene, rng) is not None for _, g in gens))
    facts: dict[str, bytes] = {}
    for gens in groups.values() if keep_facts else ():
        for _, g in gens:
            if fact_based(g) and g.facts_key not in facts:
                value = scene.memo(g.facts_key, lambda g=g: g.facts(scene))
                facts[g.facts_key] = pickle.dumps(value, protocol=pickle.HIGHEST_PROTOCOL)
    return SceneFacts(index, scene.token, tuple(eligible), facts, image)


@dataclass(frozen=True)
class ScanTask:
    """Some scenes (indices into the split) of a scene dataset directory."""

    root: str
    split: str | None
    indices: tuple[int, ...]
    kind: str
    generators: tuple[str, ...] | None
    seed: int


def plan_chunks(map_names: Sequence[str], workers: int, step: int) -> list[tuple[int, ...]]:
    """Scene indices in chunks of at most ``step``, dealt so that task ``j`` on worker ``j % workers`` (the
    local executor's affinity) gives each worker one contiguous run of maps: a map is loaded by one worker,
    or two where a run ends, instead of by every worker. Empty chunks pad the shorter runs."""
    order = sorted(range(len(map_names)), key=lambda i: (map_names[i], i))
    workers = max(1, workers)
    size = -(-len(order) // workers)
    runs = [order[w * size:(w + 1) * size] for w in range(workers)]
    per_run = []
    for run in runs:
        chunks, cur = [], []
        for i in run:
            if cur and (len(cur) == step or map_names[i] != map_names[cur[-1]]):
                chunks.append(tuple(cur))
                cur = []
            cur.append(i)
        if cur:
            chunks.append(tuple(cur))
        per_run.append(chunks)
    depth = max(len(c) for c in per_run)
    return [per_run[w][j] if j < len(per_run[w]) else () for j in range(depth) for w in range(workers)]


_DATASETS: dict[tuple, Any] = {}
_MAPS: dict[tuple[str, str], Any] = {}


def _dataset(root: str, split: str | None):
    """The scene dataset at ``root``, opened once per process (workers serve many tasks) and opened again
    when it was rebuilt since (a new file, or the same file changed)."""
    from ..scenes.dataset import MANIFEST, RECORDS, SceneDataset

    try:
        st = [(x.st_ino, x.st_mtime_ns, x.st_size) for x in (os.stat(Path(root) / f) for f in (RECORDS, MANIFEST))]
    except OSError:
        st = None  # SceneDataset names what is missing
    key = (root, split, str(st))
    if key not in _DATASETS:
        _DATASETS.clear()
        _DATASETS[key] = SceneDataset(root, split=split, load_images=False)
    return _DATASETS[key]


def _road_map(scene: Any):
    key = (scene.map_ref.path, scene.map_ref.name)
    if key not in _MAPS:  # resolving the map's path once per map, not once per scene
        _MAPS[key] = scene.load_map()
    return _MAPS[key]


def load_qa_scene(ds: Any, i: int) -> tuple[QAScene, tuple[str, Any]]:
    """QA scene ``i`` of a scene dataset and its image source: a recorded JPEG (NAVSIM's CAM_F0) is
    linked as is, anything else is encoded to JPEG when written."""
    from .sources import qa_scene_from_scene

    scene, recorded, loader = ds.scene_and_image(i)
    jpeg = recorded is not None and recorded.suffix.lower() in (".jpg", ".jpeg")
    source = ("link", str(recorded)) if jpeg else ("encode", loader)
    return qa_scene_from_scene(scene, recorded if jpeg else loader, road_map=_road_map(scene)), source


@contextlib.contextmanager
def gc_paused() -> Iterator[None]:
    """No cyclic garbage collection inside the block: a scene's JSON record makes thousands of short-lived
    lists, and each collection they trigger walks the loaded maps' objects too (about a tenth of the
    scan's CPU); what a chunk leaves for the collector is collected after it."""
    was = gc.isenabled()
    gc.disable()
    try:
        yield
    finally:
        if was:
            gc.enable()


def select_generators(kind: str, names: Sequence[str] | None = None) -> dict[str, list[tuple[str, Any]]]:
    """Registered generators grouped by category, in the built-in category order.

    ``names`` picks registered generators by name (e.g. a plugin's LLM-written variant); by default
    every registered generator of ``kind`` is used, several of one category sharing its quota.
    """
    from ..plugins import get_registry

    reg = get_registry("qa_generator")
    entries = [reg.entry(n) for n in names] if names else [e for e in reg if getattr(e.obj, "kind", "static") == kind]
    groups: dict[str, list[tuple[str, Any]]] = {}
    for e in entries:
        gkind = getattr(e.obj, "kind", "static")
        if gkind != kind:
            raise DatasetError(f"generator {e.name!r} is {gkind}, but a {kind} dataset was asked for")
        cat = getattr(e.obj, "category", None)
        if not isinstance(cat, str) or not cat:
            raise DatasetError(f"generator {e.name!r} has no category")
        groups.setdefault(cat, []).append((e.name, e.obj))
    if not groups:
        raise DatasetError(f"no {kind} Geo-QA generators are registered")
    order = {c: i for i, c in enumerate(builtin_categories(kind))}
    return {c: groups[c] for c in sorted(groups, key=lambda c: (order.get(c, len(order)), c))}


def scan_chunk(task: ScanTask) -> list[SceneFacts]:
    """:func:`scan_scene` over one chunk of a scene dataset (an executor task)."""
    ds = _dataset(task.root, task.split)
    groups = select_generators(task.kind, task.generators)
    out = []
    with gc_paused():
        for i in task.indices:
            qs, source = load_qa_scene(ds, i)
            out.append(scan_scene(qs, i, groups, task.seed, source))
    return out


def encode_jpeg(token: str, image: Any) -> bytes:
    """A front image (array, path or loader) as the JPEG bytes Geo-QA stores."""
    from PIL import Image

    arr = front_image(token, image)
    if arr is None:
        raise DatasetError(f"scene {token}: has no front image to pair with its Geo-QA samples")
    buf = io.BytesIO()
    Image.fromarray(arr).save(buf, format="JPEG", quality=JPEG_QUALITY)
    return buf.getvalue()


def encode_chunk(items: Sequence[tuple[str, Any]]) -> list[bytes]:
    """:func:`encode_jpeg` over ``(token, image)`` pairs (an executor task)."""
    return [encode_jpeg(token, image) for token, image in items]


def link_or_copy(src: str | Path, target: Path, token: str) -> None:
    """A recorded camera JPEG stays byte for byte: hard-linked where the filesystem allows, else copied."""
    import os
    import shutil

    src = Path(src)
    if not src.is_file():
        raise DatasetError(f"scene {token}: front image {src} is missing")
    try:
        os.link(src, target)
    except OSError:
        shutil.copyfile(src, target)
